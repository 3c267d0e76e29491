//! The real-time loop of one node ([`run_node_with`](super::run_node_with)): what it keeps
//! between control steps, and one method per part of a step, in the order of a step (see the
//! module docs of [`node`](super)).

use super::neighbours::Neighbours;
use super::observe::{shows_values, FrameEvent, FrameOutcome, NodeObserver, COUNTERS_PERIOD_S};
use super::{
    check_identity, graph_of, link_secret, state_key, LatencySample, NodeConfig, NodeError,
    NodeEvent, NodeRecord, NodeSeries, ReceivedSample, SentTrace, ACCEPTED_MEMORY, FRAMES_PER_STEP,
    MAX_SLEEP,
};
use crate::clock::Clock;
use crate::history::{push_bounded, RECORD_ROWS, TRACE_LEN};
use crate::ros2::RosLink;
use crate::session::{HandshakeCounts, InitiatorLink, ResponderLink, SessionIdentity};
use crate::transport::{Inbox, Publish, Transport};
use robosync_core::controller::{self, rk4_step_filtered, Command, Reference, TrackingState};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::graph::Digraph;
use robosync_core::kinematics::unicycle_velocity;
use robosync_core::safety::point_ahead;
use robosync_core::trajectory::{Trajectory, TrajectoryKind};
use robosync_core::{ControlMode, DiffDrive, Gains, Heading, Twist, Vec2};
use robosync_link::handshake::LinkIdentity;
use robosync_link::identity::PublicKey;
use robosync_link::{
    Accepted, ChaosMask, ConfigError, LeaderState, LinkConfig, LinkSecret, NodeId, Receiver,
    Sender, StreamOrder,
};
use robosync_scenario::{Cipher, Scenario};
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

struct OutLink {
    to: usize,
    cipher: Cipher,
    tx: Sender,
    /// Session modes: the handshakes with the receiver.
    session: Option<ResponderLink>,
    publisher: Box<dyn Publish>,
    /// A receiver with a slightly wrong chaos key, for the cipher trace.
    eavesdropper: Option<Receiver>,
}

struct InLink {
    from: usize,
    cipher: Cipher,
    rx: Receiver,
    /// Session modes: the handshakes with the sender.
    session: Option<InitiatorLink>,
    /// Simulated time of the newest frame accepted on this link.
    last_accept_t: Option<f64>,
    inbox: Inbox,
    held: Reference,
    /// Stream order and sequence number of the held frame.
    held_from: Option<HeldFrom>,
    /// `(stream, sequence)` of the newest [`ACCEPTED_MEMORY`] accepted frames: a restarted
    /// sender reuses sequence numbers in a new stream.
    accepted: BTreeSet<(u64, u64)>,
}

/// Where a held frame came from: its stream's order at the link's receiver and its sequence
/// number (ordered by both, in that order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct HeldFrom {
    order: StreamOrder,
    sequence: u64,
}

impl HeldFrom {
    /// Of an accepted frame.
    pub(super) fn of(a: &Accepted) -> Self {
        Self {
            order: a.order,
            sequence: a.header.sequence,
        }
    }
}

/// True when the accepted frame `from` replaces the held frame `held`: a stream the receiver
/// took on later (a restarted sender, a new session, a stream started over after a forgery),
/// or a higher sequence number of the same stream. A frame of an older stream never does,
/// whatever its sequence number (each stream counts from 0).
pub(super) fn replaces_held(from: HeldFrom, held: Option<HeldFrom>) -> bool {
    held.is_none_or(|h| from > h)
}

/// What a run fixes at its start.
struct Plan {
    me: usize,
    is_leader: bool,
    graph: Digraph,
    /// Formation offset of every robot.
    offsets: Vec<Vec2>,
    traj: TrajectoryKind,
    gains: Gains,
    /// Wheel limits, when the robot model has them.
    drive: Option<DiffDrive>,
    /// Feedforward mode: frames carry ξ̇ and the reference keeps its acceleration.
    ff: bool,
    dt: f64,
    per_frame: u64,
    per_record: u64,
    /// ROS 2 mode: steps per command.
    per_command: u64,
    /// Steps between two link-counter reports to an observer.
    per_counters: u64,
    n_steps: u64,
    timeout_s: f64,
    time_scale: f64,
    /// Wall-clock length of a step, ns.
    wall_step_ns: f64,
    /// Longest sleep waiting for a deadline, ns.
    max_sleep_ns: i128,
}

