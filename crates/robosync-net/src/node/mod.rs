//! A real-time node: one robot's controller and simulated plant, driven by a monotonic
//! clock, exchanging frames with the other nodes through a [`Transport`].
//!
//! Timing: simulated time `t = (wall − origin) · time_scale`, the same for every node of a
//! run that shares `origin_unix_ns`. The node reads the wall clock once, at its start, to
//! place the origin on its monotonic clock ([`crate::clock`]); step `k` (at `t = k·step_s`)
//! has its deadline at `origin + k·step_s / time_scale` on that monotonic clock, so a step of
//! the wall clock (NTP) changes nothing. The node waits for a deadline in sleeps of at most
//! one step (and at most 100 ms), checking the stop request between them, and counts a
//! *missed deadline* when it starts a step after the deadline of the next one (it then
//! catches up, so simulated time never drifts). At every step it first opens the frames that
//! arrived, at most [`FRAMES_PER_STEP`] per link (the rest wait for the next step; the
//! latency of a frame is measured here, at the control update that first uses it), every
//! `link.period_s` it seals its state on each outgoing link, and it integrates its plant with
//! RK4 like the simulator. The sequence number of the frame sent at step `k` is
//! `k / steps_per_frame`, so a node restarted with the same origin never reuses one.
//!
//! Held state: a follower holds, per link, the newest frame it accepted, by the stream order
//! its receiver gives every accepted frame (`robosync_link::StreamOrder`: the receiver counts
//! the sessions it installs, the starts it follows and the streams it starts over) and then
//! by sequence number. A frame replaces the held one only if its stream is newer, or the same
//! and its sequence number higher; anything else is counted (`frames_late`) and dropped. So a
//! restarted sender or a new session is followed at once, a frame of an older session or
//! start never brings back an older state (the receiver ends the previous session at the
//! first frame of the new one), and a forged far-ahead frame in `plain` or `chaos` cuts a
//! follower off for at most `robosync_link::REJOIN_AFTER_REFUSALS` frames: the receiver then
//! starts the stream over as a newer one, and the node follows it. The poses of `[safety]`
//! are held by their senders' time stamps instead (`node/neighbours.rs`).
//!
//! Memory does not grow with run time: the inboxes are bounded
//! ([`crate::transport::InboxLimits`]) and the record keeps the newest rows and frames only
//! ([`crate::history`]).
//!
//! Every start of a node seals in a stream of its own: its senders draw a random 64-bit
//! stream id from the operating system (pre-shared-key and unauthenticated modes) or get one
//! from each link's handshake (session modes), and the stream id is in every key derivation,
//! so two starts never share a key and nonce — two starts in the same second included, and
//! nothing about it depends on a clock. Receivers follow a restarted sender into its new
//! stream (see `robosync_link::link`).
//!
//! A follower that has accepted no frame for `link.timeout_s` (and before its first frame)
//! commands zero velocity and freezes its controller state; it resumes on the next accepted
//! frame. Each change is reported through the event callback.

mod cells;
mod in_turn;
mod links;
mod neighbours;
mod node_loop;
pub use node_loop::WAIT_REPORT_S;
pub mod observe;

pub use crate::clock::unix_ns;
pub use crate::history::{percentiles, LatencySample};
pub use crate::keyexpr::{cell_pose_key, hs_key, pose_domain, state_key};
pub use in_turn::run_nodes_in_turn;
pub use observe::{FrameEvent, FrameOutcome, NodeObserver};

use crate::clock::{Clock, SystemClock};
use crate::history::LatencyRecord;
use crate::session::SessionIdentity;
use crate::transport::{Transport, TransportError};
use node_loop::NodeLoop;
use robosync_core::graph::Digraph;
use robosync_link::{ChaosMask, ConfigError, LinkSecret, PresharedKey};
use robosync_records::RobotSeries;
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// Frames a node opens per link and control step at most; more wait for the next step (and
/// a full inbox drops its oldest), so a flood cannot stretch a control step.
pub const FRAMES_PER_STEP: usize = 8;

/// Accepted `(stream, sequence)` pairs a node remembers per link to count frames accepted
/// twice (the newest; far more than a replay window, which refuses anything older).
pub const ACCEPTED_MEMORY: usize = 4_096;

