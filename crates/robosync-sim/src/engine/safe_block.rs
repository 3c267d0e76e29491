//! Blocks of steps with `[safety]`: the followers integrate a whole block with the pairs
//! between them left out of the filter, then the block is checked; where it cannot be shown
//! that the filter would have let every command through, the block runs again step by step.
//!
//! The filter couples every follower to its neighbours at every step, so a filtered fleet
//! steps one step at a time: a grid query per robot and step, then the packs. Yet a fleet
//! mostly moves far from every constraint, and there the filter changes nothing but the
//! speed limit. A block of a star on an ideal channel with fixed offsets (what makes a block
//! exact without `[safety]`, [`Plan::blocked`]) therefore runs in three passes:
//!
//! 1. **The leader** through the block (it keeps to its path: it has no neighbours), its
//!    point ahead, heading and the velocity of its point ahead kept per step.
//! 2. **Every pack** through the block ([`safety_pack::block_step`]) with the filter on its
//!    walls, the speed limit and the leader (the whole pair), and no yielding neighbour.
//!    Each step keeps, per lane, the point ahead and the centre at the step's start, the
//!    first stage's velocity of the point ahead, and how far the later stages moved both;
//!    a summary of the block per lane bounds them all. A lane whose command a wall or the
//!    leader might break (a negative rounded slack) would need the QP: the attempt ends.
//! 3. **The check**, per follower and step. Its neighbours are the robots whose points ahead
//!    are within the sensing radius; they are among its candidates, the robots within the
//!    sensing radius plus twice a skin of a grid over the points at the block's start, as
//!    long as no point moved farther than the skin (else the block fails and the skin
//!    doubles). A candidate whose constraint the summaries settle for the whole block
//!    ([`pair_holds`]) is not read step by step; for the others, the constraint's slack at
//!    each step's start, then the bound of [`still_holds`] for the stages' moves, must leave
//!    the allowance of the packs' own test. Then every stage's command passes every
//!    constraint in the step-by-step filter, which therefore leaves the commands as this
//!    block did, bit for bit. The same pass takes the closest pair of every step (the pairs
//!    [`crate::safety::CollisionMeter`] measures), skipping pairs that stay beyond what the
//!    meter would record ([`crate::safety::CollisionMeter::floor_sq`]).
//!
//! Passes 2 and 3 run together per task of [`SAFE_PACKS_PER_TASK`] packs: the task's traces
//! stay in the core's cache between its steps and the check of its followers whose
//! candidates are all in the task. The others (a task's edges) are checked after every task,
//! from copies of their traces and their candidates' (a candidate in another task is itself
//! such a follower: candidates are mutual).
//!
//! When the check fails (or a NaN appears anywhere), the packs go back to the block's start
//! and the block runs step by step, reading the leader's kept steps; the next blocks then
//! wait for a while (doubling while they keep failing) before trying again. Either way the
//! bits are those of the step-by-step run.

use super::step::per_robot;
use super::*;
use crate::safety_pack::still_holds;

/// Most steps of one block with `[safety]` (each follower keeps a [`RobotTrace`] of them).
pub(super) const SAFE_BLOCK_STEPS: usize = 32;

/// Steps run one at a time after the first failed block; the wait doubles while blocks keep
/// failing, up to [`MAX_WAIT_STEPS`], and starts again from here after one that held.
const FIRST_WAIT_STEPS: usize = 8;
const MAX_WAIT_STEPS: usize = 2048;

/// One follower through a block, step by step: what the check reads.
#[derive(Clone, Copy, Debug)]
pub(super) struct RobotTrace {
    /// The point ahead at each step's start (`p + l r`, as the step-by-step grid has it).
    ax: Steps,
    ay: Steps,
    /// The centre at each step's start.
    cx: Steps,
    cy: Steps,
    /// The first stage's velocity of the point ahead.
    ux: Steps,
    uy: Steps,
    /// How far any stage's point ahead was from `(ax, ay)` and its velocity from `(ux, uy)`
    /// (`|x| + |y|`).
    dm: Steps,
    du: Steps,
}

/// One follower over a whole block, what the check reads of every candidate (a pair whose
/// constraint and meter these settle reads no step of it).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Summary {
    /// The farthest the point ahead and the centre got from where they were at the block's
    /// start, the fastest any stage's point ahead moved, and the farthest a stage's point
    /// ahead was from the step's (`|x| + |y|`; NaN when one was).
    moved: f64,
    centre_moved: f64,
    speed: f64,
    stage_moved: f64,
    /// The centre at the block's start.
    cx: f64,
    cy: f64,
}

/// One value per step of a block.
type Steps = [f64; SAFE_BLOCK_STEPS];

