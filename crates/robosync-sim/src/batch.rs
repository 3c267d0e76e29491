//! Batched runs: many scenarios — the points of a sweep — stepped together as lanes of one
//! engine run, each with the metrics its own run gives, bit for bit.
//!
//! A sweep point is a whole scenario, but most of what a sweep varies is per robot or per
//! link: gains, link period, channel loss and seed, cipher, start states, even the graph.
//! Points that share the *clock and the path* — `step_s`, the number of steps, the desired
//! trajectory, `metrics.settle_s` and the robot model (wheel geometry and limit) — can run as
//! one batch ([`mismatch`] says which of these two scenarios differ in):
//!
//! * every point keeps its own network ([`SimNetwork`], built from the point's scenario:
//!   its ciphers, channel model and seed, restarts), held frames, formation offsets and
//!   graph, and steps it exactly as [`crate::engine`] does — frames every point's own
//!   `link.period_s`, received, held, opened — at the batch's common step index;
//! * the followers of all points share the follower packs of [`crate::kernel`], lane by
//!   lane, one step at a time (each lane has its own gains, reference and accumulators);
//! * the leaders run on [`crate::staged`]: the trajectory is sampled once per RK4 stage time
//!   for the whole batch, leaders that start alike with the same gains are integrated once
//!   (their runs are the same arithmetic), and distinct leaders are lanes of staged packs.
//!   Blocks of [`CHUNK_STEPS`] steps of the leaders run first; the points then read the
//!   leaders' start state of every step (for their frames and their metrics).
//!
//! With `[realism]` on (the same table for every point of the batch: [`Mismatch::Realism`])
//! every robot is the sampled-data model of [`crate::realism`] instead: the followers step
//! in [`crate::realism_pack`] packs as the engine's do, each lane keyed by its own point's
//! seed and robot; the leaders are lanes of realism packs that read their headings as the
//! engine's scalar leader keeps them ([`Headings::Unit`]), one step at a time, and leaders
//! are shared only by points with the same seed. Frames carry the pose each sender
//! measures, as in the engine.
//!
//! A point whose formation moves (`formation.spin_radps`, `formation.growth_per_s`) moves its
//! own offsets at every step, as the engine does, and its followers' references are set at
//! every step.
//!
//! Scenarios with `[safety]` are not batched ([`batchable`] says why): the filter couples
//! every robot to its neighbours at every step (through its own point's neighbour grid), and
//! each such point runs alone through [`crate::engine::run`]. Nothing in a batch changes a point's
//! arithmetic: every robot's error statistics and energy, the events and the link
//! counters equal those of [`crate::engine::run`] on that point's scenario, which the tests
//! check bit for bit over grids of gains, link periods, losses, seeds and ciphers.
//!
//! A batch returns the metrics and realism reports, not the time series: a sweep does not
//! record rows.
//! [`parts`] splits a large batch into slices of whole packs, one per thread;
//! [`run_batch`] runs them on a pool.

use crate::engine::{
    formation_offsets, frame_of, held_base_of, held_link_of, lane_metrics, Broadcast, RunOptions,
};
use crate::kernel::{self, Block, Pack, TrueReference, LANES};
use crate::network::SimNetwork;
use crate::realism::RealismParams;
use crate::realism_pack::{self, draw_key, Headings, RealismBlock, RealismPack};
use crate::staged::{advance_staged, PackState, StageReferences, StagedBlock};
use rayon::prelude::*;
use robosync_core::controller::{control, Reference, TrackingState};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::trajectory::Trajectory;
use robosync_core::{ControlMode, Digraph, Gains, Heading, Vec2};
use robosync_link::LeaderState;
use robosync_records::{ErrorMetrics, Events, LinkStats, RealismReport, RobotMetrics};
use robosync_scenario::{Scenario, ScenarioError};
use std::ops::Range;

/// Steps of the leaders integrated ahead of the points, per block.
pub const CHUNK_STEPS: usize = 256;

