//! The closed-loop simulation of a leader–follower network.
//!
//! Why one file of about 950 production lines: it is one state machine, `Plan` (what stays
//! fixed) and `Simulation` (what a step changes), and every step method reads and writes
//! the same packs, held frames, network and recorders in the order a step runs them
//! (broadcast, leader, packs, the safety filter's pass, record). Read top to bottom it is
//! the timing model below; split across files, that order would have to be reassembled.
//!
//! Timing model: every robot's plant and controller are integrated together with classical
//! RK4 at `step_s`. Every `link.period_s` each robot that somebody listens to broadcasts its
//! position `p`, velocity `ν r` and (used in feed-forward mode) `ξ̇`, sampled at that instant;
//! each receiver holds the last frame it accepted until the next one (zero-order hold).
//! All robots step from the same held values, so the result does not depend on the order in
//! which robots are visited.
//!
//! Data layout: the leader runs on the scalar path ([`rk4_step`] against the desired
//! trajectory); the followers live in structure-of-arrays packs of [`LANES`] robots
//! ([`crate::kernel`]) whose RK4 step is the same arithmetic, lane by lane, so a two-robot
//! run and a fleet of a million go through one code path. When nothing a follower uses can
//! change between frames (ideal channel, fixed formation, every follower listening to the
//! leader only) each pack integrates a whole block of steps at once, in cache; otherwise one
//! step at a time. Nothing is allocated inside the step loop except the time series rows.
//!
//! With `[realism]` on, each robot instead steps through [`crate::realism`] (a sampled-data
//! controller on the pose it measures, actuator delay, limits, exact unicycle arc, drifting
//! odometry) and broadcasts the pose it measures: the leader on the scalar path, the
//! followers a pack at a time ([`crate::realism_pack`], the same bits as the scalar model
//! lane by lane; in blocks under the same conditions as the kernel, except that a recorded
//! row's step is a block of its own, so that the row shows the command applied in it).
//! Either way every robot's
//! `energy_rad2_per_s` sums `(ω_L² + ω_R²)·step_s` of the command applied in each step.
//!
//! Metrics use true states: the leader's error is `‖p_ℓ(t) − p_d(t)‖`; a follower's is
//! `‖p_i(t) − p_ref,i(t)‖` with `p_ref,i` built from the *current true* states of the robots
//! it listens to, not from its received copies.

use crate::kernel::{self, Block, InstructionSet, Pack, TrueReference, LANES};
use crate::network::SimNetwork;
use crate::realism::{RealismParams, RealismState};
use crate::realism_pack::{self, RealismBlock, RealismPack};
use crate::safety::{CollisionMeter, NeighbourGrid, SafetyStep};
use rayon::prelude::*;
use robosync_core::controller::{
    closed_loop_derivative, control, rk4_step, Command, Reference, TrackingState,
};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::kinematics::Twist;
use robosync_core::safety::{ahead_velocity, point_ahead, Filtered, Neighbour, SafetyParams};
use robosync_core::trajectory::{Trajectory, TrajectoryKind};
use robosync_core::{ControlMode, DiffDrive, Digraph, Gains, Heading, Vec2};
use robosync_link::LeaderState;
use robosync_records::{
    wheel_energy, ErrorAccumulator, ErrorMetrics, Events, MemoryUse, RealismReport, RobotMetrics,
    RobotSeries, RunOutput, Timeseries,
};
use robosync_scenario::{FormationMotion, Scenario, ScenarioError};
use std::time::Instant;

/// What a robot broadcasts in a frame.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Broadcast {
    position: Vec2,
    velocity: Vec2,
    acceleration: Vec2,
}

impl Broadcast {
    pub(crate) fn from_state(s: &LeaderState) -> Self {
        Broadcast {
            position: Vec2::from(s.position),
            velocity: Vec2::from(s.velocity),
            acceleration: s.acceleration.map(Vec2::from).unwrap_or(Vec2::ZERO),
        }
    }

    pub(crate) fn as_reference(&self) -> Reference {
        Reference {
            position: self.position,
            velocity: self.velocity,
            acceleration: self.acceleration,
        }
    }
}

/// The leader: one robot on the scalar path (its reference moves within a step).
struct Leader {
    state: TrackingState,
    last_rd: Heading,
    gains: Gains,
    err: ErrorAccumulator,
    energy: f64,
    events: Events,
    /// The `[realism]` model of the leader, when it is on.
    realism: Option<RealismState>,
    /// Steps the safety filter changed the leader's command / found no safe command.
    filtered_steps: u64,
    infeasible_steps: u64,
    /// The twist the plant received at the last step's first stage.
    applied: Twist,
}

/// How to run a scenario (not part of the scenario: it does not change the results).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// Worker threads for the followers (`None`: one per core). The results are
    /// bit-identical whatever the count: every follower's step reads only its own state, the
    /// reference built from its held frames and positions taken before the step.
    pub threads: Option<usize>,
}

/// Below this many followers the packs run on the calling thread (the same code).
const PARALLEL_MIN_ROBOTS: usize = 512;

/// Packs per parallel task.
const PACKS_PER_TASK: usize = 32;

/// Longest block of steps between two looks at the network, the recorder and the progress.
const MAX_BLOCK_STEPS: usize = 1024;

/// Runs a validated scenario on one thread per core. `progress(done, total)` is called every
/// few thousand steps and at the end (use `|_, _| {}` for none).
pub fn run(
    scenario: &Scenario,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, ScenarioError> {
    run_with(scenario, &RunOptions::default(), progress)
}

/// What the engine's fixed-size state is made of: per robot, per pack of followers, per
/// incoming edge and per link (the network's own state is [`SimNetwork::state_bytes`]).
struct StateCounts {
    robots: usize,
    packs: usize,
    in_edges: usize,
    links: usize,
    /// Followers with a scalar realism model.
    realism: usize,
    /// Packs with a realism pack, and the delay line's length of each.
    realism_packs: usize,
    delay_steps: usize,
    safety: bool,
}

impl StateCounts {
    fn bytes(&self) -> usize {
        use std::mem::size_of;
        let per_robot = size_of::<Option<Slot>>()
            + size_of::<Vec2>() // pos
            + size_of::<Vec2>() // base offset
            + size_of::<Offset>()
            + size_of::<LeaderState>() // outgoing
            + size_of::<usize>() // held_base
            + size_of::<usize>() // followers
            + size_of::<RobotSeries>()
            + if self.safety { size_of::<Vec2>() } else { 0 }; // point ahead
        self.robots * per_robot
            + self.packs
                * (size_of::<Pack>()
                    + size_of::<LaneRobots>()
                    + size_of::<Vec<RealismState>>()
                    + size_of::<Option<Box<RealismPack>>>())
            + self.in_edges * size_of::<u32>()
            + self.links * size_of::<Broadcast>()
            + self.realism * size_of::<RealismState>()
            + self.realism_packs
                * (size_of::<RealismPack>() + self.delay_steps * 2 * size_of::<[f64; LANES]>())
    }
}

/// The bytes of integration state a run will hold ([`planned_state`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlannedState {
    /// At its end: equal to the run's own `memory.state_bytes` up to the accepted-frame bits
    /// of links that lose frames.
    pub at_end: u64,
    /// After its first step: the part no shorter duration can shrink (every link keeps one
    /// accepted bit per frame; the rest is per robot, pack and link).
    pub first_step: u64,
}

