//! `robosync leader` and `robosync follower`: the real-time nodes of `robosync-net` over Zenoh.

use crate::node_report::{node_line, print_event};
use crate::run::ScenarioArgs;
use crate::ui::usage;
use clap::Args;
use robosync_net::clock::{Clock, SimTimeClock, SimTimeLimits, SystemClock};
use robosync_net::node::observe::Both;
use robosync_net::node_recording::FlightLog;
use robosync_net::setup::{NodeRequest, NodeSetup};
use robosync_net::{run_node_with, unix_ns, NodeError, NodeRecord, ZenohMode, ZenohTransport};
use robosync_scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Help after the options of `robosync leader` and `robosync follower`.
pub const NODE_HELP: &str = "Link modes (link.cipher): none and chaos send the state unauthenticated; \
aead and chaos+aead seal it under keys derived from one pre-shared secret (--psk FILE, made by \
`robosync keygen --out FILE`); session and chaos+session run a Noise KK handshake per link: the \
follower proves its key to the leader and the leader its key to the follower, and the leader seals \
that link's frames under the session's fresh key. A follower commands zero velocity until its \
session is up, and starts a new handshake when the leader falls silent (it may have restarted).\n\n\
Session mode, step by step:\n  \
robosync keygen --fleet paper --nodes leader,follower --out keys\n  \
robosync leader --set 'link.cipher=\"session\"' --fleet paper --roster keys/roster.toml --identity keys/leader.key\n  \
robosync follower --id follower --set 'link.cipher=\"session\"' --fleet paper --roster keys/roster.toml --identity keys/follower.key\n\
Each robot holds the roster and only its own ID.key (mode 0600).\n\n\
Exit status: 0 done, 1 a failure while running, 2 a scenario, argument, key or roster to fix \
(the message names it).";

/// Arguments shared by `robosync leader` and `robosync follower`.
#[derive(Args, Debug, Clone)]
pub struct NodeArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Scenario file (TOML), the same as the positional argument.
    #[arg(long = "scenario", value_name = "FILE")]
    pub scenario_file: Option<PathBuf>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable); retried until the peer is there.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// peer (default): connect to and accept other nodes; client: send and receive everything
    /// through the router given with --connect (`robosync router`), accepting no connection.
    #[arg(long, value_name = "MODE", default_value = "peer", value_parser = node_mode)]
    pub mode: ZenohMode,
    /// A Zenoh JSON5 configuration file, applied first (scouting stays off unless it turns it on).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Fleet name, the second chunk of the key expressions (default: the scenario name).
    #[arg(long)]
    pub fleet: Option<String>,
    /// Simulated seconds per second of wall-clock time (1 = real time).
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Pre-shared secret for the aead and chaos+aead modes (make one with `robosync keygen
    /// --out FILE`); in the session modes an optional second factor of the handshake (every
    /// robot of the fleet then needs the same file).
    #[arg(long, value_name = "FILE")]
    pub psk: Option<PathBuf>,
    /// Session modes: the fleet's roster, every robot's public key (make it with `robosync
    /// keygen --fleet NAME --nodes leader,follower --out DIR`).
    #[arg(long, value_name = "FILE", requires = "identity")]
    pub roster: Option<PathBuf>,
    /// Session modes: this robot's private key, DIR/ID.key (mode 0600) from `robosync keygen`.
    #[arg(long, value_name = "FILE", requires = "roster")]
    pub identity: Option<PathBuf>,
    /// Write this node's record (signals, counters, per-frame latency) as JSON.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Stream this node's pose, reference, state and /tf live to Foxglove: a Foxglove
    /// WebSocket server on ADDR (default 127.0.0.1:8765, loopback; give one as
    /// --live=HOST:PORT), with the channels of the MCAP recording. Clients that fall behind
    /// lose old messages; the control loop never waits for them.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = robosync_live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Write every recorded row to standard output as the binary live feed that `robosync
    /// fleet --live` reads from its nodes (robosync_live::feed); rows the reader does not
    /// take in time are dropped, never waited for.
    #[arg(long, hide = true)]
    pub live_feed: bool,
    /// Write this node's MCAP recording as it runs, at least every 0.5 s (its signals, every
    /// frame it sealed or opened, its counters, and in ROS 2 mode its Twist commands and
    /// Odometry in CDR): a killed node leaves it up to its last chunk (`robosync replay
    /// --recover FILE` makes it whole); see `robosync replay --help`.
    #[arg(long, value_name = "FILE", conflicts_with = "flight")]
    pub mcap: Option<PathBuf>,
    /// Stream this node's flight recording to FILE like --mcap, but leave it a stream at the
    /// end (no index rebuilt): what `robosync fleet` gives its nodes, to gather what a node
    /// that died left.
    #[arg(long, value_name = "FILE", hide = true)]
    pub flight: Option<PathBuf>,
    /// Wall-clock instant of t = 0, ns since the Unix epoch (default: now). Nodes of one run
    /// share it; a restarted leader given the same origin joins the trajectory where it is and
    /// never reuses a sequence number.
    #[arg(long, value_name = "NS")]
    pub origin_unix_ns: Option<u64>,
    /// Stop at this simulated time, s (default: the scenario's duration_s).
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    /// Step on simulated time owned by a physics process (`robosync-physics --lockstep ID,…`,
    /// docs/physics.md): each step waits for its turn, so the physics repeats and the run goes as fast as
    /// the machine allows. Needs --time-scale 1; waits at most 120 s for the first turn and
    /// 30 s for every later one, then fails.
    #[arg(long)]
    pub use_sim_time: bool,
    // --- TLS and access control (certs.rs) ---
    #[command(flatten)]
    pub tls: crate::certs::TlsArgs,
    /// With TLS the node enforces the fleet's access control (as printed by `robosync acl`)
    /// on what reaches it, peers identified by their certificates' common names; this flag
    /// is that default, kept for scripts that name it.
    #[arg(long, requires = "tls_ca", conflicts_with = "no_acl", hide = true)]
    pub acl: bool,
    /// With TLS: do not enforce the fleet's access control (any certificate of the CA may
    /// then put on any key, e.g. pose as the leader). Only for debugging a deployment.
    #[arg(long, requires = "tls_ca")]
    pub no_acl: bool,
}

