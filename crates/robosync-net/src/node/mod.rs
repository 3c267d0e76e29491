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
//! Held state: a follower holds, per link, the newest frame it accepted — the highest
//! sequence number of the sender's current stream (start or session). A frame that arrives
//! late (a lower sequence number the replay window still accepts) is counted
//! (`frames_late`) and never replaces it; a frame of another stream the receiver accepted
//! (a restarted sender, a new session) always does.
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

use crate::clock::{Clock, SystemClock};
use crate::history::{push_bounded, LatencyRecord, RECORD_ROWS, TRACE_LEN};
use crate::session::{HandshakeCounts, InitiatorLink, ResponderLink, SessionIdentity};
use crate::transport::{Inbox, Publish, Transport, TransportError};
use robosync_core::controller::{control, rk4_step, Reference, TrackingState};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::graph::Digraph;
use robosync_core::trajectory::Trajectory;
use robosync_core::{ControlMode, Heading, Vec2};
use robosync_link::identity::PublicKey;
use robosync_link::{
    ChaosMask, ConfigError, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver,
    Sender,
};
use robosync_scenario::Cipher;
use robosync_scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Frames a node opens per link and control step at most; more wait for the next step (and
/// a full inbox drops its oldest), so a flood cannot stretch a control step.
pub const FRAMES_PER_STEP: usize = 8;

/// Accepted `(stream, sequence)` pairs a node remembers per link to count frames accepted
/// twice (the newest; far more than a replay window, which refuses anything older).
pub const ACCEPTED_MEMORY: usize = 4_096;

/// The longest single sleep of a node waiting for a deadline (it checks the stop request
/// after each).
pub const MAX_SLEEP: Duration = Duration::from_millis(100);

/// Nanoseconds since the Unix epoch on this machine's clock (0 before 1970).
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The key expression on which `sender` publishes its frames for `receiver`:
/// `robosync/<fleet>/<sender>/state/<receiver>`.
pub fn state_key(fleet: &str, sender: &str, receiver: &str) -> String {
    format!("robosync/{fleet}/{sender}/state/{receiver}")
}

/// The key expression on which `from` publishes its handshake messages for `to` (session
/// modes): `robosync/<fleet>/<from>/hs/<to>`.
pub fn hs_key(fleet: &str, from: &str, to: &str) -> String {
    format!("robosync/{fleet}/{from}/hs/{to}")
}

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

/// Recorded signals of one node, one entry per recorded instant.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeSeries {
    /// Recorded instants (simulated time), s.
    pub t_s: Vec<f64>,
    /// x, m.
    pub x_m: Vec<f64>,
    /// y, m.
    pub y_m: Vec<f64>,
    /// Heading, rad.
    pub theta_rad: Vec<f64>,
    /// Commanded forward speed, m/s (0 while stopped).
    pub nu_mps: Vec<f64>,
    /// Commanded turn rate, rad/s (0 while stopped).
    pub omega_radps: Vec<f64>,
    /// ξ₁, m/s.
    pub xi_x_mps: Vec<f64>,
    /// ξ₂, m/s.
    pub xi_y_mps: Vec<f64>,
    /// The reference position this node tracked (held copies for a follower), x, m.
    pub ref_x_m: Vec<f64>,
    /// The reference position, y, m.
    pub ref_y_m: Vec<f64>,
    /// Distance to that reference, m.
    pub error_m: Vec<f64>,
    /// True while a follower commanded zero velocity (no fresh frames).
    pub stopped: Vec<bool>,
}

impl NodeSeries {
    /// Room for `rows` rows in every column.
    fn with_capacity(rows: usize) -> Self {
        let mut s = Self::default();
        s.t_s.reserve_exact(rows);
        for c in [
            &mut s.x_m,
            &mut s.y_m,
            &mut s.theta_rad,
            &mut s.nu_mps,
            &mut s.omega_radps,
            &mut s.xi_x_mps,
            &mut s.xi_y_mps,
            &mut s.ref_x_m,
            &mut s.ref_y_m,
            &mut s.error_m,
        ] {
            c.reserve_exact(rows);
        }
        s.stopped.reserve_exact(rows);
        s
    }