impl Plan {
    fn new(scenario: &Scenario, config: &NodeConfig) -> Result<Self, NodeError> {
        let me = config.robot;
        let graph = graph_of(scenario)?;
        let is_leader = me == scenario.leader_index();
        let dt = scenario.step_s;
        let wall_step_ns = dt / config.time_scale * 1e9;
        Ok(Self {
            me,
            is_leader,
            graph,
            offsets: scenario
                .robots
                .iter()
                .map(|r| Vec2::from(r.offset_m))
                .collect(),
            traj: scenario.trajectory,
            gains: scenario.gains_of(me),
            drive: scenario
                .robot_model
                .max_wheel_speed_radps
                .map(|_| scenario.robot_model.drive()),
            ff: scenario.follower.mode == ControlMode::Feedforward,
            dt,
            per_frame: scenario.steps_per_frame() as u64,
            per_record: scenario.steps_per_record() as u64,
            per_command: ((scenario.ros2.command_period_s / scenario.step_s).round() as u64).max(1),
            per_counters: ((COUNTERS_PERIOD_S * config.time_scale / dt).round() as u64).max(1),
            n_steps: (config.duration_s / dt).round().max(0.0) as u64,
            timeout_s: scenario.link.timeout_s,
            time_scale: config.time_scale,
            wall_step_ns,
            // Sleeps of at most one step (and `MAX_SLEEP`), checking the stop request
            // between them.
            max_sleep_ns: (wall_step_ns as i128).clamp(1_000, MAX_SLEEP.as_nanos() as i128),
        })
    }
}

/// What a node needs to open its links.
pub(super) struct LinkSetup<'s> {
    pub(super) scenario: &'s Scenario,
    pub(super) config: &'s NodeConfig,
    pub(super) transport: &'s dyn Transport,
    pub(super) ids: Vec<&'s str>,
    identity: Option<&'s SessionIdentity>,
    pub(super) me: usize,
}

impl LinkSetup<'_> {
    // Every start of a sender is a new stream with a random id (see the module docs).
    fn link_config(&self, from: usize, to: usize) -> LinkConfig {
        let mut lc =
            LinkConfig::new(NodeId(from as u32), NodeId(to as u32)).in_fleet(&self.config.fleet);
        lc.replay_window = self.scenario.link.replay_window;
        lc
    }

    pub(super) fn link_err(&self, from: usize, to: usize) -> impl FnOnce(ConfigError) -> NodeError {
        let (f, t) = (self.ids[from].to_string(), self.ids[to].to_string());
        move |source| NodeError::Link {
            from: f,
            to: t,
            source: Box::new(source),
        }
    }

    fn link_identity(&self, peer: usize) -> Option<LinkIdentity> {
        self.link_identity_in(&self.config.fleet, peer)
    }

    /// `link.rekey_s` on the node's monotonic clock, ns (handshake timers are monotonic).
    pub(super) fn rekey_ns(&self) -> u64 {
        crate::session::rekey_wall_ns(self.scenario.link.rekey_s, self.config.time_scale)
    }

    /// The handshake identity of the link with `peer`, fleet `fleet` in its prologue.
    pub(super) fn link_identity_in(&self, fleet: &str, peer: usize) -> Option<LinkIdentity> {
        let config = self.config;
        self.identity.map(|id| {
            // `check_identity` found every robot of the graph (and with `[safety]` every
            // robot) in the roster.
            let key = id.roster.robots.get(self.ids[peer]).copied();
            id.link(
                fleet,
                key.unwrap_or(PublicKey([0; 32])),
                config.psk.as_ref(),
            )
        })
    }

    /// The link from robot `j` (its frames subscribed to, its handshakes opened).
    fn input(&self, j: usize) -> Result<InLink, NodeError> {
        let (scenario, config, ids, me) = (self.scenario, self.config, &self.ids, self.me);
        let node_id = |i: usize| NodeId(i as u32);
        let secret = link_secret(scenario, j, me, config.psk.as_ref(), true)?;
        let rx = Receiver::new(self.link_config(j, me), &secret).map_err(self.link_err(j, me))?;
        let inbox = self
            .transport
            .subscribe(&state_key(&config.fleet, ids[j], ids[me]))?;
        let session = match self.link_identity(j) {
            Some(id) if scenario.cipher_of(j, me).is_session() => {
                let mut hs = InitiatorLink::open(
                    self.transport,
                    &config.fleet,
                    (ids[me], ids[j]),
                    (node_id(me), node_id(j)),
                    id,
                )?;
                hs.set_rekey_after_ns(self.rekey_ns());
                Some(hs)
            }
            _ => None,
        };
        Ok(InLink {
            from: j,
            cipher: scenario.cipher_of(j, me),
            rx,
            session,
            last_accept_t: None,
            inbox,
            held: Reference::default(),
            held_from: None,
            accepted: BTreeSet::new(),
        })
    }

    /// The link to robot `i`; `trace`: the leader's first out-link (a `chaos` one gets an
    /// eavesdropper).
    fn output(&self, i: usize, trace: bool) -> Result<OutLink, NodeError> {
        let (scenario, config, ids, me) = (self.scenario, self.config, &self.ids, self.me);
        let node_id = |i: usize| NodeId(i as u32);
        let secret = link_secret(scenario, me, i, config.psk.as_ref(), false)?;
        let tx = Sender::new(self.link_config(me, i), &secret).map_err(self.link_err(me, i))?;
        let eavesdropper = if trace && scenario.cipher_of(me, i) == Cipher::Chaos {
            let wrong = scenario
                .link
                .chaos_key()
                .with_perturbed_xa1(scenario.link.wrong_key_relative);
            let secret = LinkSecret::Chaos(ChaosMask {
                key: wrong,
                variant: scenario.link.masking,
            });
            Some(Receiver::new(self.link_config(me, i), &secret).map_err(self.link_err(me, i))?)
        } else {
            None
        };
        let publisher = self
            .transport
            .publisher(&state_key(&config.fleet, ids[me], ids[i]))?;
        let session = match self.link_identity(i) {
            Some(id) if scenario.cipher_of(me, i).is_session() => {
                let mut hs = ResponderLink::open(
                    self.transport,
                    &config.fleet,
                    (ids[me], ids[i]),
                    (node_id(me), node_id(i)),
                    id,
                )?;
                hs.set_rekey_after_ns(self.rekey_ns());
                Some(hs)
            }
            _ => None,
        };
        Ok(OutLink {
            to: i,
            cipher: scenario.cipher_of(me, i),
            tx,
            session,
            publisher,
            eavesdropper,
        })
    }

    /// ROS 2 mode (a follower): the robot is reached through cmd_vel / odometry/filtered.
    fn ros(&self, is_leader: bool) -> Result<Option<RosLink>, NodeError> {
        let scenario = self.scenario;
        if scenario.ros2.enabled && !is_leader {
            let id = &scenario.robots[self.me].id;
            let (cmd_key, odom_key) = crate::ros2::robot_keys(&scenario.ros2.namespace_of(id))?;
            Ok(Some(RosLink::open(self.transport, &cmd_key, &odom_key)?))
        } else {
            Ok(None)
        }
    }
}

