//! The closed-loop simulation of a leader–follower network.
//!
//! One state machine in rooms that follow the order of a run: `plan` (what stays fixed:
//! the scenario's constants, the coupling graph, where every robot lives, the memory a run
//! will hold), `leader` (the scalar path), `packs` (a pack of followers through a block of
//! steps), `step` (the run in progress and one method per part of a step: broadcast,
//! leader, packs, the safety filter's pass, record) and `report` (the metrics, the output
//! and the engine's report once the last step is done). This file holds what they share:
//! the options, the entry points and what a robot broadcasts.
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
//!
//! With `[safety]` on, the followers step through the filtered pack step
//! ([`crate::safety_pack`]: the barrier certificate's test over the lanes at once, the QP of
//! a lane whose command it changes on the scalar path; the bits of the scalar filtered step
//! [`SafetyStep::step`] lane by lane, which the tests check on whole runs): in blocks of
//! steps checked after them where a block would be exact without the filter
//! (`safe_block`: a block whose check fails runs again step by step), else one step at a
//! time.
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
use crate::safety_pack::{self, PackNeighbours, SafeStep};
use rayon::prelude::*;
use robosync_core::controller::{
    closed_loop_derivative, control, ClosedLoop, Command, Reference, TrackingState,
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

mod leader;
mod packs;
mod plan;
mod report;
mod safe_block;
mod step;

use leader::Leader;
use packs::{filter_counts, safety_view, PackStep};
pub(crate) use plan::{formation_offsets, held_base_of, held_link_of};
pub use plan::{planned_state, PlannedState};
use plan::{LaneRobots, Plan, SafetyPlan, StateCounts};
pub(crate) use report::lane_metrics;
pub use report::{EngineReport, Integrator, NonFinite, PathUse, Phases, SafeBlockCounts};
use safe_block::SafeBlocks;
pub(crate) use step::run_reported_in;
use step::Simulation;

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

/// Robots per task of the per-robot passes of a step on the pool (points ahead, positions).
const ROBOTS_PER_TASK: usize = 4096;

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
        FollowerPath::Packs,
        progress,
    )
}

/// How the followers run the `[realism]` model and the `[safety]` filter: a pack at a time
/// (what every run does), or lane by lane through [`RealismState`] and the scalar filtered
/// step [`SafetyStep::step`] (the references the tests compare the packs with).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum FollowerPath {
    Packs,
    #[cfg_attr(not(test), allow(dead_code))]
    Lanes,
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

#[cfg(test)]
mod realism_tests;
#[cfg(test)]
mod safety_tests;
