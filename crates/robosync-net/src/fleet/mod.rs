//! A whole fleet on one machine, as `robosync fleet` runs it: every robot a child process of
//! the node binary (`robosync leader` / `robosync follower`), each listening on its own
//! loopback port and connecting to the ports of the nodes started after it.
//!
//! The steps, one type each:
//!
//! 1. [`FleetPlan::prepare`] writes what the nodes share into a private work folder the
//!    caller owns (the scenario as TOML, a fresh pre-shared key in the aead modes, a key pair
//!    per robot and the roster in the session modes) and picks free ports. With TLS it also
//!    makes a development CA and one certificate per robot in [`FleetPlan::pki_dir`]
//!    (`crate::pki`, loopback names: the access control tells the nodes apart), valid for a
//!    day.
//! 2. [`FleetPlan::spawn`] starts the nodes with a shared origin of simulated time
//!    `startup_s` in the future, and returns the running [`Fleet`].
//!    [`FleetPlan::spawn_feeding`] also asks each node for its live feed (`--live-feed`: the
//!    rows it records, on its standard output; see `robosync_live::feed`), which
//!    [`Fleet::take_feeds`] hands to the caller, who serves them (`robosync fleet --live`).
//! 3. [`Fleet::wait`] returns when every node has exited, one has failed, the stop flag is
//!    set or the deadline has passed; [`Fleet::stop`] then ends the rest (SIGTERM by pid,
//!    a grace period, then a kill by pid).
//! 4. [`Fleet::results`] reads the nodes' records and merges them into the simulator's
//!    output ([`merge_records`]); [`nodes_json`] is the per-node summary of `nodes.json`.
//!
//! Writing the run folder is the caller's: this crate compiles no simulator or figures.

use crate::clock::unix_ns;
use crate::merge::{merge_records, MergeError};
use crate::node::{needs_identity, needs_psk, NodeError, NodeRecord};
use crate::node_recording::record_from_flight;
use crate::LatencyHistogram;
use robosync_link::identity::{
    generate_identity, identity_paths, load_identity_for, load_roster, write_roster, IdentityError,
    Roster,
};
use robosync_link::{generate_key_file, KeyFileError};
use robosync_records::RunOutput;
use robosync_scenario::{Scenario, ScenarioError};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout};
use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

mod process;
pub use process::RELAY_LINE_MAX;
pub(crate) use process::{signal, Sig};

/// How long stopped nodes get to exit before they are killed.
pub const STOP_GRACE: Duration = Duration::from_secs(10);
/// Wall-clock time a fleet gets beyond its start-up and its scaled duration before it is
/// stopped.
pub const DEADLINE_MARGIN_S: f64 = 30.0;
/// Wall-clock seconds a lockstep physics fleet may take per simulated second before the fleet
/// is stopped.
pub const LOCKSTEP_WALL_PER_SIM: f64 = 20.0;
/// How often [`Fleet::wait`] looks at the nodes.
const POLL: Duration = Duration::from_millis(50);