/// The controller's output of one step and what it was computed from.
struct Control {
    reference: Reference,
    command: Command,
    /// The twist the robot applies: the command through the safety filter (if any).
    applied: Twist,
    /// Whether the robot moved before this step.
    was_driving: bool,
}

/// One node between control steps.
pub(crate) struct NodeLoop<'a, E> {
    plan: Plan,
    clock: &'a dyn Clock,
    stop: &'a AtomicBool,
    /// Monotonic reading of `t = 0`, ns (signed).
    origin_mono_ns: i128,
    /// Simulated time of the first step, s.
    start_t: f64,
    /// The in-link of the first link from the leader.
    first_from_leader: Option<usize>,
    // Dropped in this order (a dropped `ros` stops the robot).
    ros: Option<RosLink>,
    outputs: Vec<OutLink>,
    inputs: Vec<InLink>,
    /// `[safety]`: the neighbours' poses and the filter.
    neighbours: Option<Neighbours>,
    on_event: E,
    /// Told of rows, frames, counters and ROS 2 messages (live streaming).
    observer: Option<&'a dyn NodeObserver>,
    /// Robot ids, in scenario order.
    ids: Vec<String>,
    /// The step to run next.
    k: u64,
    state: TrackingState,
    last_rd: Heading,
    /// Simulated time of the newest frame accepted on any link.
    last_accept_t: Option<f64>,
    /// Not timed out (always true for the leader).
    active: bool,
    /// Moving: fresh frames (follower) and, in ROS 2 mode, fresh odometry.
    driving: bool,
    /// ROS 2 mode: fresh odometry (always true otherwise).
    odom_ok: bool,
    handshakes: HandshakeCounts,
    /// A follower that has accepted no frame yet: how many times it has said it waits.
    wait_reports: u64,
    frame_buf: Vec<u8>,
    rec: NodeRecord,
}

/// Wall-clock seconds between a waiting follower's reports ([`NodeEvent::Waiting`]).
pub const WAIT_REPORT_S: f64 = 3.0;