/// The longest single sleep of a node waiting for a deadline (it checks the stop request
/// after each).
pub const MAX_SLEEP: Duration = Duration::from_millis(100);

/// Why a node could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(Box<robosync_scenario::ScenarioError>),
    /// No robot has this id.
    #[error("no robot {id:?} in the scenario; robots are {known}")]
    UnknownRobot {
        /// The id asked for.
        id: String,
        /// The ids there are.
        known: String,
    },
    /// A name cannot be a chunk of a key expression.
    #[error("{what} {value:?} cannot be used in a key expression; use letters, digits, '-', '_' and '.' only")]
    BadName {
        /// Which name.
        what: &'static str,
        /// The value.
        value: String,
    },
    /// An authenticated link mode but no pre-shared secret.
    #[error("link {from} → {to} uses {mode}, which needs a pre-shared secret; pass --psk FILE (make one with `robosync keygen --out FILE`)")]
    MissingPsk {
        /// Sender id.
        from: String,
        /// Receiver id.
        to: String,
        /// The mode.
        mode: &'static str,
    },
    /// A session-mode link but no identity (key pair and roster).
    #[error("link {from} → {to} uses {mode}, which needs each robot's key pair and the fleet's roster; pass --roster FILE --identity FILE (make them with `robosync keygen --fleet FLEET --nodes {from},{to} --out DIR`)")]
    MissingIdentity {
        /// Sender id.
        from: String,
        /// Receiver id.
        to: String,
        /// The mode.
        mode: &'static str,
    },
    /// `[safety]`: a point ahead can move further than the pose grid's margin (one sensing
    /// radius) before a silent neighbour's pose goes stale.
    #[error("safety.sensing_radius_m = {sensing_m} m: a point ahead can travel {travel_m:.3} m within link.timeout_s + link.period_s, and the pose grid needs less than one sensing radius; raise safety.sensing_radius_m above {travel_m:.3} or lower link.timeout_s")]
    PoseGrid {
        /// The distance, m.
        travel_m: f64,
        /// `safety.sensing_radius_m`.
        sensing_m: f64,
    },
    /// The roster is another fleet's.
    #[error("the roster is fleet {roster:?}'s but this node runs in fleet {fleet:?}; pass --fleet {roster} or the roster of fleet {fleet:?}")]
    RosterFleet {
        /// The roster's fleet.
        roster: String,
        /// The node's fleet.
        fleet: String,
    },
    /// A robot of the graph is not in the roster, or this node's key is not its entry.
    #[error(transparent)]
    Identity(Box<robosync_link::identity::IdentityError>),
    /// This node's key pair is not the roster's entry for its robot.
    #[error("this node's key pair (public key {found}) is not robot {id:?}'s in the roster ({expected}); pass --identity DIR/{id}.key")]
    IdentityMismatch {
        /// The robot id.
        id: String,
        /// Public key of the key pair given.
        found: robosync_link::identity::PublicKey,
        /// Public key in the roster.
        expected: robosync_link::identity::PublicKey,
    },
    /// A link could not be set up.
    #[error("link {from} → {to}: {source}")]
    Link {
        /// Sender id.
        from: String,
        /// Receiver id.
        to: String,
        /// The cause.
        source: Box<ConfigError>,
    },
    /// `time_scale` is not a positive finite number.
    #[error("time scale is {0}; use a positive number (1 = real time, 10 = ten times faster)")]
    TimeScale(f64),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The ROS namespace is not a ROS name.
    #[error("ros2.namespace: {0}")]
    RosName(#[from] robosync_ros::NameError),
}

impl From<robosync_scenario::ScenarioError> for NodeError {
    fn from(e: robosync_scenario::ScenarioError) -> Self {
        NodeError::Scenario(Box::new(e))
    }
}