/// Robots per slice below which a batch is not split further across threads (32 two-robot
/// points: four follower packs for one staged pack of leaders).
pub const MIN_PART_ROBOTS: usize = 8 * LANES;

/// What one point of a batch produced: what [`crate::engine::run`] gives for its scenario,
/// without the time series.
#[derive(Clone, Debug, PartialEq)]
pub struct PointOutput {
    /// Per robot, in scenario order.
    pub metrics: Vec<RobotMetrics>,
    /// Summed over the robots.
    pub events: Events,
    /// The point's link counters.
    pub link: LinkStats,
    /// Integration steps.
    pub steps: u64,
    /// With `[realism]`, each robot's drift and limit counters, in scenario order (empty
    /// without).
    pub realism: Vec<RealismReport>,
}

/// Why a scenario is not run in a batch (it runs alone, through [`crate::engine::run`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Unbatched {
    /// `[safety]` is on: the filter couples every robot to its neighbours at every step.
    #[error("[safety] is on (the filter couples every robot to its neighbours at every step)")]
    Safety,
}

/// What two scenarios of one batch must share and these do not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Mismatch {
    /// `step_s` differs.
    #[error("step_s differs")]
    Step,
    /// The number of steps (`duration_s / step_s`) differs.
    #[error("the number of steps (duration_s) differs")]
    Duration,
    /// The desired trajectory differs.
    #[error("the trajectory differs")]
    Trajectory,
    /// `metrics.settle_s` differs.
    #[error("metrics.settle_s differs")]
    Settle,
    /// The robot model (wheel geometry or speed limit) differs.
    #[error("robot_model differs")]
    RobotModel,
    /// The `[realism]` table differs (or is on for one and off for the other).
    #[error("the [realism] table differs")]
    Realism,
}

/// Why a set of scenarios cannot run as one batch, or one of them failed in it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BatchError {
    /// Scenario `index` is not batched.
    #[error("scenario {index} cannot run in a batch: {reason}")]
    Unbatched {
        /// Its position in the batch.
        index: usize,
        /// Why.
        reason: Unbatched,
    },
    /// Scenario `index` differs from the batch's first in something a batch shares.
    #[error("scenario {index} cannot share a batch with scenario 0: {mismatch}")]
    Mismatch {
        /// Its position in the batch.
        index: usize,
        /// What differs.
        mismatch: Mismatch,
    },
    /// Scenario `index` is invalid or its network could not be built.
    #[error("scenario {index}: {source}")]
    Scenario {
        /// Its position in the batch.
        index: usize,
        /// What failed.
        #[source]
        source: ScenarioError,
    },
    /// The thread pool could not be built.
    #[error("cannot start the worker threads: {0}")]
    Threads(String),
}

/// Whether `s` can run in a batch at all.
pub fn batchable(s: &Scenario) -> Result<(), Unbatched> {
    if s.safety.is_some() {
        return Err(Unbatched::Safety);
    }
    Ok(())
}

/// What `a` and `b` differ in that one batch must share (`None`: they can share one, when
/// both are [`batchable`]).
pub fn mismatch(a: &Scenario, b: &Scenario) -> Option<Mismatch> {
    if a.step_s.to_bits() != b.step_s.to_bits() {
        Some(Mismatch::Step)
    } else if a.step_count() != b.step_count() {
        Some(Mismatch::Duration)
    } else if a.trajectory != b.trajectory {
        Some(Mismatch::Trajectory)
    } else if a.metrics.settle_s.to_bits() != b.metrics.settle_s.to_bits() {
        Some(Mismatch::Settle)
    } else if a.robot_model != b.robot_model {
        Some(Mismatch::RobotModel)
    } else if RealismParams::of(a) != RealismParams::of(b) {
        Some(Mismatch::Realism)
    } else {
        None
    }
}

/// Whether `scenarios` can run as one batch, and the first reason why not.
pub fn can_share(scenarios: &[&Scenario]) -> Result<(), BatchError> {
    for (index, s) in scenarios.iter().enumerate() {
        batchable(s).map_err(|reason| BatchError::Unbatched { index, reason })?;
        if let Some(mismatch) = mismatch(scenarios[0], s) {
            return Err(BatchError::Mismatch { index, mismatch });
        }
    }
    Ok(())
}