impl<'a, E: FnMut(&NodeEvent)> NodeLoop<'a, E> {
    /// Sets a node up: its links (subscribed first, so that nothing sent after its start is
    /// missed) and their handshakes, the ROS 2 link, the origin on the monotonic clock and
    /// the first step.
    pub(crate) fn new(
        scenario: &Scenario,
        config: &NodeConfig,
        transport: &dyn Transport,
        clock: &'a dyn Clock,
        stop: &'a AtomicBool,
        on_event: E,
        observer: Option<&'a dyn NodeObserver>,
    ) -> Result<Self, NodeError> {
        let plan = Plan::new(scenario, config)?;
        let (me, is_leader) = (plan.me, plan.is_leader);
        let links = LinkSetup {
            scenario,
            config,
            transport,
            ids: scenario.robots.iter().map(|r| r.id.as_str()).collect(),
            identity: check_identity(scenario, config, &plan.graph)?,
            me,
        };
        let mut inputs = Vec::new();
        for &j in plan.graph.in_neighbors(me) {
            inputs.push(links.input(j)?);
        }
        let mut outputs = Vec::new();
        for &i in plan.graph.out_neighbors(me) {
            outputs.push(links.output(i, is_leader && outputs.is_empty())?);
        }
        let ros = links.ros(is_leader)?;
        let neighbours = Neighbours::open(&links)?;
        let (origin_mono_ns, k) = Self::place_origin(clock, config, &plan);
        let rows_expected = (plan.n_steps.saturating_sub(k) / plan.per_record + 1) as usize;
        let cfg = &scenario.robots[me];
        let rec = NodeRecord {
            id: cfg.id.clone(),
            index: me,
            first_row: k / plan.per_record,
            series: NodeSeries::with_capacity(rows_expected.min(RECORD_ROWS)),
            ..Default::default()
        };
        let xi0 = Vec2::from(cfg.xi0_mps);
        let leader = scenario.leader_index();
        Ok(Self {
            clock,
            stop,
            origin_mono_ns,
            start_t: k as f64 * plan.dt,
            first_from_leader: inputs.iter().position(|l| l.from == leader),
            odom_ok: ros.is_none(),
            ros,
            outputs,
            inputs,
            neighbours,
            on_event,
            observer,
            ids: scenario.robots.iter().map(|r| r.id.clone()).collect(),
            k,
            state: TrackingState {
                position: Vec2::new(cfg.x_m, cfg.y_m),
                heading: Heading::from_angle(cfg.theta_rad),
                xi: xi0,
            },
            last_rd: Heading::from_vector(xi0).unwrap_or_default(),
            last_accept_t: None,
            active: is_leader,
            driving: is_leader,
            handshakes: HandshakeCounts::default(),
            wait_reports: 0,
            frame_buf: Vec::with_capacity(robosync_link::frame::MAX_FRAME_LEN),
            rec,
            plan,
        })
    }

    /// The monotonic reading of `t = 0` (ns, signed) and the first step.
    fn place_origin(clock: &dyn Clock, config: &NodeConfig, plan: &Plan) -> (i128, u64) {
        // The one reading of the wall clock that places the origin on the monotonic clock:
        // deadlines are monotonic from here on (ns on `clock.monotonic()`, signed).
        let now_wall = clock.unix_ns();
        let origin_mono_ns = clock.monotonic().as_nanos() as i128
            - (i128::from(now_wall) - i128::from(config.origin_unix_ns));
        // A node that starts (or restarts) after the origin joins at the current step, so its
        // sequence numbers continue beyond any it sent before.
        let k = if now_wall > config.origin_unix_ns {
            (((now_wall - config.origin_unix_ns) as f64 / plan.wall_step_ns).ceil() as u64)
                .next_multiple_of(plan.per_record)
        } else {
            0
        };
        (origin_mono_ns, k)
    }

    /// Runs the steps until `duration_s` or a stop request; returns the record.
    pub(crate) fn run(mut self) -> Result<NodeRecord, NodeError> {
        (self.on_event)(&NodeEvent::Started { t_s: self.start_t });
        let mut reason = "completed";
        while self.k < self.plan.n_steps {
            let t = self.k as f64 * self.plan.dt;
            let Some(now) = self.wait() else {
                reason = "signal";
                break;
            };
            self.handshake(t, now)?;
            self.receive(t);
            let c = self.control(t);
            self.send(t, &c)?;
            self.command_robot(t, &c)?;
            self.record(t, &c);
            self.step_robot(t);
            if let Some(o) = self.observer {
                if self.k % self.plan.per_counters == 0 {
                    o.counters(t, &self.rec.stats);
                }
            }
        }
        self.finish(reason)
    }

    /// Deadline of step `k` on the monotonic clock, ns.
    fn deadline(&self, k: u64) -> i128 {
        self.origin_mono_ns + (k as f64 * self.plan.wall_step_ns) as i128
    }