/// The integration state a run of `scenario` will hold, counted from the scenario without
/// building the run (what `robosync run` checks against free memory before it starts).
/// Frames in flight on a delaying channel and the coupling graph's adjacency lists are not
/// counted.
pub fn planned_state(scenario: &Scenario) -> Result<PlannedState, ScenarioError> {
    let graph = scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))?;
    let n = scenario.robots.len();
    let followers = n.saturating_sub(1);
    let in_edges = (0..n).map(|i| graph.in_degree(i)).sum();
    let (links, senders) = crate::network::planned_links(scenario, &graph);
    let steps = (scenario.duration_s / scenario.step_s).round() as usize;
    let per_frame = scenario.steps_per_frame().max(1);
    let packs = followers.div_ceil(LANES);
    let counts = StateCounts {
        robots: n,
        packs,
        in_edges,
        links,
        realism: 0,
        realism_packs: if scenario.realism.is_on() { packs } else { 0 },
        delay_steps: scenario.realism.delay_steps(scenario.step_s),
        safety: scenario.safety.is_some(),
    };
    let after = |steps: usize| {
        let net = SimNetwork::planned_state_bytes(
            n,
            links,
            in_edges,
            senders,
            steps.div_ceil(per_frame),
            scenario.link.replay_window,
        );
        (counts.bytes() + net) as u64
    };
    Ok(PlannedState {
        at_end: after(steps),
        first_step: after(steps.min(1)),
    })
}

/// [`run`] with explicit [`RunOptions`].
pub fn run_with(
    scenario: &Scenario,
    options: &RunOptions,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, ScenarioError> {
    run_reported(scenario, options, progress).map(|(out, _)| out)
}

/// [`run_with`], with the engine's report: which integration path every robot took and
/// whether every state stayed finite.
pub fn run_reported(
    scenario: &Scenario,
    options: &RunOptions,
    progress: impl FnMut(u64, u64),
) -> Result<(RunOutput, EngineReport), ScenarioError> {
    let started = Instant::now();
    let graph = scenario.validate_graph()?;
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(t) = options.threads {
        builder = builder.num_threads(t.max(1));
    }
    let pool = builder.build().map_err(|e| {
        ScenarioError::Invalid(vec![robosync_scenario::FieldError {
            field: "threads".into(),
            value: format!("{:?}", options.threads),
            allowed: format!("a thread count the system can start: {e}"),
        }])
    })?;
    run_reported_in(
        scenario,
        graph,
        &pool,
        started,
        RealismPath::Packs,
        progress,
    )
}

/// How the followers run the `[realism]` model: a pack at a time (what every run does), or
/// lane by lane through [`RealismState`] (the reference the tests compare the packs with).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RealismPath {
    Packs,
    #[cfg_attr(not(test), allow(dead_code))]
    Lanes,
}

/// How a robot was integrated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Integrator {
    /// [`rk4_step`] on the scalar path, one step at a time (the leader without `[realism]`
    /// or `[safety]`: its reference moves within a step).
    ScalarRk4,
    /// [`rk4_step`] through the `[safety]` filter, on the scalar path, one step at a time.
    ScalarSafety,
    /// The `[realism]` sampled-data model ([`crate::realism`]), on the scalar path.
    ScalarRealism,
    /// The `[realism]` sampled-data model over packs of [`LANES`] followers
    /// ([`crate::realism_pack`]): whole blocks of steps between frames and rows when nothing
    /// a follower uses changes inside them (as for [`Integrator::Vector`]), otherwise one step
    /// at a time.
    VectorRealism {
        /// The build of the pack step that ran.
        instruction_set: InstructionSet,
        /// Whole blocks of steps per pack; otherwise one step at a time.
        blocked: bool,
    },
    /// The follower kernel ([`crate::kernel`]) over packs of [`LANES`] robots.
    Vector {
        /// The build of the kernel that ran.
        instruction_set: InstructionSet,
        /// Whole blocks of steps per pack (ideal channel, fixed formation, a star);
        /// otherwise one step at a time.
        blocked: bool,
    },
}

impl Integrator {
    /// A short name: `scalar`, `scalar+safety`, `scalar+realism`, `vector-realism-<isa>` or
    /// `vector-<isa>`.
    pub fn name(&self) -> String {
        match self {
            Integrator::ScalarRk4 => "scalar".into(),
            Integrator::ScalarSafety => "scalar+safety".into(),
            Integrator::ScalarRealism => "scalar+realism".into(),
            Integrator::VectorRealism {
                instruction_set, ..
            } => {
                format!("vector-realism-{}", instruction_set.name())
            }
            Integrator::Vector {
                instruction_set, ..
            } => format!("vector-{}", instruction_set.name()),
        }
    }

    /// Whether this is a pack path (the vector kernel or the realism packs).
    pub fn is_vector(&self) -> bool {
        matches!(
            self,
            Integrator::Vector { .. } | Integrator::VectorRealism { .. }
        )
    }
}

/// Robots that went through one [`Integrator`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PathUse {
    /// `leader` or `followers`.
    pub role: &'static str,
    /// Robots.
    pub robots: usize,
    /// How they were integrated.
    pub integrator: Integrator,
}

/// Robots whose state or metrics were not finite at the end of a run.
///
/// Checked once over the final states and the accumulated metrics: a non-finite value in
/// any step propagates into the state, the squared-error sum or the energy sum, so a state
/// that went non-finite at any time is caught without a check inside the step loop.
#[derive(Clone, Debug, PartialEq)]
pub struct NonFinite {
    /// Robots affected.
    pub robots: usize,
    /// The first of them in scenario order: its id.
    pub first_id: String,
    /// What of that robot is not finite: some of `x`, `y`, `heading`, `xi`, `error`,
    /// `energy`.
    pub quantities: Vec<&'static str>,
    /// The first recorded instant at which a recorded robot's row (pose, ξ, command or
    /// error) was not finite, s (none: every recorded row is finite).
    pub first_recorded_t_s: Option<f64>,
}

impl NonFinite {
    /// One sentence for a person.
    pub fn describe(&self) -> String {
        let when = self.first_recorded_t_s.map_or_else(
            || "after the last recorded instant or outside the recorded robots".to_string(),
            |t| format!("first seen in the recorded series at t = {t} s"),
        );
        format!(
            "{} robot(s) ended with non-finite values; the first, {}, has non-finite {} ({when})",
            self.robots,
            self.first_id,
            self.quantities.join(", ")
        )
    }
}

/// What the engine did besides the output: the integration paths, and whether every state
/// stayed finite.
#[derive(Clone, Debug, PartialEq)]
pub struct EngineReport {
    /// The leader's path, then the followers' (absent without followers).
    pub paths: Vec<PathUse>,
    /// Follower packs of [`LANES`] lanes (the last one may be partly padding).
    pub packs: usize,
    /// Robots with non-finite values at the end (none: every state and metric is finite).
    pub non_finite: Option<NonFinite>,
    /// Where the wall time went.
    pub phases: Phases,
}

/// The wall time of a run's three phases, s (measured with the monotonic clock; they vary
/// from run to run with the machine's load, and nothing in the results depends on them).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Phases {
    /// Validating the scenario, building the graph, the network, the packs and the series.
    pub setup_s: f64,
    /// The step loop: every robot through every step, frames and recorded rows.
    pub steps_s: f64,
    /// The final error, every robot's metrics, the report and the output.
    pub finish_s: f64,
}

/// Which scenario index each lane of a pack holds (None: padding).
type LaneRobots = [Option<usize>; LANES];

/// Where follower `i` (a scenario index) lives: pack and lane.
#[derive(Clone, Copy, Debug)]
struct Slot {
    pack: usize,
    lane: usize,
}