    /// Drops the oldest `n` rows.
    fn drop_oldest(&mut self, n: usize) {
        let n = n.min(self.t_s.len());
        self.t_s.drain(..n);
        for c in [
            &mut self.x_m,
            &mut self.y_m,
            &mut self.theta_rad,
            &mut self.nu_mps,
            &mut self.omega_radps,
            &mut self.xi_x_mps,
            &mut self.xi_y_mps,
            &mut self.ref_x_m,
            &mut self.ref_y_m,
            &mut self.error_m,
        ] {
            c.drain(..n);
        }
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
    /// Rows of the series dropped to keep the newest [`RECORD_ROWS`].
    #[serde(default)]
    pub rows_dropped: u64,
    /// Session modes: handshakes completed (sessions installed).
    #[serde(default)]
    pub handshakes_completed: u64,
    /// Session modes: handshake messages refused (malformed, replayed, unauthenticated or
    /// unexpected).
    #[serde(default)]
    pub handshakes_refused: u64,
    /// Times a follower stopped for lack of frames.
    pub timeouts: u64,
    /// Steps during which it commanded zero velocity.
    pub stopped_steps: u64,
    /// Steps with ‖ξ‖ ≈ 0.
    pub singular_steps: u64,
    /// Steps limited by the wheel speeds.
    pub wheel_limited_steps: u64,
}

/// One accepted frame's end-to-end latency.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencySample {
    /// Index of the sending robot.
    pub from: usize,
    /// Its sequence number.
    pub sequence: u64,
    /// From the sender's time stamp to the control update that used it, ns.
    pub latency_ns: u64,
    /// Simulated time of that control update, s.
    pub t_s: f64,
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

/// The leader's x as sent on a `chaos` link, per frame (the seed's Fig. 7).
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
    /// Recorded signals: the newest [`RECORD_ROWS`] rows.
    pub series: NodeSeries,
    /// Counters.
    pub stats: NodeStats,
    /// Latency of every accepted frame (histogram) and of the newest [`TRACE_LEN`].
    pub latency: LatencyRecord,
    /// Leader on a `chaos` link: what it sent on its first one (the newest [`TRACE_LEN`]).
    pub sent_trace: Vec<SentTrace>,
    /// Accepted from the leader on the first link from it (the newest [`TRACE_LEN`]).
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

/// `(p50, p99, max)` of `v` (nearest rank), `None` when empty.
pub fn percentiles(v: &mut [u64]) -> Option<(u64, u64, u64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Some((rank(0.50), rank(0.99), v[v.len() - 1]))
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
    let mask = ChaosMask {
        key,
        variant: scenario.link.masking,
    };
    let cipher = scenario.cipher_of(from, to);
    let need_psk = |mode| {
        psk.cloned().ok_or_else(|| NodeError::MissingPsk {
            from: scenario.robots[from].id.clone(),
            to: scenario.robots[to].id.clone(),
            mode,
        })
    };
    Ok(match cipher {
        Cipher::None => LinkSecret::Plain,
        Cipher::Chaos => LinkSecret::Chaos(mask),
        Cipher::Aead => LinkSecret::Aead(need_psk("aead")?),
        Cipher::ChaosAead => LinkSecret::ChaosAead {
            mask,
            psk: need_psk("chaos+aead")?,
        },
        Cipher::Session => LinkSecret::Session,
        Cipher::ChaosSession => LinkSecret::ChaosSession(mask),
    })
}

/// True when some link of the scenario's graph needs a pre-shared secret.
pub fn needs_psk(scenario: &Scenario) -> Result<bool, NodeError> {
    let graph = graph_of(scenario)?;
    let any = graph
        .edges()
        .any(|(i, j)| matches!(scenario.cipher_of(j, i), Cipher::Aead | Cipher::ChaosAead));
    Ok(any)
}

/// True when some link of the scenario's graph uses a session mode (its nodes need key pairs
/// and a roster).
pub fn needs_identity(scenario: &Scenario) -> Result<bool, NodeError> {
    let graph = graph_of(scenario)?;
    let any = graph
        .edges()
        .any(|(i, j)| scenario.cipher_of(j, i).is_session());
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

struct OutLink {
    tx: Sender,
    /// Session modes: the handshakes with the receiver.
    session: Option<ResponderLink>,
    publisher: Box<dyn Publish>,
    /// A receiver with a slightly wrong chaos key, for the cipher trace.
    eavesdropper: Option<Receiver>,
}

struct InLink {
    from: usize,
    rx: Receiver,
    /// Session modes: the handshakes with the sender.
    session: Option<InitiatorLink>,
    /// Simulated time of the newest frame accepted on this link.
    last_accept_t: Option<f64>,
    inbox: Inbox,
    held: Reference,
    /// Sender stream and sequence number of the held frame.
    held_from: Option<(u64, u64)>,
    /// `(stream, sequence)` of the newest [`ACCEPTED_MEMORY`] accepted frames: a restarted
    /// sender reuses sequence numbers in a new stream.
    accepted: BTreeSet<(u64, u64)>,
}

/// True when a frame of sender stream `stream` with `sequence` replaces the held frame
/// `held`: another stream (the receiver accepted it: a restarted sender or a new session),
/// or a higher sequence number of the same stream. (Sequence numbers are compared only
/// within one stream: each stream counts from 0.)
fn replaces_held(stream: u64, sequence: u64, held: Option<(u64, u64)>) -> bool {
    match held {
        None => true,
        Some((s, q)) => stream != s || sequence > q,
    }
}

/// Session modes: the node's identity, checked against the scenario (`None` when no link of
/// this node uses a session mode).
fn check_identity<'a>(
    scenario: &Scenario,
    config: &'a NodeConfig,
    graph: &Digraph,
) -> Result<Option<&'a SessionIdentity>, NodeError> {
    let me = config.robot;
    let session_link = graph
        .in_neighbors(me)
        .iter()
        .map(|&j| (j, me))
        .chain(graph.out_neighbors(me).iter().map(|&i| (me, i)))
        .find(|&(f, t)| scenario.cipher_of(f, t).is_session());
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
    let in_graph: BTreeSet<usize> = graph.edges().flat_map(|(i, j)| [i, j]).collect();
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
    mut on_event: impl FnMut(&NodeEvent),
) -> Result<NodeRecord, NodeError> {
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
    let me = config.robot;
    let graph = graph_of(scenario)?;
    let leader = scenario.leader_index();
    let is_leader = me == leader;
    let cfg = &scenario.robots[me];
    let ids: Vec<&str> = scenario.robots.iter().map(|r| r.id.as_str()).collect();
    // Every start of a sender is a new stream with a random id (see the module docs).
    let link_config = |from: usize, to: usize| {
        let mut lc =
            LinkConfig::new(NodeId(from as u32), NodeId(to as u32)).in_fleet(&config.fleet);
        lc.replay_window = scenario.link.replay_window;
        lc
    };
    let sender_config = link_config;
    let link_err = |from: usize, to: usize| {
        let (f, t) = (ids[from].to_string(), ids[to].to_string());
        move |source| NodeError::Link {
            from: f,
            to: t,
            source: Box::new(source),
        }
    };

    let identity = check_identity(scenario, config, &graph)?;
    let link_identity = |peer: usize| {
        identity.map(|id| {
            // `check_identity` found every robot of the graph in the roster.
            let key = id.roster.robots.get(ids[peer]).copied();
            id.link(
                &config.fleet,
                key.unwrap_or(PublicKey([0; 32])),
                config.psk.as_ref(),
            )
        })
    };
    let node_id = |i: usize| NodeId(i as u32);

    // Subscribe first, so that nothing sent after our start is missed.
    let mut inputs = Vec::new();
    for &j in graph.in_neighbors(me) {
        let secret = link_secret(scenario, j, me, config.psk.as_ref(), true)?;
        let rx = Receiver::new(link_config(j, me), &secret).map_err(link_err(j, me))?;
        let inbox = transport.subscribe(&state_key(&config.fleet, ids[j], ids[me]))?;
        let session = match link_identity(j) {
            Some(id) if scenario.cipher_of(j, me).is_session() => Some(InitiatorLink::open(
                transport,
                &config.fleet,
                (ids[me], ids[j]),
                (node_id(me), node_id(j)),
                id,
            )?),
            _ => None,
        };
        inputs.push(InLink {
            from: j,
            rx,
            session,
            last_accept_t: None,
            inbox,
            held: Reference::default(),
            held_from: None,
            accepted: BTreeSet::new(),
        });
    }
    let mut outputs = Vec::new();
    for &i in graph.out_neighbors(me) {
        let secret = link_secret(scenario, me, i, config.psk.as_ref(), false)?;
        let tx = Sender::new(sender_config(me, i), &secret).map_err(link_err(me, i))?;
        let eavesdropper =
            if is_leader && outputs.is_empty() && scenario.cipher_of(me, i) == Cipher::Chaos {
                let wrong = scenario
                    .link
                    .chaos_key()
                    .with_perturbed_xa1(scenario.link.wrong_key_relative);
                let secret = LinkSecret::Chaos(ChaosMask {
                    key: wrong,
                    variant: scenario.link.masking,
                });
                Some(Receiver::new(link_config(me, i), &secret).map_err(link_err(me, i))?)
            } else {
                None
            };
        let publisher = transport.publisher(&state_key(&config.fleet, ids[me], ids[i]))?;
        let session = match link_identity(i) {
            Some(id) if scenario.cipher_of(me, i).is_session() => Some(ResponderLink::open(
                transport,
                &config.fleet,
                (ids[me], ids[i]),
                (node_id(me), node_id(i)),
                id,
            )?),
            _ => None,
        };
        outputs.push(OutLink {
            tx,
            session,
            publisher,
            eavesdropper,
        });
    }

    // ROS 2 mode: the robot is reached through cmd_vel / odometry/filtered.
    let mut ros = if scenario.ros2.enabled && !is_leader {
        let (cmd_key, odom_key) = crate::ros2::robot_keys(&scenario.ros2.namespace_of(&cfg.id))?;
        Some(crate::ros2::RosLink::open(transport, &cmd_key, &odom_key)?)
    } else {
        None
    };
    let per_command = ((scenario.ros2.command_period_s / scenario.step_s).round() as u64).max(1);
    let mut odom_ok = ros.is_none();

    let dt = scenario.step_s;
    let per_frame = scenario.steps_per_frame() as u64;
    let per_record = scenario.steps_per_record() as u64;
    let n_steps = (config.duration_s / dt).round().max(0.0) as u64;
    let ff = scenario.follower.mode == ControlMode::Feedforward;
    let gains = scenario.gains_of(me);
    let drive = scenario
        .robot_model
        .max_wheel_speed_radps
        .map(|_| scenario.robot_model.drive());
    let traj = scenario.trajectory;
    let offsets: Vec<Vec2> = scenario
        .robots
        .iter()
        .map(|r| Vec2::from(r.offset_m))
        .collect();
    let timeout_s = scenario.link.timeout_s;
    let wall_step_ns = dt / config.time_scale * 1e9;

    let xi0 = Vec2::from(cfg.xi0_mps);
    let mut state = TrackingState {
        position: Vec2::new(cfg.x_m, cfg.y_m),
        heading: Heading::from_angle(cfg.theta_rad),
        xi: xi0,
    };
    let mut last_rd = Heading::from_vector(xi0).unwrap_or_default();

    // The one reading of the wall clock that places the origin on the monotonic clock:
    // deadlines are monotonic from here on (ns on `clock.monotonic()`, signed).
    let now_wall = clock.unix_ns();
    let origin_mono_ns = clock.monotonic().as_nanos() as i128
        - (i128::from(now_wall) - i128::from(config.origin_unix_ns));
    let deadline = |k: u64| origin_mono_ns + (k as f64 * wall_step_ns) as i128;
    let mono_ns = || clock.monotonic().as_nanos() as i128;
    // A node that starts (or restarts) after the origin joins at the current step, so its
    // sequence numbers continue beyond any it sent before.
    let mut k = if now_wall > config.origin_unix_ns {
        (((now_wall - config.origin_unix_ns) as f64 / wall_step_ns).ceil() as u64)
            .next_multiple_of(per_record)
    } else {
        0
    };
    let rows_expected = (n_steps.saturating_sub(k) / per_record + 1) as usize;
    let mut rec = NodeRecord {
        id: cfg.id.clone(),
        index: me,
        first_row: k / per_record,
        series: NodeSeries::with_capacity(rows_expected.min(RECORD_ROWS)),
        ..Default::default()
    };
    let mut last_accept_t: Option<f64> = None;
    let mut active = is_leader;
    // Moving: fresh frames (follower) and, in ROS 2 mode, fresh odometry.
    let mut driving = is_leader;
    let mut reason = "completed";
    let start_t = k as f64 * dt;
    on_event(&NodeEvent::Started { t_s: start_t });
    let first_from_leader = inputs.iter().position(|l| l.from == leader);
    let mut frame_buf = Vec::with_capacity(robosync_link::frame::MAX_FRAME_LEN);
    let mut handshakes = HandshakeCounts::default();

    // Sleeps of at most one step (and `MAX_SLEEP`), checking the stop request between them.
    let max_sleep_ns = (wall_step_ns as i128).clamp(1_000, MAX_SLEEP.as_nanos() as i128);
    'steps: while k < n_steps {
        let t = k as f64 * dt;
        let due = deadline(k);
        let now = loop {
            if stop.load(Ordering::Relaxed) {
                reason = "signal";
                break 'steps;
            }
            let now = mono_ns();
            if now >= due {
                break now;
            }
            let wait = (due - now).min(max_sleep_ns);
            clock.sleep(Duration::from_nanos(wait as u64));
        };
        let late_ns = now - due;
        rec.stats.max_lateness_s = rec.stats.max_lateness_s.max(late_ns as f64 * 1e-9);
        if late_ns as f64 > wall_step_ns {
            rec.stats.missed_deadlines += 1;
        }

        // 0. Session modes: the handshakes (before the frames, so that a session that comes
        // up now opens this step's frames).
        let now_hs = now.max(0) as u64;
        for link in inputs.iter_mut() {
            if let Some(hs) = &mut link.session {
                let silent_since = |from: Option<f64>| from.is_none_or(|ta| t - ta > timeout_s);
                let session_s = hs
                    .established_at_ns()
                    .map(|e| now_hs.saturating_sub(e) as f64 * 1e-9 * config.time_scale);
                let silent =
                    session_s.is_some_and(|s| s > timeout_s) && silent_since(link.last_accept_t);
                hs.step(&mut link.rx, now_hs, silent, &mut handshakes)?;
            }
        }
        for link in outputs.iter_mut() {
            if let Some(hs) = &mut link.session {
                hs.step(&mut link.tx, now_hs, &mut handshakes)?;
            }
        }

        // 1. Open what has arrived (a bounded number per link); the control update below
        // uses the newest.
        for (n, link) in inputs.iter_mut().enumerate() {
            for _ in 0..FRAMES_PER_STEP {
                let Some(bytes) = link.inbox.try_recv() else {
                    break;
                };
                rec.stats.frames_received += 1;
                match link.rx.open(&bytes) {
                    Ok(a) => {
                        let used_at = clock.unix_ns();
                        let (stream, sequence) = (a.header.stream.0, a.header.sequence);
                        rec.stats.frames_accepted += 1;
                        if !link.accepted.insert((stream, sequence)) {
                            rec.stats.frames_accepted_twice += 1;
                        }
                        if link.accepted.len() > ACCEPTED_MEMORY {
                            link.accepted.pop_first();
                        }
                        rec.latency.push(LatencySample {
                            from: link.from,
                            sequence,
                            latency_ns: used_at.saturating_sub(a.header.timestamp_ns),
                            t_s: t,
                        });
                        if Some(n) == first_from_leader {
                            push_bounded(
                                &mut rec.received_x,
                                ReceivedSample {
                                    sequence,
                                    t_s: t,
                                    x_m: a.state.position[0],
                                },
                                TRACE_LEN,
                            );
                        }
                        if !replaces_held(stream, sequence, link.held_from) {
                            rec.stats.frames_late += 1;
                            continue;
                        }
                        link.held_from = Some((stream, sequence));
                        link.held = Reference {
                            position: Vec2::from(a.state.position),
                            velocity: Vec2::from(a.state.velocity),
                            acceleration: a
                                .state
                                .acceleration
                                .map(Vec2::from)
                                .unwrap_or(Vec2::ZERO),
                        };
                        last_accept_t = Some(t);
                        link.last_accept_t = Some(t);
                        if let Some(hs) = &mut link.session {
                            hs.frame_accepted();
                        }
                    }
                    Err(r) => {
                        *rec.stats
                            .frames_refused
                            .entry(r.reason().as_str().to_string())
                            .or_default() += 1;
                    }
                }
            }
        }

        // 2. Follower timeout.
        if !is_leader {
            match last_accept_t {
                Some(ta) if t - ta <= timeout_s => {
                    if !active {
                        active = true;
                        on_event(&NodeEvent::Receiving { t_s: t });
                    }
                }
                other => {
                    let silent_s = t - other.unwrap_or(start_t);
                    if active && silent_s > timeout_s {
                        active = false;
                        rec.stats.timeouts += 1;
                        on_event(&NodeEvent::TimedOut { t_s: t, silent_s });
                    }
                }
            }
        }

        // 2b. ROS 2 mode: the pose comes from the robot's odometry.
        if let Some(r) = &mut ros {
            if let Some((x, y, yaw)) = r.poll_pose(t) {
                state.position = Vec2::new(x, y);
                state.heading = Heading::from_angle(yaw);
            }
            let fresh = r.pose_fresh(t, timeout_s);
            if fresh != odom_ok {
                odom_ok = fresh;
                on_event(&NodeEvent::Odometry {
                    t_s: t,
                    receiving: fresh,
                });
            }
        }
        let was_driving = driving;
        driving = active && odom_ok;

        // 3. The reference (held copies for a follower: constant over the step).
        let held_reference = |tau: f64| -> Reference {
            if is_leader {
                return Reference::from(traj.sample(t + tau));
            }
            let r = neighbor_reference(
                &graph,
                me,
                |n, _| inputs[n].held,
                |j| Offset {
                    position: offsets[j],
                    ..Default::default()
                },
            )
            .unwrap_or_default();
            Reference {
                acceleration: if ff { r.acceleration } else { Vec2::ZERO },
                ..r
            }
        };
        let reference = held_reference(0.0);
        let command = control(
            &gains,
            state.position,
            state.heading.vector(),
            state.xi,
            &reference,
            last_rd,
        );

        // 4. Send.
        if k % per_frame == 0 && !outputs.is_empty() {
            let sequence = k / per_frame;
            let velocity = if driving {
                state.heading.vector() * command.twist.linear_mps
            } else {
                Vec2::ZERO
            };
            let out = LeaderState {
                position: state.position.to_array(),
                velocity: velocity.to_array(),
                acceleration: ff.then(|| {
                    if driving {
                        command.xi_dot.to_array()
                    } else {
                        [0.0; 2]
                    }
                }),
            };
            for link in outputs.iter_mut() {
                // A session counts its frames from 0 (and the chaos keystream index with it).
                if !link.tx.mode().is_session()
                    && link.tx.next_sequence().is_some_and(|s| s < sequence)
                {
                    link.tx.resume_at(sequence);
                }
                frame_buf.clear();
                // A state that cannot be sealed (non-finite) is not sent.
                let Ok(_) = link.tx.seal_into(&out, clock.unix_ns(), &mut frame_buf) else {
                    continue;
                };
                if let Some(ev) = &mut link.eavesdropper {
                    let wire_x = robosync_link::frame::decode(&frame_buf)
                        .ok()
                        .and_then(|f| f.payload.get(..8).and_then(|b| b.try_into().ok()))
                        .map(f64::from_le_bytes)
                        .unwrap_or(f64::NAN);
                    let wrong = ev
                        .open(&frame_buf)
                        .map(|a| a.state.position[0])
                        .unwrap_or(f64::NAN);
                    push_bounded(
                        &mut rec.sent_trace,
                        SentTrace {
                            sequence,
                            t_s: t,
                            plain_x_m: out.position[0],
                            wire_x_m: wire_x,
                            wrong_key_x_m: wrong,
                        },
                        TRACE_LEN,
                    );
                }
                // On an error the robot is stopped when `ros` is dropped.
                link.publisher.put(&frame_buf)?;
                rec.stats.frames_sent += 1;
            }
        }

        // 4b. ROS 2 mode: the command to the robot (wheel limits applied; zero while
        // stopped, and at once on stopping).
        if let Some(r) = &mut ros {
            if k % per_command == 0 || was_driving != driving {
                let twist = match &drive {
                    Some(d) => d.limit_twist(command.twist).0,
                    None => command.twist,
                };
                let (nu, om) = if driving {
                    (twist.linear_mps, twist.angular_radps)
                } else {
                    (0.0, 0.0)
                };
                r.command(t, nu, om)?;
            }
        }

        // 5. Record, then integrate (or hold still).
        if k % per_record == 0 {
            if rec.series.t_s.len() >= RECORD_ROWS {
                let n = RECORD_ROWS / 8;
                rec.series.drop_oldest(n);
                rec.first_row += n as u64;
                rec.stats.rows_dropped += n as u64;
            }
            let s = &mut rec.series;
            s.t_s.push(t);
            s.x_m.push(state.position.x);
            s.y_m.push(state.position.y);
            s.theta_rad.push(state.heading.angle());
            s.nu_mps.push(if driving {
                command.twist.linear_mps
            } else {
                0.0
            });
            s.omega_radps.push(if driving {
                command.twist.angular_radps
            } else {
                0.0
            });
            s.xi_x_mps.push(state.xi.x);
            s.xi_y_mps.push(state.xi.y);
            s.ref_x_m.push(reference.position.x);
            s.ref_y_m.push(reference.position.y);
            s.error_m.push((state.position - reference.position).norm());
            s.stopped.push(!driving);
        }
        if driving {
            let out = rk4_step(&gains, &state, dt, held_reference, last_rd, drive.as_ref());
            rec.stats.singular_steps += u64::from(out.singular);
            rec.stats.wheel_limited_steps += u64::from(out.wheel_limited);
            state = out.state;
            last_rd = out.last_rd;
        } else {
            rec.stats.stopped_steps += 1;
        }
        rec.stats.steps += 1;
        k += 1;
    }
    for link in &inputs {
        let c = link.inbox.counters();
        rec.stats.samples_too_large += c.too_large;
        rec.stats.samples_overflowed += c.overflowed;
    }
    let hs_dropped = inputs
        .iter()
        .filter_map(|l| l.session.as_ref().map(InitiatorLink::dropped))
        .chain(
            outputs
                .iter()
                .filter_map(|l| l.session.as_ref().map(ResponderLink::dropped)),
        );
    for (too_large, overflowed) in hs_dropped {
        rec.stats.samples_too_large += too_large;
        rec.stats.samples_overflowed += overflowed;
    }
    rec.stats.handshakes_completed = handshakes.completed;
    rec.stats.handshakes_refused = handshakes.refused;
    if let Some(r) = &mut ros {
        r.stop_robot(k as f64 * dt)?;
        rec.ros2 = Some(std::mem::take(&mut r.trace));
    }
    on_event(&NodeEvent::Stopped {
        t_s: k as f64 * dt,
        reason,
    });
    rec.stop_reason = reason.into();
    Ok(rec)
}
