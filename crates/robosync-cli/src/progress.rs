//! A progress bar on stderr for long runs: it appears only after a second and only when stderr
//! is a terminal.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Reports `(done, total)` steps; draws nothing for the first second or off a terminal.
pub struct Progress {
    start: Instant,
    bar: Option<ProgressBar>,
    enabled: bool,
    label: String,
}

impl Progress {
    /// A progress reporter labelled `label`.
    pub fn new(label: impl Into<String>) -> Self {
        Progress {
            start: Instant::now(),
            bar: None,
            enabled: std::io::stderr().is_terminal(),
            label: label.into(),
        }
    }

    /// Records progress.
    pub fn update(&mut self, done: u64, total: u64) {
        if !self.enabled {
            return;
        }
        if self.bar.is_none() && self.start.elapsed() > Duration::from_secs(1) && done < total {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            if let Ok(style) = ProgressStyle::with_template(
                "{msg} [{bar:40.cyan/blue}] {percent:>3}% {human_pos}/{human_len} steps, ETA {eta}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_message(self.label.clone());
            self.bar = Some(bar);
        }
        if let Some(bar) = &self.bar {
            bar.set_position(done);
            if done >= total {
                bar.finish_and_clear();
            }
        }
    }
}