/// How a set of scenarios runs: in batches, or alone.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Group {
    /// These scenarios (indices, in order) run as one batch.
    Batch(Vec<usize>),
    /// This scenario runs alone, through [`crate::engine::run`].
    Alone {
        /// Its index.
        index: usize,
        /// Why.
        reason: Unbatched,
    },
}

/// Sorts `scenarios` into batches of scenarios that can share one (in order of first
/// appearance, each batch in input order) and those that run alone.
pub fn groups(scenarios: &[&Scenario]) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    let mut batches: Vec<(usize, usize)> = Vec::new(); // (first scenario, index into out)
    for (i, s) in scenarios.iter().enumerate() {
        if let Err(reason) = batchable(s) {
            out.push(Group::Alone { index: i, reason });
            continue;
        }
        match batches
            .iter()
            .find(|&&(first, _)| mismatch(scenarios[first], s).is_none())
        {
            Some(&(_, g)) => {
                if let Group::Batch(v) = &mut out[g] {
                    v.push(i);
                }
            }
            None => {
                batches.push((i, out.len()));
                out.push(Group::Batch(vec![i]));
            }
        }
    }
    out
}

/// Splits a batch into contiguous slices for `threads` threads: about one per thread by
/// robot count (each slice integrates its own leaders, and its followers fill whole packs of
/// [`LANES`] lanes), none smaller than [`MIN_PART_ROBOTS`] robots unless it is the last.
pub fn parts(scenarios: &[&Scenario], threads: usize) -> Vec<Range<usize>> {
    let total: usize = scenarios.iter().map(|s| s.robots.len()).sum();
    let target = total.div_ceil(threads.max(1)).max(MIN_PART_ROBOTS);
    let mut out = Vec::new();
    let (mut start, mut weight) = (0, 0);
    for (i, s) in scenarios.iter().enumerate() {
        weight += s.robots.len();
        if weight >= target {
            out.push(start..i + 1);
            (start, weight) = (i + 1, 0);
        }
    }
    if start < scenarios.len() {
        out.push(start..scenarios.len());
    }
    out
}

/// Runs `scenarios` as one batch on a pool of `options.threads` threads (split by
/// [`parts`]); the outputs are in input order.
pub fn run_batch(
    scenarios: &[Scenario],
    options: &RunOptions,
) -> Result<Vec<PointOutput>, BatchError> {
    let refs: Vec<&Scenario> = scenarios.iter().collect();
    can_share(&refs)?;
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(t) = options.threads {
        builder = builder.num_threads(t.max(1));
    }
    let pool = builder
        .build()
        .map_err(|e| BatchError::Threads(e.to_string()))?;
    let slices = parts(&refs, pool.current_num_threads());
    let outs: Vec<Result<Vec<PointOutput>, BatchError>> = pool.install(|| {
        slices
            .par_iter()
            .map(|r| run_batch_here(&refs[r.clone()], || {}).map_err(|e| shift(e, r.start)))
            .collect()
    });
    let mut all = Vec::with_capacity(refs.len());
    for o in outs {
        all.extend(o?);
    }
    Ok(all)
}

/// An error of a slice starting at `start`, renumbered for the whole batch.
fn shift(e: BatchError, start: usize) -> BatchError {
    match e {
        BatchError::Unbatched { index, reason } => BatchError::Unbatched {
            index: index + start,
            reason,
        },
        BatchError::Mismatch { index, mismatch } => BatchError::Mismatch {
            index: index + start,
            mismatch,
        },
        BatchError::Scenario { index, source } => BatchError::Scenario {
            index: index + start,
            source,
        },
        e => e,
    }
}