/// The run on `pool`: blocks of steps to the end, then the metrics and the report.
pub(crate) fn run_reported_in(
    scenario: &Scenario,
    graph: Digraph,
    pool: &rayon::ThreadPool,
    started: Instant,
    path: RealismPath,
    mut progress: impl FnMut(u64, u64),
) -> Result<(RunOutput, EngineReport), ScenarioError> {
    let mut sim = Simulation::new(scenario, graph, pool, path)?;
    let loop_start = Instant::now();
    let n_steps = sim.plan.n_steps;
    let mut last_progress = 0usize;
    while sim.step < n_steps {
        sim.step_block(pool)?;
        if sim.step - last_progress >= 4096 {
            last_progress = sim.step;
            progress(sim.step as u64, n_steps as u64);
        }
    }
    let finish_start = Instant::now();
    let (metrics, events) = sim.final_metrics(pool);
    progress(n_steps as u64, n_steps as u64);
    let mut report = sim.report(&metrics);
    let out = sim.finish(metrics, events);
    report.phases = Phases {
        setup_s: (loop_start - started).as_secs_f64(),
        steps_s: (finish_start - loop_start).as_secs_f64(),
        finish_s: finish_start.elapsed().as_secs_f64(),
    };
    Ok((out, report))
}

/// The frame a sender seals: its (measured) position, its velocity ν r along its (measured)
/// heading `r` (unicycle_velocity), and ξ̇ in feed-forward mode, from its command `c`.
pub(crate) fn frame_of(position: Vec2, r: Vec2, c: &Command, ff: bool) -> LeaderState {
    LeaderState {
        position: position.to_array(),
        velocity: (r * c.twist.linear_mps).to_array(),
        acceleration: ff.then(|| c.xi_dot.to_array()),
    }
}

/// A scenario field the run could not use.
fn invalid(field: &str, value: String, allowed: String) -> ScenarioError {
    ScenarioError::Invalid(vec![robosync_scenario::FieldError {
        field: field.into(),
        value,
        allowed,
    }])
}

/// What stays fixed through a run: the scenario's constants, the coupling graph, where each
/// robot lives and which entries of the held frames it reads.
struct Plan<'a> {
    scenario: &'a Scenario,
    graph: Digraph,
    n: usize,
    leader_i: usize,
    dt: f64,
    n_steps: usize,
    per_frame: usize,
    per_record: usize,
    ff: bool,
    drive: Option<DiffDrive>,
    energy_drive: DiffDrive,
    traj: TrajectoryKind,
    settle: f64,
    /// With `[realism]` every robot is a sampled-data system (crate::realism): the leader on
    /// the scalar path, the followers in realism packs; otherwise followers go through the
    /// vector kernel.
    realism: Option<RealismParams>,
    /// Formation offsets δ_i(0); δ_i(t) is recomputed every step when the formation moves
    /// (`formation.spin_radps`, `formation.growth_per_s`).
    base_offsets: Vec<Vec2>,
    motion: FormationMotion,
    /// Followers in scenario order, packed LANES at a time.
    followers: Vec<usize>,
    slot_of: Vec<Option<Slot>>,
    /// Which scenario index each lane holds (None: padding).
    lane_robot: Vec<LaneRobots>,
    /// Incoming edge `slot` of robot i is entry `held_base[i] + slot`.
    held_base: Vec<usize>,
    /// Which link each incoming edge hears.
    held_link: Vec<u32>,
    /// Time series: the leader and the first `recorded_followers` followers.
    recorded: Vec<usize>,
    /// The robots somebody listens to.
    senders: Vec<usize>,
    /// Blocks of several steps are exact when nothing a follower uses changes inside them:
    /// frames arrive only when they are sent (ideal channel), the offsets are fixed, and
    /// every follower listens to the leader alone (so its metric needs only the leader's
    /// path).
    blocked: bool,
    /// Whether the packs run on the pool (at least [`PARALLEL_MIN_ROBOTS`] followers).
    parallel: bool,
    /// `[safety]`: the filter's parameters, whether it acts, the sensing radius.
    safety: Option<SafetyPlan>,
}

/// The constants of `[safety]`.
#[derive(Clone, Copy, Debug)]
struct SafetyPlan {
    params: SafetyParams,
    active: bool,
    sensing_m: f64,
}

impl<'a> Plan<'a> {
    /// The plan of `scenario` and its followers' packs in their initial state.
    fn new(
        scenario: &'a Scenario,
        graph: Digraph,
        net: &SimNetwork,
        pool: &rayon::ThreadPool,
        path: RealismPath,
    ) -> (Self, Vec<Pack>) {
        let n = scenario.robots.len();
        let leader_i = scenario.leader_index();
        let followers: Vec<usize> = (0..n).filter(|&i| i != leader_i).collect();
        let parallel = followers.len() >= PARALLEL_MIN_ROBOTS;
        let (packs, slot_of, lane_robot) =
            pack_followers(scenario, &followers, parallel.then_some(pool));
        let held_base = held_base_of(&graph, n);
        let held_link = held_link_of(net, &held_base);
        let recorded: Vec<usize> = std::iter::once(leader_i)
            .chain(
                followers
                    .iter()
                    .copied()
                    .take(scenario.output.recorded_followers),
            )
            .collect();
        let senders: Vec<usize> = (0..n).filter(|&j| graph.out_degree(j) > 0).collect();
        let realism = RealismParams::of(scenario);
        let motion = scenario.formation;
        let ideal = scenario.channel.model == robosync_link::ChannelParams::IDEAL;
        let star_like = followers
            .iter()
            .all(|&i| graph.in_neighbors(i) == [leader_i]);
        let plan = Plan {
            scenario,
            n,
            leader_i,
            dt: scenario.step_s,
            n_steps: scenario.step_count(),
            per_frame: scenario.steps_per_frame(),
            per_record: scenario.steps_per_record(),
            ff: scenario.follower.mode == ControlMode::Feedforward,
            drive: scenario
                .robot_model
                .max_wheel_speed_radps
                .map(|_| scenario.robot_model.drive()),
            energy_drive: scenario.robot_model.drive(),
            traj: scenario.trajectory,
            settle: scenario.metrics.settle_s,
            realism,
            base_offsets: scenario
                .robots
                .iter()
                .map(|r| Vec2::from(r.offset_m))
                .collect(),
            motion,
            // The filter couples every robot to its neighbours at every step; realism packs
            // step through a block themselves, the lane-by-lane reference path one step.
            blocked: ideal
                && !motion.is_moving()
                && star_like
                && (realism.is_none() || path == RealismPath::Packs)
                && scenario.safety.is_none(),
            safety: scenario.safety.map(|c| SafetyPlan {
                params: c.params(),
                active: c.filter,
                sensing_m: c.sensing_radius_m,
            }),
            parallel,
            followers,
            slot_of,
            lane_robot,
            held_base,
            held_link,
            recorded,
            senders,
            graph,
        };
        (plan, packs)
    }

    /// The `[realism]` model of robot `i` starting from `s`, when it is on.
    fn realism_state(&self, i: usize, s: &TrackingState) -> Option<RealismState> {
        self.realism
            .map(|p| RealismState::new(p, s, i, self.scenario.channel.seed))
    }

