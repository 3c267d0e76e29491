//! `robosync bench seal`: what sealing the leader's state for every follower costs per
//! control period (`robosync_net::bench::bench_fanout`).

use crate::ui::usage;
use clap::Args;
use robosync_link::Mode;
use std::process::ExitCode;

/// Arguments of `robosync bench seal`.
#[derive(Args, Debug)]
#[command(
    long_about = "Measure what sealing the leader's state costs per control period when every follower has \
its own link (sessions are per link, so the leader seals once per follower). For each fleet size and mode: \
that many links (the session modes after a real in-memory Noise handshake per link, whose median time is \
reported), then the time to seal one state for every link, median over many periods, as µs per period, ns \
per frame, percent of the period at --rate, and the ratio to none at the same size measured in the same run. \
Modes are interleaved over rounds so that a load change hits them alike.\n\nExamples:\n  \
robosync bench seal\n  robosync bench seal --followers 1,100,10000 --modes none,aead,session --json"
)]
pub struct BenchSealArgs {
    /// Fleet sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 100, 10_000])]
    pub followers: Vec<usize>,
    /// Modes, comma-separated (none is always measured: the ratios refer to it).
    #[arg(long, value_delimiter = ',', default_values_t = [Mode::None, Mode::Chaos, Mode::Aead, Mode::ChaosAead, Mode::Session, Mode::ChaosSession])]
    pub modes: Vec<Mode>,
    /// Control rate the budget refers to, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Measured time per (size, mode), s.
    #[arg(long, default_value_t = 0.5)]
    pub time: f64,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `robosync bench seal`.
pub fn bench_seal(a: BenchSealArgs) -> anyhow::Result<ExitCode> {
    let report = match robosync_net::bench::bench_fanout(&a.followers, &a.modes, a.rate, a.time, 5)
    {
        Ok(r) => r,
        Err(e @ robosync_net::bench::BenchError::Argument { .. }) => return Err(usage(e)),
        Err(e) => return Err(e.into()),
    };
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "seal cost per period at {} Hz (one seal per follower; ratios to plain, same run)",
        report.rate_hz
    )?;
    outln!(
        "{:>9} {:>14} {:>12} {:>10} {:>9} {:>8} {:>13}",
        "followers",
        "mode",
        "µs/period",
        "ns/frame",
        "% period",
        "× plain",
        "handshake µs"
    )?;
    for c in &report.cells {
        outln!(
            "{:>9} {:>14} {:>12.1} {:>10.0} {:>9.3} {:>8.2} {:>13}",
            c.followers,
            c.mode,
            c.period_us,
            c.per_frame_ns,
            c.budget_percent,
            c.ratio_to_plain,
            c.handshake_us
                .map_or("-".to_string(), |h| format!("{h:.0}"))
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
