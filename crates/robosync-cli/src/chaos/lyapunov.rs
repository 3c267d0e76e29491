//! `robosync chaos lyapunov`: the Lyapunov spectrum of the key's orbit.

use super::output::pretty;
use super::KeyArgs;
use crate::ui::{emit, usage};
use clap::Args;
use robosync_report::chaos::lyapunov::Spectrum;

/// Arguments of `robosync chaos lyapunov`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync chaos lyapunov                     the paper key, 10⁵ iterations\n  \
robosync chaos lyapunov --iterations 1000000 --json\n  \
robosync chaos lyapunov --key my-key.toml"
)]
pub struct LyapunovArgs {
    #[command(flatten)]
    pub key: KeyArgs,
    /// Iterations averaged over (more: more accurate; the error shrinks like 1/√N).
    #[arg(long, value_name = "N", default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    pub iterations: u64,
    /// Iterations discarded first, so that the orbit has reached its attractor.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub transient: u64,
    /// Print JSON: {"exponents": [λ1..λ4], "sum", "mean_log_abs_det_jacobian", "positive", "iterations", "transient"}.
    #[arg(long)]
    pub json: bool,
}

pub(super) fn lyapunov(a: &LyapunovArgs) -> anyhow::Result<()> {
    let key = a.key.load()?;
    let spectrum =
        Spectrum::measure(&key, a.iterations, a.transient).map_err(|e| usage(e.to_string()))?;
    if a.json {
        emit(|w| writeln!(w, "{}", pretty(&spectrum.to_json())))
    } else {
        emit(|w| w.write_all(spectrum.human(&a.key.describe()).as_bytes()))
    }
}
