//! `robosync run` and `robosync scenario`.

use crate::estimate::{self, Estimate};
use crate::progress::Progress;
use clap::{Args, Subcommand};
use robosync_report::run_folder::{human_summary, summary, write_run_with, RecordOptions};
use robosync_scenario::{resolve, Source, PRESETS};
use robosync_scenario::{Scenario, ScenarioError};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Where a scenario comes from, shared by every command that takes one.
#[derive(Args, Clone, Debug)]
pub struct ScenarioArgs {
    /// Scenario file (TOML). Without it, the preset is used.
    pub scenario: Option<PathBuf>,
    /// Built-in preset to use when no file is given.
    #[arg(long, default_value = "paper", value_parser = clap::builder::PossibleValuesParser::new(PRESETS))]
    pub preset: String,
    /// Override any scenario field, e.g. --set link.period_s=0.05 --set robots.1.theta_rad=3.1
    /// (lists are indexed by number; values are TOML: 0.5, "chain", [0.1, 0.2]).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

impl ScenarioArgs {
    /// Loads, overrides and validates the scenario; a scenario the user must fix is a usage
    /// error that names the file or preset.
    pub fn load(&self) -> anyhow::Result<Scenario> {
        self.read(resolve)
    }

    /// The file or preset, for messages.
    pub fn origin(&self) -> String {
        match &self.scenario {
            Some(p) => p.display().to_string(),
            None => format!("preset {}", self.preset),
        }
    }

    /// The source of these arguments: the file (read here) or the preset.
    pub fn source(&self) -> anyhow::Result<Source> {
        Ok(match &self.scenario {
            Some(path) => Source::File {
                path: path.clone(),
                // A missing or unreadable scenario is the user's to fix: exit status 2.
                text: std::fs::read_to_string(path).map_err(|e| {
                    crate::ui::usage(format!(
                        "cannot read the scenario file {}: {}",
                        path.display(),
                        crate::ui::io_reason(&e)
                    ))
                })?,
            },
            None => Source::Preset(self.preset.clone()),
        })
    }

    /// Reads the scenario with `how` ([`resolve`] or [`robosync_scenario::load`]).
    fn read(
        &self,
        how: fn(&Source, &[String]) -> Result<Scenario, ScenarioError>,
    ) -> anyhow::Result<Scenario> {
        let source = self.source()?;
        how(&source, &self.sets).map_err(|e| {
            let origin = self.origin();
            let tail = if matches!(e, ScenarioError::Invalid(_)) {
                "\nnothing was run and nothing was written."
            } else {
                ""
            };
            crate::ui::usage(format!("in {origin}: {e}{tail}"))
        })
    }
}

/// Arguments of `robosync run`.
#[derive(Args, Debug)]
#[command(
    after_help = "Writes into OUT (moved into place whole when the run ends):\n  \
summary.json     the resolved scenario and per-robot metrics\n  \
timeseries.csv   every recorded instant of every recorded robot\n  \
states, paths, errors (.png and .svg)   the figures of every run\n  \
cipher (.png, .svg)   the mask and what an eavesdropper decodes (link.cipher = \"chaos\")\n  \
safety (.png, .svg)   distances and the filter's interventions (with [safety])\n  \
index.html       the run page: figures, metrics and a playback in one file\n  \
run.mcap         with --mcap: the recording for Foxglove\n\
A missing or invalid scenario writes nothing and exits with status 2."
)]
pub struct RunArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Output folder (default: out/<scenario name>); an earlier run there is replaced.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print summary.json on stdout instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// Also write OUT/run.mcap: poses, references, errors, commands and the link's frames as
    /// sent and as decoded, for Foxglove (see `robosync replay --help`).
    #[arg(long)]
    pub mcap: bool,
    /// Stream the run to Foxglove while it plays at real time: a Foxglove WebSocket server
    /// on ADDR (default 127.0.0.1:8765, loopback) with the channels of the MCAP recording.
    /// The server speaks the Foxglove WebSocket protocol under the subprotocol name
    /// foxglove.sdk.v1 (Foxglove's current name; clients that offer only
    /// foxglove.websocket.v1 are refused). The simulation runs first; the playback starts
    /// when the first client has subscribed (or after --startup-s), and its recorded
    /// instants are published at the wall-clock time they fall on (see --time-scale), so a
    /// viewer sees the run from t = 0. Give an address as --live=HOST:PORT.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = robosync_live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// With --live: simulated seconds per wall-clock second (2 plays twice as fast).
    #[arg(long, default_value_t = 1.0, requires = "live")]
    pub time_scale: f64,
    /// With --live: start playing after this many seconds even if no client has connected
    /// (default: wait for the first client; Ctrl-C stops waiting).
    #[arg(long, value_name = "S", requires = "live")]
    pub startup_s: Option<f64>,
}

