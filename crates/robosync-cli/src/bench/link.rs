//! `robosync bench link`: latency and delivery of the leader's frames over Zenoh on
//! loopback (`robosync_net::bench::bench_link`), optionally over mutual TLS.

use crate::ui::usage;
use clap::Args;
use robosync_link::Mode;
use robosync_net::fleet::free_ports;
use robosync_net::{bench_link as run_bench, BenchConfig, Transport, ZenohOptions, ZenohTransport};
use std::process::ExitCode;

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

/// `robosync bench link`.
pub fn bench_link(a: BenchLinkArgs) -> anyhow::Result<ExitCode> {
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
            tls: Some(robosync_net::pki::node_files(pki.path(), id)),
            access_control: None,
        })
    };
    if a.tls {
        let mut ids = vec!["leader".to_string()];
        ids.extend((0..a.followers).map(|i| format!("follower{i}")));
        robosync_net::pki::write_pki(pki.path(), &ids, &robosync_net::pki::with_loopback(&[]), 1)?;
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
    let report = match run_bench(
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
