//! `robosync router`: a Zenoh router for a fleet whose nodes run in client mode
//! (`--mode client`), with the fleet's access control enforced at the router too.

use crate::nodes::load_scenario;
use crate::run::ScenarioArgs;
use crate::ui::usage;
use clap::Args;
use robosync_net::setup::{resolve_router, RouterRequest};
use robosync_net::ZenohTransport;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The long help of `robosync router`.
pub const LONG_ABOUT: &str = "Run a Zenoh router for a fleet whose nodes meet through it: nodes \
started with `--mode client --connect ENDPOINT` send and receive everything through the router, so \
robots on other hosts or sites need no connection to each other and accept none.\n\n\
With TLS (--tls-ca, --tls-cert, --tls-key) the router accepts only certificates of the fleet's CA and \
enforces the fleet's access control itself (the rules of `robosync acl --router`): each robot may put \
only on its own keys and is sent only what it receives, a certificate of the CA that names no robot of \
the fleet gets nothing. The router's certificate must have the common name `router` (the nodes admit \
the router by that name): `robosync certs --nodes leader,follower,router --node-san router=ADDRESS`.\n\n\
The router holds no keys of the link modes: in the aead and session modes it forwards frames it can \
neither read nor forge. It runs until Ctrl-C or SIGTERM, or for --duration-s.\n\n\
Example (one machine):\n  robosync router --listen tcp/127.0.0.1:7447\n  \
robosync leader --mode client --connect tcp/127.0.0.1:7447\n  \
robosync follower --id follower --mode client --connect tcp/127.0.0.1:7447";

/// Arguments of `robosync router`.
#[derive(Args, Debug)]
pub struct RouterArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Scenario file (TOML), the same as the positional argument: the fleet whose access
    /// control the router enforces.
    #[arg(long = "scenario", value_name = "FILE")]
    pub scenario_file: Option<PathBuf>,
    /// Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, tls/… with TLS).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Another router to connect to (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file, applied first.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Fleet name, the second chunk of the key expressions (default: the scenario name).
    #[arg(long)]
    pub fleet: Option<String>,
    /// Stop after this many wall-clock seconds (default: run until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    #[command(flatten)]
    pub tls: crate::certs::TlsArgs,
    /// With TLS: do not enforce the fleet's access control at the router (debugging only).
    #[arg(long, requires = "tls_ca")]
    pub no_acl: bool,
}

/// `robosync router`.
pub fn router(a: RouterArgs) -> anyhow::Result<ExitCode> {
    if let Some(d) = a.duration_s.filter(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(usage(format!(
            "--duration-s is {d}; give a positive number of seconds"
        )));
    }
    let stop = crate::ui::stop_flag()?;
    let scenario = load_scenario(&a.scenario, &a.scenario_file)?;
    let request = RouterRequest {
        fleet: a.fleet.clone(),
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        zenoh_config: a.zenoh_config.clone(),
        tls: a.tls.files(),
        no_acl: a.no_acl,
    };
    let (fleet, options) = resolve_router(&scenario, &request).map_err(usage)?;
    let acl = match options
        .security
        .as_ref()
        .map(|s| s.access_control.is_some())
    {
        Some(true) => "mutual TLS, the fleet's access control enforced",
        Some(false) => "mutual TLS, access control OFF (--no-acl)",
        None => "no TLS: any peer may connect",
    };
    let transport = ZenohTransport::open(&options)?;
    eprintln!(
        "router: fleet {fleet} ({} robots), {}; {acl}",
        scenario.robots.len(),
        transport.plan()
    );
    let started = Instant::now();
    let limit = a.duration_s.map(Duration::from_secs_f64);
    while !stop.load(Ordering::SeqCst) && limit.is_none_or(|l| started.elapsed() < l) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = transport.close();
    eprintln!(
        "router: stopped after {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