/// `robosync run`.
pub fn run(a: RunArgs) -> anyhow::Result<ExitCode> {
    let scenario = a.scenario.load()?;
    if scenario.plant.is_physics() {
        return Err(crate::ui::usage(
            "plant.kind = \"mujoco\": `robosync run` is the kinematic engine; run the physics \
             with `robosync fleet`, or add --set plant.kind=\"kinematic\"",
        ));
    }
    if let Some(w) = scenario.settle_window_warning(scenario.duration_s) {
        eprintln!("warning: {w}");
    }
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&scenario.name));
    let live = match &a.live {
        Some(addr) => {
            if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
                return Err(crate::ui::usage(format!(
                    "--time-scale {}: must be a positive number of simulated seconds per second",
                    a.time_scale
                )));
            }
            if let Some(s) = a.startup_s {
                if !(s.is_finite() && s >= 0.0) {
                    return Err(crate::ui::usage(format!(
                        "--startup-s {s}: give a number of seconds ≥ 0"
                    )));
                }
            }
            let addr = robosync_live::parse_addr(addr).map_err(crate::ui::usage)?;
            let server = robosync_live::LiveServer::start(addr)?;
            eprintln!(
                "live: Foxglove WebSocket server on ws://{} (Foxglove: Open connection → \
                 Foxglove WebSocket)",
                server.local_addr()
            );
            Some(server)
        }
        None => None,
    };
    let estimate = Estimate::of(&scenario);
    if let Some(why) =
        estimate::available_memory().and_then(|free| estimate.refusal(&scenario, free))
    {
        return Err(crate::ui::usage(format!(
            "in {}: {why}",
            a.scenario.origin()
        )));
    }
    let label = format!("simulating {}", scenario.name);
    let progress = if estimate.is_big() {
        let wall = estimate::wall_time_s(&scenario, &estimate)
            .map(|s| format!("about {}", estimate::duration(s)))
            .unwrap_or_else(|| "an unknown time".into());
        eprintln!(
            "{}: {} steps × {} robots = {} robot-steps, {wall} of wall time, {} of memory \
             ({} of recorded series, {} of engine state)",
            scenario.name,
            estimate::count(estimate.steps),
            estimate.robots,
            estimate::count(estimate.robot_steps),
            estimate::bytes(estimate.memory_bytes),
            estimate::bytes(estimate.series_bytes),
            estimate::bytes(estimate.state_bytes)
        );
        Progress::counting(label, "steps", std::time::Duration::ZERO)
    } else {
        Progress::new(label)
    };
    let start = Instant::now();
    let output = robosync_sim::run(&scenario, |done, total| progress.update(done, total))?;
    let wall = start.elapsed().as_secs_f64();
    let dir = write_run_with(
        &out_dir,
        &scenario,
        &output,
        wall,
        RecordOptions { mcap: a.mcap },
    )?;
    if a.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&summary(&scenario, &output, wall))?
        )?;
    } else {
        out!("{}", human_summary(&scenario, &output, wall))?;
        let mut files = robosync_report::run_folder::run_files(&scenario);
        if a.mcap {
            files.push(robosync_records::mcap::RUN_MCAP);
        }
        let files = files.join(", ");
        outln!("wrote {}/ ({files})", dir.display())?;
    }
    if let Some(server) = live {
        let ids: Vec<String> = scenario.robots.iter().map(|r| r.id.clone()).collect();
        server.advertise_run(&ids, &output)?;
        let stop = crate::ui::stop_flag()?;
        match a.startup_s {
            Some(s) => eprintln!(
                "live: waiting up to {s} s for a client on ws://{} before playing",
                server.local_addr()
            ),
            None => eprintln!(
                "live: waiting for a client on ws://{} before playing (--startup-s S plays \
                 after S s without one; Ctrl-C stops)",
                server.local_addr()
            ),
        }
        let came = server.wait_for_client(a.startup_s.map(Duration::from_secs_f64), stop);
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!("live: stopped before playing");
            server.stop();
            return Ok(ExitCode::SUCCESS);
        }
        if !came {
            eprintln!(
                "live: no client after {} s; playing anyway",
                a.startup_s.unwrap_or(0.0)
            );
        }
        eprintln!(
            "live: playing {} instants at {}× real time ({:.1} s); Ctrl-C stops",
            output.timeseries.t_s.len(),
            a.time_scale,
            scenario.duration_s / a.time_scale
        );
        let stats = robosync_live::play(&server, &ids, &output, a.time_scale, stop)?;
        eprintln!(
            "live: published {} instants ({} late) to {} connected client(s)",
            stats.instants,
            stats.late,
            server.client_count()
        );
        server.stop();
    }
    Ok(ExitCode::SUCCESS)
}

/// `robosync scenario ...`.
#[derive(Subcommand, Debug)]
pub enum ScenarioCommand {
    /// Print a scenario as commented TOML (the preset by default: scenarios/paper.toml);
    /// a file is shown merged over its base (`extends`, by default the paper).
    Show(ShowArgs),
    /// Validate a scenario and report every problem; exit status 2 when there is one.
    Check(ScenarioArgs),
}

/// Arguments of `robosync scenario show`.
#[derive(Args, Debug)]
pub struct ShowArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Print the full scenario that runs: the `[fleet]` expanded into `[[robots]]`, every
    /// field validated.
    #[arg(long)]
    pub resolved: bool,
}

/// `robosync scenario`.
pub fn scenario(c: ScenarioCommand) -> anyhow::Result<ExitCode> {
    match c {
        ScenarioCommand::Show(a) => {
            let s = if a.resolved {
                a.scenario.load()?
            } else {
                a.scenario.read(robosync_scenario::load)?
            };
            let text = s.to_commented_toml()?;
            crate::ui::emit(|w| write!(w, "{text}"))?;
            Ok(ExitCode::SUCCESS)
        }
        ScenarioCommand::Check(a) => {
            let s = a.load()?;
            outln!(
                "scenario {} is valid: {} robots, {} steps",
                s.name,
                s.robots.len(),
                s.step_count()
            )?;
            Ok(ExitCode::SUCCESS)
        }
    }
}