/// How a node runs.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// Index of this node's robot in `scenario.robots`.
    pub robot: usize,
    /// Fleet name: the second chunk of every key expression.
    pub fleet: String,
    /// Simulated seconds per wall-clock second (1 = real time).
    pub time_scale: f64,
    /// Wall-clock instant of `t = 0`, ns since the Unix epoch (shared by the nodes of a run).
    pub origin_unix_ns: u64,
    /// Simulated time at which the node stops, s.
    pub duration_s: f64,
    /// Pre-shared secret for the `aead` and `chaos+aead` modes; in the session modes the
    /// optional fleet-wide second factor of the handshake (Noise KKpsk2).
    pub psk: Option<PresharedKey>,
    /// Key pair and roster for the `session` and `chaos+session` modes.
    pub identity: Option<SessionIdentity>,
}

/// Something a node reports while it runs.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum NodeEvent {
    /// The first step is about to run.
    Started {
        /// Simulated time of the first step, s.
        t_s: f64,
    },
    /// A follower accepted a frame after having none (at start or after a timeout).
    Receiving {
        /// Simulated time, s.
        t_s: f64,
    },
    /// A follower has accepted no frame for `silent_s` and now commands zero velocity.
    TimedOut {
        /// Simulated time, s.
        t_s: f64,
        /// Time since the last accepted frame (or since the start), s.
        silent_s: f64,
    },
    /// A follower has accepted no frame since its start; sent every
    /// [`WAIT_REPORT_S`] of wall-clock time until one arrives.
    Waiting {
        /// Simulated time, s.
        t_s: f64,
        /// Wall-clock time since the start, s.
        waited_s: f64,
        /// How many times the follower has reported waiting (1 for the first).
        reports: u64,
        /// Session modes with no handshake completed yet: the follower waits for the
        /// leader's handshake, not only for frames.
        handshake: bool,
    },
    /// ROS 2 mode: the robot's odometry started (`receiving`) or stopped arriving.
    Odometry {
        /// Simulated time, s.
        t_s: f64,
        /// True when usable odometry arrives again, false when it has been missing for
        /// `link.timeout_s` (the node then commands zero velocity).
        receiving: bool,
    },
    /// The node stopped its robot.
    Stopped {
        /// Simulated time, s.
        t_s: f64,
        /// `completed` or `signal`.
        reason: &'static str,
    },
}

/// Recorded signals of one node, one entry per recorded instant: the simulator's
/// [`RobotSeries`] (commands are 0 while stopped; the reference is the held copies a follower
/// tracked), with the time and whether the node stood still.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeSeries {
    /// Recorded instants (simulated time), s.
    pub t_s: Vec<f64>,
    /// The robot's signals, as the simulator records them.
    #[serde(flatten)]
    pub robot: RobotSeries,
    /// True while a follower commanded zero velocity (no fresh frames).
    pub stopped: Vec<bool>,
}

impl NodeSeries {
    /// Room for `rows` rows in every column.
    pub(crate) fn with_capacity(rows: usize) -> Self {
        let mut s = Self::default();
        s.t_s.reserve_exact(rows);
        s.robot.reserve(rows);
        s.stopped.reserve_exact(rows);
        s
    }

    /// Drops the oldest `n` rows.
    pub(crate) fn drop_oldest(&mut self, n: usize) {
        let n = n.min(self.t_s.len());
        self.t_s.drain(..n);
        self.robot.drop_oldest(n);
        self.stopped.drain(..n);
    }
}

