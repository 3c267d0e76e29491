//! `robosync chaos bifurcation`: the flags; the diagram, its CSV and its report are
//! `robosync_report::chaos::bifurcation`.

use super::output::pretty;
use super::{finite_f64, KeyArgs};
use crate::ui::{emit, usage, write_atomic};
use anyhow::Context;
use clap::{Args, ValueEnum};
use robosync_chaos::BifurcationParam;
use robosync_report::chaos::bifurcation::BifurcationSweep;
use serde_json::json;
use std::path::PathBuf;

/// A parameter of the map that a bifurcation diagram sweeps.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamName {
    /// b: the gain of the second state of each 2-D map (paper −0.5; |b| < 1 keeps it bounded).
    B,
    /// c: the coupling strength (paper 4).
    C,
    /// η: the bifurcation parameter of the coupling (paper −0.5).
    Eta,
}

impl ParamName {
    /// The library's parameter.
    pub fn library(self) -> BifurcationParam {
        match self {
            Self::B => BifurcationParam::B,
            Self::C => BifurcationParam::C,
            Self::Eta => BifurcationParam::Eta,
        }
    }
}

/// Arguments of `robosync chaos bifurcation`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync chaos bifurcation --param b --from -1.5 --to 1.5 --steps 601\n  \
robosync chaos bifurcation --param eta --from -1 --to 0 --steps 401 --out out/eta\n  \
robosync chaos bifurcation --param c --from -10 --to 10 --steps 801 --json"
)]
pub struct BifurcationArgs {
    /// The parameter to sweep.
    #[arg(long, value_enum)]
    pub param: ParamName,
    /// First parameter value.
    #[arg(long, value_name = "X", allow_hyphen_values = true, value_parser = finite_f64)]
    pub from: f64,
    /// Last parameter value (greater than --from).
    #[arg(long, value_name = "Y", allow_hyphen_values = true, value_parser = finite_f64)]
    pub to: f64,
    /// Number of parameter values, both ends included (at least 1; 2 gives just --from and --to).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub steps: u64,
    #[command(flatten)]
    pub key: KeyArgs,
    /// Output folder; created if missing, earlier bifurcation.* files there are replaced.
    #[arg(long, value_name = "DIR", default_value = "out/bifurcation")]
    pub out: PathBuf,
    /// Iterations thrown away at each parameter value before sampling.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub transient: u64,
    /// Values of the masked component recorded at each parameter value.
    #[arg(long, value_name = "N", default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub samples: u64,
    /// Print a JSON report (files, points, diverged parameter values) instead of the text one.
    #[arg(long)]
    pub json: bool,
}

pub(super) fn bifurcation(a: &BifurcationArgs) -> anyhow::Result<()> {
    let whole = |n: u64, flag: &str| usize::try_from(n).with_context(|| flag.to_string());
    let sweep = BifurcationSweep::new(
        a.param.library(),
        (a.from, a.to),
        whole(a.steps, "--steps")?,
        whole(a.samples, "--samples")?,
        whole(a.transient, "--transient")?,
    )
    .map_err(|e| usage(e.to_string()))?;
    let key = a.key.load()?;
    let report = sweep.run(&key);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating output folder {}", a.out.display()))?;
    let csv_path = a.out.join("bifurcation.csv");
    write_atomic(&csv_path, sweep.csv(&key, &report).as_bytes())?;
    let saved = sweep
        .figure(&key, &report)
        .save(&a.out.join("bifurcation"))
        .context("drawing the bifurcation diagram")?;
    if a.json {
        let mut doc = sweep.json(&key, &report);
        doc["files"] = json!({ "png": saved.png, "svg": saved.svg, "csv": csv_path });
        emit(|w| writeln!(w, "{}", pretty(&doc)))
    } else {
        let text = format!(
            "{}wrote {}, {} and {}\n",
            sweep.human(&key, &report),
            saved.png.display(),
            saved.svg.display(),
            csv_path.display()
        );
        emit(|w| w.write_all(text.as_bytes()))
    }
}
