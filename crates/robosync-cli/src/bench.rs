//! `robosync bench`: the dispatch of the benchmarks, and `bench seal` and `bench link`
//! (`bench sim` and `bench sweep` have their own files).

use crate::ui::usage;
use clap::{Args, Subcommand};
use robosync_link::Mode;
use robosync_net::fleet::free_ports;
use robosync_net::{bench_link, BenchConfig, Transport, ZenohOptions, ZenohTransport};
use std::process::ExitCode;

/// `robosync bench ...`.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Latency and delivery of the leader's frames over Zenoh on loopback.
    Link(BenchLinkArgs),
    /// Simulation throughput in robot-steps per second on a star fleet.
    Sim(crate::bench_sim::BenchSimArgs),
    /// A sweep's wall time batched against unbatched (default: the 125-run sweep of docs/sweep-check.md).
    Sweep(crate::bench_sweep::BenchSweepArgs),
    /// The leader's seal cost per control period for fleets of 1, 100 and 10 000 followers.
    Seal(BenchSealArgs),
}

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

fn bench_seal(a: BenchSealArgs) -> anyhow::Result<ExitCode> {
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

/// Arguments of `robosync bench link`.
#[derive(Args, Debug)]
pub struct BenchLinkArgs {
    /// Followers (one Zenoh session and one link each).
    #[arg(long, default_value_t = 1)]
    pub followers: usize,
    /// Frames per second per link.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Measured time, s.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Channel mode: plain, chaos, aead, chaos+aead, session or chaos+session (the session
    /// modes first run each link's Noise handshake over Zenoh and report its time).
    #[arg(long, default_value = "aead")]
    pub mode: Mode,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
    /// Over mutual TLS (tls/127.0.0.1) with a development CA made for this run.
    #[arg(long)]
    pub tls: bool,
}

/// `robosync bench`.
pub fn bench(c: BenchCommand) -> anyhow::Result<ExitCode> {
    let a = match c {
        BenchCommand::Link(a) => a,
        BenchCommand::Sim(s) => return crate::bench_sim::bench_sim(s),
        BenchCommand::Sweep(s) => return crate::bench_sweep::bench_sweep(s),
        BenchCommand::Seal(s) => return bench_seal(s),
    };
    if a.followers == 0 || a.followers > 64 {
        return Err(usage(format!(
            "--followers is {}; use 1 to 64",
            a.followers
        )));
    }
    let port = free_ports(1)?[0];
    let scheme = if a.tls { "tls" } else { "tcp" };
    let ep = format!("{scheme}/127.0.0.1:{port}");
    // --- TLS (certs.rs): one certificate for the leader's session, one per follower's ---
    let pki = tempfile::Builder::new()
        .prefix("robosync-bench-pki-")
        .tempdir()?;
    let security = |id: &str| {
        a.tls.then(|| robosync_net::security::Security {
            tls: Some(robosync_net::security::TlsFiles {
                ca: pki.path().join("ca.pem"),
                cert: pki.path().join(format!("{id}.pem")),
                key: pki.path().join(format!("{id}.key")),
            }),
            access_control: None,
        })
    };
    if a.tls {
        let mut ids = vec!["leader".to_string()];
        ids.extend((0..a.followers).map(|i| format!("follower{i}")));
        crate::certs::write_pki(pki.path(), &ids, &crate::certs::with_loopback(&[]), 1)?;
    }
    let leader = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        security: security("leader"),
        ..Default::default()
    })?;
    let followers: Vec<ZenohTransport> = (0..a.followers)
        .map(|i| {
            ZenohTransport::open(&ZenohOptions {
                connect: vec![ep.clone()],
                security: security(&format!("follower{i}")),
                ..Default::default()
            })
        })
        .collect::<Result<_, _>>()?;
    let refs: Vec<&dyn Transport> = followers.iter().map(|f| f as &dyn Transport).collect();
    let report = match bench_link(
        &BenchConfig {
            followers: a.followers,
            rate_hz: a.rate,
            duration_s: a.duration,
            mode: a.mode,
        },
        &leader,
        &refs,
    ) {
        Ok(r) => r,
        Err(e @ robosync_net::bench::BenchError::Argument { .. }) => return Err(usage(e)),
        Err(e) => return Err(e.into()),
    };
    for f in followers {
        let _ = f.close();
    }
    let _ = leader.close();
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        outln!(
            "{} follower(s), {} Hz, {} s, mode {}, Zenoh over {scheme}/127.0.0.1",
            report.followers,
            report.rate_hz,
            report.duration_s,
            report.mode
        )?;
        outln!(
            "  latency p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            report.latency_p50_us,
            report.latency_p99_us,
            report.latency_max_us
        )?;
        outln!(
            "  delivered {}/{} frames (ratio {:.4}), {} refused, {} late publishes",
            report.frames_accepted,
            report.frames_sent,
            report.delivery_ratio,
            report.frames_refused,
            report.missed_deadlines
        )?;
        if let Some(h) = &report.handshake {
            outln!(
                "  handshake (hello to verified confirmation, over Zenoh) p50 {:.0} µs, max {:.0} µs over {} link(s), {} message(s) refused",
                h.p50_us, h.max_us, h.links, h.refused
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