/// Counters of one node.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeStats {
    /// Steps run.
    pub steps: u64,
    /// Steps started after the deadline of the next step.
    pub missed_deadlines: u64,
    /// Largest lateness of a step start, s (wall clock).
    pub max_lateness_s: f64,
    /// Frames sealed and published.
    pub frames_sent: u64,
    /// Frames that arrived.
    pub frames_received: u64,
    /// Frames accepted.
    pub frames_accepted: u64,
    /// Frames refused, by reason.
    pub frames_refused: BTreeMap<String, u64>,
    /// Frames accepted more than once (must be 0).
    pub frames_accepted_twice: u64,
    /// Frames accepted that were older than the held one (lower sequence number of the same
    /// sender start), so not used as the reference.
    #[serde(default)]
    pub frames_late: u64,
    /// Samples dropped on arrival because they were longer than the inbox takes.
    #[serde(default)]
    pub samples_too_large: u64,
    /// Samples dropped unopened because newer ones filled the inbox.
    #[serde(default)]
    pub samples_overflowed: u64,
    /// Rows of the series dropped to keep the newest
    /// [`RECORD_ROWS`](crate::history::RECORD_ROWS).
    #[serde(default)]
    pub rows_dropped: u64,
    /// Session modes: handshakes completed (sessions installed).
    #[serde(default)]
    pub handshakes_completed: u64,
    /// Session modes: handshake messages refused (malformed, replayed, unauthenticated or
    /// unexpected).
    #[serde(default)]
    pub handshakes_refused: u64,
    /// Session modes: a follower's announcements of a (re)started leader followed (a hello
    /// sent at once).
    #[serde(default)]
    pub announcements_followed: u64,
    /// Session modes: authentic announcements a follower ignored (one HMAC each, nothing
    /// changed).
    #[serde(default)]
    pub announcements_ignored: u64,
    /// Times a follower stopped for lack of frames.
    pub timeouts: u64,
    /// Steps during which it commanded zero velocity.
    pub stopped_steps: u64,
    /// Steps with ‖ξ‖ ≈ 0.
    pub singular_steps: u64,
    /// Steps limited by the wheel speeds.
    pub wheel_limited_steps: u64,
    /// `[safety]`: pose frames sealed and published (to every other robot).
    #[serde(default)]
    pub pose_frames_sent: u64,
    /// `[safety]`: pose frames accepted.
    #[serde(default)]
    pub pose_frames_accepted: u64,
    /// `[safety]`: pose frames refused (any reason).
    #[serde(default)]
    pub pose_frames_refused: u64,
    /// `[safety]`: times a neighbour's pose became older than `link.timeout_s` and was
    /// dropped from the filter.
    #[serde(default)]
    pub stale_neighbour_drops: u64,
    /// `[safety]`: steps during which the robot stood still because a neighbour within the
    /// sensing radius had gone stale.
    #[serde(default)]
    pub blind_steps: u64,
    /// `[safety]`: steps in which the filter replaced the controller's command (first RK4
    /// stage, while driving).
    #[serde(default)]
    pub filter_interventions: u64,
    /// `[safety]`: steps in which the filter found no safe command (the robot stopped).
    #[serde(default)]
    pub infeasible_steps: u64,
}

/// The leader's x as a follower decoded it from an accepted frame (first link from the
/// leader).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReceivedSample {
    /// Sequence number.
    pub sequence: u64,
    /// Simulated time of the control update that opened it, s.
    pub t_s: f64,
    /// x, m.
    pub x_m: f64,
}

/// The leader's x as sent on a `chaos` link, per frame (the paper's Fig. 7).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SentTrace {
    /// Sequence number.
    pub sequence: u64,
    /// Simulated time, s.
    pub t_s: f64,
    /// x as measured, m.
    pub plain_x_m: f64,
    /// x on the wire.
    pub wire_x_m: f64,
    /// x as a receiver with a slightly wrong key recovers it.
    pub wrong_key_x_m: f64,
}

/// Everything a node writes when it stops.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeRecord {
    /// Robot id.
    pub id: String,
    /// Index in `scenario.robots`.
    pub index: usize,
    /// Row number (multiple of `output.record_period_s`) of the first recorded row.
    pub first_row: u64,
    /// Recorded signals: the newest [`RECORD_ROWS`](crate::history::RECORD_ROWS) rows.
    pub series: NodeSeries,
    /// Counters.
    pub stats: NodeStats,
    /// Latency of every accepted frame (histogram) and of the newest
    /// [`TRACE_LEN`](crate::history::TRACE_LEN).
    pub latency: LatencyRecord,
    /// Leader on a `chaos` link: what it sent on its first one (the newest
    /// [`TRACE_LEN`](crate::history::TRACE_LEN)).
    pub sent_trace: Vec<SentTrace>,
    /// Accepted from the leader on the first link from it (the newest
    /// [`TRACE_LEN`](crate::history::TRACE_LEN)).
    pub received_x: Vec<ReceivedSample>,
    /// `completed` or `signal`.
    pub stop_reason: String,
    /// ROS 2 mode: the commands published and the odometry used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros2: Option<crate::ros2::Ros2Trace>,
}