    fn mono_ns(&self) -> i128 {
        self.clock.monotonic().as_nanos() as i128
    }

    /// Waits for the deadline of step `k` and counts its lateness; returns the monotonic
    /// reading (ns), `None` on a stop request.
    fn wait(&mut self) -> Option<i128> {
        let due = self.deadline(self.k);
        let now = loop {
            if self.stop.load(Ordering::Relaxed) {
                return None;
            }
            let now = self.mono_ns();
            if now >= due {
                break now;
            }
            let wait = (due - now).min(self.plan.max_sleep_ns);
            self.clock.sleep(Duration::from_nanos(wait as u64));
        };
        let late_ns = now - due;
        let stats = &mut self.rec.stats;
        stats.max_lateness_s = stats.max_lateness_s.max(late_ns as f64 * 1e-9);
        if late_ns as f64 > self.plan.wall_step_ns {
            stats.missed_deadlines += 1;
        }
        Some(now)
    }

    /// Session modes: the handshakes (before the frames, so that a session that comes up
    /// now opens this step's frames).
    fn handshake(&mut self, t: f64, now: i128) -> Result<(), NodeError> {
        let (timeout_s, time_scale) = (self.plan.timeout_s, self.plan.time_scale);
        let now_hs = now.max(0) as u64;
        for link in self.inputs.iter_mut() {
            if let Some(hs) = &mut link.session {
                let silent_since = |from: Option<f64>| from.is_none_or(|ta| t - ta > timeout_s);
                let session_s = hs
                    .established_at_ns()
                    .map(|e| now_hs.saturating_sub(e) as f64 * 1e-9 * time_scale);
                let silent =
                    session_s.is_some_and(|s| s > timeout_s) && silent_since(link.last_accept_t);
                hs.step(&mut link.rx, now_hs, silent, &mut self.handshakes)?;
            }
        }
        for link in self.outputs.iter_mut() {
            if let Some(hs) = &mut link.session {
                hs.step(&mut link.tx, now_hs, &mut self.handshakes)?;
            }
        }
        if let Some(nb) = &mut self.neighbours {
            nb.handshake(t, now_hs, timeout_s, &mut self.handshakes)?;
        }
        Ok(())
    }

    /// Opens what has arrived (a bounded number per link); the control update uses the
    /// newest.
    fn receive(&mut self, t: f64) {
        for n in 0..self.inputs.len() {
            for _ in 0..FRAMES_PER_STEP {
                let Some(bytes) = self.inputs[n].inbox.try_recv() else {
                    break;
                };
                self.rec.stats.frames_received += 1;
                let opened = self.inputs[n].rx.open(&bytes);
                if let Some(o) = self.observer {
                    o.frame(&self.opened_event(n, t, &bytes, &opened));
                }
                match opened {
                    Ok(a) => self.accept(n, t, &a),
                    Err(r) => {
                        *self
                            .rec
                            .stats
                            .frames_refused
                            .entry(r.reason().as_str().to_string())
                            .or_default() += 1;
                    }
                }
            }
        }
        if let Some(nb) = &mut self.neighbours {
            nb.receive(t, &mut self.rec.stats);
        }
    }