/// `--mode`: a node is a peer or a client (the router is `robosync router`).
fn node_mode(s: &str) -> Result<ZenohMode, String> {
    match s.parse()? {
        ZenohMode::Router => {
            Err("a node is a peer or a client; run the router with `robosync router`".into())
        }
        m => Ok(m),
    }
}

/// Arguments of `robosync follower`.
#[derive(Args, Debug)]
pub struct FollowerArgs {
    /// Robot id of this follower (as in the scenario's robots list).
    #[arg(long)]
    pub id: String,
    #[command(flatten)]
    pub node: NodeArgs,
}

pub(crate) fn load_scenario(s: &ScenarioArgs, file: &Option<PathBuf>) -> anyhow::Result<Scenario> {
    let mut s = s.clone();
    if file.is_some() {
        s.scenario = file.clone();
    }
    s.load()
}

/// `robosync leader`.
pub fn leader(a: NodeArgs) -> anyhow::Result<ExitCode> {
    node(a, None)
}

/// `robosync follower`.
pub fn follower(a: FollowerArgs) -> anyhow::Result<ExitCode> {
    node(a.node, Some(a.id))
}

impl NodeArgs {
    /// The flags as the request `robosync_net::setup::resolve` takes.
    fn request(&self, follower: Option<String>) -> NodeRequest {
        NodeRequest {
            follower,
            fleet: self.fleet.clone(),
            time_scale: self.time_scale,
            origin_unix_ns: self.origin_unix_ns,
            duration_s: self.duration_s,
            psk: self.psk.clone(),
            identity: self.roster.clone().zip(self.identity.clone()),
            mode: self.mode,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            zenoh_config: self.zenoh_config.clone(),
            tls: self.tls.files(),
            no_acl: self.no_acl,
        }
    }
}

