//! The real-time loop of one node ([`run_node_with`](super::run_node_with)): what it keeps
//! between control steps, the loop itself (wait for the step's deadline, then its parts in
//! order) and its end. Each part of a step has its own file, in the order of a step (see the
//! module docs of [`node`](super)): `receive` (handshakes, frames opened and held),
//! `control` (reference and command), `send` (frames sealed and published, the ROS 2
//! command) and `record` (the row, then the plant's step).

use super::links::{replaces_held, HeldFrom, InLink, LinkSetup, OutLink};
use super::neighbours::Neighbours;
use super::observe::{shows_values, FrameEvent, FrameOutcome, NodeObserver, COUNTERS_PERIOD_S};
use super::{
    check_identity, graph_of, LatencySample, NodeConfig, NodeError, NodeEvent, NodeRecord,
    NodeSeries, ReceivedSample, SentTrace, ACCEPTED_MEMORY, FRAMES_PER_STEP, MAX_SLEEP,
};
use crate::clock::Clock;
use crate::history::{push_bounded, RECORD_ROWS, TRACE_LEN};
use crate::ros2::RosLink;
use crate::session::{HandshakeCounts, InitiatorLink, ResponderLink};
use crate::transport::Transport;
use robosync_core::controller::{self, ClosedLoop, Command, Reference, TrackingState};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::graph::Digraph;
use robosync_core::kinematics::unicycle_velocity;
use robosync_core::safety::point_ahead;
use robosync_core::trajectory::{Trajectory, TrajectoryKind};
use robosync_core::{ControlMode, DiffDrive, Gains, Heading, Twist, Vec2};
use robosync_link::{Accepted, LeaderState, Receiver};
use robosync_scenario::Scenario;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

mod control;
mod receive;
mod record;
mod send;

use send::wire_x;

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
    neighbours: Option<Neighbours<'a>>,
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
        transport: &'a dyn Transport,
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
        let neighbours = Neighbours::open(&links, transport)?;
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
        self.started();
        let mut reason = "completed";
        while self.k < self.plan.n_steps {
            let Some(now) = self.wait() else {
                reason = "signal";
                break;
            };
            self.step(now)?;
        }
        self.finish(reason)
    }

    /// Reports the start (before the first step).
    pub(crate) fn started(&mut self) {
        (self.on_event)(&NodeEvent::Started { t_s: self.start_t });
    }

    /// The deadline of the next step on the monotonic clock, ns; `None` once the last step
    /// has run.
    pub(crate) fn next_deadline(&self) -> Option<i128> {
        (self.k < self.plan.n_steps).then(|| self.deadline(self.k))
    }

    /// Runs the next step at the monotonic reading `now` (ns), its deadline come.
    pub(crate) fn step(&mut self, now: i128) -> Result<(), NodeError> {
        let t = self.k as f64 * self.plan.dt;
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
        Ok(())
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

    /// Counts what the inboxes dropped and the handshakes, stops the robot (ROS 2 mode) and
    /// reports the stop.
    pub(crate) fn finish(mut self, reason: &'static str) -> Result<NodeRecord, NodeError> {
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
        stats.announcements_followed = self.handshakes.announcements_followed;
        stats.announcements_ignored = self.handshakes.announcements_ignored;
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