/// Runs `scenarios` as one batch on the calling thread; `watch()` is called after every
/// block of [`CHUNK_STEPS`] steps (where a caller that must stop looks at its flag).
pub fn run_batch_here(
    scenarios: &[&Scenario],
    mut watch: impl FnMut(),
) -> Result<Vec<PointOutput>, BatchError> {
    can_share(scenarios)?;
    let Some(first) = scenarios.first() else {
        return Ok(Vec::new());
    };
    let mut b = BatchSim::new(first, scenarios)?;
    let n_steps = first.step_count();
    let mut start = 0;
    while start < n_steps {
        let len = CHUNK_STEPS.min(n_steps - start);
        b.chunk(start, len)?;
        start += len;
        watch();
    }
    Ok(b.finish())
}

/// A scenario field the batch could not use.
fn invalid(index: usize, field: &str, value: String, allowed: String) -> BatchError {
    BatchError::Scenario {
        index,
        source: ScenarioError::Invalid(vec![robosync_scenario::FieldError {
            field: field.into(),
            value,
            allowed,
        }]),
    }
}

/// Where a robot of a point lives: pack and lane.
#[derive(Clone, Copy, Debug)]
struct Slot {
    pack: usize,
    lane: usize,
}

/// One point of the batch: its plan, network and held frames.
struct Point<'a> {
    scenario: &'a Scenario,
    graph: Digraph,
    leader_i: usize,
    /// The staged lane of its leader.
    leader: Slot,
    leader_gains: Gains,
    /// Followers with their lanes in the follower packs.
    followers: Vec<(usize, Slot)>,
    slot_of: Vec<Option<Slot>>,
    held_base: Vec<usize>,
    held_link: Vec<u32>,
    senders: Vec<usize>,
    per_frame: usize,
    /// The step of the next frame.
    next_frame: usize,
    /// Whether some frame was in flight after the last look at the links.
    in_flight: bool,
    ff: bool,
    /// The formation offsets at the current step, moved from `base_offsets` when the
    /// formation moves.
    offsets: Vec<Offset>,
    base_offsets: Vec<Vec2>,
    moving: bool,
    net: SimNetwork,
    held: Vec<Broadcast>,
    outgoing: Vec<LeaderState>,
    /// True positions at the start of the current step.
    pos: Vec<Vec2>,
}

impl Point<'_> {
    /// The reference follower `i` tracks from its held copies (constant between frames), as
    /// the engine builds it.
    fn held_reference(&self, i: usize) -> Reference {
        let base = self.held_base[i];
        let r = neighbor_reference(
            &self.graph,
            i,
            |k, _| self.held[self.held_link[base + k] as usize].as_reference(),
            |j| self.offsets[j],
        )
        .unwrap_or_default();
        Reference {
            acceleration: if self.ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    }

    /// The position reference of follower `i` from the true current positions.
    fn true_reference(&self, i: usize) -> Vec2 {
        neighbor_reference(
            &self.graph,
            i,
            |_, j| Reference {
                position: self.pos[j],
                ..Default::default()
            },
            |j| self.offsets[j],
        )
        .map(|r| r.position)
        .unwrap_or(self.pos[i])
    }
}

/// A batch in progress.
struct BatchSim<'a> {
    first: &'a Scenario,
    points: Vec<Point<'a>>,
    /// Distinct leaders, [`LANES`] per staged pack.
    leaders: Vec<Pack>,
    /// Start states of every step of the current chunk, per staged pack.
    leader_states: Vec<Vec<PackState>>,
    packs: Vec<Pack>,
    references: Vec<StageReferences>,
    /// With `[realism]`: its parameters, the leaders' realism packs (beside `leaders`) and
    /// the followers' (beside `packs`).
    realism: Option<RealismParams>,
    leader_realism: Vec<RealismPack>,
    follower_realism: Vec<RealismPack>,
}