    /// The reference robot i tracks from its held copies — constant over a step for
    /// followers.
    fn held_reference(&self, i: usize, held: &[Broadcast], off: &[Offset], t: f64) -> Reference {
        if i == self.leader_i {
            return Reference::from(self.traj.sample(t));
        }
        let base = self.held_base[i];
        let r = neighbor_reference(
            &self.graph,
            i,
            |k, _| held[self.held_link[base + k] as usize].as_reference(),
            |j| off[j],
        )
        .unwrap_or_default();
        Reference {
            acceleration: if self.ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    }

    /// The position reference from the true current positions `pos`, for metrics.
    fn true_reference(&self, i: usize, pos: &[Vec2], off: &[Offset], t: f64) -> Vec2 {
        if i == self.leader_i {
            return self.traj.sample(t).position;
        }
        neighbor_reference(
            &self.graph,
            i,
            |_, j| Reference {
                position: pos[j],
                ..Default::default()
            },
            |j| off[j],
        )
        .map(|r| r.position)
        .unwrap_or(pos[i])
    }

    /// Robot i's state, last desired heading and gains.
    fn state_of(
        &self,
        i: usize,
        leader: &Leader,
        packs: &[Pack],
    ) -> (TrackingState, Heading, Gains) {
        match self.slot_of[i] {
            Some(s) => {
                let p = &packs[s.pack];
                (p.state(s.lane), p.last_rd(s.lane), p.gains(s.lane))
            }
            None => (leader.state, leader.last_rd, leader.gains),
        }
    }

    /// Steps in the block from `step`: up to the next frame, record or progress report when
    /// blocked, else one.
    fn block_len(&self, step: usize) -> usize {
        // With realism a recorded row shows the command applied during its own step.
        if !self.blocked || (self.realism.is_some() && step % self.per_record == 0) {
            return 1;
        }
        let next = |every: usize| (step / every + 1) * every;
        next(self.per_frame)
            .min(next(self.per_record))
            .min(step + MAX_BLOCK_STEPS)
            .min(self.n_steps)
            - step
    }
}

/// The followers in `followers` order packed LANES at a time, where each one lives, and
/// which robot each lane holds; the packs are filled on `pool` when given (each pack reads
/// only its own robots, so the result is the same).
fn pack_followers(
    scenario: &Scenario,
    followers: &[usize],
    pool: Option<&rayon::ThreadPool>,
) -> (Vec<Pack>, Vec<Option<Slot>>, Vec<LaneRobots>) {
    let mut slot_of: Vec<Option<Slot>> = vec![None; scenario.robots.len()];
    let mut lane_robot: Vec<LaneRobots> = vec![[None; LANES]; followers.len().div_ceil(LANES)];
    for (k, &i) in followers.iter().enumerate() {
        let slot = Slot {
            pack: k / LANES,
            lane: k % LANES,
        };
        slot_of[i] = Some(slot);
        lane_robot[slot.pack][slot.lane] = Some(i);
    }
    let fill = |lanes: &LaneRobots| {
        let mut p = Pack::default();
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            let r = &scenario.robots[i];
            let xi = Vec2::from(r.xi0_mps);
            p.set_robot(
                l,
                &TrackingState {
                    position: Vec2::new(r.x_m, r.y_m),
                    heading: Heading::from_angle(r.theta_rad),
                    xi,
                },
                Heading::from_vector(xi).unwrap_or_default(),
                &scenario.gains_of(i),
            );
        }
        p
    };
    let packs: Vec<Pack> = match pool {
        Some(pool) => pool.install(|| lane_robot.par_iter().map(fill).collect()),
        None => lane_robot.iter().map(fill).collect(),
    };
    (packs, slot_of, lane_robot)
}

/// Where each robot's incoming edges start among the held entries (n + 1 bounds).
pub(crate) fn held_base_of(graph: &Digraph, n: usize) -> Vec<usize> {
    let mut held_base = Vec::with_capacity(n + 1);
    held_base.push(0usize);
    for i in 0..n {
        held_base.push(held_base[i] + graph.in_degree(i));
    }
    held_base
}

/// Which link each incoming edge hears (a broadcast link serves all its listeners).
pub(crate) fn held_link_of(net: &SimNetwork, held_base: &[usize]) -> Vec<u32> {
    let mut held_link: Vec<u32> = vec![0; held_base[held_base.len() - 1]];
    for e in 0..net.len() {
        for &(i, slot) in net.destinations(e) {
            held_link[held_base[i] + slot] = e as u32;
        }
    }
    held_link
}

impl Leader {
    fn new(plan: &Plan<'_>) -> Self {
        let r = &plan.scenario.robots[plan.leader_i];
        let xi = Vec2::from(r.xi0_mps);
        let state = TrackingState {
            position: Vec2::new(r.x_m, r.y_m),
            heading: Heading::from_angle(r.theta_rad),
            xi,
        };
        Leader {
            realism: plan.realism_state(plan.leader_i, &state),
            state,
            last_rd: Heading::from_vector(xi).unwrap_or_default(),
            gains: plan.scenario.gains_of(plan.leader_i),
            err: ErrorAccumulator::default(),
            energy: 0.0,
            events: Events::default(),
            filtered_steps: 0,
            infeasible_steps: 0,
            applied: Twist::default(),
        }
    }

    /// Step `k` at `ts`: the error at its start, then the plant through it (through the
    /// safety filter when there is one).
    #[allow(clippy::too_many_arguments)] // the step's inputs, as the followers' PackStep has them
    fn step(
        &mut self,
        plan: &Plan<'_>,
        held: &[Broadcast],
        offsets: &[Offset],
        ts: f64,
        k: u64,
        safety: Option<&SafetyStep<'_>>,
        scratch: &mut Vec<Neighbour>,
    ) {
        let (dt, leader_i) = (plan.dt, plan.leader_i);
        let e2 = (self.state.position - plan.traj.sample(ts).position).norm_sq();
        self.err.push_sq(e2, ts >= plan.settle);
        if let Some(rs) = self.realism.as_mut() {
            let reference = plan.held_reference(leader_i, held, offsets, ts);
            let out = rs.step(&self.gains, &reference, &self.state, self.last_rd, dt, k);
            self.energy += wheel_energy(&plan.energy_drive, out.applied, dt);
            self.events.singular_steps += u64::from(out.command.singular);
            self.events.wheel_limited_steps += u64::from(out.wheel_limited);
            self.state = out.state;
            self.last_rd = out.last_rd;
            return;
        }
        let reference_at = |tau| plan.held_reference(leader_i, held, offsets, ts + tau);
        let out = match safety {
            Some(sf) => {
                let (out, f) = sf.step(
                    leader_i,
                    &self.gains,
                    &self.state,
                    dt,
                    reference_at,
                    self.last_rd,
                    plan.drive.as_ref(),
                    scratch,
                );
                let (fs, inf) = filter_counts(f);
                self.filtered_steps += u64::from(fs);
                self.infeasible_steps += u64::from(inf);
                out
            }
            None => rk4_step(
                &self.gains,
                &self.state,
                dt,
                reference_at,
                self.last_rd,
                plan.drive.as_ref(),
            ),
        };
        self.energy += wheel_energy(&plan.energy_drive, out.command.twist, dt);
        self.applied = out.command.twist;
        self.events.singular_steps += u64::from(out.singular);
        self.events.wheel_limited_steps += u64::from(out.wheel_limited);
        self.state = out.state;
        self.last_rd = out.last_rd;
    }
}

/// The safety filter's view of a step (with `[safety]`): the grid over the points ahead.
fn safety_view<'s>(
    sp: Option<SafetyPlan>,
    grid: &'s NeighbourGrid,
    ahead: &'s [Vec2],
    leader: usize,
    leader_velocity: Vec2,
) -> Option<SafetyStep<'s>> {
    sp.map(|sp| SafetyStep {
        params: sp.params,
        active: sp.active,
        sensing_m: sp.sensing_m,
        grid,
        ahead,
        leader,
        leader_velocity,
    })
}

/// Whether the filter intervened and whether it found no safe command, at a step's first
/// stage.
fn filter_counts(f: Option<Filtered>) -> (bool, bool) {
    f.map_or((false, false), |f| (f.intervened, f.infeasible))
}

/// What every follower pack reads in one block: the held frames, the offsets and true
/// positions at the block's start, and the safety filter's view of the step.
struct PackStep<'s, 'a> {
    plan: &'s Plan<'a>,
    held: &'s [Broadcast],
    offsets: &'s [Offset],
    pos: &'s [Vec2],
    t: f64,
    step: usize,
    block: Block<'s>,
    safety: Option<SafetyStep<'s>>,
}