impl Default for RobotTrace {
    fn default() -> Self {
        let z = [0.0; SAFE_BLOCK_STEPS];
        RobotTrace {
            ax: z,
            ay: z,
            cx: z,
            cy: z,
            ux: z,
            uy: z,
            dm: z,
            du: z,
        }
    }
}

/// The leader through a block, step by step.
#[derive(Clone, Debug, Default)]
pub(super) struct LeaderSteps {
    /// Its point ahead and heading at each step's start.
    pub(super) ahead: Vec<Vec2>,
    pub(super) heading: Vec<Vec2>,
    /// The velocity of its point ahead over each step (its first-stage command).
    pub(super) velocity: Vec<Vec2>,
}

impl LeaderSteps {
    pub(super) fn clear(&mut self) {
        self.ahead.clear();
        self.heading.clear();
        self.velocity.clear();
    }
}

/// The state of blocks with `[safety]` from block to block.
#[derive(Debug, Default)]
pub(super) struct SafeBlocks {
    /// The packs at the block's start.
    snapshot: Vec<Pack>,
    /// The steps of the followers checked after every task and of their candidates, per task
    /// (reused from block to block; `kept_at[pack * LANES + lane]` says where in its task's
    /// list, `u32::MAX`: not kept), and every follower's summary.
    kept: Vec<Vec<RobotTrace>>,
    kept_at: Vec<u32>,
    summaries: Vec<Summary>,
    /// The leader over the block.
    pub(super) leader: LeaderSteps,
    /// Every robot's point ahead at the block's start, and the grid of candidates over them.
    points: Vec<Vec2>,
    grid: NeighbourGrid,
    /// What the grid's cells add to the sensing radius on each side.
    skin_m: f64,
    /// Steps still to run one at a time, and the wait after the next failure.
    wait: usize,
    next_wait: usize,
    /// Blocks that held, and blocks run again step by step.
    pub(super) held: u64,
    pub(super) steps_held: u64,
    pub(super) replayed: u64,
}

/// The most the blocks with `[safety]` of a run of `robots` robots in `packs` packs hold:
/// every robot's point ahead and summary, a snapshot of every pack, and a trace kept for
/// every follower (the bound: a task keeps only those checked after every task and their
/// candidates, on a line a few per task).
pub(super) fn state_bytes(robots: usize, packs: usize) -> usize {
    use std::mem::size_of;
    robots * (size_of::<Vec2>() + size_of::<Summary>() + size_of::<u32>())
        + packs * (size_of::<Pack>() + LANES * size_of::<RobotTrace>())
}

impl SafeBlocks {
    /// How many steps of the `len` the plan allows the next block has (1: a single step).
    pub(super) fn admit(&mut self, len: usize) -> usize {
        if self.wait > 0 {
            self.wait -= 1;
            return 1;
        }
        len.min(SAFE_BLOCK_STEPS)
    }
}

/// What one task of packs found in pass 2: the farthest a point ahead moved, or that a lane
/// needed the QP.
#[derive(Clone, Copy, Debug)]
struct Moves {
    needs_qp: bool,
    farthest: f64,
}

impl Moves {
    const NONE: Moves = Moves {
        needs_qp: false,
        farthest: 0.0,
    };

    fn and(self, o: Moves) -> Moves {
        Moves {
            needs_qp: self.needs_qp | o.needs_qp,
            farthest: largest(self.farthest, o.farthest),
        }
    }
}

/// What pass 2 of a pack reads besides the pack: the plan, the held frames and offsets,
/// the block's first step and its time, the leader over the block and its path.
struct BlockInputs<'s, 'a> {
    plan: &'s Plan<'a>,
    held: &'s [Broadcast],
    offsets: &'s [Offset],
    step: usize,
    t: f64,
    leader: &'s LeaderSteps,
    leader_path: &'s [Vec2],
}

