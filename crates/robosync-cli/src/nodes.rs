//! `robosync leader`, `robosync follower`, `robosync fleet` and `robosync bench link`: the
//! real-time nodes of `robosync-net` over Zenoh.

use crate::run::ScenarioArgs;
use crate::ui::usage;
use anyhow::Context;
use clap::{Args, Subcommand};
use robosync_link::identity::{load_identity_for, load_roster};
use robosync_link::{load_key_file, Mode};
use robosync_net::fleet::{free_ports, nodes_json, STOP_GRACE};
use robosync_net::node::robot_index;
use robosync_net::{
    bench_link, run_node, unix_ns, BenchConfig, FleetOptions, FleetPlan, FleetResults, NodeConfig,
    NodeError, NodeEvent, NodeRecord, SessionIdentity, Transport, WaitEnd, ZenohOptions,
    ZenohTransport,
};
use robosync_scenario::Role;
use robosync_scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Default endpoint of a leader started without `--listen` and `--connect` (followers
/// started without either connect to it).
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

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
    /// Write this node's MCAP recording (its signals, the frames it sent or decoded, and in
    /// ROS 2 mode its Twist commands and Odometry in CDR); see `robosync replay --help`.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// Wall-clock instant of t = 0, ns since the Unix epoch (default: now). Nodes of one run
    /// share it; a restarted leader given the same origin joins the trajectory where it is and
    /// never reuses a sequence number.
    #[arg(long, value_name = "NS")]
    pub origin_unix_ns: Option<u64>,
    /// Stop at this simulated time, s (default: the scenario's duration_s).
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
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

/// Arguments of `robosync follower`.
#[derive(Args, Debug)]
pub struct FollowerArgs {
    /// Robot id of this follower (as in the scenario's robots list).
    #[arg(long)]
    pub id: String,
    #[command(flatten)]
    pub node: NodeArgs,
}

fn load_scenario(s: &ScenarioArgs, file: &Option<PathBuf>) -> anyhow::Result<Scenario> {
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

fn node(a: NodeArgs, id: Option<String>) -> anyhow::Result<ExitCode> {
    let stop = crate::ui::stop_flag()?;
    let scenario = load_scenario(&a.scenario, &a.scenario_file)?;
    let robot = match &id {
        None => scenario.leader_index(),
        Some(id) => match robot_index(&scenario, id) {
            Ok(i) if scenario.robots[i].role == Role::Follower => i,
            Ok(_) => {
                return Err(usage(format!(
                    "robot {id:?} is the leader; start it with `robosync leader`"
                )))
            }
            Err(e) => return Err(usage(e)),
        },
    };
    let name = scenario.robots[robot].id.clone();
    let psk = match &a.psk {
        Some(p) => Some(load_key_file(p).map_err(usage)?), // the user's file to fix: exit 2
        None => None,
    };
    let identity = match (&a.roster, &a.identity) {
        (Some(r), Some(k)) => {
            let loaded = load_roster(r).and_then(|roster| {
                load_identity_for(k, &roster, &name)
                    .map(|keypair| SessionIdentity { keypair, roster })
            });
            match loaded {
                Ok(i) => Some(i),
                Err(e) => return Err(usage(e)),
            }
        }
        _ => None,
    };
    let (mut listen, mut connect) = (a.listen.clone(), a.connect.clone());
    if listen.is_empty() && connect.is_empty() && a.zenoh_config.is_none() {
        let default = crate::certs::endpoint_for(a.tls.files().is_some(), DEFAULT_ENDPOINT);
        if id.is_none() {
            listen.push(default);
        } else {
            connect.push(default);
        }
    }
    let config = NodeConfig {
        robot,
        fleet: a.fleet.clone().unwrap_or_else(|| scenario.name.clone()),
        time_scale: a.time_scale,
        origin_unix_ns: a.origin_unix_ns.unwrap_or_else(unix_ns),
        duration_s: a.duration_s.unwrap_or(scenario.duration_s),
        psk,
        identity,
    };
    // --- TLS and access control (certs.rs) ---
    // Secure by default: with TLS the fleet's access control is enforced unless --no-acl.
    let mut security = a.tls.security();
    if let (Some(sec), false) = (&mut security, a.no_acl) {
        match robosync_net::security::fleet_acl(&scenario, &config.fleet) {
            Ok(acl) => sec.access_control = Some(acl),
            Err(e) => return Err(usage(e)),
        }
    }
    if security.is_some() {
        eprintln!(
            "{name}: mutual TLS, access control {}",
            if a.no_acl {
                "OFF (--no-acl): any certificate of the CA may put on any key"
            } else {
                "enforced (robosync acl)"
            }
        );
    }
    let transport = ZenohTransport::open(&ZenohOptions {
        listen,
        connect,
        config_file: a.zenoh_config.clone(),
        security,
    })?;
    // What the session really opened, from its effective configuration.
    eprintln!(
        "{name}: fleet {}, {}, origin {} ns, time scale {}",
        config.fleet,
        transport.plan(),
        config.origin_unix_ns,
        config.time_scale
    );
    if scenario.ros2.enabled && id.is_some() {
        match robosync_net::ros2::robot_keys(&scenario.ros2.namespace_of(&name)) {
            Ok((cmd, odom)) => eprintln!(
                "{name}: ROS 2 mode: geometry_msgs/msg/Twist on {cmd} every {} s, pose from nav_msgs/msg/Odometry on {odom}",
                scenario.ros2.command_period_s
            ),
            Err(e) => return Err(usage(e)),
        }
    }
    let live = match &a.live {
        Some(addr) => {
            let addr = robosync_live::parse_addr(addr).map_err(usage)?;
            let server = robosync_live::LiveServer::start(addr)?;
            eprintln!(
                "{name}: live: Foxglove WebSocket server on ws://{}",
                server.local_addr()
            );
            let robot = server.robot(&name)?;
            let ros2 = scenario.ros2.enabled && id.is_some();
            let topics = crate::live_node::advertise(&server, &name, ros2)?;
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
        run_node(&scenario, &config, &transport, stop, |e| {
            print_event(&name, e)
        })
    } else {
        // Stamped at the wall-clock instant of the simulated time.
        let tap = crate::live_node::LiveTap {
            origin_unix_ns: config.origin_unix_ns,
            time_scale: config.time_scale,
            own: live.as_ref().map(|(_, r, t)| (&**r, t)),
            feed: feed.as_ref(),
            topics: crate::live_node::robot_topics(&name),
        };
        robosync_net::run_node_observed(
            &scenario,
            &config,
            &transport,
            stop,
            |e| print_event(&name, e),
            &tap,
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
    let rec = match result {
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
    let _ = transport.close();
    if let Some(path) = &a.record {
        write_json_atomic(path, &rec)?;
    }
    if let Some(path) = &a.mcap {
        robosync_net::node_recording::write_node_mcap(path, &scenario, &rec)?;
    }
    eprintln!(
        "{}",
        node_line(&rec, id.is_some(), scenario.link.cipher.is_session())
    );
    Ok(ExitCode::SUCCESS)
}

fn print_event(name: &str, e: &NodeEvent) {
    match e {
        NodeEvent::Started { t_s } => eprintln!("{name}: started at t = {t_s:.3} s"),
        NodeEvent::Receiving { t_s } => eprintln!("{name}: t = {t_s:.3} s: frames arrive, tracking"),
        NodeEvent::TimedOut { t_s, silent_s } => eprintln!(
            "{name}: t = {t_s:.3} s: no frame accepted for {silent_s:.3} s, commanding zero velocity"
        ),
        NodeEvent::Waiting {
            t_s,
            waited_s,
            reports,
            handshake,
        } => {
            let what = if *handshake {
                "a session handshake with the leader (none completed yet)"
            } else {
                "the leader's first frame"
            };
            eprintln!(
                "{name}: t = {t_s:.3} s: waiting for {what}, {waited_s:.0} s so far (report \
                 {reports}); standing still. Is the leader running, and does one of them \
                 --connect to the other's --listen endpoint?"
            )
        }
        NodeEvent::Odometry { t_s, receiving: true } => {
            eprintln!("{name}: t = {t_s:.3} s: odometry arrives, driving the robot")
        }
        NodeEvent::Odometry { t_s, receiving: false } => eprintln!(
            "{name}: t = {t_s:.3} s: no odometry, commanding zero velocity"
        ),
        NodeEvent::Stopped { t_s, reason } => {
            eprintln!("{name}: t = {t_s:.3} s: stopped the robot ({reason})")
        }
        _ => {}
    }
}

/// A node's closing line; `follower` and `session` (a session mode) say what a silent run
/// lacked.
fn node_line(r: &NodeRecord, follower: bool, session: bool) -> String {
    let lat = match r.latency_summary() {
        Some((p50, p99, max)) => format!(
            ", latency p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
            p50 as f64 / 1e3,
            p99 as f64 / 1e3,
            max as f64 / 1e3
        ),
        None => String::new(),
    };
    let st = &r.stats;
    // `[safety]`: the neighbour poses and the filter.
    let safety = if st.pose_frames_sent + st.pose_frames_accepted > 0 {
        format!(
            "; poses {} sent, {} accepted, {} refused, {} stale drops, {} blind steps, {} filter interventions, {} infeasible steps",
            st.pose_frames_sent,
            st.pose_frames_accepted,
            st.pose_frames_refused,
            st.stale_neighbour_drops,
            st.blind_steps,
            st.filter_interventions,
            st.infeasible_steps
        )
    } else {
        String::new()
    };
    // A follower that never heard its leader says so instead of "0 timeouts".
    let never = match (follower && st.frames_accepted == 0 && st.steps > 0, session) {
        (false, _) => String::new(),
        (true, false) => "; no frame accepted in the whole run, so it stood still".to_string(),
        (true, true) => format!(
            "; no frame accepted in the whole run, so it stood still ({} session handshakes \
             completed)",
            st.handshakes_completed
        ),
    };
    format!(
        "{}: {} steps, {} missed deadlines, {} frames sent, {} accepted, {} refused, {} timeouts{lat}{safety}{never}",
        r.id,
        st.steps,
        st.missed_deadlines,
        st.frames_sent,
        st.frames_accepted,
        st.frames_refused.values().sum::<u64>(),
        st.timeouts
    )
}

fn write_json_atomic(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    crate::ui::write_atomic(path, &serde_json::to_vec(value)?)
}

/// Arguments of `robosync fleet`.
#[derive(Args, Debug)]
#[command(
    after_help = "Starts the leader and every follower as child processes of this program, each \
listening on its own loopback port (tcp/127.0.0.1, ephemeral), gathers their records and writes \
the same run folder as `robosync run` (summary.json, timeseries.csv, figures) plus nodes.json \
(per-node counters and latency). Exits non-zero if a node failed."
)]
pub struct FleetArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Scenario file (TOML), the same as the positional argument.
    #[arg(long = "scenario", value_name = "FILE")]
    pub scenario_file: Option<PathBuf>,
    /// Output folder (default: out/<scenario name>-fleet).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print summary.json on stdout instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Wall-clock time the nodes get to open their sessions and connect before t = 0, s.
    #[arg(long, default_value_t = 2.0)]
    pub startup_s: f64,
    /// Also write OUT/run.mcap (the recording of `robosync run --mcap`).
    #[arg(long)]
    pub mcap: bool,
    /// Run every node over mutual TLS (tls/127.0.0.1) with a development CA and one
    /// certificate per robot made for this run (`robosync certs --loopback`); every node
    /// enforces the fleet's access control unless --no-acl.
    #[arg(long)]
    pub tls: bool,
    /// With --tls every node enforces the fleet's access control (`robosync acl`); this flag
    /// is that default, kept for scripts that name it.
    #[arg(long, requires = "tls", conflicts_with = "no_acl", hide = true)]
    pub acl: bool,
    /// With --tls: the nodes do not enforce the fleet's access control (debugging only).
    #[arg(long, requires = "tls")]
    pub no_acl: bool,
    /// Stream every robot live to Foxglove through one Foxglove WebSocket server on ADDR
    /// (default 127.0.0.1:8765, loopback; give one as --live=HOST:PORT): the channels of the
    /// fleet's MCAP recording for the leader and every follower. Each node hands its rows to
    /// this process over a pipe; neither a node nor the server waits for a slow client.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = robosync_live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// aead modes: use this pre-shared key file (`robosync keygen --out FILE`) instead
    /// of a throwaway one made for the run.
    #[arg(long, value_name = "FILE")]
    pub psk: Option<PathBuf>,
    /// Session modes: use this roster (`robosync keygen --fleet NAME --nodes … --out DIR`
    /// writes DIR/roster.toml) and the robots' private keys in --identity-dir instead of
    /// throwaway ones; the fleet takes the roster's fleet name.
    #[arg(long, value_name = "FILE", requires = "identity_dir")]
    pub roster: Option<PathBuf>,
    /// Session modes, with --roster: the folder of the robots' key pairs (ID.key, 0600).
    #[arg(long, value_name = "DIR", requires = "roster")]
    pub identity_dir: Option<PathBuf>,
}

/// `robosync fleet`.
pub fn fleet(a: FleetArgs) -> anyhow::Result<ExitCode> {
    let stop = crate::ui::stop_flag()?;
    let scenario = load_scenario(&a.scenario, &a.scenario_file)?;
    if let Some(w) = scenario.settle_window_warning(scenario.last_recorded_s()) {
        eprintln!("fleet: warning: {w}");
    }
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        return Err(usage(format!(
            "--time-scale is {}; use a positive number (1 = real time)",
            a.time_scale
        )));
    }
    if !(a.startup_s.is_finite() && a.startup_s >= 0.0) {
        return Err(usage(format!(
            "--startup-s is {}; use a non-negative number of seconds",
            a.startup_s
        )));
    }
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-fleet", scenario.name)));
    // The shared files, keys among them, in a private temporary folder (0700, removed with it).
    let tmp = tempfile::Builder::new()
        .prefix("robosync-fleet-")
        .tempdir()?;
    let options = FleetOptions {
        time_scale: a.time_scale,
        startup_s: a.startup_s,
        tls: a.tls,
        acl: a.tls && !a.no_acl,
    };
    let keys = robosync_net::fleet::FleetKeys {
        psk: a.psk.clone(),
        identities: a.roster.clone().zip(a.identity_dir.clone()),
    };
    let plan = FleetPlan::prepare_with(&scenario, tmp.path(), options, std::process::id(), &keys)
        .map_err(|e| match e {
        // The user's own files: their mistake to fix, exit status 2.
        robosync_net::fleet::FleetError::Identity(_)
        | robosync_net::fleet::FleetError::KeyFile(_)
            if keys != robosync_net::fleet::FleetKeys::default() =>
        {
            usage(e)
        }
        e => e.into(),
    })?;
    if let Some(pki) = plan.pki_dir() {
        // Every node on this machine: loopback names (the access control tells them apart).
        crate::certs::write_pki(
            &pki,
            &plan.robot_ids(),
            &crate::certs::with_loopback(&[]),
            1,
        )?;
    }
    let exe = std::env::current_exe().context("finding the robosync executable")?;
    let mut live = match &a.live {
        Some(addr) => Some(crate::fleet_live::FleetLive::start(
            addr,
            &plan.robot_ids(),
            &scenario,
        )?),
        None => None,
    };
    let mut nodes = match &live {
        Some(_) => plan.spawn_feeding(&exe)?,
        None => plan.spawn(&exe)?,
    };
    if let Some(l) = &mut live {
        if let Err(e) = l.serve(nodes.take_feeds()) {
            nodes.stop(STOP_GRACE);
            return Err(e.into());
        }
    }
    // Wait for every node; stop them all if one fails, on a signal, or at the deadline.
    let end = nodes.wait(stop);
    if end == WaitEnd::TimedOut {
        eprintln!(
            "fleet: the nodes did not finish within {:.0} s; stopping them",
            nodes.deadline().as_secs_f64()
        );
    }
    if end != WaitEnd::Exited {
        nodes.stop(STOP_GRACE);
    }
    let wall = nodes.elapsed_s();
    if !nodes.failed().is_empty() {
        eprintln!("fleet: node(s) failed: {}", nodes.failed().join(", "));
        return Ok(ExitCode::FAILURE);
    }
    let FleetResults {
        records: recs,
        output,
    } = nodes.results(&scenario)?;
    let live = live.map(|l| l.finish(&recs));
    let nodes = nodes_json(&recs);
    let nodes_text = serde_json::to_string_pretty(&nodes)? + "\n";
    // nodes.json goes into the run folder before it is moved into place: all or nothing.
    let dir = robosync_report::run_folder::write_run_with_files(
        &out_dir,
        &scenario,
        &output,
        wall,
        robosync_report::run_folder::RecordOptions { mcap: a.mcap },
        &[("nodes.json", nodes_text.as_bytes())],
    )?;
    if a.json {
        let mut s = robosync_report::run_folder::summary(&scenario, &output, wall);
        if let Some(o) = s.as_object_mut() {
            o.insert("nodes".into(), nodes);
            if let Some(l) = &live {
                o.insert("live".into(), serde_json::to_value(l)?);
            }
        }
        outln!("{}", serde_json::to_string_pretty(&s)?)?;
    } else {
        out!(
            "{}",
            robosync_report::run_folder::human_summary(&scenario, &output, wall)
        )?;
        for r in &recs {
            let follower = scenario.robots[r.index].role == Role::Follower;
            outln!(
                "  {}",
                node_line(r, follower, scenario.link.cipher.is_session())
            )?;
        }
        if let Some(l) = &live {
            outln!("{}", l.line())?;
        }
        outln!(
            "wrote {}/ (the files of `robosync run`, and nodes.json)",
            dir.display()
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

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