impl PackStep<'_, '_> {
    /// Sets each lane's references, then steps the pack: the kernel over the block, the
    /// realism pack over one step, or each lane's scalar realism model over one step.
    fn advance(
        &self,
        p: &mut Pack,
        lanes: &LaneRobots,
        models: &mut [RealismState],
        realism: Option<&mut RealismPack>,
        scratch: &mut Vec<Neighbour>,
    ) {
        let plan = self.plan;
        if let (Some(rp), Some(params)) = (realism, plan.realism.as_ref()) {
            // On an ideal channel frames arrive only when they are sent: with fixed offsets
            // the references set at the last send still hold (setting them again would
            // write the same bits).
            let held_fixed = self.step % plan.per_frame != 0
                && plan.scenario.channel.model == robosync_link::ChannelParams::IDEAL
                && !plan.motion.is_moving();
            for (l, i) in lanes.iter().enumerate() {
                let Some(i) = *i else { continue };
                if !held_fixed {
                    p.set_reference(l, &plan.held_reference(i, self.held, self.offsets, self.t));
                }
                if !plan.blocked {
                    p.set_true(l, plan.true_reference(i, self.pos, self.offsets, self.t));
                }
            }
            let mut block = RealismBlock {
                params,
                dt: plan.dt,
                step: self.step as u64,
                settled: self.t >= plan.settle,
                energy_drive: &plan.energy_drive,
            };
            let TrueReference::LeaderPath {
                path,
                leader_offset,
            } = self.block.truth
            else {
                realism_pack::step(p, rp, &block);
                return;
            };
            // A block of steps: `true_{x,y}` hold the lanes' offsets; each step's reference
            // point is the leader's position at its start plus the offset, with the kernel's
            // arithmetic (TrueReference::LeaderPath), and the offsets are put back after.
            let (off_x, off_y) = (p.true_x, p.true_y);
            for (s, lp) in path.iter().enumerate().take(self.block.steps) {
                let k = self.step + s;
                let (bx, by) = (lp.x - leader_offset.x, lp.y - leader_offset.y);
                for l in 0..LANES {
                    p.true_x[l] = bx * 1.0 + off_x[l];
                    p.true_y[l] = by * 1.0 + off_y[l];
                }
                block.step = k as u64;
                block.settled = k as f64 * plan.dt >= plan.settle;
                realism_pack::step(p, rp, &block);
            }
            (p.true_x, p.true_y) = (off_x, off_y);
            return;
        }
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            let reference = plan.held_reference(i, self.held, self.offsets, self.t);
            p.set_reference(l, &reference);
            if !plan.blocked {
                p.set_true(l, plan.true_reference(i, self.pos, self.offsets, self.t));
            }
            if let Some(rs) = models.get_mut(l) {
                self.step_realism(p, l, rs, &reference);
            } else if let Some(sf) = &self.safety {
                self.step_safe(p, l, i, sf, &reference, scratch);
            }
        }
        if models.is_empty() && self.safety.is_none() {
            kernel::advance(p, &self.block);
        }
    }

    /// Lane `l` (robot `i`) through one scalar RK4 step with the safety filter (never
    /// blocked).
    fn step_safe(
        &self,
        p: &mut Pack,
        l: usize,
        i: usize,
        sf: &SafetyStep<'_>,
        reference: &Reference,
        scratch: &mut Vec<Neighbour>,
    ) {
        let (dt, t) = (self.plan.dt, self.t);
        let e2 = (p.position(l) - Vec2::new(p.true_x[l], p.true_y[l])).norm_sq();
        p.push_error(l, e2, t >= self.plan.settle);
        let (out, f) = sf.step(
            i,
            &p.gains(l),
            &p.state(l),
            dt,
            |_| *reference,
            p.last_rd(l),
            self.plan.drive.as_ref(),
            scratch,
        );
        p.set_state(l, &out.state, out.last_rd);
        p.energy[l] += wheel_energy(&self.plan.energy_drive, out.command.twist, dt);
        p.singular_steps[l] += u32::from(out.singular);
        p.limited_steps[l] += u32::from(out.wheel_limited);
        let (fs, inf) = filter_counts(f);
        p.filtered_steps[l] += u32::from(fs);
        p.infeasible_steps[l] += u32::from(inf);
    }

    /// Lane `l` through the sampled-data model instead of the kernel (never blocked: one
    /// step).
    fn step_realism(&self, p: &mut Pack, l: usize, rs: &mut RealismState, reference: &Reference) {
        let (dt, t) = (self.plan.dt, self.t);
        let e2 = (p.position(l) - Vec2::new(p.true_x[l], p.true_y[l])).norm_sq();
        p.push_error(l, e2, t >= self.plan.settle);
        let out = rs.step(
            &p.gains(l),
            reference,
            &p.state(l),
            p.last_rd(l),
            dt,
            self.step as u64,
        );
        p.set_state(l, &out.state, out.last_rd);
        p.energy[l] += wheel_energy(&self.plan.energy_drive, out.applied, dt);
        p.singular_steps[l] += u32::from(out.command.singular);
        p.limited_steps[l] += u32::from(out.wheel_limited);
    }
}

/// A run in progress: the plan and everything that changes from step to step.
struct Simulation<'a> {
    plan: Plan<'a>,
    leader: Leader,
    packs: Vec<Pack>,
    /// The followers' realism state per pack (`None` when it is off or runs lane by lane).
    /// The followers' realism packs, boxed: a run without `[realism]` holds a null pointer
    /// per pack.
    realism_packs: Vec<Option<Box<RealismPack>>>,
    /// The realism models of the followers run lane by lane, per pack and lane (empty
    /// unless [`RealismPath::Lanes`]).
    realism_lanes: Vec<Vec<RealismState>>,
    /// Formation offsets δ_i(t) with their derivatives.
    offsets: Vec<Offset>,
    net: SimNetwork,
    /// The last frame each link accepted, one copy per link.
    held: Vec<Broadcast>,
    outgoing: Vec<LeaderState>,
    series: Vec<RobotSeries>,
    t_rec: Vec<f64>,
    /// True positions at the start of the current step (every robot when not blocked; the
    /// leader's entry is what blocked followers' metrics read).
    pos: Vec<Vec2>,
    /// The leader's positions over the current block.
    leader_path: Vec<Vec2>,
    /// `[safety]`: every robot's point ahead at the step's start, the grid over them, the
    /// collision meter and the leader's scratch list of neighbours.
    ahead: Vec<Vec2>,
    grid: NeighbourGrid,
    meter: Option<CollisionMeter>,
    scratch: Vec<Neighbour>,
    /// The velocity of the leader's point ahead over the current step (`[safety]`).
    leader_velocity: Vec2,
    /// The first step not yet integrated.
    step: usize,
}