/// The bits that make two leaders' runs the same: gains and start state (with `[realism]`,
/// also the seed and robot index that key the model's draws).
fn leader_key(s: &Scenario) -> Vec<u64> {
    let i = s.leader_index();
    let r = &s.robots[i];
    let g = s.gains_of(i);
    let mut k = vec![
        r.x_m.to_bits(),
        r.y_m.to_bits(),
        r.theta_rad.to_bits(),
        r.xi0_mps[0].to_bits(),
        r.xi0_mps[1].to_bits(),
        g.lambda1.to_bits(),
    ];
    k.extend(g.lambda2.0.iter().flatten().map(|v| v.to_bits()));
    k.extend(g.lambda3.0.iter().flatten().map(|v| v.to_bits()));
    if s.realism.is_on() {
        // The model's draws are keyed by (seed, robot).
        k.extend([s.channel.seed, i as u64]);
    }
    k
}

/// A robot's start state and held desired heading, as the engine sets them.
fn start_state(s: &Scenario, i: usize) -> (TrackingState, Heading) {
    let r = &s.robots[i];
    let xi = Vec2::from(r.xi0_mps);
    (
        TrackingState {
            position: Vec2::new(r.x_m, r.y_m),
            heading: Heading::from_angle(r.theta_rad),
            xi,
        },
        Heading::from_vector(xi).unwrap_or_default(),
    )
}