impl BlockInputs<'_, '_> {
    /// Pass 2 for one pack: the block's steps with the leader as its lanes' only neighbour,
    /// each lane's trace kept in `trace` (one per lane) and its summary in `summaries`.
    fn pack(
        &self,
        p: &mut Pack,
        lanes: &LaneRobots,
        out: (&mut [RobotTrace], &mut [Summary]),
    ) -> Moves {
        match InstructionSet::detected() {
            #[cfg(target_arch = "x86_64")]
            InstructionSet::Avx2 | InstructionSet::Avx512f => {
                // SAFETY: the CPU has been checked to support AVX2.
                #[allow(unsafe_code)]
                unsafe {
                    self.pack_avx2(p, lanes, out)
                }
            }
            _ => self.pack_any(p, lanes, out),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn pack_avx2(
        &self,
        p: &mut Pack,
        lanes: &LaneRobots,
        out: (&mut [RobotTrace], &mut [Summary]),
    ) -> Moves {
        self.pack_any(p, lanes, out)
    }

    #[inline(always)]
    fn pack_any(
        &self,
        p: &mut Pack,
        lanes: &LaneRobots,
        (trace, summaries): (&mut [RobotTrace], &mut [Summary]),
    ) -> Moves {
        let plan = self.plan;
        let Some(sp) = plan.safety else {
            return Moves::NONE;
        };
        let la = sp.params.look_ahead_m;
        if !plan.held_fixed(self.step) {
            for (l, i) in lanes.iter().enumerate() {
                if let Some(i) = *i {
                    p.set_reference(l, &plan.held_reference(i, self.held, self.offsets, self.t));
                }
            }
        }
        let leader_offset = self.offsets[plan.leader_i].position;
        let steps = self.leader.ahead.len();
        let r2 = sp.sensing_m * sp.sensing_m;
        let used = lanes.map(|i| i.is_some());
        let own = lanes.map(|i| i.map(|i| self.offsets[i].position));
        for k in 0..steps {
            // Plan::star_base with the leader where it was at this step.
            let base = Vec2::ZERO + (self.leader_path[k] - leader_offset);
            for (l, own) in own.iter().enumerate() {
                if let Some(own) = *own {
                    p.set_true(l, base * 1.0 + own);
                }
            }
            let (mut ax, mut ay) = ([0.0; LANES], [0.0; LANES]);
            for (l, tr) in trace.iter_mut().enumerate() {
                let c = Vec2::new(p.px[l], p.py[l]);
                let a = point_ahead(c, Vec2::new(p.rx[l], p.ry[l]), la);
                (ax[l], ay[l]) = (a.x, a.y);
                (tr.cx[k], tr.cy[k], tr.ax[k], tr.ay[k]) = (c.x, c.y, a.x, a.y);
            }
            let (leader_ahead, leader_velocity) = (self.leader.ahead[k], self.leader.velocity[k]);
            let near = std::array::from_fn(|l| {
                lanes[l].is_some() && (leader_ahead - Vec2::new(ax[l], ay[l])).norm_sq() < r2
            });
            let step = SafeStep {
                params: sp.active.then_some(&sp.params),
                dt: plan.dt,
                settled: (self.step + k) as f64 * plan.dt >= plan.settle,
                drive: plan.drive.as_ref(),
                energy_drive: &plan.energy_drive,
            };
            let lanes = safety_pack::BlockLanes {
                leader: (leader_ahead, leader_velocity),
                near_leader: near,
                used,
            };
            let moves = safety_pack::block_step(p, &step, &sp.params, &lanes);
            if moves.needs_qp {
                return Moves {
                    needs_qp: true,
                    farthest: 0.0,
                };
            }
            for (l, tr) in trace.iter_mut().enumerate() {
                let dm = (moves.m1x[l] - ax[l]).abs() + (moves.m1y[l] - ay[l]).abs() + moves.dm[l];
                (tr.ux[k], tr.uy[k], tr.du[k], tr.dm[k]) =
                    (moves.u1x[l], moves.u1y[l], moves.du[l], dm);
            }
        }
        // The farthest any lane's point ahead got from where it was at the start.
        let mut farthest = 0.0f64;
        for ((tr, sm), i) in trace.iter().zip(summaries).zip(lanes) {
            *sm = tr.summary(steps);
            if i.is_some() {
                farthest = largest(farthest, sm.moved);
            }
        }
        Moves {
            needs_qp: false,
            farthest,
        }
    }
}

impl RobotTrace {
    /// The summary of the block's first `n` steps.
    #[inline(always)]
    fn summary(&self, n: usize) -> Summary {
        let (mut speed, mut stage_moved) = (0.0f64, 0.0f64);
        for k in 0..n {
            speed = largest(speed, self.ux[k].abs() + self.uy[k].abs() + self.du[k]);
            stage_moved = largest(stage_moved, self.dm[k]);
        }
        Summary {
            moved: farthest_of(&self.ax[..n], &self.ay[..n]),
            centre_moved: farthest_of(&self.cx[..n], &self.cy[..n]),
            speed,
            stage_moved,
            cx: self.cx[0],
            cy: self.cy[0],
        }
    }
}

/// The larger of `a` and `b`, neither negative, NaN when either is (their sum is NaN exactly
/// then): selects, so that loops of it stay vector code.
#[inline(always)]
fn largest(a: f64, b: f64) -> f64 {
    if (a + b).is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// The farthest the points `(x[k], y[k])` get from the first (`|x| + |y|`; NaN when one is).
fn farthest_of(x: &[f64], y: &[f64]) -> f64 {
    let (x0, y0) = (x[0], y[0]);
    x.iter().zip(y).fold(0.0f64, |m, (&x, &y)| {
        largest(m, (x - x0).abs() + (y - y0).abs())
    })
}

/// What the check of one task of packs found: whether every constraint held, and the
/// closest pair of each step.
struct Checked {
    held: bool,
    closest_sq: [f64; SAFE_BLOCK_STEPS],
}

impl Checked {
    fn new() -> Self {
        Checked {
            held: true,
            closest_sq: [f64::INFINITY; SAFE_BLOCK_STEPS],
        }
    }

    fn and(mut self, o: Checked) -> Checked {
        self.held &= o.held;
        for (a, b) in self.closest_sq.iter_mut().zip(o.closest_sq) {
            *a = a.min(b);
        }
        self
    }
}

/// Pass 3's inputs: the traces, the leader, the candidates.
struct CheckInputs<'s> {
    plan: &'s Plan<'s>,
    steps: usize,
    /// The leader's point ahead and centre at each step's start, and its summary.
    leader: (&'s RobotTrace, &'s Summary),
    grid: &'s NeighbourGrid,
    points: &'s [Vec2],
    /// The candidates' radius (the grid's cell).
    reach_m: f64,
    /// A pair farther apart than this (squared) at every step changes nothing the meter
    /// records ([`CollisionMeter::floor_sq`]).
    meter_floor_sq: f64,
}

/// One candidate `o` of robot `me` over the block's `n` steps: where it is a neighbour
/// (its point ahead within the sensing radius, `r2` its square), this robot's constraint
/// with it (`YIELDS`: it yields, so this robot takes half of the pair; `(g, rr)` the gain and
/// the squared safety radius) into the least slack and the farthest reach of each step, and
/// its centre's distance (`METER`: a pair the meter counts) into the closest.
#[inline(always)]
fn pair<const YIELDS: bool, const METER: bool>(
    me: &RobotTrace,
    o: &RobotTrace,
    n: usize,
    (g, rr, r2): (f64, f64, f64),
    (nan, slack, reach_sq, closest): (&mut u64, &mut Steps, &mut Steps, &mut Steps),
) {
    for k in 0..n {
        // PackNeighbours::gather's test.
        let (dx, dy) = (o.ax[k] - me.ax[k], o.ay[k] - me.ay[k]);
        let d2 = dx * dx + dy * dy;
        let within = d2 < r2;
        *nan |= u64::from(d2.is_nan());
        if YIELDS {
            // This robot's half of the pair at the step's start: γ (|d|² − R²)/2 +
            // 2 (a − b)·u, the slack of the packs' test.
            let f = g * (d2 - rr) * 0.5 + 2.0 * -(dx * me.ux[k] + dy * me.uy[k]);
            *nan |= u64::from(within & f.is_nan());
            let f = if within { f } else { f64::INFINITY };
            slack[k] = if f < slack[k] { f } else { slack[k] };
            let d2 = if within { d2 } else { 0.0 };
            reach_sq[k] = if d2 > reach_sq[k] { d2 } else { reach_sq[k] };
        }
        if METER {
            let (ex, ey) = (o.cx[k] - me.cx[k], o.cy[k] - me.cy[k]);
            let e2 = ex * ex + ey * ey;
            *nan |= u64::from(within & e2.is_nan());
            let e2 = if within { e2 } else { f64::INFINITY };
            closest[k] = if e2 < closest[k] { e2 } else { closest[k] };
        }
    }
}

/// Whether robot `me`'s constraint with `o` (their points ahead `d0` apart at the block's
/// start; `(g, rr)` the gain and the squared safety radius) holds at every stage of every
/// step whatever the step's details: no stage's point ahead gets nearer to `o`'s than
/// `d = d0 − ` both points' moves `−` the stages' (`|x| + |y|`, no shorter than the
/// length), no stage moves it faster than `U`, and `F = γ (|d|² − R²)/2 + 2 d·u ≥
/// γ (d² − R²)/2 − 2 d U`, which grows with `d` beyond `2U/γ`, leaves the allowance of
/// [`still_holds`] (false when unsure, a NaN included).
#[inline(always)]
fn pair_holds(me: &Summary, o: &Summary, d0: f64, (g, rr): (f64, f64)) -> bool {
    let spread = me.moved + o.moved + me.stage_moved;
    let (lo, hi) = (d0 * (1.0 - 1e-12) - spread, d0 * (1.0 + 1e-12) + spread);
    let u = me.speed;
    let f = g * (lo * lo - rr) * 0.5 - 2.0 * lo * u;
    let allowance = 1e-9 * (1.0 + g * hi * hi + 2.0 * hi * u);
    lo > 0.0 && g * lo >= 2.0 * u && f >= allowance
}

impl CheckInputs<'_> {
    /// The check of robot `i` (its trace at `slot`) over the block, into `out` (`cands`:
    /// scratch), reading the traces and summaries of `view`; false (and nothing checked)
    /// when one of its candidates is not in the view.
    fn robot(
        &self,
        view: &View<'_>,
        i: usize,
        slot: usize,
        cands: &mut Vec<(usize, u32)>,
        out: &mut Checked,
    ) -> bool {
        match InstructionSet::detected() {
            #[cfg(target_arch = "x86_64")]
            InstructionSet::Avx2 | InstructionSet::Avx512f => {
                // SAFETY: the CPU has been checked to support AVX2.
                #[allow(unsafe_code)]
                unsafe {
                    self.robot_avx2(view, i, slot, cands, out)
                }
            }
            _ => self.robot_any(view, i, slot, cands, out),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn robot_avx2(
        &self,
        view: &View<'_>,
        i: usize,
        slot: usize,
        cands: &mut Vec<(usize, u32)>,
        out: &mut Checked,
    ) -> bool {
        self.robot_any(view, i, slot, cands, out)
    }

    #[inline(always)]
    fn robot_any(
        &self,
        view: &View<'_>,
        i: usize,
        slot: usize,
        cands: &mut Vec<(usize, u32)>,
        out: &mut Checked,
    ) -> bool {
        let plan = self.plan;
        let Some(sp) = plan.safety else { return true };
        if !self.candidates(view, i, cands) {
            return false;
        }
        let p = &sp.params;
        let (g, rr) = (p.gain_per_s, p.radius_m * p.radius_m);
        let r2 = sp.sensing_m * sp.sensing_m;
        let n = self.steps;
        let Some(me) = view.trace(slot - view.base) else {
            return false;
        };
        let mut slack = [f64::INFINITY; SAFE_BLOCK_STEPS];
        let mut reach_sq = [0.0f64; SAFE_BLOCK_STEPS];
        let mut closest = [f64::INFINITY; SAFE_BLOCK_STEPS];
        // Steps where something was not a number (the check then fails).
        let mut nan = 0u64;
        let me_a0 = self.points[i];
        let sm = &view.summaries[slot - view.base];
        for &(at, j) in cands.iter() {
            let (so, leader) = match at {
                usize::MAX => (self.leader.1, true),
                at => (&view.summaries[at], false),
            };
            // The leader's constraints were checked in the block; the others' unless no
            // stage of any step can come near them ([`pair_holds`]).
            let d0 = (self.points[j as usize] - me_a0).norm_sq().sqrt();
            let yields = sp.active && !leader && !pair_holds(sm, so, d0, (g, rr));
            // The meter's pairs: with a robot of higher index, and the leader; unless the
            // pair stays beyond what the meter would record.
            let counted = leader || j as usize > i;
            let e0 = (Vec2::new(so.cx, so.cy) - Vec2::new(sm.cx, sm.cy))
                .norm_sq()
                .sqrt();
            let elo = e0 * (1.0 - 1e-12) - sm.centre_moved - so.centre_moved;
            let far = elo > 0.0 && elo * elo >= self.meter_floor_sq * (1.0 + 1e-12);
            let metered = counted && !far;
            if !(yields || metered) {
                continue;
            }
            let o = match (leader, view.trace(at)) {
                (true, _) => self.leader.0,
                (false, Some(o)) => o,
                // Not kept (cannot happen: candidates are mutual): the check fails.
                (false, None) => return false,
            };
            let k3 = (g, rr, r2);
            let acc = (&mut nan, &mut slack, &mut reach_sq, &mut closest);
            match (yields, metered) {
                (true, true) => pair::<true, true>(me, o, n, k3, acc),
                (true, false) => pair::<true, false>(me, o, n, k3, acc),
                (false, true) => pair::<false, true>(me, o, n, k3, acc),
                (false, false) => unreachable!("skipped above"),
            }
        }
        // A NaN in a summary: some step had one (not every pair above reads the steps).
        nan |= u64::from((sm.moved + sm.centre_moved + sm.speed + sm.stage_moved).is_nan());
        let mut broken = nan != 0;
        if sp.active {
            for k in 0..n {
                let u1 = me.ux[k].abs() + me.uy[k].abs();
                let moved = (me.dm[k], me.du[k]);
                broken |= !still_holds(slack[k], reach_sq[k], g, u1, moved);
            }
        }
        out.held &= !broken;
        for (a, &b) in out.closest_sq[..n].iter_mut().zip(&closest[..n]) {
            *a = a.min(b);
        }
        true
    }

    /// Robot `i`'s candidates into `cands`, as places in `view` (`usize::MAX`: the leader)
    /// and robots; false when one is not in the view.
    fn candidates(&self, view: &View<'_>, i: usize, cands: &mut Vec<(usize, u32)>) -> bool {
        let plan = self.plan;
        let (lo, hi) = (view.base, view.base + view.summaries.len());
        let mut inside = true;
        cands.clear();
        self.grid
            .for_each_within(self.points, i, self.reach_m, |j, _| {
                let at = match plan.slot_of[j] {
                    Some(s) => {
                        let at = s.pack * LANES + s.lane;
                        inside &= (lo..hi).contains(&at);
                        at.wrapping_sub(lo)
                    }
                    None => usize::MAX,
                };
                cands.push((at, j as u32));
            });
        inside
    }
}

/// The traces and summaries of the followers in `base..base + summaries.len()`: a task's
/// traces, or those kept for after every task.
struct View<'v> {
    base: usize,
    traces: Traces<'v>,
    summaries: &'v [Summary],
}

enum Traces<'v> {
    Task(&'v [RobotTrace]),
    /// Every task's kept traces, `per_task` followers a task.
    Kept {
        at: &'v [u32],
        kept: &'v [Vec<RobotTrace>],
        per_task: usize,
    },
}

impl View<'_> {
    /// The trace of the follower `rel` places after `base`, when the view has it.
    fn trace(&self, rel: usize) -> Option<&RobotTrace> {
        match self.traces {
            Traces::Task(t) => t.get(rel),
            Traces::Kept { at, kept, per_task } => {
                kept.get(rel / per_task)?.get(*at.get(rel)? as usize)
            }
        }
    }
}

/// Followers' packs per task of a block: their traces (about 2 kB a follower) stay in the
/// core's cache between the task's steps and its check.
const SAFE_PACKS_PER_TASK: usize = 16;

thread_local! {
    /// A task's traces (the check of the task's followers reads them while they are in
    /// cache; those that a follower checked after every task reads are copied out).
    static TASK_TRACE: std::cell::RefCell<Vec<RobotTrace>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// What one task of a block found: the packs' moves, the check of its followers whose
/// candidates are all in the task, and the others, left for after every task.
struct TaskOutcome {
    moves: Moves,
    checked: Checked,
    deferred: Vec<(usize, usize)>,
}

impl TaskOutcome {
    fn new() -> Self {
        TaskOutcome {
            moves: Moves::NONE,
            checked: Checked::new(),
            deferred: Vec::new(),
        }
    }

    fn and(mut self, mut o: TaskOutcome) -> TaskOutcome {
        self.moves = self.moves.and(o.moves);
        self.checked = self.checked.and(o.checked);
        self.deferred.append(&mut o.deferred);
        self
    }
}

impl Simulation<'_> {
    /// A block of `len` steps from `t` with `[safety]` (the module's three passes), run
    /// again step by step when its check fails; on `pool` when the plan is parallel.
    pub(super) fn safe_block(&mut self, pool: &rayon::ThreadPool, t: f64, len: usize) {
        self.step_leader(len);
        let plan = &self.plan;
        let Some(sp) = plan.safety else { return };
        let la = sp.params.look_ahead_m;
        let blocks = &mut self.blocks;
        blocks
            .snapshot
            .resize_with(self.packs.len(), || self.packs[0].clone());
        let slots = self.packs.len() * LANES;
        blocks.summaries.resize(slots, Summary::default());
        // The leader's steps as a trace, and its summary.
        let mut leader = RobotTrace::default();
        for (k, (a, c)) in blocks
            .leader
            .ahead
            .iter()
            .zip(&self.leader_path)
            .enumerate()
        {
            (leader.ax[k], leader.ay[k], leader.cx[k], leader.cy[k]) = (a.x, a.y, c.x, c.y);
        }
        let leader_summary = leader.summary(len);
        // The candidates: every robot's point ahead at the block's start (as the block's
        // first step takes it), the grid over them with cells wider by twice the skin.
        if blocks.skin_m == 0.0 {
            blocks.skin_m = sp.sensing_m / 32.0;
        }
        let cell = (sp.sensing_m + 2.0 * blocks.skin_m) * (1.0 + 1e-9);
        if blocks.grid.cell_m() != cell {
            blocks.grid = NeighbourGrid::new(cell);
        }
        blocks.points.resize(plan.n, Vec2::ZERO);
        let (packs, leader_a0) = (&self.packs, blocks.leader.ahead[0]);
        let point = |(i, pt): (usize, &mut Vec2)| {
            *pt = match plan.slot_of[i] {
                Some(s) => {
                    let p = &packs[s.pack];
                    let (c, r) = (p.position(s.lane), Vec2::new(p.rx[s.lane], p.ry[s.lane]));
                    point_ahead(c, r, la)
                }
                None => leader_a0,
            };
        };
        let pool_if = plan.parallel.then_some(pool);
        per_robot(pool_if, &mut blocks.points, point);
        match pool_if {
            Some(pool) => pool.install(|| blocks.grid.rebuild(&blocks.points, true)),
            None => blocks.grid.rebuild(&blocks.points, false),
        }
        let inputs = BlockInputs {
            plan,
            held: &self.held,
            offsets: &self.offsets,
            step: self.step,
            t,
            leader: &blocks.leader,
            leader_path: &self.leader_path,
        };
        let check = CheckInputs {
            plan,
            steps: len,
            leader: (&leader, &leader_summary),
            grid: &blocks.grid,
            points: &blocks.points,
            reach_m: cell,
            meter_floor_sq: self.meter.map_or(f64::INFINITY, |m| m.floor_sq()),
        };
        let chunk = SAFE_PACKS_PER_TASK * LANES;
        blocks
            .kept
            .resize_with(self.packs.len().div_ceil(SAFE_PACKS_PER_TASK), Vec::new);
        blocks.kept_at.resize(slots, u32::MAX);
        type Task<'x> = (
            ((usize, (&'x mut [Pack], &'x [LaneRobots])), &'x mut [Pack]),
            (&'x mut [Summary], (&'x mut [u32], &'x mut Vec<RobotTrace>)),
        );
        let task = |(((k, (ps, ls)), snap), (sm, (kept_at, kept))): Task<'_>| {
            let base = k * chunk;
            TASK_TRACE.with_borrow_mut(|tr| {
                tr.resize(ps.len() * LANES, RobotTrace::default());
                let mut out = TaskOutcome::new();
                for (((p, snap), lanes), (tr, sm)) in ps
                    .iter_mut()
                    .zip(snap)
                    .zip(ls)
                    .zip(tr.chunks_mut(LANES).zip(sm.chunks_mut(LANES)))
                {
                    // The pack at the block's start, for a run step by step.
                    snap.clone_from(p);
                    out.moves = out.moves.and(inputs.pack(p, lanes, (tr, sm)));
                }
                if out.moves.needs_qp {
                    return out;
                }
                let view = View {
                    base,
                    traces: Traces::Task(tr),
                    summaries: sm,
                };
                let mut cands = Vec::new();
                // Marks the traces to keep (0), then says where they are.
                kept_at.fill(u32::MAX);
                kept.clear();
                for (q, lanes) in ls.iter().enumerate() {
                    for (l, i) in lanes.iter().enumerate() {
                        let Some(i) = *i else { continue };
                        let slot = base + q * LANES + l;
                        if check.robot(&view, i, slot, &mut cands, &mut out.checked) {
                            continue;
                        }
                        // Checked after every task: it, and its candidates here, are kept.
                        out.deferred.push((i, slot));
                        for &(at, _) in &cands {
                            if let Some(k) = kept_at.get_mut(at) {
                                *k = 0;
                            }
                        }
                        kept_at[slot - base] = 0;
                    }
                }
                for (at, k) in kept_at.iter_mut().enumerate().filter(|(_, k)| **k == 0) {
                    *k = kept.len() as u32;
                    kept.push(tr[at]);
                }
                out
            })
        };
        let out = if plan.parallel {
            pool.install(|| {
                self.packs
                    .par_chunks_mut(SAFE_PACKS_PER_TASK)
                    .zip(plan.lane_robot.par_chunks(SAFE_PACKS_PER_TASK))
                    .enumerate()
                    .zip(blocks.snapshot.par_chunks_mut(SAFE_PACKS_PER_TASK))
                    .zip(
                        blocks.summaries.par_chunks_mut(chunk).zip(
                            blocks
                                .kept_at
                                .par_chunks_mut(chunk)
                                .zip(blocks.kept.par_iter_mut()),
                        ),
                    )
                    .map(task)
                    .reduce(TaskOutcome::new, TaskOutcome::and)
            })
        } else {
            self.packs
                .chunks_mut(SAFE_PACKS_PER_TASK)
                .zip(plan.lane_robot.chunks(SAFE_PACKS_PER_TASK))
                .enumerate()
                .zip(blocks.snapshot.chunks_mut(SAFE_PACKS_PER_TASK))
                .zip(
                    blocks
                        .summaries
                        .chunks_mut(chunk)
                        .zip(blocks.kept_at.chunks_mut(chunk).zip(blocks.kept.iter_mut())),
                )
                .map(task)
                .fold(TaskOutcome::new(), TaskOutcome::and)
        };
        let TaskOutcome {
            moves,
            mut checked,
            deferred,
        } = out;
        let moves = moves.and(Moves {
            needs_qp: false,
            farthest: leader_summary.moved,
        });
        // The candidates hold only when no point ahead moved farther than the skin.
        let mut held = !moves.needs_qp && moves.farthest <= blocks.skin_m;
        if held {
            let view = View {
                base: 0,
                traces: Traces::Kept {
                    at: &blocks.kept_at,
                    kept: &blocks.kept,
                    per_task: chunk,
                },
                summaries: &blocks.summaries,
            };
            let mut cands = Vec::new();
            for &(i, slot) in &deferred {
                held &= check.robot(&view, i, slot, &mut cands, &mut checked);
            }
            held &= checked.held;
        }
        if moves.farthest > blocks.skin_m && moves.farthest.is_finite() {
            blocks.skin_m = 2.0 * moves.farthest;
        }
        if held {
            if let Some(m) = self.meter.as_mut() {
                for (k, &closest) in checked.closest_sq[..len].iter().enumerate() {
                    m.record(closest, (self.step + k) as f64 * plan.dt, true);
                }
            }
            blocks.held += 1;
            blocks.steps_held += len as u64;
            blocks.next_wait = FIRST_WAIT_STEPS;
        } else {
            std::mem::swap(&mut self.packs, &mut blocks.snapshot);
            blocks.replayed += 1;
            blocks.wait = blocks.next_wait.max(FIRST_WAIT_STEPS);
            blocks.next_wait = (blocks.wait * 2).min(MAX_WAIT_STEPS);
            self.replay(pool, len);
        }
    }

    /// The block of `len` steps again, one step at a time, from the packs at its start and
    /// the leader's kept steps.
    fn replay(&mut self, pool: &rayon::ThreadPool, len: usize) {
        let first = self.step;
        let leader_i = self.plan.leader_i;
        let pool_if = self.plan.parallel.then_some(pool);
        for k in 0..len {
            self.step = first + k;
            let t = self.step as f64 * self.plan.dt;
            self.pos[leader_i] = self.leader_path[k];
            let heading = self.blocks.leader.heading[k];
            self.look_around(t, true, pool_if, false, heading);
            self.leader_velocity = self.blocks.leader.velocity[k];
            self.step_packs(pool, t, 1);
            self.record_closest(t);
            self.follower_positions(pool_if);
        }
        self.step = first;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Lcg;
    use robosync_core::safety::{neighbour_constraint, HalfPlane, Neighbour};

    /// A point within `r` of `c` as `|x| + |y|`.
    fn near(g: &mut Lcg, c: Vec2, r: f64) -> Vec2 {
        let (x, y) = (g.next(), g.next());
        let s = r / (x.abs() + y.abs()).max(1.0);
        c + Vec2::new(x, y) * s
    }

    #[test]
    fn a_pair_settled_for_the_block_keeps_its_constraint_wherever_the_moves_allow() {
        // Random pairs and block-wide moves; wherever pair_holds says the constraint holds,
        // every stage point and velocity the summaries allow passes it as the filter tests it.
        let params = robosync_scenario::SafetyConfig::default().params();
        let (g, rr) = (params.gain_per_s, params.radius_m * params.radius_m);
        let mut rng = Lcg(7);
        let (mut sure, mut unsure) = (0, 0);
        for case in 0..4000 {
            let scale = [0.001, 0.01, 0.05, 0.2][case % 4];
            let a_me = Vec2::new(rng.next(), rng.next()) * 1.5;
            let a_o = Vec2::new(rng.next(), rng.next()) * 1.5;
            let me = Summary {
                moved: rng.unit() * scale,
                stage_moved: rng.unit() * scale * 0.1,
                speed: rng.unit() * 1.5,
                ..Summary::default()
            };
            let o = Summary {
                moved: rng.unit() * scale,
                ..Summary::default()
            };
            let d0 = (a_o - a_me).norm_sq().sqrt();
            if !pair_holds(&me, &o, d0, (g, rr)) {
                unsure += 1;
                continue;
            }
            sure += 1;
            for _ in 0..20 {
                // A step's point ahead, a stage's point within it, the other's point.
                let step = near(&mut rng, a_me, me.moved);
                let m = near(&mut rng, step, me.stage_moved);
                let b = near(&mut rng, a_o, o.moved);
                let u = near(&mut rng, Vec2::ZERO, me.speed);
                let c: HalfPlane = neighbour_constraint(m, &Neighbour::yielding(b), &params);
                assert!(
                    c.admits(u),
                    "case {case}: {me:?} {o:?} at {m:?}, {b:?} with {u:?}"
                );
            }
        }
        assert!(sure > 1000 && unsure > 500, "{sure} sure, {unsure} unsure");
    }
}