impl<'a> Simulation<'a> {
    /// Every robot at its initial state on the validated scenario's coupling `graph`, the
    /// network set up, nothing yet sent; the followers' `[realism]` models on `path`.
    fn new(
        scenario: &'a Scenario,
        graph: Digraph,
        pool: &rayon::ThreadPool,
        path: RealismPath,
    ) -> Result<Self, ScenarioError> {
        let net = SimNetwork::new(scenario, &graph)
            .map_err(|e| invalid("link", format!("{:?}", scenario.link.cipher), e.to_string()))?;
        let (plan, mut packs) = Plan::new(scenario, graph, &net, pool, path);
        let n = plan.n;
        let mut offsets: Vec<Offset> = vec![Offset::default(); n];
        formation_offsets(&plan.base_offsets, &plan.motion, 0.0, &mut offsets);
        let mut realism_lanes: Vec<Vec<RealismState>> = vec![Vec::new(); packs.len()];
        let mut realism_packs: Vec<Option<Box<RealismPack>>> = vec![None; packs.len()];
        match (plan.realism.as_ref(), path) {
            (None, _) => {}
            (Some(params), RealismPath::Packs) => {
                for ((rp, p), lanes) in realism_packs.iter_mut().zip(&packs).zip(&plan.lane_robot) {
                    *rp = Some(Box::new(RealismPack::new(
                        params,
                        p,
                        lanes,
                        scenario.channel.seed,
                    )));
                }
            }
            (Some(_), RealismPath::Lanes) => {
                for (k, &i) in plan.followers.iter().enumerate() {
                    if let Some(rs) = plan.realism_state(i, &packs[k / LANES].state(k % LANES)) {
                        realism_lanes[k / LANES].push(rs);
                    }
                }
            }
        }
        let leader = Leader::new(&plan);
        let records = plan.n_steps / plan.per_record + 1;
        let mut series: Vec<RobotSeries> = (0..n).map(|_| RobotSeries::default()).collect();
        for &i in &plan.recorded {
            series[i].reserve(records);
        }
        if plan.blocked {
            for &i in &plan.followers {
                if let Some(s) = plan.slot_of[i] {
                    packs[s.pack].set_true(s.lane, offsets[i].position);
                }
            }
        }
        let pos: Vec<Vec2> = (0..n)
            .map(|i| plan.state_of(i, &leader, &packs).0.position)
            .collect();
        let outgoing = LeaderState {
            position: [0.0; 2],
            velocity: [0.0; 2],
            acceleration: None,
        };
        Ok(Simulation {
            held: vec![Broadcast::default(); net.len()],
            outgoing: vec![outgoing; n],
            t_rec: Vec::with_capacity(records),
            leader_path: Vec::with_capacity(MAX_BLOCK_STEPS),
            ahead: vec![Vec2::ZERO; if plan.safety.is_some() { n } else { 0 }],
            grid: NeighbourGrid::new(plan.safety.map_or(1.0, |s| s.sensing_m)),
            meter: plan.safety.map(|s| CollisionMeter::new(s.params.radius_m)),
            scratch: Vec::new(),
            leader_velocity: Vec2::ZERO,
            step: 0,
            plan,
            leader,
            packs,
            realism_packs,
            realism_lanes,
            offsets,
            net,
            series,
            pos,
        })
    }

    /// One pass of the loop at the current step: offsets, frames, a recorded row, then a
    /// block of steps of every robot.
    fn step_block(&mut self, pool: &rayon::ThreadPool) -> Result<(), ScenarioError> {
        let step = self.step;
        let t = step as f64 * self.plan.dt;
        if self.plan.motion.is_moving() && step > 0 {
            formation_offsets(
                &self.plan.base_offsets,
                &self.plan.motion,
                t,
                &mut self.offsets,
            );
        }
        if step % self.plan.per_frame == 0 {
            self.broadcast(t)?;
        }
        // Every receiver opens what has arrived by now and holds the last state it accepted.
        let held = &mut self.held;
        self.net
            .receive_links(t, |e, s| held[e] = Broadcast::from_state(s));
        let recording = step % self.plan.per_record == 0;
        if recording {
            self.record(t);
        }
        let len = self.plan.block_len(step);
        self.look_around(t, true, self.plan.parallel.then_some(pool));
        // The leader first: its path over the block is what blocked followers' metrics use.
        self.step_leader(len);
        self.step_packs(pool, t, len);
        if self.plan.realism.is_some() && recording {
            self.record_applied();
        }
        self.step += len;
        self.pos[self.plan.leader_i] = self.leader.state.position;
        if !self.plan.blocked {
            self.follower_positions();
        }
        Ok(())
    }

    /// Every sender samples its state (ξ̇ from the references in force before this frame
    /// arrives) and seals it on each of its links; then the network sends the frame.
    fn broadcast(&mut self, t: f64) -> Result<(), ScenarioError> {
        let plan = &self.plan;
        let k_frame = (self.step / plan.per_frame) as u64;
        for &j in &plan.senders {
            let (true_st, last_rd, gains) = plan.state_of(j, &self.leader, &self.packs);
            // With realism a robot sends the pose it measures, not the true one.
            let (position, r, xi) = self.realism_of(j).map_or(
                (true_st.position, true_st.heading.vector(), true_st.xi),
                |m| m.measured(&true_st, self.step as u64),
            );
            let reference = plan.held_reference(j, &self.held, &self.offsets, t);
            let c = control(&gains, position, r, xi, &reference, last_rd);
            self.outgoing[j] = frame_of(position, r, &c, plan.ff);
            self.net
                .record_plain(j, k_frame, self.outgoing[j].to_values().0);
        }
        self.net
            .run_events(t)
            .map_err(|e| invalid("link.restarts", format!("t = {t} s"), e.to_string()))?;
        self.net.send_frame(&self.outgoing, t);
        Ok(())
    }

    /// The row at `t` of every recorded robot.
    fn record(&mut self, t: f64) {
        self.t_rec.push(t);
        let plan = &self.plan;
        for &i in &plan.recorded {
            let (st, last_rd, gains) = plan.state_of(i, &self.leader, &self.packs);
            let reference = plan.held_reference(i, &self.held, &self.offsets, t);
            let (_, c) = closed_loop_derivative(
                &gains,
                st.position,
                st.heading.vector(),
                st.xi,
                &reference,
                last_rd,
                plan.drive.as_ref(),
            );
            let p_ref = plan.true_reference(i, &self.pos, &self.offsets, t);
            let e = (st.position - p_ref).norm();
            self.series[i].push(&st, c.twist.linear_mps, c.twist.angular_radps, e, p_ref);
        }
    }

    /// With realism, what a robot applied during the step is what its row records.
    fn record_applied(&mut self) {
        for &i in &self.plan.recorded {
            let Some(a) = self.realism_of(i).map(|m| m.last_applied()) else {
                continue;
            };
            let row = &mut self.series[i];
            if let (Some(nu), Some(om)) = (row.nu_mps.last_mut(), row.omega_radps.last_mut()) {
                (*nu, *om) = (a.linear_mps, a.angular_radps);
            }
        }
    }

    /// With `[safety]`: every robot's point ahead and the grid over them at the current
    /// step's start, and the closest pair measured (`counts`: the instant stands for a step),
    /// on `pool` when given.
    fn look_around(&mut self, t: f64, counts: bool, pool: Option<&rayon::ThreadPool>) {
        let Some(sp) = self.plan.safety else { return };
        let l = sp.params.look_ahead_m;
        for i in 0..self.plan.n {
            let r = match self.plan.slot_of[i] {
                Some(s) => {
                    let p = &self.packs[s.pack];
                    Vec2::new(p.rx[s.lane], p.ry[s.lane])
                }
                None => self.leader.state.heading.vector(),
            };
            self.ahead[i] = point_ahead(self.pos[i], r, l);
        }
        let (grid, ahead, pos) = (&mut self.grid, &self.ahead, &self.pos);
        let parallel = pool.is_some();
        let mut work = || {
            grid.rebuild(ahead, parallel);
            let view = safety_view(
                self.plan.safety,
                grid,
                ahead,
                self.plan.leader_i,
                Vec2::ZERO,
            );
            if let (Some(m), Some(v)) = (self.meter.as_mut(), view) {
                m.measure(&v, pos, t, counts, parallel);
            }
        };
        match pool {
            Some(pool) => pool.install(work),
            None => work(),
        }
    }