impl<'a> BatchSim<'a> {
    fn new(first: &'a Scenario, scenarios: &[&'a Scenario]) -> Result<Self, BatchError> {
        let mut keys: Vec<Vec<u64>> = Vec::new();
        let mut leaders: Vec<Pack> = Vec::new();
        let mut packs: Vec<Pack> = Vec::new();
        let mut next_lane = 0usize;
        let mut points = Vec::with_capacity(scenarios.len());
        // The realism draws' key of every leader and follower lane.
        let (mut leader_keys, mut follower_keys) = (Vec::new(), Vec::new());
        for (index, &s) in scenarios.iter().enumerate() {
            // The points of a batch share their trajectory and clock: the whole-run checks
            // of validation are run once, for the first.
            if index == 0 {
                s.validate()
            } else {
                s.validate_like(first)
            }
            .map_err(|source| BatchError::Scenario { index, source })?;
            let graph = s.graph().map_err(|e| BatchError::Scenario {
                index,
                source: ScenarioError::Invalid(vec![e]),
            })?;
            let net = SimNetwork::new(s, &graph).map_err(|e| {
                invalid(index, "link", format!("{:?}", s.link.cipher), e.to_string())
            })?;
            let n = s.robots.len();
            let leader_i = s.leader_index();
            let key = leader_key(s);
            let k = match keys.iter().position(|x| *x == key) {
                Some(k) => k,
                None => {
                    if keys.len() % LANES == 0 {
                        leaders.push(Pack::default());
                    }
                    let k = keys.len();
                    let (st, rd) = start_state(s, leader_i);
                    leaders[k / LANES].set_robot(k % LANES, &st, rd, &s.gains_of(leader_i));
                    keys.push(key);
                    leader_keys.push(draw_key(s.channel.seed, leader_i));
                    k
                }
            };
            let mut slot_of = vec![None; n];
            let mut followers = Vec::with_capacity(n.saturating_sub(1));
            for i in (0..n).filter(|&i| i != leader_i) {
                let slot = Slot {
                    pack: next_lane / LANES,
                    lane: next_lane % LANES,
                };
                next_lane += 1;
                if slot.pack == packs.len() {
                    packs.push(Pack::default());
                }
                let (st, rd) = start_state(s, i);
                packs[slot.pack].set_robot(slot.lane, &st, rd, &s.gains_of(i));
                follower_keys.push(draw_key(s.channel.seed, i));
                slot_of[i] = Some(slot);
                followers.push((i, slot));
            }
            let held_base = held_base_of(&graph, n);
            let held_link = held_link_of(&net, &held_base);
            let base_offsets: Vec<Vec2> = s.robots.iter().map(|r| Vec2::from(r.offset_m)).collect();
            let mut offsets = vec![Offset::default(); n];
            formation_offsets(&base_offsets, &s.formation, 0.0, &mut offsets);
            let senders = (0..n).filter(|&j| graph.out_degree(j) > 0).collect();
            let pos = (0..n).map(|i| start_state(s, i).0.position).collect();
            let outgoing = LeaderState {
                position: [0.0; 2],
                velocity: [0.0; 2],
                acceleration: None,
            };
            points.push(Point {
                scenario: s,
                leader_i,
                leader: Slot {
                    pack: k / LANES,
                    lane: k % LANES,
                },
                leader_gains: s.gains_of(leader_i),
                followers,
                slot_of,
                held_base,
                held_link,
                senders,
                per_frame: s.steps_per_frame(),
                next_frame: 0,
                in_flight: false,
                ff: s.follower.mode == ControlMode::Feedforward,
                offsets,
                moving: s.formation.is_moving(),
                base_offsets,
                held: vec![Broadcast::default(); net.len()],
                outgoing: vec![outgoing; n],
                pos,
                net,
                graph,
            });
        }
        let realism = RealismParams::of(first);
        let realism_packs = |packs: &[Pack], keys: &[u64], headings| -> Vec<RealismPack> {
            let Some(params) = &realism else {
                return Vec::new();
            };
            packs
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let lane_key = |l: usize| keys.get(k * LANES + l).copied().unwrap_or(0);
                    RealismPack::keyed(params, p, std::array::from_fn(lane_key), headings)
                })
                .collect()
        };
        Ok(BatchSim {
            first,
            // The realism leaders step one step at a time beside the points.
            leader_states: if realism.is_some() {
                Vec::new()
            } else {
                vec![vec![PackState::default(); CHUNK_STEPS]; leaders.len()]
            },
            leader_realism: realism_packs(&leaders, &leader_keys, Headings::Unit),
            follower_realism: realism_packs(&packs, &follower_keys, Headings::Renormalised),
            realism,
            leaders,
            packs,
            points,
            references: Vec::with_capacity(CHUNK_STEPS),
        })
    }

    /// Steps `start .. start + len`: the leaders first, then every point step by step.
    fn chunk(&mut self, start: usize, len: usize) -> Result<(), BatchError> {
        let s0 = self.first;
        let dt = s0.step_s;
        let drive = s0
            .robot_model
            .max_wheel_speed_radps
            .map(|_| s0.robot_model.drive());
        let energy_drive = s0.robot_model.drive();
        self.references.clear();
        self.references.extend(
            (start..start + len).map(|k| StageReferences::of(&s0.trajectory, k as f64 * dt, dt)),
        );
        let block = StagedBlock {
            references: &self.references,
            first_step: start,
            dt,
            settle_s: s0.metrics.settle_s,
            drive: drive.as_ref(),
            energy_drive: &energy_drive,
        };
        if self.realism.is_none() {
            for (p, states) in self.leaders.iter_mut().zip(&mut self.leader_states) {
                advance_staged(p, &block, states);
            }
        }
        for s in 0..len {
            let k = start + s;
            let t = k as f64 * dt;
            for (index, pt) in self.points.iter_mut().enumerate() {
                if pt.moving && k > 0 {
                    let motion = &pt.scenario.formation;
                    formation_offsets(&pt.base_offsets, motion, t, &mut pt.offsets);
                }
                let leader = match &self.realism {
                    None => LeaderView::Staged(&self.leader_states[pt.leader.pack][s]),
                    Some(params) => LeaderView::Realism {
                        pack: &self.leaders[pt.leader.pack],
                        model: &self.leader_realism[pt.leader.pack],
                        params,
                    },
                };
                pt.pos[pt.leader_i] = leader.position(pt.leader.lane);
                for &(i, sl) in &pt.followers {
                    pt.pos[i] = self.packs[sl.pack].position(sl.lane);
                }
                let sends = k == pt.next_frame;
                if sends {
                    let followers = Followers {
                        packs: &self.packs,
                        realism: self
                            .realism
                            .as_ref()
                            .map(|p| (p, &self.follower_realism[..])),
                    };
                    broadcast(pt, &followers, &leader, &self.references[s].start, k, t)
                        .map_err(|e| invalid(index, "link.restarts", format!("t = {t} s"), e))?;
                    pt.next_frame += pt.per_frame;
                }
                let mut got = k == 0;
                // With nothing in flight nothing can arrive before the next send: the
                // engine's look at the links would find nothing.
                if sends || pt.in_flight {
                    let (held, net) = (&mut pt.held, &mut pt.net);
                    net.receive_links(t, |e, st| {
                        held[e] = Broadcast::from_state(st);
                        got = true;
                    });
                    pt.in_flight = net.in_flight();
                }
                for &(i, sl) in &pt.followers {
                    // Moving offsets move the held reference between frames too.
                    if got || pt.moving {
                        let r = pt.held_reference(i);
                        self.packs[sl.pack].set_reference(sl.lane, &r);
                    }
                    let tr = pt.true_reference(i);
                    self.packs[sl.pack].set_true(sl.lane, tr);
                }
            }
            if let Some(params) = &self.realism {
                // The engine's order: the leader, then the followers (neither reads the
                // other within a step).
                let block = RealismBlock {
                    params,
                    dt,
                    step: k as u64,
                    settled: t >= s0.metrics.settle_s,
                    energy_drive: &energy_drive,
                };
                let reference = &self.references[s].start;
                for (p, rp) in self.leaders.iter_mut().zip(&mut self.leader_realism) {
                    for l in 0..LANES {
                        p.set_reference(l, reference);
                        p.set_true(l, reference.position);
                    }
                    realism_pack::step(p, rp, &block);
                }
                for (p, rp) in self.packs.iter_mut().zip(&mut self.follower_realism) {
                    realism_pack::step(p, rp, &block);
                }
                continue;
            }
            let block = Block {
                steps: 1,
                first_step: k,
                dt,
                settle_s: s0.metrics.settle_s,
                truth: TrueReference::PerLane,
                drive: drive.as_ref(),
                energy_drive: &energy_drive,
            };
            for p in &mut self.packs {
                kernel::advance(p, &block);
            }
        }
        Ok(())
    }

    /// The final instant's errors and every point's metrics.
    fn finish(mut self) -> Vec<PointOutput> {
        let s0 = self.first;
        let n_steps = s0.step_count();
        let t_end = n_steps as f64 * s0.step_s;
        let settled_end = t_end >= s0.metrics.settle_s;
        let count = n_steps as u64 + 1;
        let end = s0.trajectory.sample(t_end).position;
        // Each distinct leader's metrics, once.
        let mut leader_out: Vec<(ErrorMetrics, f64, Events)> = Vec::new();
        for p in &mut self.leaders {
            for l in 0..LANES {
                let e2 = (p.position(l) - end).norm_sq();
                let mut events = Events::default();
                let (errors, energy) = lane_metrics(p, l, e2, settled_end, count, &mut events);
                leader_out.push((errors, energy, events));
            }
        }
        let mut outs = Vec::with_capacity(self.points.len());
        for mut pt in std::mem::take(&mut self.points) {
            let motion = pt.scenario.formation;
            formation_offsets(&pt.base_offsets, &motion, t_end, &mut pt.offsets);
            let lp = &self.leaders[pt.leader.pack];
            pt.pos[pt.leader_i] = lp.position(pt.leader.lane);
            for &(i, sl) in &pt.followers {
                pt.pos[i] = self.packs[sl.pack].position(sl.lane);
            }
            let (lerr, lenergy, levents) = leader_out[pt.leader.pack * LANES + pt.leader.lane];
            let mut events = levents;
            let mut metrics = Vec::with_capacity(pt.scenario.robots.len());
            let realism = if self.realism.is_some() {
                let report = |i: usize| match pt.slot_of[i] {
                    None => self.leader_realism[pt.leader.pack].report(pt.leader.lane),
                    Some(sl) => self.follower_realism[sl.pack].report(sl.lane),
                };
                (0..pt.scenario.robots.len()).map(report).collect()
            } else {
                Vec::new()
            };
            for (i, cfg) in pt.scenario.robots.iter().enumerate() {
                let (errors, energy) = match pt.slot_of[i] {
                    None => (lerr, lenergy),
                    Some(sl) => {
                        let e2 = (pt.pos[i] - pt.true_reference(i)).norm_sq();
                        let p = &mut self.packs[sl.pack];
                        lane_metrics(p, sl.lane, e2, settled_end, count, &mut events)
                    }
                };
                metrics.push(RobotMetrics {
                    id: cfg.id.clone(),
                    role: cfg.role,
                    errors,
                    energy_rad2_per_s: energy,
                });
            }
            pt.net.finish();
            outs.push(PointOutput {
                metrics,
                events,
                link: std::mem::take(&mut pt.net.stats),
                steps: n_steps as u64,
                realism,
            });
        }
        outs
    }
}