impl NodeRecord {
    /// Latency percentiles `(p50, p99, max)` in ns over every accepted frame, if any (from
    /// the histogram: p50 and p99 at most 6.25 % above the exact ones, max exact).
    pub fn latency_summary(&self) -> Option<(u64, u64, u64)> {
        self.latency.histogram.summary()
    }
}

fn valid_chunk(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// The secrets of the link `from → to` of `scenario` (the receiver's view with
/// `receiver_side`, which applies a robot's `wrong_key_relative`).
pub fn link_secret(
    scenario: &Scenario,
    from: usize,
    to: usize,
    psk: Option<&PresharedKey>,
    receiver_side: bool,
) -> Result<LinkSecret, NodeError> {
    let mut key = scenario.link.chaos_key();
    if receiver_side {
        if let Some(w) = scenario.robots[to].wrong_key_relative {
            key = key.with_perturbed_xa1(w);
        }
    }
    secret_of(scenario, scenario.cipher_of(from, to), key, psk, from, to)
}

/// The secrets of a link `from → to` in mode `cipher` with chaos key `key`.
fn secret_of(
    scenario: &Scenario,
    cipher: Mode,
    key: robosync_chaos::ChaosKey,
    psk: Option<&PresharedKey>,
    from: usize,
    to: usize,
) -> Result<LinkSecret, NodeError> {
    let mask = ChaosMask {
        key,
        variant: scenario.link.masking,
    };
    LinkSecret::of_mode(cipher, mask, psk).map_err(|e| NodeError::MissingPsk {
        from: scenario.robots[from].id.clone(),
        to: scenario.robots[to].id.clone(),
        mode: e.mode.as_str(),
    })
}

/// True when some link of the scenario's graph (or, with `[safety]`, the poses in the
/// fleet's mode) needs a pre-shared secret.
pub fn needs_psk(scenario: &Scenario) -> Result<bool, NodeError> {
    let graph = graph_of(scenario)?;
    let psk = Mode::uses_psk;
    let any = graph.edges().any(|(i, j)| psk(scenario.cipher_of(j, i)))
        || (scenario.safety.is_some() && psk(scenario.link.cipher));
    Ok(any)
}

/// True when some link of the scenario's graph (or, with `[safety]`, the poses) uses a
/// session mode (its nodes need key pairs and a roster).
pub fn needs_identity(scenario: &Scenario) -> Result<bool, NodeError> {
    let graph = graph_of(scenario)?;
    let any = graph
        .edges()
        .any(|(i, j)| scenario.cipher_of(j, i).is_session())
        || (scenario.safety.is_some() && scenario.link.cipher.is_session());
    Ok(any)
}

fn graph_of(scenario: &Scenario) -> Result<Digraph, NodeError> {
    Ok(robosync_scenario::graph_of(scenario)?)
}

/// Index of robot `id`.
pub fn robot_index(scenario: &Scenario, id: &str) -> Result<usize, NodeError> {
    scenario
        .robots
        .iter()
        .position(|r| r.id == id)
        .ok_or_else(|| NodeError::UnknownRobot {
            id: id.into(),
            known: scenario
                .robots
                .iter()
                .map(|r| r.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// Session modes: the node's identity, checked against the scenario (`None` when no link of
/// this node uses a session mode).
fn check_identity<'a>(
    scenario: &Scenario,
    config: &'a NodeConfig,
    graph: &Digraph,
) -> Result<Option<&'a SessionIdentity>, NodeError> {
    let me = config.robot;
    // With `[safety]` every other robot's poses are verified under its roster key.
    let pose_peer = (0..scenario.robots.len())
        .find(|&j| j != me)
        .filter(|_| scenario.safety.is_some() && scenario.link.cipher.is_session());
    let session_link = graph
        .in_neighbors(me)
        .iter()
        .map(|&j| (j, me))
        .chain(graph.out_neighbors(me).iter().map(|&i| (me, i)))
        .find(|&(f, t)| scenario.cipher_of(f, t).is_session())
        .or(pose_peer.map(|j| (me, j)));
    let Some((from, to)) = session_link else {
        return Ok(None);
    };
    let id = |i: usize| scenario.robots[i].id.clone();
    let identity = config
        .identity
        .as_ref()
        .ok_or_else(|| NodeError::MissingIdentity {
            from: id(from),
            to: id(to),
            mode: scenario.cipher_of(from, to).as_str(),
        })?;
    let roster = &identity.roster;
    if roster.fleet != config.fleet {
        return Err(NodeError::RosterFleet {
            roster: roster.fleet.clone(),
            fleet: config.fleet.clone(),
        });
    }
    let mut in_graph: BTreeSet<usize> = graph.edges().flat_map(|(i, j)| [i, j]).collect();
    if pose_peer.is_some() {
        in_graph.extend(0..scenario.robots.len());
    }
    for &i in &in_graph {
        roster
            .key_of(&scenario.robots[i].id)
            .map_err(|e| NodeError::Identity(Box::new(e)))?;
    }
    let expected = roster
        .key_of(&scenario.robots[me].id)
        .map_err(|e| NodeError::Identity(Box::new(e)))?;
    if identity.keypair.public() != expected {
        return Err(NodeError::IdentityMismatch {
            id: id(me),
            found: identity.keypair.public(),
            expected,
        });
    }
    Ok(Some(identity))
}

/// Runs one node until `config.duration_s` or until `stop` is set; returns its record.
pub fn run_node(
    scenario: &Scenario,
    config: &NodeConfig,
    transport: &dyn Transport,
    stop: &AtomicBool,
    on_event: impl FnMut(&NodeEvent),
) -> Result<NodeRecord, NodeError> {
    run_node_with(
        scenario,
        config,
        transport,
        &SystemClock::new(),
        stop,
        on_event,
    )
}

/// [`run_node`] on `clock` (deadlines from its monotonic reading, time stamps from its wall
/// reading).
pub fn run_node_with(
    scenario: &Scenario,
    config: &NodeConfig,
    transport: &dyn Transport,
    clock: &dyn Clock,
    stop: &AtomicBool,
    on_event: impl FnMut(&NodeEvent),
) -> Result<NodeRecord, NodeError> {
    run_node_checked(scenario, config)?;
    NodeLoop::new(scenario, config, transport, clock, stop, on_event, None)?.run()
}

/// What every run of a node checks first: the scenario, the time scale and the names.
fn run_node_checked(scenario: &Scenario, config: &NodeConfig) -> Result<(), NodeError> {
    scenario.validate()?;
    if !(config.time_scale.is_finite() && config.time_scale > 0.0) {
        return Err(NodeError::TimeScale(config.time_scale));
    }
    if !valid_chunk(&config.fleet) {
        return Err(NodeError::BadName {
            what: "fleet name",
            value: config.fleet.clone(),
        });
    }
    for r in &scenario.robots {
        if !valid_chunk(&r.id) {
            return Err(NodeError::BadName {
                what: "robot id",
                value: r.id.clone(),
            });
        }
    }
    Ok(())
}

/// [`run_node`] with `observer` told of every recorded row, every frame sealed or opened,
/// the link counters and (ROS 2 mode) the commands and odometry (see [`observe`]).
pub fn run_node_observed(
    scenario: &Scenario,
    config: &NodeConfig,
    transport: &dyn Transport,
    stop: &AtomicBool,
    on_event: impl FnMut(&NodeEvent),
    observer: &dyn NodeObserver,
) -> Result<NodeRecord, NodeError> {
    run_node_observed_with(
        scenario,
        config,
        transport,
        &SystemClock::new(),
        stop,
        on_event,
        observer,
    )
}

/// [`run_node_observed`] on `clock`.
pub fn run_node_observed_with(
    scenario: &Scenario,
    config: &NodeConfig,
    transport: &dyn Transport,
    clock: &dyn Clock,
    stop: &AtomicBool,
    on_event: impl FnMut(&NodeEvent),
    observer: &dyn NodeObserver,
) -> Result<NodeRecord, NodeError> {
    run_node_checked(scenario, config)?;
    NodeLoop::new(
        scenario,
        config,
        transport,
        clock,
        stop,
        on_event,
        Some(observer),
    )?
    .run()
}