    /// The leader through `len` steps, its path kept.
    fn step_leader(&mut self, len: usize) {
        self.leader_path.clear();
        let safety = safety_view(
            self.plan.safety,
            &self.grid,
            &self.ahead,
            self.plan.leader_i,
            Vec2::ZERO,
        );
        let heading = self.leader.state.heading.vector();
        for s in 0..len {
            let k = self.step + s;
            let ts = k as f64 * self.plan.dt;
            self.leader_path.push(self.leader.state.position);
            self.leader.step(
                &self.plan,
                &self.held,
                &self.offsets,
                ts,
                k as u64,
                safety.as_ref(),
                &mut self.scratch,
            );
        }
        // With [safety] a block is one step: what the followers read of the leader's motion.
        if let Some(sp) = self.plan.safety {
            self.leader_velocity =
                ahead_velocity(heading, self.leader.applied, sp.params.look_ahead_m);
        }
    }

    /// The follower packs through `len` steps from `t`, in parallel for large fleets.
    fn step_packs(&mut self, pool: &rayon::ThreadPool, t: f64, len: usize) {
        let plan = &self.plan;
        let work = PackStep {
            plan,
            held: &self.held,
            offsets: &self.offsets,
            pos: &self.pos,
            t,
            step: self.step,
            block: Block {
                steps: len,
                first_step: self.step,
                dt: plan.dt,
                settle_s: plan.settle,
                truth: if plan.blocked {
                    TrueReference::LeaderPath {
                        path: &self.leader_path,
                        leader_offset: self.offsets[plan.leader_i].position,
                    }
                } else {
                    TrueReference::PerLane
                },
                drive: plan.drive.as_ref(),
                energy_drive: &plan.energy_drive,
            },
            safety: safety_view(
                plan.safety,
                &self.grid,
                &self.ahead,
                plan.leader_i,
                self.leader_velocity,
            ),
        };
        type Item<'x> = (
            ((&'x mut Pack, &'x LaneRobots), &'x mut Vec<RealismState>),
            &'x mut Option<Box<RealismPack>>,
        );
        let advance = |scratch: &mut Vec<Neighbour>, (((p, lanes), models), rp): Item<'_>| {
            work.advance(p, lanes, models, rp.as_deref_mut(), scratch)
        };
        if plan.parallel {
            pool.install(|| {
                self.packs
                    .par_iter_mut()
                    .zip(plan.lane_robot.par_iter())
                    .zip(self.realism_lanes.par_iter_mut())
                    .zip(self.realism_packs.par_iter_mut())
                    .with_min_len(PACKS_PER_TASK)
                    .for_each_init(Vec::new, advance)
            });
        } else {
            let scratch = &mut self.scratch;
            self.packs
                .iter_mut()
                .zip(plan.lane_robot.iter())
                .zip(self.realism_lanes.iter_mut())
                .zip(self.realism_packs.iter_mut())
                .for_each(|x| advance(scratch, x));
        }
    }

    /// Every follower's true position from its pack.
    fn follower_positions(&mut self) {
        for &i in &self.plan.followers {
            if let Some(s) = self.plan.slot_of[i] {
                self.pos[i] = self.packs[s.pack].position(s.lane);
            }
        }
    }

    /// The error at the final instant, then every robot's metrics in scenario order and the
    /// events summed over the robots.
    fn final_metrics(&mut self, pool: &rayon::ThreadPool) -> (Vec<RobotMetrics>, Events) {
        let t_end = self.plan.n_steps as f64 * self.plan.dt;
        formation_offsets(
            &self.plan.base_offsets,
            &self.plan.motion,
            t_end,
            &mut self.offsets,
        );
        self.follower_positions();
        self.look_around(t_end, false, None);
        let plan = &self.plan;
        let settled_end = t_end >= plan.settle;
        self.leader.err.push_sq(
            (self.pos[plan.leader_i] - plan.traj.sample(t_end).position).norm_sq(),
            settled_end,
        );
        let count = plan.n_steps as u64 + 1;
        // Every follower's final squared error reads only the final positions: on the pool
        // for large fleets.
        let (pos, offsets) = (&self.pos, &self.offsets);
        let final_sq = |i: usize| match plan.slot_of[i] {
            Some(_) => (pos[i] - plan.true_reference(i, pos, offsets, t_end)).norm_sq(),
            None => 0.0,
        };
        let e2_of: Vec<f64> = if plan.parallel {
            pool.install(|| (0..plan.n).into_par_iter().map(final_sq).collect())
        } else {
            (0..plan.n).map(final_sq).collect()
        };
        let mut events = self.leader.events;
        let mut metrics = Vec::with_capacity(plan.n);
        for (i, cfg) in plan.scenario.robots.iter().enumerate() {
            let (err, energy) = match plan.slot_of[i] {
                None => (self.leader.err.finish(), self.leader.energy),
                Some(s) => {
                    let e2 = e2_of[i];
                    let p = &mut self.packs[s.pack];
                    lane_metrics(p, s.lane, e2, settled_end, count, &mut events)
                }
            };
            metrics.push(RobotMetrics {
                id: cfg.id.clone(),
                role: cfg.role,
                errors: err,
                energy_rad2_per_s: energy,
            });
        }
        (metrics, events)
    }

    /// The integration paths and the non-finite check over the final states and `metrics`.
    fn report(&self, metrics: &[RobotMetrics]) -> EngineReport {
        let plan = &self.plan;
        let scalar = if plan.realism.is_some() {
            Integrator::ScalarRealism
        } else if plan.safety.is_some() {
            Integrator::ScalarSafety
        } else {
            Integrator::ScalarRk4
        };
        let mut paths = vec![PathUse {
            role: "leader",
            robots: 1,
            integrator: scalar,
        }];
        if !plan.followers.is_empty() {
            paths.push(PathUse {
                role: "followers",
                robots: plan.followers.len(),
                integrator: if scalar == Integrator::ScalarRk4 {
                    Integrator::Vector {
                        instruction_set: InstructionSet::detected(),
                        blocked: plan.blocked,
                    }
                } else if self.realism_packs.iter().any(Option::is_some) {
                    Integrator::VectorRealism {
                        instruction_set: InstructionSet::detected(),
                        blocked: plan.blocked,
                    }
                } else {
                    scalar
                },
            });
        }
        EngineReport {
            paths,
            packs: self.packs.len(),
            non_finite: self.non_finite(metrics),
            phases: Phases::default(),
        }
    }

    /// The robots whose final state or metrics are not finite.
    fn non_finite(&self, metrics: &[RobotMetrics]) -> Option<NonFinite> {
        let plan = &self.plan;
        let quantities = |i: usize| {
            let (px, py, rx, ry, xx, xy) = match plan.slot_of[i] {
                Some(s) => {
                    let p = &self.packs[s.pack];
                    let l = s.lane;
                    (p.px[l], p.py[l], p.rx[l], p.ry[l], p.xix[l], p.xiy[l])
                }
                None => {
                    let st = &self.leader.state;
                    let r = st.heading.vector();
                    (st.position.x, st.position.y, r.x, r.y, st.xi.x, st.xi.y)
                }
            };
            let m = &metrics[i];
            let e = &m.errors;
            let errors = [
                e.error_rms_m,
                e.error_max_m,
                e.error_final_m,
                e.error_max_after_settle_m.unwrap_or(0.0),
            ];
            let mut bad: Vec<&'static str> = Vec::new();
            for (name, ok) in [
                ("x", px.is_finite()),
                ("y", py.is_finite()),
                ("heading", rx.is_finite() && ry.is_finite()),
                ("xi", xx.is_finite() && xy.is_finite()),
                ("error", errors.iter().all(|v| v.is_finite())),
                ("energy", m.energy_rad2_per_s.is_finite()),
            ] {
                if !ok {
                    bad.push(name);
                }
            }
            bad
        };
        let mut robots = 0usize;
        let mut first: Option<(usize, Vec<&'static str>)> = None;
        for i in 0..plan.n {
            let bad = quantities(i);
            if !bad.is_empty() {
                robots += 1;
                first.get_or_insert((i, bad));
            }
        }
        let (i, bad) = first?;
        Some(NonFinite {
            robots,
            first_id: plan.scenario.robots[i].id.clone(),
            quantities: bad,
            first_recorded_t_s: self.first_non_finite_row(),
        })
    }

    /// The first recorded instant at which some recorded robot's row is not finite.
    fn first_non_finite_row(&self) -> Option<f64> {
        let finite_at = |r: &RobotSeries, k: usize| {
            [
                &r.x_m,
                &r.y_m,
                &r.theta_rad,
                &r.nu_mps,
                &r.omega_radps,
                &r.xi_x_mps,
                &r.xi_y_mps,
                &r.error_m,
            ]
            .iter()
            .all(|v| v.get(k).is_none_or(|x| x.is_finite()))
        };
        (0..self.t_rec.len())
            .find(|&k| {
                self.plan
                    .recorded
                    .iter()
                    .any(|&i| !finite_at(&self.series[i], k))
            })
            .map(|k| self.t_rec[k])
    }

    /// The run's output, with `metrics` and `events` from [`Self::final_metrics`].
    fn finish(mut self, metrics: Vec<RobotMetrics>, events: Events) -> RunOutput {
        self.net.finish();
        let memory = self.memory();
        let realism = self.realism_reports();
        let safety = self.safety_report();
        RunOutput {
            metrics,
            timeseries: Timeseries {
                t_s: self.t_rec,
                robots: self.series,
            },
            events,
            link: self.net.stats,
            cipher_trace: self.net.trace,
            realism,
            steps: self.plan.n_steps as u64,
            memory,
            safety,
        }
    }

    /// The collision meter's report with the filter's counters (with `[safety]`).
    fn safety_report(&self) -> Option<crate::safety::SafetyReport> {
        let (sp, meter) = (self.plan.safety?, self.meter?);
        let (mut filtered, mut infeasible) =
            (self.leader.filtered_steps, self.leader.infeasible_steps);
        for p in &self.packs {
            filtered += p.filtered_steps.iter().map(|&k| u64::from(k)).sum::<u64>();
            infeasible += p
                .infeasible_steps
                .iter()
                .map(|&k| u64::from(k))
                .sum::<u64>();
        }
        Some(meter.report(sp.active, self.plan.dt, filtered, infeasible))
    }

    /// The integration state and the time series' heap, bytes.
    fn memory(&self) -> MemoryUse {
        let plan = &self.plan;
        let counts = StateCounts {
            robots: plan.n,
            packs: self.packs.len(),
            in_edges: plan.held_link.len(),
            links: self.held.len(),
            realism: self.realism_lanes.iter().map(Vec::len).sum(),
            realism_packs: self.realism_packs.iter().flatten().count(),
            delay_steps: plan.realism.map_or(0, |r| r.delay_steps),
            safety: !self.ahead.is_empty(),
        };
        MemoryUse {
            state_bytes: (counts.bytes() + self.net.state_bytes()) as u64,
            series_bytes: self
                .series
                .iter()
                .map(RobotSeries::heap_bytes)
                .sum::<usize>() as u64,
            robots: plan.n as u64,
        }
    }

    /// Every robot's realism report in scenario order (none when it is off).
    fn realism_reports(&self) -> Vec<RealismReport> {
        if self.plan.realism.is_none() {
            return Vec::new();
        }
        (0..self.plan.n)
            .filter_map(|i| self.realism_of(i).map(|m| m.report()))
            .collect()
    }

    /// The realism model of robot `i`, when it has one.
    fn realism_of(&self, i: usize) -> Option<RealismOf<'_>> {
        let params = self.plan.realism.as_ref()?;
        let Some(s) = self.plan.slot_of[i] else {
            return self.leader.realism.as_ref().map(RealismOf::Scalar);
        };
        match &self.realism_packs[s.pack] {
            Some(pack) => Some(RealismOf::Lane {
                pack,
                lane: s.lane,
                params,
            }),
            None => self.realism_lanes[s.pack]
                .get(s.lane)
                .map(RealismOf::Scalar),
        }
    }
}