/// The leader of a point at the start of a step, as a sender reads it.
enum LeaderView<'x> {
    /// Its staged start state (the ideal leader: no `[realism]`).
    Staged(&'x PackState),
    /// Its realism pack, stepped one step at a time.
    Realism {
        pack: &'x Pack,
        model: &'x RealismPack,
        params: &'x RealismParams,
    },
}

impl LeaderView<'_> {
    /// The true position of lane `l`.
    fn position(&self, l: usize) -> Vec2 {
        match self {
            LeaderView::Staged(ls) => ls.position(l),
            LeaderView::Realism { pack, .. } => pack.position(l),
        }
    }

    /// What lane `l` sends from: position, heading vector and ξ — measured with
    /// `[realism]`, as the engine's leader sends.
    fn sensed(&self, l: usize, step: u64) -> (Vec2, Vec2, Vec2) {
        match self {
            LeaderView::Staged(ls) => (
                ls.position(l),
                Vec2::new(ls.rx[l], ls.ry[l]),
                Vec2::new(ls.xix[l], ls.xiy[l]),
            ),
            LeaderView::Realism {
                pack,
                model,
                params,
            } => model.measured_in(params, pack, l, step),
        }
    }
}

/// The follower packs as a sender reads them (with their realism packs under `[realism]`).
struct Followers<'x> {
    packs: &'x [Pack],
    realism: Option<(&'x RealismParams, &'x [RealismPack])>,
}