    /// What an observer is told of a frame opened on in-link `n`.
    fn opened_event<'s>(
        &'s self,
        n: usize,
        t: f64,
        bytes: &[u8],
        opened: &Result<Accepted, robosync_link::Refusal>,
    ) -> FrameEvent<'s> {
        let link = &self.inputs[n];
        let me = &self.ids[self.plan.me];
        let header = match opened {
            Ok(a) => Some(a.header),
            Err(_) => robosync_link::frame::decode(bytes).ok().map(|f| f.header),
        };
        let values = shows_values(link.cipher);
        let (outcome, decrypted) = match opened {
            Ok(a) => (FrameOutcome::Accepted, Some(a.state.position[0])),
            Err(r) => (FrameOutcome::Refused(r.reason().as_str()), None),
        };
        FrameEvent {
            t_s: t,
            node: me,
            from: &self.ids[link.from],
            to: me,
            cipher: link.cipher,
            outcome,
            stream: header.map(|h| h.stream.0),
            sequence: header.map(|h| h.sequence),
            length_bytes: bytes.len(),
            plain_x_m: None,
            wire_x_m: values.then(|| wire_x(bytes)).flatten(),
            decrypted_x_m: decrypted.filter(|_| values),
            wrong_key_x_m: None,
        }
    }

    /// Counts and traces a frame accepted on in-link `n`; holds it when it is the newest.
    fn accept(&mut self, n: usize, t: f64, a: &Accepted) {
        let used_at = self.clock.unix_ns();
        let (link, rec) = (&mut self.inputs[n], &mut self.rec);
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
        if Some(n) == self.first_from_leader {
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
        let from = HeldFrom::of(a);
        if !replaces_held(from, link.held_from) {
            rec.stats.frames_late += 1;
            return;
        }
        link.held_from = Some(from);
        link.held = Reference {
            position: Vec2::from(a.state.position),
            velocity: Vec2::from(a.state.velocity),
            acceleration: a.state.acceleration.map(Vec2::from).unwrap_or(Vec2::ZERO),
        };
        self.last_accept_t = Some(t);
        link.last_accept_t = Some(t);
        if let Some(hs) = &mut link.session {
            hs.frame_accepted();
        }
    }

    /// The follower timeout and the ROS 2 odometry decide whether the robot moves;
    /// the controller's command for the reference.
    fn control(&mut self, t: f64) -> Control {
        self.watch_frames(t);
        self.watch_odometry(t);
        let was_driving = self.driving;
        let blind = self.watch_neighbours(t);
        self.driving = self.active && self.odom_ok && !blind;
        let reference = self.reference_at(t, 0.0);
        let state = &self.state;
        let (p, r) = (state.position, state.heading.vector());
        let command =
            controller::control(&self.plan.gains, p, r, state.xi, &reference, self.last_rd);
        let mut applied = command.twist;
        if let Some(nb) = self.neighbours.as_ref().filter(|nb| nb.acting()) {
            // The first RK4 stage's filter: counted as the simulator counts it.
            let f = nb.filter(p, r, command.twist);
            applied = f.twist;
            if self.driving {
                let stats = &mut self.rec.stats;
                stats.filter_interventions += u64::from(f.intervened);
                stats.infeasible_steps += u64::from(f.infeasible);
            }
        }
        Control {
            reference,
            command,
            applied,
            was_driving,
        }
    }

    /// `[safety]`: the neighbours this step and whether the robot must stop for a stale one
    /// within the sensing radius.
    fn watch_neighbours(&mut self, t: f64) -> bool {
        let Some(nb) = &mut self.neighbours else {
            return false;
        };
        let s = &self.state;
        let me = point_ahead(s.position, s.heading.vector(), nb.look_ahead_m());
        let blind = nb.look(t, me, &mut self.rec.stats);
        self.rec.stats.blind_steps += u64::from(blind);
        blind
    }

    /// Follower timeout.
    fn watch_frames(&mut self, t: f64) {
        if self.plan.is_leader {
            return;
        }
        let timeout_s = self.plan.timeout_s;
        match self.last_accept_t {
            Some(ta) if t - ta <= timeout_s => {
                if !self.active {
                    self.active = true;
                    (self.on_event)(&NodeEvent::Receiving { t_s: t });
                }
            }
            None => {
                // No frame yet: say so every WAIT_REPORT_S of wall-clock time, naming what
                // is missing (a session needs its handshake first).
                let waited_wall_s = (t - self.start_t) / self.plan.time_scale;
                if waited_wall_s >= (self.wait_reports + 1) as f64 * WAIT_REPORT_S {
                    self.wait_reports += 1;
                    let handshake = self.inputs.iter().any(|l| l.session.is_some())
                        && self.handshakes.completed == 0;
                    (self.on_event)(&NodeEvent::Waiting {
                        t_s: t,
                        waited_s: waited_wall_s,
                        reports: self.wait_reports,
                        handshake,
                    });
                }
            }
            Some(ta) => {
                let silent_s = t - ta;
                if self.active && silent_s > timeout_s {
                    self.active = false;
                    self.rec.stats.timeouts += 1;
                    (self.on_event)(&NodeEvent::TimedOut { t_s: t, silent_s });
                }
            }
        }
    }

    /// ROS 2 mode: the pose comes from the robot's odometry.
    fn watch_odometry(&mut self, t: f64) {
        let Some(r) = &mut self.ros else {
            return;
        };
        let pose = match self.observer {
            Some(o) => r.poll_pose_tapped(t, &mut |cdr| o.ros2_odometry(t, cdr)),
            None => r.poll_pose(t),
        };
        if let Some((x, y, yaw)) = pose {
            self.state.position = Vec2::new(x, y);
            self.state.heading = Heading::from_angle(yaw);
        }
        let fresh = r.pose_fresh(t, self.plan.timeout_s);
        if fresh != self.odom_ok {
            self.odom_ok = fresh;
            (self.on_event)(&NodeEvent::Odometry {
                t_s: t,
                receiving: fresh,
            });
        }
    }

    /// The reference at `t + tau` (held copies for a follower: constant over the step).
    fn reference_at(&self, t: f64, tau: f64) -> Reference {
        let plan = &self.plan;
        if plan.is_leader {
            return Reference::from(plan.traj.sample(t + tau));
        }
        let r = neighbor_reference(
            &plan.graph,
            plan.me,
            |n, _| self.inputs[n].held,
            |j| Offset {
                position: plan.offsets[j],
                ..Default::default()
            },
        )
        .unwrap_or_default();
        Reference {
            acceleration: if plan.ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    }

    /// Every `link.period_s`: seals the state on each out-link and publishes it.
    fn send(&mut self, t: f64, c: &Control) -> Result<(), NodeError> {
        let per_frame = self.plan.per_frame;
        if self.k % per_frame != 0 {
            return Ok(());
        }
        let sequence = self.k / per_frame;
        if let Some(nb) = &mut self.neighbours {
            let s = &self.state;
            let applied = self.driving.then_some(c.applied);
            let now = self.clock.unix_ns();
            let stats = &mut self.rec.stats;
            nb.send(
                s.position,
                s.heading.vector(),
                applied,
                sequence,
                now,
                stats,
            )?;
        }
        if self.outputs.is_empty() {
            return Ok(());
        }
        let out = self.sent_state(c);
        for link in self.outputs.iter_mut() {
            // A session counts its frames from 0 (and the chaos keystream index with it).
            if !link.tx.mode().is_session() && link.tx.next_sequence().is_some_and(|s| s < sequence)
            {
                link.tx.resume_at(sequence);
            }
            self.frame_buf.clear();
            // A state that cannot be sealed (non-finite) is not sent.
            let Ok(_) = link
                .tx
                .seal_into(&out, self.clock.unix_ns(), &mut self.frame_buf)
            else {
                continue;
            };
            let mut wrong_key_x_m = None;
            if let Some(ev) = &mut link.eavesdropper {
                let trace = sent_trace(ev, &self.frame_buf, sequence, t, out.position[0]);
                wrong_key_x_m = Some(trace.wrong_key_x_m);
                push_bounded(&mut self.rec.sent_trace, trace, TRACE_LEN);
            }
            // On an error the robot is stopped when `ros` is dropped.
            link.publisher.put(&self.frame_buf)?;
            self.rec.stats.frames_sent += 1;
            if let Some(o) = self.observer {
                let header = robosync_link::frame::decode(&self.frame_buf)
                    .ok()
                    .map(|f| f.header);
                let values = shows_values(link.cipher);
                let me = &self.ids[self.plan.me];
                o.frame(&FrameEvent {
                    t_s: t,
                    node: me,
                    from: me,
                    to: &self.ids[link.to],
                    cipher: link.cipher,
                    outcome: FrameOutcome::Sealed,
                    stream: header.map(|h| h.stream.0),
                    sequence: header.map(|h| h.sequence),
                    length_bytes: self.frame_buf.len(),
                    plain_x_m: values.then_some(out.position[0]),
                    wire_x_m: values.then(|| wire_x(&self.frame_buf)).flatten(),
                    decrypted_x_m: None,
                    wrong_key_x_m,
                });
            }
        }
        Ok(())
    }

    /// The state a frame carries (zero velocity and ξ̇ while stopped).
    fn sent_state(&self, command: &Control) -> LeaderState {
        let (state, driving) = (&self.state, self.driving);
        let velocity = if driving {
            unicycle_velocity(state.heading, command.applied)
        } else {
            Vec2::ZERO
        };
        LeaderState {
            position: state.position.to_array(),
            velocity: velocity.to_array(),
            acceleration: self.plan.ff.then(|| {
                if driving {
                    command.command.xi_dot.to_array()
                } else {
                    [0.0; 2]
                }
            }),
        }
    }

    /// ROS 2 mode: the command to the robot (wheel limits applied; zero while stopped,
    /// and at once on stopping).
    fn command_robot(&mut self, t: f64, c: &Control) -> Result<(), NodeError> {
        let Some(r) = &mut self.ros else {
            return Ok(());
        };
        if self.k % self.plan.per_command == 0 || c.was_driving != self.driving {
            let twist = match &self.plan.drive {
                Some(d) => d.limit_twist(c.applied).0,
                None => c.applied,
            };
            let (nu, om) = if self.driving {
                (twist.linear_mps, twist.angular_radps)
            } else {
                (0.0, 0.0)
            };
            match self.observer {
                Some(o) => r.command_tapped(t, nu, om, &mut |cdr| o.ros2_command(t, cdr))?,
                None => r.command(t, nu, om)?,
            }
        }
        Ok(())
    }

    /// Every `output.record_period_s`: one row (the oldest eighth dropped when
    /// [`RECORD_ROWS`] are kept).
    fn record(&mut self, t: f64, c: &Control) {
        if self.k % self.plan.per_record != 0 {
            return;
        }
        let rec = &mut self.rec;
        if rec.series.t_s.len() >= RECORD_ROWS {
            let n = RECORD_ROWS / 8;
            rec.series.drop_oldest(n);
            rec.first_row += n as u64;
            rec.stats.rows_dropped += n as u64;
        }
        let (state, driving) = (&self.state, self.driving);
        let (command, reference) = (&c.command, &c.reference);
        let s = &mut rec.series;
        let (nu, omega) = if driving {
            (command.twist.linear_mps, command.twist.angular_radps)
        } else {
            (0.0, 0.0)
        };
        s.t_s.push(t);
        let error = (state.position - reference.position).norm();
        s.robot.push(state, nu, omega, error, reference.position);
        s.stopped.push(!driving);
        if let Some(o) = self.observer {
            o.row(t, &s.robot, s.t_s.len() - 1);
        }
    }

    /// Integrates the plant over the step (or holds it still), then moves to the next.
    fn step_robot(&mut self, t: f64) {
        if self.driving {
            let plan = &self.plan;
            let reference_at = |tau| self.reference_at(t, tau);
            // Neighbours held over the step, the filter at every stage; without an acting
            // filter the identity, which is `rk4_step` bit for bit.
            let acting = self.neighbours.as_ref().filter(|nb| nb.acting());
            let out = rk4_step_filtered(
                &plan.gains,
                &self.state,
                plan.dt,
                reference_at,
                self.last_rd,
                plan.drive.as_ref(),
                |p, r, twist| acting.map_or(twist, |nb| nb.filter(p, r, twist).twist),
            );
            self.rec.stats.singular_steps += u64::from(out.singular);
            self.rec.stats.wheel_limited_steps += u64::from(out.wheel_limited);
            self.state = out.state;
            self.last_rd = out.last_rd;
        } else {
            self.rec.stats.stopped_steps += 1;
        }
        self.rec.stats.steps += 1;
        self.k += 1;
    }

    /// Counts what the inboxes dropped and the handshakes, stops the robot (ROS 2 mode) and
    /// reports the stop.
    fn finish(mut self, reason: &'static str) -> Result<NodeRecord, NodeError> {
        let stats = &mut self.rec.stats;
        for link in &self.inputs {
            let c = link.inbox.counters();
            stats.samples_too_large += c.too_large;
            stats.samples_overflowed += c.overflowed;
        }
        let hs_dropped = self
            .inputs
            .iter()
            .filter_map(|l| l.session.as_ref().map(InitiatorLink::dropped))
            .chain(
                self.outputs
                    .iter()
                    .filter_map(|l| l.session.as_ref().map(ResponderLink::dropped)),
            );
        let pose_dropped = self.neighbours.as_ref().map(Neighbours::dropped);
        for (too_large, overflowed) in hs_dropped.chain(pose_dropped) {
            stats.samples_too_large += too_large;
            stats.samples_overflowed += overflowed;
        }
        stats.handshakes_completed = self.handshakes.completed;
        stats.handshakes_refused = self.handshakes.refused;
        let t_s = self.k as f64 * self.plan.dt;
        if let Some(r) = &mut self.ros {
            r.stop_robot(t_s)?;
            self.rec.ros2 = Some(std::mem::take(&mut r.trace));
        }
        if let Some(o) = self.observer {
            o.counters(t_s, &self.rec.stats);
        }
        (self.on_event)(&NodeEvent::Stopped { t_s, reason });
        self.rec.stop_reason = reason.into();
        Ok(self.rec)
    }
}

/// The x a frame's payload starts with (in clear on `none`, masked on `chaos`).
fn wire_x(frame: &[u8]) -> Option<f64> {
    robosync_link::frame::decode(frame)
        .ok()
        .and_then(|f| f.payload.get(..8).and_then(|b| b.try_into().ok()))
        .map(f64::from_le_bytes)
}

/// The cipher trace of one frame: its x as sealed, on the wire and as `ev` opens it.
fn sent_trace(ev: &mut Receiver, frame: &[u8], sequence: u64, t: f64, plain_x: f64) -> SentTrace {
    let wire_x = wire_x(frame).unwrap_or(f64::NAN);
    let wrong = ev
        .open(frame)
        .map(|a| a.state.position[0])
        .unwrap_or(f64::NAN);
    SentTrace {
        sequence,
        t_s: t,
        plain_x_m: plain_x,
        wire_x_m: wire_x,
        wrong_key_x_m: wrong,
    }
}
