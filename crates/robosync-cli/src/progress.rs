//! The progress bar on stderr of long runs and sweeps: it appears only after its delay and
//! only when stderr is a terminal.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Reports `(done, total)` units of work; draws nothing before `delay` or off a terminal.
pub struct Progress {
    start: Instant,
    bar: std::sync::OnceLock<ProgressBar>,
    enabled: bool,
    label: String,
    unit: &'static str,
    delay: Duration,
}

impl Progress {
    /// Steps of one run, labelled `label`: a bar after the first second.
    pub fn new(label: impl Into<String>) -> Self {
        Self::counting(label, "steps", Duration::from_secs(1))
    }

    /// `unit`s of work (e.g. "runs"), labelled `label`: a bar once `delay` has passed.
    pub fn counting(label: impl Into<String>, unit: &'static str, delay: Duration) -> Self {
        Progress {
            start: Instant::now(),
            bar: std::sync::OnceLock::new(),
            enabled: std::io::stderr().is_terminal(),
            label: label.into(),
            unit,
            delay,
        }
    }

    /// Records progress.
    pub fn update(&self, done: u64, total: u64) {
        if !self.enabled {
            return;
        }
        if self.bar.get().is_none() && self.start.elapsed() >= self.delay && done < total {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            let template = format!(
                "{{msg}} [{{bar:40.cyan/blue}}] {{percent:>3}}% {{human_pos}}/{{human_len}} {}, {{elapsed}} elapsed, ETA {{eta}}",
                self.unit
            );
            if let Ok(style) = ProgressStyle::with_template(&template) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_message(self.label.clone());
            let _ = self.bar.set(bar);
        }
        if let Some(bar) = self.bar.get() {
            bar.set_position(done);
            if done >= total {
                bar.finish_and_clear();
            }
        }
    }
}
