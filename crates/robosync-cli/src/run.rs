//! `robosync run` and `robosync scenario`.

use crate::progress::Progress;
use anyhow::Context;
use clap::{Args, Subcommand};
use robosync_report::run_folder::{human_summary, summary, write_run_with, RecordOptions};
use robosync_scenario::{resolve, Source, PRESETS};
use robosync_scenario::{Scenario, ScenarioError};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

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
        let source = match &self.scenario {
            Some(path) => Source::Toml {
                text: std::fs::read_to_string(path)
                    .with_context(|| format!("reading scenario file {}", path.display()))?,
            },
            None => Source::Preset(self.preset.clone()),
        };
        resolve(&source, &self.sets).map_err(|e| {
            let origin = match &self.scenario {
                Some(p) => p.display().to_string(),
                None => format!("preset {}", self.preset),
            };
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
    after_help = "Writes OUT/summary.json (the resolved scenario and per-robot metrics), \
OUT/timeseries.csv and the figures OUT/{states,paths,errors}.{png,svg}. \
A run whose scenario is invalid writes nothing and exits with status 2."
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
    /// (foxglove.websocket.v1) on ADDR (default 127.0.0.1:8765, loopback) with the channels
    /// of the MCAP recording. The simulation runs first, then its recorded instants are
    /// published at the wall-clock time they fall on (see --time-scale). Give an address
    /// as --live=HOST:PORT.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = robosync_live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// With --live: simulated seconds per wall-clock second (2 plays twice as fast).
    #[arg(long, default_value_t = 1.0, requires = "live")]
    pub time_scale: f64,
}

/// `robosync run`.
pub fn run(a: RunArgs) -> anyhow::Result<ExitCode> {
    let scenario = a.scenario.load()?;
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
    let start = Instant::now();
    let progress = Progress::new(format!("simulating {}", scenario.name));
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
        eprintln!(
            "live: playing {} instants at {}× real time ({:.1} s); Ctrl-C stops",
            output.timeseries.t_s.len(),
            a.time_scale,
            scenario.duration_s / a.time_scale
        );
        let stats = robosync_live::play(
            &server,
            &ids,
            &output,
            a.time_scale,
            crate::ui::stop_flag()?,
        )?;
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
    /// Print the resolved scenario (preset or file, with --set applied) as TOML.
    Show(ScenarioArgs),
    /// Validate a scenario and report every problem; exit status 2 when there is one.
    Check(ScenarioArgs),
}

/// `robosync scenario`.
pub fn scenario(c: ScenarioCommand) -> anyhow::Result<ExitCode> {
    match c {
        ScenarioCommand::Show(a) => {
            let s = a.load()?;
            crate::ui::emit(|w| write!(w, "{}", s.to_toml().map_err(std::io::Error::other)?))?;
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
