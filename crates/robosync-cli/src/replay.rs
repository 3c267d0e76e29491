//! `robosync replay FILE`: what a recording holds, and the run's figures drawn again from it.

use anyhow::Context;
use clap::Args;
use robosync_records::flight::recover_file;
use robosync_records::mcap::read_recording;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `robosync replay`.
#[derive(Args, Debug)]
#[command(
    long_about = "Summarise an MCAP recording: every channel with its schema, encoding, message \
count and time span, and for a robosync run recording the scenario and its metrics. With \
--figures DIR, draw the figures of `robosync run` (states, paths, errors and, for a chaos link, \
cipher) again from the recording alone.\n\n\
Recordings come from `robosync run --mcap` and `robosync fleet --mcap` (OUT/run.mcap) and from \
`robosync leader|follower --mcap FILE`. Any other MCAP file is summarised too. To look at a run \
in Foxglove, open the file there (File → Open local file): /tf and /robots/<id>/pose show in \
the 3D panel, and any field of /robots/<id>/state (error_m, nu_mps, omega_radps …) plots in a \
Plot panel.",
    after_help = "Examples:\n  robosync run --mcap && robosync replay out/paper/run.mcap\n  \
robosync replay out/paper/run.mcap --figures out/replayed --json\n  \
robosync replay leader.mcap --recover leader-whole.mcap"
)]
pub struct ReplayArgs {
    /// The recording (.mcap).
    pub file: PathBuf,
    /// Draw the run's figures again into this folder (PNG and SVG).
    #[arg(long, value_name = "DIR")]
    pub figures: Option<PathBuf>,
    /// Make a recording whole first: read every complete chunk of FILE — a node's flight
    /// recording left by a killed process, or any MCAP file cut off — and write it to OUT
    /// with its summary and index (OUT may be FILE itself); then summarise OUT.
    #[arg(long, value_name = "OUT")]
    pub recover: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `robosync replay`.
pub fn replay(mut a: ReplayArgs) -> anyhow::Result<ExitCode> {
    let mut recovered = None;
    if let Some(out) = a.recover.take() {
        let r = recover_file(&a.file, &out).map_err(|e| {
            crate::ui::usage(format!("{} cannot be recovered: {e}", a.file.display()))
        })?;
        if !a.json {
            eprintln!(
                "{}: {}; {} messages on {} channels{} → {}",
                a.file.display(),
                if r.complete {
                    "complete".to_string()
                } else {
                    format!(
                        "cut off (a killed writer), {} bytes after its last complete chunk dropped",
                        r.dropped_bytes
                    )
                },
                r.messages,
                r.channels,
                r.last_s
                    .map(|t| format!(", the last at t = {t:.3} s"))
                    .unwrap_or_default(),
                out.display()
            );
        }
        a.file = out;
        recovered = Some(r);
    }
    let bytes = std::fs::read(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let rec = match read_recording(&bytes) {
        Ok(r) => r,
        Err(e) => {
            return Err(crate::ui::usage(format!(
                "{} is not a readable MCAP recording: {e}; if a process was killed while \
                 writing it, `robosync replay {} --recover OUT` keeps every complete chunk",
                a.file.display(),
                a.file.display()
            )));
        }
    };
    let mut drawn = Vec::new();
    if let Some(dir) = &a.figures {
        let (Some(scenario), Some(output)) = (&rec.scenario, &rec.output) else {
            return Err(crate::ui::usage(format!(
                "{} has no robosync run metadata, so there is nothing to draw; \
                 --figures needs a recording from `robosync run --mcap` or `robosync fleet --mcap`",
                a.file.display()
            )));
        };
        if output.timeseries.t_s.is_empty() {
            return Err(crate::ui::usage(format!(
                "{} has no /robots/<id>/state messages to draw",
                a.file.display()
            )));
        }
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (name, fig) in robosync_report::run_folder::figures(scenario, output) {
            fig.save(&dir.join(name))
                .with_context(|| format!("drawing {name} into {}", dir.display()))?;
            drawn.push(format!("{name}.png"));
            drawn.push(format!("{name}.svg"));
        }
    }
    let metrics = rec
        .summary
        .as_ref()
        .and_then(|s| s.get("robots"))
        .cloned()
        .unwrap_or(serde_json::Value::Null);
    if a.json {
        let v = json!({
            "file": a.file.display().to_string(),
            "robosync_version": rec.version,
            "scenario": rec.scenario.as_ref().map(|s| s.name.clone()),
            "channels": rec.channels,
            "messages": rec.channels.iter().map(|c| c.messages).sum::<u64>(),
            "robots": metrics,
            "figures": drawn,
            "recovered": recovered,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let total: u64 = rec.channels.iter().map(|c| c.messages).sum();
    match (&rec.scenario, &rec.version) {
        (Some(s), v) => outln!(
            "{}: robosync {} recording of scenario {} ({} robots), {} channels, {total} messages",
            a.file.display(),
            v.as_deref().unwrap_or("?"),
            s.name,
            s.robots.len(),
            rec.channels.len()
        )?,
        (None, _) => outln!(
            "{}: MCAP file without robosync metadata, {} channels, {total} messages",
            a.file.display(),
            rec.channels.len()
        )?,
    }
    outln!(
        "  {:<34} {:<26} {:<6} {:>9} {:>19}",
        "topic",
        "schema",
        "enc.",
        "messages",
        "t [s]"
    )?;
    for c in &rec.channels {
        outln!(
            "  {:<34} {:<26} {:<6} {:>9} {:>9.3}–{:<9.3}",
            c.topic,
            c.schema,
            c.encoding,
            c.messages,
            c.first_s,
            c.last_s
        )?;
    }
    if let Some(robots) = metrics.as_object() {
        outln!(
            "  {:<14} {:>12} {:>12} {:>16}",
            "robot",
            "rms [m]",
            "max [m]",
            "max t≥settle [m]"
        )?;
        for (id, m) in robots {
            let g = |k: &str| m.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
            let settled = match m.get("error_max_after_settle_m").and_then(|v| v.as_f64()) {
                Some(e) => format!("{e:.3e}"),
                None => robosync_records::metrics::NO_SETTLED_SAMPLES.to_string(),
            };
            outln!(
                "  {:<14} {:>12.3e} {:>12.3e} {:>16}",
                id,
                g("error_rms_m"),
                g("error_max_m"),
                settled
            )?;
        }
    }
    if let Some(dir) = &a.figures {
        outln!("drew {} into {}/", drawn.join(", "), dir.display())?;
    }
    Ok(ExitCode::SUCCESS)
}