/// Parse → set up → run → print: one node from its flags to its closing line.
fn node(a: NodeArgs, id: Option<String>) -> anyhow::Result<ExitCode> {
    let stop = crate::ui::stop_flag()?;
    let scenario = load_scenario(&a.scenario, &a.scenario_file)?;
    // Every setup error names the user's flag or file to fix: exit status 2.
    let setup =
        robosync_net::setup::resolve(&scenario, &a.request(id), unix_ns()).map_err(usage)?;
    let name = setup.name.clone();
    match setup.access_control() {
        Some(true) => eprintln!("{name}: mutual TLS, access control enforced (robosync acl)"),
        Some(false) => eprintln!(
            "{name}: mutual TLS, access control OFF (--no-acl): any certificate of the CA may put \
             on any key"
        ),
        None => {}
    }
    if a.use_sim_time && setup.config.time_scale != 1.0 {
        return Err(usage(format!(
            "--time-scale {} with --use-sim-time: simulated time comes from the physics \
             process; drop --time-scale (or give 1)",
            setup.config.time_scale
        )));
    }
    let transport = ZenohTransport::open(&setup.zenoh)?;
    let config = &setup.config;
    let sim_clock = match a.use_sim_time {
        true => Some(SimTimeClock::open(
            &transport,
            &config.fleet,
            &name,
            // The robots that may send it frames: a turn waits until their frames are in.
            &scenario
                .robots
                .iter()
                .map(|r| r.id.as_str())
                .collect::<Vec<_>>(),
            config.origin_unix_ns,
            SimTimeLimits::default(),
        )?),
        false => None,
    };
    let system_clock = SystemClock::new();
    let clock: &dyn Clock = match &sim_clock {
        Some(c) => {
            eprintln!("{name}: simulated time: a turn at a time from the physics process");
            c
        }
        None => &system_clock,
    };
    // What the session really opened, from its effective configuration.
    eprintln!(
        "{name}: fleet {}, {}, origin {} ns, time scale {}",
        config.fleet,
        transport.plan(),
        config.origin_unix_ns,
        config.time_scale
    );
    if let Some((cmd, odom)) = &setup.ros2_keys {
        eprintln!(
            "{name}: ROS 2 mode: geometry_msgs/msg/Twist on {cmd} every {} s, pose from nav_msgs/msg/Odometry on {odom}",
            scenario.ros2.command_period_s
        );
    }
    // The flight recorder: on disk from the first step, so a killed node leaves its recording.
    let flight = match a.mcap.as_ref().or(a.flight.as_ref()) {
        Some(path) => Some(FlightLog::create(path, &scenario, setup.config.robot)?),
        None => None,
    };
    let rec = match run_with_views(
        &a,
        &scenario,
        &setup,
        &transport,
        clock,
        stop,
        flight.as_ref(),
    )? {
        Ok(r) => r,
        Err(
            e @ (NodeError::MissingPsk { .. }
            | NodeError::MissingIdentity { .. }
            | NodeError::RosterFleet { .. }
            | NodeError::Identity(_)
            | NodeError::IdentityMismatch { .. }
            | NodeError::BadName { .. }
            | NodeError::TimeScale(_)
            | NodeError::UnknownRobot { .. }),
        ) => return Err(usage(e)),
        Err(e) => return Err(e.into()),
    };
    // Leaves the lockstep (its last request) while the session is still open.
    drop(sim_clock);
    let _ = transport.close();
    if let Some(path) = &a.record {
        write_json_atomic(path, &rec)?;
    }
    if let Some(log) = flight {
        log.finish(&rec, &scenario, a.mcap.is_some())?;
    }
    eprintln!(
        "{}",
        node_line(&rec, setup.follower, scenario.link.cipher.is_session())
    );
    Ok(ExitCode::SUCCESS)
}

/// Runs the node's loop, with its own Foxglove server (`--live`) and its live feed to `robosync
/// fleet --live` (`--live-feed`) when asked for. The outer error is a view that could not start.
fn run_with_views(
    a: &NodeArgs,
    scenario: &Scenario,
    setup: &NodeSetup,
    transport: &ZenohTransport,
    clock: &dyn Clock,
    stop: &std::sync::atomic::AtomicBool,
    flight: Option<&FlightLog>,
) -> anyhow::Result<Result<NodeRecord, NodeError>> {
    let (name, config) = (&setup.name, &setup.config);
    let live = match &a.live {
        Some(addr) => {
            let addr = robosync_live::parse_addr(addr).map_err(usage)?;
            let server = robosync_live::LiveServer::start(addr)?;
            eprintln!(
                "{name}: live: Foxglove WebSocket server on ws://{}",
                server.local_addr()
            );
            let robot = server.robot(name)?;
            let ros2 = setup.ros2_keys.is_some();
            let topics = robosync_net::live::advertise(&server, name, ros2)?;
            Some((server, robot, topics))
        }
        None => None,
    };
    let feed = match a.live_feed {
        true => Some(robosync_live::feed::FeedWriter::start(
            std::io::BufWriter::with_capacity(1 << 16, std::io::stdout()),
        )?),
        false => None,
    };
    let result = if live.is_none() && feed.is_none() {
        match flight {
            None => run_node_with(scenario, config, transport, clock, stop, |e| {
                print_event(name, e)
            }),
            Some(log) => robosync_net::run_node_observed_with(
                scenario,
                config,
                transport,
                clock,
                stop,
                |e| print_event(name, e),
                log,
            ),
        }
    } else {
        // Stamped at the wall-clock instant of the simulated time.
        let tap = robosync_net::live::LiveTap {
            origin_unix_ns: config.origin_unix_ns,
            time_scale: config.time_scale,
            own: live.as_ref().map(|(_, r, t)| (&**r, t)),
            feed: feed.as_ref(),
            topics: robosync_net::live::robot_topics(name),
        };
        let both;
        let observer: &dyn robosync_net::NodeObserver = match flight {
            Some(log) => {
                both = Both(&tap, log);
                &both
            }
            None => &tap,
        };
        robosync_net::run_node_observed_with(
            scenario,
            config,
            transport,
            clock,
            stop,
            |e| print_event(name, e),
            observer,
        )
    };
    if let Some(f) = feed {
        let st = f.finish();
        if st.dropped > 0 || st.messages_dropped > 0 {
            eprintln!(
                "{name}: live feed: {} rows written, {} dropped; {} messages written, {} dropped \
                 (the reader fell behind)",
                st.written, st.dropped, st.messages_written, st.messages_dropped
            );
        }
    }
    Ok(result)
}

fn write_json_atomic(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    crate::ui::write_atomic(path, &serde_json::to_vec(value)?)
}