/// Why a fleet could not be planned, started or gathered.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FleetError {
    /// A file of the work folder could not be written or read.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// An operating-system step failed (finding ports, starting a node, reading a record).
    #[error("{what}")]
    System {
        /// What was being done.
        what: String,
        /// Why it failed.
        #[source]
        source: std::io::Error,
    },
    /// The scenario could not be written as TOML.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The scenario's graph is invalid.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The pre-shared key could not be written.
    #[error(transparent)]
    KeyFile(#[from] KeyFileError),
    /// A robot's key pair or the roster could not be written.
    #[error(transparent)]
    Identity(#[from] IdentityError),
    /// The development certificates could not be made.
    #[error(transparent)]
    Pki(#[from] crate::pki::PkiError),
    /// A node's record is not a record.
    #[error(transparent)]
    Record(#[from] serde_json::Error),
    /// The records do not merge into one run.
    #[error(transparent)]
    Merge(#[from] MergeError),
}

fn system(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> FleetError {
    let what = what.into();
    move |source| FleetError::System { what, source }
}

/// `n` loopback ports that were free a moment ago (bound together, then released).
pub fn free_ports(n: usize) -> Result<Vec<u16>, FleetError> {
    let listeners: Vec<std::net::TcpListener> = (0..n)
        .map(|_| std::net::TcpListener::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()
        .map_err(system("finding free loopback ports"))?;
    listeners
        .iter()
        .map(|l| Ok(l.local_addr()?.port()))
        .collect()
}

/// The fleet name of one run: `<scenario>-<pid>`, every character but ASCII letters, digits,
/// `-` and `_` replaced by `_` (it is a chunk of the key expressions).
pub fn fleet_name(scenario: &str, pid: u32) -> String {
    format!("{scenario}-{pid}")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// How the nodes of a fleet run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FleetOptions {
    /// Simulated seconds per wall-clock second.
    pub time_scale: f64,
    /// Wall-clock time the nodes get to open their sessions before t = 0, s.
    pub startup_s: f64,
    /// Every node over mutual TLS (certificates in [`FleetPlan::pki_dir`]).
    pub tls: bool,
    /// With TLS: every node enforces the fleet's access control (false: the nodes get
    /// `--no-acl`).
    pub acl: bool,
}

/// Keys the user brings to a fleet instead of the throwaway ones [`FleetPlan::prepare`]
/// writes: a pre-shared key file (aead modes) and a roster with the folder of the robots'
/// key pairs, `ID.key` per robot (session modes; the fleet then takes the roster's fleet
/// name). A field that the scenario's mode does not use is ignored.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FleetKeys {
    /// The pre-shared key file (`robosync keygen --out FILE`).
    pub psk: Option<PathBuf>,
    /// The roster file and the identity folder (`robosync keygen --node ID --out DIR`).
    pub identities: Option<(PathBuf, PathBuf)>,
}

/// One node of a planned fleet.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedNode {
    /// The robot's index in the scenario.
    pub index: usize,
    /// The robot's id.
    pub id: String,
    /// Whether it is the leader.
    pub leader: bool,
    /// The endpoint it listens on.
    pub listen: String,
    /// The endpoints it connects to (those of the nodes after it).
    pub connect: Vec<String>,
    /// Where it writes its record.
    pub record: PathBuf,
    /// Where it streams its flight recording (what is left of a node that died).
    pub mcap: PathBuf,
}

/// Everything the nodes of a fleet need, written and chosen, before any is started.
#[derive(Clone, Debug)]
pub struct FleetPlan {
    /// The fleet name (see [`fleet_name`]).
    pub name: String,
    /// The scenario file every node reads.
    pub scenario_path: PathBuf,
    /// The pre-shared key file (aead modes).
    pub psk: Option<PathBuf>,
    /// The roster and the folder of the robots' key pairs (session modes).
    pub identities: Option<(PathBuf, PathBuf)>,
    /// The nodes, the leader first.
    pub nodes: Vec<PlannedNode>,
    /// The physics process of a `[plant] kind = "mujoco"` scenario (every node connects to it).
    pub physics: Option<crate::physics::PhysicsPlan>,
    work: PathBuf,
    options: FleetOptions,
    duration_s: f64,
}

impl FleetPlan {
    /// Writes the shared files into `work` (a private folder the caller removes) and picks
    /// a free port per robot; `pid` goes into the fleet name.
    pub fn prepare(
        scenario: &Scenario,
        work: &Path,
        options: FleetOptions,
        pid: u32,
    ) -> Result<Self, FleetError> {
        Self::prepare_with(scenario, work, options, pid, &FleetKeys::default())
    }

    /// [`prepare`](Self::prepare), with the user's own keys where `keys` has them (checked
    /// here, before any node starts: every robot of the scenario in the roster, its private
    /// key in the folder and matching the roster).
    pub fn prepare_with(
        scenario: &Scenario,
        work: &Path,
        options: FleetOptions,
        pid: u32,
        keys: &FleetKeys,
    ) -> Result<Self, FleetError> {
        let scenario_path = work.join("scenario.toml");
        std::fs::write(&scenario_path, scenario.to_toml()?)?;
        let psk = match (needs_psk(scenario)?, &keys.psk) {
            (false, _) => None,
            (true, Some(own)) => {
                robosync_link::load_key_file(own)?;
                Some(own.clone())
            }
            (true, None) => {
                let path = work.join("fleet.key");
                generate_key_file(&path)?;
                Some(path)
            }
        };
        let mut name = fleet_name(&scenario.name, pid);
        let identities = match (needs_identity(scenario)?, &keys.identities) {
            (false, _) => None,
            (true, Some((roster_path, dir))) => {
                let roster = load_roster(roster_path)?;
                for r in &scenario.robots {
                    load_identity_for(&identity_paths(dir, &r.id).0, &roster, &r.id)?;
                }
                name = roster.fleet;
                Some((roster_path.clone(), dir.clone()))
            }
            (true, None) => Some(write_identities(scenario, &work.join("keys"), &name)?),
        };
        let scheme = if options.tls { "tls" } else { "tcp" };
        let nodes = plan_nodes(scenario, work, scheme)?;
        let physics = match scenario.plant.is_physics() {
            true => Some(crate::physics::PhysicsPlan {
                endpoint: format!("tcp/127.0.0.1:{}", free_ports(1)?[0]),
                truth_csv: work.join("truth.csv"),
                lockstep: scenario.plant.lockstep,
            }),
            false => None,
        };
        if options.tls {
            let ids: Vec<String> = scenario.robots.iter().map(|r| r.id.clone()).collect();
            crate::pki::write_pki(&work.join("pki"), &ids, &crate::pki::with_loopback(&[]), 1)?;
        }
        Ok(Self {
            nodes,
            physics,
            name,
            scenario_path,
            psk,
            identities,
            work: work.to_path_buf(),
            options,
            duration_s: scenario.duration_s,
        })
    }

    /// With TLS, the folder of the fleet's certificates: `ca.pem` (and `ca.key`), and
    /// `ID.pem` and `ID.key` for every robot id.
    pub fn pki_dir(&self) -> Option<PathBuf> {
        self.options.tls.then(|| self.work.join("pki"))
    }

    /// Simulated seconds per wall-clock second of the fleet's nodes.
    pub fn time_scale(&self) -> f64 {
        self.options.time_scale
    }

    /// The robots' ids in scenario order.
    pub fn robot_ids(&self) -> Vec<String> {
        let mut nodes: Vec<&PlannedNode> = self.nodes.iter().collect();
        nodes.sort_by_key(|n| n.index);
        nodes.into_iter().map(|n| n.id.clone()).collect()
    }

    /// How long the fleet may run before it is stopped: start-up, the scaled duration and
    /// [`DEADLINE_MARGIN_S`].
    pub fn deadline(&self) -> Duration {
        // A lockstep run has no wall-clock pace (as fast as the machine allows, which may be
        // slower than real time); each of its turns is bounded by the nodes' and the
        // physics' own stall limits, so the whole run gets a generous bound.
        let pace = match &self.physics {
            Some(p) if p.lockstep => LOCKSTEP_WALL_PER_SIM,
            _ => 1.0 / self.options.time_scale,
        };
        Duration::from_secs_f64(self.options.startup_s + self.duration_s * pace + DEADLINE_MARGIN_S)
    }

    /// The arguments of node `pos` (after the node binary's path), given the origin of
    /// simulated time.
    pub fn node_args(&self, pos: usize, origin_unix_ns: u64) -> Vec<OsString> {
        let node = &self.nodes[pos];
        let mut args: Vec<OsString> = Vec::new();
        let mut push = |a: &dyn AsRef<std::ffi::OsStr>| args.push(a.as_ref().to_os_string());
        if node.leader {
            push(&"leader");
        } else {
            push(&"follower");
            push(&"--id");
            push(&node.id);
        }
        push(&self.scenario_path);
        push(&"--listen");
        push(&node.listen);
        push(&"--fleet");
        push(&self.name);
        push(&"--time-scale");
        push(&self.options.time_scale.to_string());
        push(&"--origin-unix-ns");
        push(&origin_unix_ns.to_string());
        push(&"--record");
        push(&node.record);
        push(&"--flight");
        push(&node.mcap);
        for ep in &node.connect {
            push(&"--connect");
            push(ep);
        }
        if let Some(p) = &self.physics {
            push(&"--connect");
            push(&p.endpoint);
            if p.lockstep {
                push(&"--use-sim-time");
            }
        }
        if let Some(p) = &self.psk {
            push(&"--psk");
            push(p);
        }
        if let Some(pki) = self.pki_dir() {
            let files = crate::pki::node_files(&pki, &node.id);
            push(&"--tls-ca");
            push(&files.ca);
            push(&"--tls-cert");
            push(&files.cert);
            push(&"--tls-key");
            push(&files.key);
            if !self.options.acl {
                push(&"--no-acl");
            }
        }
        if let Some((roster, keys)) = &self.identities {
            push(&"--roster");
            push(roster);
            push(&"--identity");
            push(&identity_paths(keys, &node.id).0);
        }
        args
    }

    /// Starts every node from the node binary `exe`, t = 0 being `startup_s` from now. If one
    /// cannot be started, those already running are stopped.
    pub fn spawn(&self, exe: &Path) -> Result<Fleet, FleetError> {
        self.spawn_with(exe, false)
    }

    /// [`spawn`](Self::spawn), every node writing its live feed (`--live-feed`) to a pipe
    /// of its standard output; take them with [`Fleet::take_feeds`] and read them
    /// continuously (a node whose pipe is full drops rows rather than wait).
    pub fn spawn_feeding(&self, exe: &Path) -> Result<Fleet, FleetError> {
        self.spawn_with(exe, true)
    }

    fn spawn_with(&self, exe: &Path, feed: bool) -> Result<Fleet, FleetError> {
        let origin = unix_ns() + (self.options.startup_s * 1e9) as u64;
        let mut fleet = Fleet {
            children: Vec::new(),
            relays: Vec::new(),
            records: Vec::new(),
            failed: Vec::new(),
            start: Instant::now(),
            deadline: self.deadline(),
            origin_unix_ns: origin,
        };
        for (pos, node) in self.nodes.iter().enumerate() {
            if let Err(e) = fleet.start_node(exe, node, self.node_args(pos, origin), feed) {
                fleet.stop(STOP_GRACE);
                return Err(e);
            }
        }
        Ok(fleet)
    }
}

/// A fresh key pair per robot and the roster in `keys_dir` (inside the private work
/// folder); returns the roster's path and `keys_dir`.
fn write_identities(
    scenario: &Scenario,
    keys_dir: &Path,
    fleet: &str,
) -> Result<(PathBuf, PathBuf), FleetError> {
    let roster_path = keys_dir.join("roster.toml");
    let mut roster = Roster {
        fleet: fleet.to_string(),
        robots: Default::default(),
    };
    for r in &scenario.robots {
        let kp = generate_identity(keys_dir, &r.id)?;
        roster.robots.insert(r.id.clone(), kp.public());
    }
    write_roster(&roster_path, &roster)?;
    Ok((roster_path, keys_dir.to_path_buf()))
}

/// The leader first, then the followers in scenario order; each listens on its own port and
/// connects to the ports of the nodes after it.
fn plan_nodes(
    scenario: &Scenario,
    work: &Path,
    scheme: &str,
) -> Result<Vec<PlannedNode>, FleetError> {
    let leader = scenario.leader_index();
    let mut order = vec![leader];
    order.extend((0..scenario.robots.len()).filter(|&i| i != leader));
    let ports = free_ports(order.len())?;
    let ep = |p: u16| format!("{scheme}/127.0.0.1:{p}");
    Ok(order
        .iter()
        .enumerate()
        .map(|(pos, &i)| PlannedNode {
            index: i,
            id: scenario.robots[i].id.clone(),
            leader: i == leader,
            listen: ep(ports[pos]),
            connect: ports[pos + 1..].iter().map(|&p| ep(p)).collect(),
            record: work.join(format!("node-{i}.json")),
            mcap: work.join(format!("node-{i}.mcap")),
        })
        .collect())
}

/// Why [`Fleet::wait`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum WaitEnd {
    /// Every node has exited.
    Exited,
    /// A node failed while others still run.
    Failed,
    /// The stop flag was set.
    Stopped,
    /// The deadline passed.
    TimedOut,
}

/// The running nodes of a fleet.
#[derive(Debug)]
pub struct Fleet {
    /// The running processes (a fault run takes out those it killed).
    pub(crate) children: Vec<(String, Child)>,
    /// The threads that copy the nodes' standard error, line by line.
    relays: Vec<JoinHandle<()>>,
    /// Each process's record and flight recording, in start order (restarts last).
    pub(crate) records: Vec<(PathBuf, PathBuf)>,
    pub(crate) failed: Vec<String>,
    start: Instant,
    deadline: Duration,
    /// The origin of simulated time, Unix ns.
    pub(crate) origin_unix_ns: u64,
}

impl Fleet {
    /// Waits until every node has exited, one has failed, `stop` is set or the deadline has
    /// passed. Nodes still running then are the caller's to [`stop`](Self::stop).
    pub fn wait(&mut self, stop: &AtomicBool) -> WaitEnd {
        loop {
            if let Some(end) = self.ended(stop) {
                return end;
            }
            std::thread::sleep(POLL);
        }
    }

    /// The live feeds of a fleet started with [`FleetPlan::spawn_feeding`]: each node's id
    /// and the read end of its pipe, in start order (the leader first); empty after the
    /// first call or without feeds.
    pub fn take_feeds(&mut self) -> Vec<(String, ChildStdout)> {
        self.children
            .iter_mut()
            .filter_map(|(id, c)| c.stdout.take().map(|o| (id.clone(), o)))
            .collect()
    }

    /// The ids of the nodes that failed (exited with failure, could not be waited for, or
    /// had to be killed).
    pub fn failed(&self) -> &[String] {
        &self.failed
    }

    /// The deadline of [`wait`](Self::wait).
    pub fn deadline(&self) -> Duration {
        self.deadline
    }

    /// The nodes' origin of simulated time (`--origin-unix-ns`): `t = 0` on the wall clock,
    /// ns, the stamp base of their live rows.
    pub fn origin_unix_ns(&self) -> u64 {
        self.origin_unix_ns
    }

    /// Wall-clock seconds since the first node was started.
    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The nodes' records, in start order (the leader first), and their merge into the
    /// simulator's output.
    ///
    /// A node that died (killed, and so wrote no record) is rebuilt from its flight recording
    /// ([`record_from_flight`]: rows and counters up to its last chunk) and named in
    /// [`FleetResults::died`]; the merge then covers the instants every node recorded.
    pub fn results(&self, scenario: &Scenario) -> Result<FleetResults, FleetError> {
        let mut records = Vec::new();
        let mut died = Vec::new();
        for (r, mcap) in &self.records {
            let (rec, from_flight) = read_node_record(scenario, r, mcap)?;
            if from_flight {
                died.push(DiedNode {
                    id: rec.id.clone(),
                    last_row_s: rec.series.t_s.last().copied(),
                });
            }
            records.push(rec);
        }
        let output = merge_records(scenario, &records)?;
        Ok(FleetResults {
            records,
            output,
            died,
        })
    }
}

/// A process's record at `record`, or, when it left none (it died), the record rebuilt from
/// its flight recording `mcap` ([`record_from_flight`]); true when it is the latter.
pub(crate) fn read_node_record(
    scenario: &Scenario,
    record: &Path,
    mcap: &Path,
) -> Result<(NodeRecord, bool), FleetError> {
    match std::fs::read(record) {
        Ok(text) => Ok((serde_json::from_slice::<NodeRecord>(&text)?, false)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let rec = record_from_flight(scenario, mcap).map_err(|e| FleetError::System {
                what: format!(
                    "node record {} is missing and its flight recording {} does not help",
                    record.display(),
                    mcap.display()
                ),
                source: std::io::Error::other(e.to_string()),
            })?;
            Ok((rec, true))
        }
        Err(e) => Err(system(format!("reading node record {}", record.display()))(
            e,
        )),
    }
}

/// What a finished fleet recorded.
#[derive(Debug)]
pub struct FleetResults {
    /// One record per node, the leader first.
    pub records: Vec<NodeRecord>,
    /// The records merged into the simulator's output.
    pub output: RunOutput,
    /// The nodes that died (no record): rebuilt from their flight recordings.
    pub died: Vec<DiedNode>,
}

/// A node of a fleet that left no record, only its flight recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DiedNode {
    /// The robot id.
    pub id: String,
    /// Simulated time of its last recorded row, s (about when it died: its recording is
    /// flushed every 0.5 s of wall time).
    pub last_row_s: Option<f64>,
}

/// The per-node summary of `nodes.json`: counters, stop reason and latency of every node,
/// the latency over all of them and the missed deadlines.
pub fn nodes_json(recs: &[NodeRecord]) -> serde_json::Value {
    let us = |l: Option<(u64, u64, u64)>, k: usize| l.map(|l| [l.0, l.1, l.2][k] as f64 / 1e3);
    let mut m = serde_json::Map::new();
    for r in recs {
        let lat = r.latency_summary();
        m.insert(
            r.id.clone(),
            serde_json::json!({
                "stats": r.stats,
                "stop_reason": r.stop_reason,
                "last_row_s": r.series.t_s.last(),
                "latency_p50_us": us(lat, 0),
                "latency_p99_us": us(lat, 1),
                "latency_max_us": us(lat, 2),
            }),
        );
    }
    let mut all = LatencyHistogram::default();
    for r in recs {
        all.merge(&r.latency.histogram);
    }
    let lat = all.summary();
    serde_json::json!({
        "by_node": m,
        "latency_p50_us": us(lat, 0),
        "latency_p99_us": us(lat, 1),
        "latency_max_us": us(lat, 2),
        "missed_deadlines": recs.iter().map(|r| r.stats.missed_deadlines).sum::<u64>(),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;
    use robosync_scenario::Mode;

    fn options(tls: bool) -> FleetOptions {
        FleetOptions {
            time_scale: 4.0,
            startup_s: 1.0,
            tls,
            acl: tls,
        }
    }

    fn strings(args: &[OsString]) -> Vec<String> {
        args.iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect()
    }

    #[test]
    fn the_fleet_name_is_a_key_expression_chunk() {
        assert_eq!(fleet_name("paper", 42), "paper-42");
        assert_eq!(fleet_name("a b/c*é", 7), "a_b_c__-7");
    }

    #[test]
    fn the_leader_starts_first_and_each_node_connects_to_those_after_it() {
        let s = Scenario::star_fleet(2, 8.0).unwrap();
        let work = tempfile::tempdir().unwrap();
        let plan = FleetPlan::prepare(&s, work.path(), options(false), 9).unwrap();
        assert_eq!(plan.nodes.len(), 3);
        assert!(plan.nodes[0].leader && plan.nodes[0].index == s.leader_index());
        assert!(plan.nodes[1..].iter().all(|n| !n.leader));
        for (pos, n) in plan.nodes.iter().enumerate() {
            assert!(n.listen.starts_with("tcp/127.0.0.1:"), "{}", n.listen);
            let after: Vec<String> = plan.nodes[pos + 1..]
                .iter()
                .map(|m| m.listen.clone())
                .collect();
            assert_eq!(n.connect, after);
        }
        let mut listens: Vec<&String> = plan.nodes.iter().map(|n| &n.listen).collect();
        listens.dedup();
        assert_eq!(listens.len(), 3, "one port per node");
        assert_eq!(
            Scenario::from_toml(&std::fs::read_to_string(&plan.scenario_path).unwrap()).unwrap(),
            s
        );
        // 8 s at 4× after 1 s of start-up, plus the margin.
        assert_eq!(plan.deadline(), Duration::from_secs_f64(1.0 + 2.0 + 30.0));
        assert_eq!(plan.pki_dir(), None);
        let ids: Vec<String> = s.robots.iter().map(|r| r.id.clone()).collect();
        assert_eq!(plan.robot_ids(), ids);

        let follower = &plan.nodes[1];
        let args = strings(&plan.node_args(1, 123));
        let mut want = vec![
            "follower".to_string(),
            "--id".into(),
            follower.id.clone(),
            plan.scenario_path.display().to_string(),
            "--listen".into(),
            follower.listen.clone(),
            "--fleet".into(),
            "star-2-9".into(),
            "--time-scale".into(),
            "4".into(),
            "--origin-unix-ns".into(),
            "123".into(),
            "--record".into(),
            follower.record.display().to_string(),
            "--flight".into(),
            follower.mcap.display().to_string(),
            "--connect".into(),
            plan.nodes[2].listen.clone(),
        ];
        if let Some(psk) = &plan.psk {
            want.extend(["--psk".to_string(), psk.display().to_string()]);
        }
        assert_eq!(args, want);
        assert_eq!(strings(&plan.node_args(0, 123))[0], "leader");
    }

    #[test]
    fn the_authenticated_modes_get_their_keys_in_the_work_folder() {
        let mut s = Scenario::star_fleet(1, 4.0).unwrap();
        s.link.cipher = Mode::Aead;
        let work = tempfile::tempdir().unwrap();
        let plan = FleetPlan::prepare(&s, work.path(), options(true), 1).unwrap();
        let psk = plan.psk.clone().unwrap();
        assert!(psk.is_file() && plan.identities.is_none());
        let args = strings(&plan.node_args(1, 0));
        let pki = work.path().join("pki");
        let id = &plan.nodes[1].id;
        for (flag, value) in [
            ("--psk", psk),
            ("--tls-ca", pki.join("ca.pem")),
            ("--tls-cert", pki.join(format!("{id}.pem"))),
            ("--tls-key", pki.join(format!("{id}.key"))),
        ] {
            let at = args.iter().position(|a| a == flag).unwrap();
            assert_eq!(args[at + 1], value.display().to_string());
        }
        // Access control is the nodes' default with TLS; only its absence is a flag.
        assert!(!args.contains(&"--no-acl".to_string()));
        assert!(plan.nodes[0].listen.starts_with("tls/127.0.0.1:"));
        let no_acl = FleetOptions {
            acl: false,
            ..options(true)
        };
        let work = tempfile::tempdir().unwrap();
        let plan = FleetPlan::prepare(&s, work.path(), no_acl, 1).unwrap();
        assert!(strings(&plan.node_args(1, 0)).contains(&"--no-acl".to_string()));

        s.link.cipher = Mode::Session;
        let work = tempfile::tempdir().unwrap();
        let plan = FleetPlan::prepare(&s, work.path(), options(false), 1).unwrap();
        let (roster, keys) = plan.identities.clone().unwrap();
        let text = std::fs::read_to_string(&roster).unwrap();
        assert!(text.contains("fleet = \"star-1-1\""), "{text}");
        let args = strings(&plan.node_args(0, 0));
        let at = args.iter().position(|a| a == "--identity").unwrap();
        let key = identity_paths(&keys, &plan.nodes[0].id).0;
        assert_eq!(args[at + 1], key.display().to_string());
        assert!(key.is_file());
    }

    #[test]
    fn nodes_json_sums_missed_deadlines_and_has_no_latency_without_frames() {
        let v = nodes_json(&[]);
        assert_eq!(v["missed_deadlines"], 0);
        assert!(v["latency_p50_us"].is_null());
        assert!(v["by_node"].as_object().unwrap().is_empty());
    }
}