/// Every sender of `pt` samples its state at step `k` (the leader from `leader`, against
/// the trajectory sample `start`) and seals it on its links, as the engine's broadcast does
/// (with `[realism]` every sender sends the pose it measures). The leader's held desired
/// heading is not needed: what a frame carries (position, ν r, ξ̇) does not depend on it.
fn broadcast(
    pt: &mut Point<'_>,
    followers: &Followers<'_>,
    leader: &LeaderView<'_>,
    start: &Reference,
    k: usize,
    t: f64,
) -> Result<(), String> {
    let k_frame = (k / pt.per_frame) as u64;
    for &j in &pt.senders {
        let (position, r, c) = match pt.slot_of[j] {
            None => {
                let (position, r, xi) = leader.sensed(pt.leader.lane, k as u64);
                let c = control(&pt.leader_gains, position, r, xi, start, Heading::default());
                (position, r, c)
            }
            Some(sl) => {
                let p = &followers.packs[sl.pack];
                let st = p.state(sl.lane);
                let (position, r, xi) = match followers.realism {
                    None => (st.position, st.heading.vector(), st.xi),
                    Some((params, models)) => {
                        models[sl.pack].measured(params, sl.lane, &st, k as u64)
                    }
                };
                let reference = pt.held_reference(j);
                let c = control(
                    &p.gains(sl.lane),
                    position,
                    r,
                    xi,
                    &reference,
                    p.last_rd(sl.lane),
                );
                (position, r, c)
            }
        };
        pt.outgoing[j] = frame_of(position, r, &c, pt.ff);
        pt.net
            .record_plain(j, k_frame, pt.outgoing[j].to_values().0);
    }
    pt.net.run_events(t).map_err(|e| e.to_string())?;
    pt.net.send_frame(&pt.outgoing, t);
    Ok(())
}