/// Lane `l`'s final error `e2` pushed, its events added to `events`, and its error metrics
/// and energy.
pub(crate) fn lane_metrics(
    p: &mut Pack,
    l: usize,
    e2: f64,
    settled: bool,
    count: u64,
    events: &mut Events,
) -> (ErrorMetrics, f64) {
    p.push_error(l, e2, settled);
    events.singular_steps += u64::from(p.singular_steps[l]);
    events.wheel_limited_steps += u64::from(p.limited_steps[l]);
    let acc = ErrorAccumulator::from_parts(
        p.sum_sq[l],
        count,
        p.max_sq[l],
        // The run's last instant is its latest sample: the window is empty unless it settled.
        settled.then_some(p.max_settled_sq[l]),
        p.last_sq[l],
    );
    (acc.finish(), p.energy[l])
}

/// One robot's realism model: a scalar one, or a lane of a realism pack.
enum RealismOf<'a> {
    Scalar(&'a RealismState),
    Lane {
        pack: &'a RealismPack,
        lane: usize,
        params: &'a RealismParams,
    },
}

impl RealismOf<'_> {
    /// What the controller reads at `step` from `true_state`: (position, heading vector, ξ).
    fn measured(&self, true_state: &TrackingState, step: u64) -> (Vec2, Vec2, Vec2) {
        match self {
            RealismOf::Scalar(rs) => {
                let m = rs.measured(true_state, step);
                (m.position, m.heading.vector(), m.xi)
            }
            RealismOf::Lane { pack, lane, params } => {
                pack.measured(params, *lane, true_state, step)
            }
        }
    }

    fn last_applied(&self) -> Twist {
        match self {
            RealismOf::Scalar(rs) => rs.last_applied(),
            RealismOf::Lane { pack, lane, .. } => pack.last_applied(*lane),
        }
    }

    fn report(&self) -> RealismReport {
        match self {
            RealismOf::Scalar(rs) => rs.report(),
            RealismOf::Lane { pack, lane, .. } => pack.report(*lane),
        }
    }
}

#[cfg(test)]
#[path = "engine_realism_tests.rs"]
mod realism_tests;

/// δ_i(t) = (1 + g t) R(Ω t) δ_i(0) with its first two derivatives, for every robot
/// (the rotation and scale are shared, so they are computed once).
pub(crate) fn formation_offsets(base: &[Vec2], m: &FormationMotion, t: f64, out: &mut [Offset]) {
    if !m.is_moving() {
        for (o, b) in out.iter_mut().zip(base) {
            *o = Offset {
                position: *b,
                ..Default::default()
            };
        }
        return;
    }
    let unit = robosync_core::formation::moving_offset(
        Vec2::new(1.0, 0.0),
        m.spin_radps,
        m.growth_per_s,
        t,
    );
    let perp = robosync_core::formation::moving_offset(
        Vec2::new(0.0, 1.0),
        m.spin_radps,
        m.growth_per_s,
        t,
    );
    // The map δ₀ ↦ δ(t) is linear: combine the images of the two unit vectors.
    for (o, b) in out.iter_mut().zip(base) {
        *o = Offset {
            position: unit.position * b.x + perp.position * b.y,
            velocity: unit.velocity * b.x + perp.velocity * b.y,
            acceleration: unit.acceleration * b.x + perp.acceleration * b.y,
        };
    }
}
