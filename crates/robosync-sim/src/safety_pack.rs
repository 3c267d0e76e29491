//! The safety filter over a pack of [`LANES`] followers: one RK4 step of the pack with the
//! barrier-certificate filter between every stage's controller and its plant, the bits of
//! the scalar step ([`crate::safety::SafetyStep::step`]) lane by lane.
//!
//! Most commands pass the filter untouched: the nominal point-ahead velocity already
//! satisfies every constraint. That test is what every lane does at every stage, and it runs
//! here as straight-line arithmetic over the lanes: the lanes' neighbours are gathered once
//! per step into slots (slot `k` holds the `k`-th neighbour of every lane, a lane with fewer
//! neighbours masked out), and each slot's pair constraint, then each wall, is checked for
//! all lanes at once with the arithmetic of [`robosync_core::safety::HalfPlane::admits`]. A
//! lane whose nominal command breaks a constraint is handed to the scalar filter
//! ([`filter_neighbours`]) with the same inputs, which solves its two-variable QP exactly;
//! the few lanes that need it pay for it, the others never branch.
//!
//! The rest of the step is the kernel's ([`crate::kernel`]): the controller and the plant of
//! every lane, stage by stage over the lanes, then the RK4 combination. As the scalar step
//! reads its state through [`Pack::state`], the headings `r` and `r_d` are normalised
//! exactly at the start of each step.

use crate::kernel::{
    finish_lane, lane_control, lane_plant, FarLanes, InstructionSet, Lane, LaneControl, LaneDeriv,
    LaneParams, Lanes, Pack, StepConsts, LANES,
};
use crate::safety::SafetyStep;
use robosync_core::kinematics::Twist;
use robosync_core::safety::{filter_neighbours, Arena, Neighbour, SafetyParams};
use robosync_core::{DiffDrive, Vec2};

/// The neighbours of a pack's lanes over one step, slot by slot, and the scratch list the
/// scalar filter reads. Reused from step to step (it grows to the largest neighbourhood).
///
/// Neighbours that yield (every follower) take half of each pair and only their point ahead
/// matters: slot `k` holds the `k`-th such neighbour's point of every lane. The few that do
/// not (the leader) have slots of their own with their velocity, and the place in the lane's
/// list where each came, so that [`PackNeighbours::lane`] gives the scalar filter the list in
/// the order of [`SafetyStep::neighbours_of`].
#[derive(Clone, Debug)]
pub struct PackNeighbours {
    /// Neighbours that yield, per lane.
    count: [usize; LANES],
    /// Lanes with a robot (the filter leaves the others be).
    used: [bool; LANES],
    /// Slot `k`: the point ahead of each lane's `k`-th neighbour that yields (read where
    /// `k < count[l]`); as many slots as a gather may write.
    ax: Vec<Lanes>,
    ay: Vec<Lanes>,
    /// Slot `k`: the robot of each lane's `k`-th yielding neighbour.
    jx: Vec<[u32; LANES]>,
    /// Neighbours that do not yield, per lane, and their slots: point ahead, velocity, and
    /// how many yielding neighbours came before each in the lane's list.
    whole: [usize; LANES],
    wx: Vec<Lanes>,
    wy: Vec<Lanes>,
    wvx: Vec<Lanes>,
    wvy: Vec<Lanes>,
    w_at: Vec<[usize; LANES]>,
    /// What the first stage of the step found of the yielding neighbours, for the others.
    margins: Margins,
    /// One lane's neighbours as [`Neighbour`]s (for the scalar filter).
    list: Vec<Neighbour>,
    /// The squared distance between the centres of the closest pair gathered since the last
    /// [`PackNeighbours::take_closest`] (what [`crate::safety::CollisionMeter`] measures).
    closest_sq: f64,
}

impl Default for PackNeighbours {
    fn default() -> Self {
        PackNeighbours {
            count: [0; LANES],
            used: [false; LANES],
            ax: vec![[0.0; LANES]],
            ay: vec![[0.0; LANES]],
            jx: vec![[0; LANES]],
            whole: [0; LANES],
            wx: Vec::new(),
            wy: Vec::new(),
            wvx: Vec::new(),
            wvy: Vec::new(),
            w_at: Vec::new(),
            margins: Margins::default(),
            list: Vec::new(),
            closest_sq: f64::INFINITY,
        }
    }
}

impl PackNeighbours {
    /// The closest pair's squared distance gathered since the last call, and a fresh start.
    pub fn take_closest(&mut self) -> f64 {
        std::mem::replace(&mut self.closest_sq, f64::INFINITY)
    }

    /// The neighbours of every lane's robot (`lanes[l]`, none for an empty lane) at the
    /// step's start, in the order [`SafetyStep::neighbours_of`] gives them; with the closest
    /// pair of robot centres `centres` among them (each pair of robots `i < j` where `i` is
    /// a lane's robot, or `j` is and `i` is the leader, whose own neighbours are not
    /// gathered: between them every pair [`crate::safety::CollisionMeter::measure`] visits).
    ///
    /// Every robot of the cells around is written to the next slot, and the count moves on
    /// only for those within the sensing radius: no branch on the distance.
    pub fn gather(
        &mut self,
        sf: &SafetyStep<'_>,
        lanes: &[Option<usize>; LANES],
        centres: &[Vec2],
    ) {
        self.count = [0; LANES];
        self.whole = [0; LANES];
        self.used = lanes.map(|i| i.is_some());
        let (ahead, leader) = (sf.ahead, sf.leader);
        let r2 = sf.sensing_m * sf.sensing_m;
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            if i == leader {
                continue;
            }
            let me = ahead[i];
            let near = sf.grid.near(i);
            // Room for every robot around (each is written before the count moves on).
            let room = near.iter().map(|row| row.len()).sum::<usize>() + 1;
            if self.ax.len() < room {
                self.ax.resize(room, [0.0; LANES]);
                self.ay.resize(room, [0.0; LANES]);
                self.jx.resize(room, [0; LANES]);
            }
            // Slices held in locals: the stores below cannot move the vectors under them.
            let (ax, ay, jx) = (&mut self.ax[..], &mut self.ay[..], &mut self.jx[..]);
            let mut k = 0;
            let mut leader_at = None;
            for &j in near.iter().copied().flatten() {
                let a = ahead[j as usize];
                let within = (j as usize != i) & ((a - me).norm_sq() < r2);
                let is_leader = j as usize == leader;
                ax[k][l] = a.x;
                ay[k][l] = a.y;
                jx[k][l] = j;
                k += usize::from(within & !is_leader);
                if within & is_leader {
                    leader_at = Some(k);
                }
            }
            self.count[l] = k;
            // The pairs the meter counts: those with a robot of higher index, and the leader.
            let centre = centres[i];
            let mut closest = self.closest_sq;
            for slot in &self.jx[..k] {
                let j = slot[l] as usize;
                let d2 = (centres[j] - centre).norm_sq();
                let d2 = d2 + if j > i { 0.0 } else { f64::INFINITY };
                // `f64::min` without its NaN fix-up (a NaN is not less).
                closest = if d2 < closest { d2 } else { closest };
            }
            if let Some(at) = leader_at {
                closest = closest.min((centres[leader] - centre).norm_sq());
                self.push_whole(l, ahead[leader], sf.leader_velocity, at);
            }
            self.closest_sq = closest;
        }
    }

    /// Appends a neighbour that does not yield to lane `l`, after its `at` first yielding
    /// neighbours.
    fn push_whole(&mut self, l: usize, ahead: Vec2, velocity: Vec2, at: usize) {
        let w = self.whole[l];
        if w == self.wx.len() {
            self.wx.push([0.0; LANES]);
            self.wy.push([0.0; LANES]);
            self.wvx.push([0.0; LANES]);
            self.wvy.push([0.0; LANES]);
            self.w_at.push([0; LANES]);
        }
        self.wx[w][l] = ahead.x;
        self.wy[w][l] = ahead.y;
        self.wvx[w][l] = velocity.x;
        self.wvy[w][l] = velocity.y;
        self.w_at[w][l] = at;
        self.whole[l] += 1;
    }

    /// The neighbours of lane `l`, as a list in the order they were gathered.
    fn lane(&mut self, l: usize) -> &[Neighbour] {
        self.list.clear();
        let mut w = 0;
        for k in 0..=self.count[l] {
            while w < self.whole[l] && self.w_at[w][l] == k {
                self.list.push(Neighbour {
                    ahead: Vec2::new(self.wx[w][l], self.wy[w][l]),
                    velocity: Vec2::new(self.wvx[w][l], self.wvy[w][l]),
                    yields: false,
                });
                w += 1;
            }
            if k < self.count[l] {
                self.list
                    .push(Neighbour::yielding(Vec2::new(self.ax[k][l], self.ay[k][l])));
            }
        }
        &self.list
    }

    /// The most yielding neighbours of any lane, and the most that do not yield.
    fn slots(&self) -> (usize, usize) {
        let most = |c: [usize; LANES]| c.into_iter().max().unwrap_or(0);
        (most(self.count), most(self.whole))
    }
}

/// The first stage's slack in the yielding neighbours' constraints, per lane, and where the
/// lane was: the later stages of the step move a lane's point ahead and its velocity by a
/// little, and while that little cannot use up the slack, every constraint still holds and
/// the lane skips them ([`Margins::holds`]).
///
/// For a neighbour at `a`, a constraint holds where `F(m, u) = b − n·u = γ (|d|² − R²)/2 +
/// 2 d·u ≥ 0`, `d = m − a`. From the first stage `(m₁, u₁)`, with `δ = |m − m₁|`,
/// `Δ = |u − u₁|` and `D ≥ |m₁ − a|`: `F(m, u) ≥ F(m₁, u₁) − 2 (D + δ) Δ − δ (γ (D + δ/2) +
/// 2 |u₁|)`. The lengths are taken as `|x| + |y|` (no smaller than the length), `D` as the
/// farthest yielding neighbour's distance, and what is left must exceed an allowance for
/// rounding a thousand times larger than [`admits`]'s own (`1e-9` of the terms): then
/// `admits` passes every one of them, bit for bit what the scalar filter finds.
#[derive(Clone, Copy, Debug)]
struct Margins {
    /// `min F(m₁, u₁)` over the lane's yielding neighbours (∞ without one; NaN when one was
    /// NaN).
    slack: Lanes,
    /// The farthest yielding neighbour's squared distance from `m₁`.
    reach_sq: Lanes,
    m1x: Lanes,
    m1y: Lanes,
    u1x: Lanes,
    u1y: Lanes,
}

impl Default for Margins {
    fn default() -> Self {
        Margins {
            slack: [f64::INFINITY; LANES],
            reach_sq: [0.0; LANES],
            m1x: [0.0; LANES],
            m1y: [0.0; LANES],
            u1x: [0.0; LANES],
            u1y: [0.0; LANES],
        }
    }
}

impl Margins {
    /// How far lane `l` at point ahead `(mx, my)` with velocity `(ux, uy)` is from the first
    /// stage's, `(δ, Δ)` as `|x| + |y|`.
    #[inline(always)]
    fn moved(&self, l: usize, (mx, my): (f64, f64), (ux, uy): (f64, f64)) -> (f64, f64) {
        let len = |x: f64, y: f64| x.abs() + y.abs();
        let dm = len(mx - self.m1x[l], my - self.m1y[l]);
        let du = len(ux - self.u1x[l], uy - self.u1y[l]);
        (dm, du)
    }

    /// Whether lane `l`, moved by `(δ, Δ)` from the first stage, keeps every yielding
    /// neighbour's constraint (false when unsure).
    #[inline(always)]
    fn holds(&self, l: usize, g: f64, (dm, du): (f64, f64)) -> bool {
        let u1 = self.u1x[l].abs() + self.u1y[l].abs();
        still_holds(self.slack[l], self.reach_sq[l], g, u1, (dm, du))
    }
}

/// Whether every yielding neighbour's constraint still holds after a move of `(δ, Δ)`
/// (`|x| + |y|`), from a point where the least slack was `slack`, the farthest of them at a
/// squared distance `reach_sq`, at velocity `u1` (`|x| + |y|`): the bound of the margins
/// with its allowance (false when unsure, a NaN included).
#[inline(always)]
pub fn still_holds(slack: f64, reach_sq: f64, g: f64, u1: f64, (dm, du): (f64, f64)) -> bool {
    let d = reach_sq.sqrt() * (1.0 + 1e-9);
    let used = 2.0 * (d + dm) * du + dm * (g * (d + dm * 0.5) + 2.0 * u1);
    let allowance = 1e-9 * (1.0 + g * d * d + 2.0 * d * (u1 + du));
    // NaN anywhere: not sure.
    slack - used >= allowance
}

/// One mask per lane: all ones (true) or zero.
type Masks = [u64; LANES];

/// The mask of `b`.
#[inline(always)]
fn mask(b: bool) -> u64 {
    (b as u64).wrapping_neg()
}

/// `HalfPlane::admits` for lanes: `n·u ≤ b + 1e-12 (1 + |b| + ‖n‖ ‖u‖)`.
#[inline(always)]
fn admits(nx: f64, ny: f64, b: f64, ux: f64, uy: f64) -> bool {
    let n_norm = (nx * nx + ny * ny).sqrt();
    let u_norm = (ux * ux + uy * uy).sqrt();
    nx * ux + ny * uy <= b + 1e-12 * (1.0 + b.abs() + n_norm * u_norm)
}

/// The slack `b − n·u` of a constraint, rounded. The rounded difference has the sign of the
/// exact one, so `slack ≥ 0` is `n·u ≤ b`, which [`admits`] allows with room to spare: the
/// test without square roots, where [`admits`] decides only when it fails (a NaN fails both).
#[inline(always)]
fn slack(nx: f64, ny: f64, b: f64, ux: f64, uy: f64) -> f64 {
    b - (nx * ux + ny * uy)
}

/// Whether a slack is below zero or not a number (the constraint may be broken).
#[inline(always)]
fn negative(f: f64) -> bool {
    (f < 0.0) | f.is_nan()
}

/// One lane's point ahead `(mx, my)` at position `(px, py)` and heading `(rx, ry)`, its
/// saturated speed and the velocity `(ux, uy)` of its point ahead under the saturated
/// nominal twist `(nu, omega)` (`point_ahead`, the speed limit, `ahead_velocity`).
#[inline(always)]
fn nominal_lane(
    params: &SafetyParams,
    (px, py, rx, ry): (f64, f64, f64, f64),
    (nu, omega): (f64, f64),
) -> (f64, f64, f64, f64, f64) {
    let (la, vmax) = (params.look_ahead_m, params.max_speed_mps);
    let (mx, my) = (px + rx * la, py + ry * la);
    let sat = if nu.abs() > vmax {
        vmax.copysign(nu)
    } else {
        nu
    };
    let turn = la * omega;
    (mx, my, sat, rx * sat + -ry * turn, ry * sat + rx * turn)
}

/// `neighbour_constraint` of a neighbour that does not yield, at point ahead `(ax, ay)` with
/// velocity `(vx, vy)`, for a lane at `(mx, my)`: the whole pair, `(n_x, n_y, b)`.
#[inline(always)]
fn whole_pair(
    params: &SafetyParams,
    (mx, my): (f64, f64),
    (ax, ay, vx, vy): (f64, f64, f64, f64),
) -> (f64, f64, f64) {
    let r2 = params.radius_m * params.radius_m;
    let (dx, dy) = (mx - ax, my - ay);
    let h = (dx * dx + dy * dy) - r2;
    let b = params.gain_per_s * h - 2.0 * (dx * vx + dy * vy);
    (dx * -2.0, dy * -2.0, b)
}

/// `wall_constraint` 0 to 3 of `arena` for a lane at `(mx, my)`, each `(n_x, n_y, b)`.
#[inline(always)]
fn walls(params: &SafetyParams, a: &Arena, (mx, my): (f64, f64)) -> [(f64, f64, f64); 4] {
    let (g, m) = (params.gain_per_s, params.radius_m * 0.5);
    [
        (-1.0, 0.0, g * (mx - a.min.x - m)),
        (1.0, 0.0, g * (a.max.x - mx - m)),
        (0.0, -1.0, g * (my - a.min.y - m)),
        (0.0, 1.0, g * (a.max.y - my - m)),
    ]
}

/// The lanes' state at one RK4 stage, structure of arrays (what the loops over the lanes
/// read and write, so that they compile to vector instructions).
#[derive(Clone, Copy)]
struct Stage {
    px: Lanes,
    py: Lanes,
    rx: Lanes,
    ry: Lanes,
    xx: Lanes,
    xy: Lanes,
}

impl Stage {
    const ZERO: Stage = Stage {
        px: [0.0; LANES],
        py: [0.0; LANES],
        rx: [0.0; LANES],
        ry: [0.0; LANES],
        xx: [0.0; LANES],
        xy: [0.0; LANES],
    };

    #[inline(always)]
    fn lane(&self, l: usize) -> Lane {
        Lane {
            px: self.px[l],
            py: self.py[l],
            rx: self.rx[l],
            ry: self.ry[l],
            xx: self.xx[l],
            xy: self.xy[l],
        }
    }

    #[inline(always)]
    fn set(&mut self, l: usize, s: &Lane) {
        self.px[l] = s.px;
        self.py[l] = s.py;
        self.rx[l] = s.rx;
        self.ry[l] = s.ry;
        self.xx[l] = s.xx;
        self.xy[l] = s.xy;
    }

    /// `self + k·h`, lane by lane ([`Lane::plus`]).
    #[inline(always)]
    fn plus(&self, k: &Stage, h: f64) -> Stage {
        let mut out = Stage::ZERO;
        for l in 0..LANES {
            out.set(l, &self.lane(l).plus(&k.lane(l), h));
        }
        out
    }
}

/// The lanes' derivatives at one stage, with their commands.
#[derive(Clone, Copy)]
struct Derivs {
    d: Stage,
    hx: Lanes,
    hy: Lanes,
    nu: Lanes,
    omega: Lanes,
    singular: [bool; LANES],
    limited: [bool; LANES],
}

impl Derivs {
    #[inline(always)]
    fn lane(&self, l: usize) -> LaneDeriv {
        LaneDeriv {
            d: self.d.lane(l),
            hx: self.hx[l],
            hy: self.hy[l],
            nu: self.nu[l],
            omega: self.omega[l],
            singular: self.singular[l],
            limited: self.limited[l],
        }
    }
}

/// What the filter did to the lanes' commands at a stage: replaced them, found none safe.
type Verdicts = ([bool; LANES], [bool; LANES]);

/// The lanes' points ahead, saturated speeds and the velocities of their points ahead
/// under the saturated nominal commands at a stage (`point_ahead`, the speed limit,
/// `ahead_velocity`).
struct Nominal {
    mex: Lanes,
    mey: Lanes,
    ux: Lanes,
    uy: Lanes,
    sat: Lanes,
}

impl Nominal {
    #[inline(always)]
    fn of(params: &SafetyParams, s: &Stage, nu: &Lanes, omega: &Lanes) -> Nominal {
        let mut n = Nominal {
            mex: [0.0; LANES],
            mey: [0.0; LANES],
            ux: [0.0; LANES],
            uy: [0.0; LANES],
            sat: [0.0; LANES],
        };
        for l in 0..LANES {
            let pose = (s.px[l], s.py[l], s.rx[l], s.ry[l]);
            (n.mex[l], n.mey[l], n.sat[l], n.ux[l], n.uy[l]) =
                nominal_lane(params, pose, (nu[l], omega[l]));
        }
        n
    }

    /// Where the constraints of the neighbours that do not yield, then the walls, break the
    /// lanes' commands (`!admits`, NaN included), into `broken`.
    #[inline(always)]
    fn break_whole_and_walls(
        &self,
        params: &SafetyParams,
        nb: &PackNeighbours,
        whole: usize,
        broken: &mut Masks,
    ) {
        let (mex, mey, ux, uy) = (&self.mex, &self.mey, &self.ux, &self.uy);
        for w in 0..whole {
            let (ax, ay, vx, vy) = (&nb.wx[w], &nb.wy[w], &nb.wvx[w], &nb.wvy[w]);
            for l in 0..LANES {
                if w < nb.whole[l] {
                    let other = (ax[l], ay[l], vx[l], vy[l]);
                    let (nx, ny, b) = whole_pair(params, (mex[l], mey[l]), other);
                    broken[l] |= !mask(admits(nx, ny, b, ux[l], uy[l]));
                }
            }
        }
        if let Some(a) = &params.arena {
            let walls = |l: usize| walls(params, a, (mex[l], mey[l]));
            let mut unsure = 0;
            for l in 0..LANES {
                for (nx, ny, b) in walls(l) {
                    unsure |= mask(negative(slack(nx, ny, b, ux[l], uy[l])));
                }
            }
            if unsure != 0 {
                for l in 0..LANES {
                    for (nx, ny, b) in walls(l) {
                        broken[l] |= !mask(admits(nx, ny, b, ux[l], uy[l]));
                    }
                }
            }
        }
    }

    /// The saturated command where no constraint broke it; whether some used lane is left
    /// for the QP.
    #[inline(always)]
    fn pass(&self, nb: &PackNeighbours, broken: &Masks, nu: &mut Lanes) -> ([bool; LANES], bool) {
        let ok = broken.map(|b| b == 0);
        for l in 0..LANES {
            nu[l] = if ok[l] { self.sat[l] } else { nu[l] };
        }
        let left = ok.iter().zip(&nb.used).any(|(&ok, &used)| !ok && used);
        (ok, left)
    }
}

/// Filters the stage's nominal twists `(nu, omega)` of the lanes at the poses of `s` (the
/// filter's inputs of [`SafetyStep::step`]) in place, and says what it did per lane.
///
/// At the step's first stage (`FIRST`) every yielding neighbour is checked and the lanes'
/// [`Margins`] kept; at the others, only lanes whose margins do not settle it.
#[inline(always)]
fn filter_lanes<const FIRST: bool>(
    params: &SafetyParams,
    nb: &mut PackNeighbours,
    s: &Stage,
    nu: &mut Lanes,
    omega: &mut Lanes,
) -> Verdicts {
    let r2 = params.radius_m * params.radius_m;
    let g = params.gain_per_s;
    let nominal = Nominal::of(params, s, nu, omega);
    let (mex, mey, ux, uy) = (&nominal.mex, &nominal.mey, &nominal.ux, &nominal.uy);
    // Set where a lane's nominal command breaks a constraint (`!admits`, NaN included):
    // first the test without square roots over the lanes, then, for a slot where some lane
    // failed it, `admits` itself.
    let mut broken: Masks = [0; LANES];
    let (yielding, whole) = nb.slots();
    // The lanes whose yielding neighbours are checked one by one at this stage.
    let mut check: Masks = nb.used.map(mask);
    if FIRST {
        let m = &mut nb.margins;
        (m.m1x, m.m1y, m.u1x, m.u1y) = (*mex, *mey, *ux, *uy);
        m.slack = [f64::INFINITY; LANES];
        m.reach_sq = [0.0; LANES];
    } else {
        for l in 0..LANES {
            let moved = nb.margins.moved(l, (mex[l], mey[l]), (ux[l], uy[l]));
            check[l] &= !mask(nb.margins.holds(l, g, moved));
        }
    }
    let any_check = check.iter().any(|&c| c != 0);
    for k in 0..if any_check { yielding } else { 0 } {
        let (ax, ay) = (&nb.ax[k], &nb.ay[k]);
        // neighbour_constraint of a neighbour that yields: its half of the pair.
        let constraint = |l: usize| {
            let (dx, dy) = (mex[l] - ax[l], mey[l] - ay[l]);
            let d2 = dx * dx + dy * dy;
            (dx * -2.0, dy * -2.0, g * (d2 - r2) * 0.5, d2)
        };
        let live = |l: usize| mask(k < nb.count[l]) & check[l];
        let mut unsure = 0;
        for l in 0..LANES {
            let (nx, ny, b, d2) = constraint(l);
            let f = slack(nx, ny, b, ux[l], uy[l]);
            unsure |= live(l) & !mask(f >= 0.0);
            if FIRST {
                let m = &mut nb.margins;
                let here = k < nb.count[l];
                let f = if here { f } else { f64::INFINITY };
                // A NaN slack stays NaN (it is neither less nor more than anything).
                let keep = f >= m.slack[l] || m.slack[l].is_nan();
                m.slack[l] = if keep { m.slack[l] } else { f };
                let d2 = if here { d2 } else { 0.0 };
                m.reach_sq[l] = if d2 > m.reach_sq[l] {
                    d2
                } else {
                    m.reach_sq[l]
                };
            }
        }
        if unsure != 0 {
            for l in 0..LANES {
                let (nx, ny, b, _) = constraint(l);
                broken[l] |= live(l) & !mask(admits(nx, ny, b, ux[l], uy[l]));
            }
        }
    }
    nominal.break_whole_and_walls(params, nb, whole, &mut broken);
    let (ok, left) = nominal.pass(nb, &broken, nu);
    let mut what = ([false; LANES], [false; LANES]);
    if !left {
        return what;
    }
    for l in 0..LANES {
        if ok[l] || !nb.used[l] {
            continue;
        }
        let nominal = Twist {
            linear_mps: nu[l],
            angular_radps: omega[l],
        };
        let (p, r) = (Vec2::new(s.px[l], s.py[l]), Vec2::new(s.rx[l], s.ry[l]));
        let f = filter_neighbours(params, p, r, nominal, nb.lane(l));
        nu[l] = f.twist.linear_mps;
        omega[l] = f.twist.angular_radps;
        (what.0[l], what.1[l]) = (f.intervened, f.infeasible);
    }
    what
}

/// The exact normalisation of `(x, y)` ([`robosync_core::Heading::from_vector`], `+x` when
/// it is not a direction), as [`Pack::state`] and [`Pack::last_rd`] read a lane.
#[inline(always)]
fn unit(x: f64, y: f64) -> (f64, f64) {
    let n = (x * x + y * y).sqrt();
    let inv = 1.0 / n;
    if n.is_finite() && n > 0.0 {
        (x * inv, y * inv)
    } else {
        (1.0, 0.0)
    }
}

/// What one filtered step of a pack reads besides the pack.
#[derive(Clone, Copy, Debug)]
pub struct SafeStep<'a> {
    /// The filter's parameters; `None`: the filter only measures (the plain RK4 step).
    pub params: Option<&'a SafetyParams>,
    /// Step, s.
    pub dt: f64,
    /// The step's time is at or after `metrics.settle_s`.
    pub settled: bool,
    /// The wheel-speed limit, when the model has one.
    pub drive: Option<&'a DiffDrive>,
    /// The model whose wheel speeds the energy is measured on.
    pub energy_drive: &'a DiffDrive,
}

/// One RK4 step of every lane of `p` with the safety filter at every stage (against the
/// neighbours `nb` gathered for this step), the lanes' metrics accumulated at its start
/// against `true_{x,y}`: the bits of [`SafetyStep::step`] lane by lane, with the build
/// [`InstructionSet::detected`] names. Lanes without a robot are stepped unfiltered and
/// never read.
pub fn step(p: &mut Pack, nb: &mut PackNeighbours, st: &SafeStep<'_>) {
    match InstructionSet::detected() {
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx512f => {
            // SAFETY: the CPU has been checked to support AVX-512F.
            #[allow(unsafe_code)]
            unsafe {
                step_avx512(p, nb, st)
            }
        }
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx2 => {
            // SAFETY: the CPU has been checked to support AVX2.
            #[allow(unsafe_code)]
            unsafe {
                step_avx2(p, nb, st)
            }
        }
        _ => step_portable(p, nb, st),
    }
}

/// [`step`] compiled for the baseline instruction set only.
pub fn step_portable(p: &mut Pack, nb: &mut PackNeighbours, st: &SafeStep<'_>) {
    step_any(p, nb, st)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_avx2(p: &mut Pack, nb: &mut PackNeighbours, st: &SafeStep<'_>) {
    step_any(p, nb, st)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn step_avx512(p: &mut Pack, nb: &mut PackNeighbours, st: &SafeStep<'_>) {
    step_any(p, nb, st)
}

#[inline(always)]
fn step_any(p: &mut Pack, nb: &mut PackNeighbours, st: &SafeStep<'_>) {
    match st.drive {
        Some(d) if d.max_wheel_speed_radps.is_finite() => step_with::<true>(p, nb, st, d),
        _ => step_with::<false>(p, nb, st, st.energy_drive),
    }
}

/// Every lane's stage at `s` (held desired headings `rd`): the controller with the gains
/// and reference of `p`, the filter, the plant.
#[inline(always)]
fn stage<const LIMIT: bool, const FIRST: bool>(
    p: &Pack,
    s: &Stage,
    (rdx, rdy): (&Lanes, &Lanes),
    params: Option<&SafetyParams>,
    nb: &mut PackNeighbours,
    c: &StepConsts,
) -> (Derivs, Verdicts) {
    let (mut xdx, mut xdy, mut hx, mut hy) =
        ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    let (mut nu, mut omega, mut singular) = ([0.0; LANES], [0.0; LANES], [false; LANES]);
    for l in 0..LANES {
        let k = LaneParams::of(p, l);
        let ctl = lane_control(&k, &s.lane(l), rdx[l], rdy[l]);
        (xdx[l], xdy[l], hx[l], hy[l]) = (ctl.xdx, ctl.xdy, ctl.hx, ctl.hy);
        (nu[l], omega[l], singular[l]) = (ctl.nu, ctl.omega, ctl.singular);
    }
    let what = match params {
        Some(params) => filter_lanes::<FIRST>(params, nb, s, &mut nu, &mut omega),
        None => ([false; LANES], [false; LANES]),
    };
    let mut out = Derivs {
        d: Stage::ZERO,
        hx,
        hy,
        nu,
        omega,
        singular,
        limited: [false; LANES],
    };
    for l in 0..LANES {
        let ctl = LaneControl {
            xdx: xdx[l],
            xdy: xdy[l],
            hx: hx[l],
            hy: hy[l],
            nu: nu[l],
            omega: omega[l],
            singular: singular[l],
        };
        let d = lane_plant::<LIMIT>(&s.lane(l), &ctl, nu[l], omega[l], c.wheels);
        out.d.set(l, &d.d);
        (out.nu[l], out.omega[l], out.limited[l]) = (d.nu, d.omega, d.limited);
    }
    (out, what)
}

#[inline(always)]
fn step_with<const LIMIT: bool>(
    p: &mut Pack,
    nb: &mut PackNeighbours,
    st: &SafeStep<'_>,
    d: &DiffDrive,
) {
    let c = StepConsts::new(st.dt, d, st.energy_drive);
    let (dt, h) = (c.dt, c.h);
    let mut s = Stage::ZERO;
    let (mut rdx, mut rdy) = ([0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        let (dx, dy) = (p.px[l] - p.true_x[l], p.py[l] - p.true_y[l]);
        p.push_error(l, dx * dx + dy * dy, st.settled);
        (s.rx[l], s.ry[l]) = unit(p.rx[l], p.ry[l]);
        (rdx[l], rdy[l]) = unit(p.rdx[l], p.rdy[l]);
    }
    (s.px, s.py, s.xx, s.xy) = (p.px, p.py, p.xix, p.xiy);
    let (k1, first) = stage::<LIMIT, true>(p, &s, (&rdx, &rdy), st.params, nb, &c);
    let (k2, _) = stage::<LIMIT, false>(p, &s.plus(&k1.d, h), (&k1.hx, &k1.hy), st.params, nb, &c);
    let (k3, _) = stage::<LIMIT, false>(p, &s.plus(&k2.d, h), (&k2.hx, &k2.hy), st.params, nb, &c);
    let (k4, _) = stage::<LIMIT, false>(p, &s.plus(&k3.d, dt), (&k3.hx, &k3.hy), st.params, nb, &c);
    let mut far = FarLanes::new();
    for l in 0..LANES {
        let k = [k1.lane(l), k2.lane(l), k3.lane(l), k4.lane(l)];
        finish_lane(p, l, &s.lane(l), [&k[0], &k[1], &k[2], &k[3]], &c, &mut far);
        p.filtered_steps[l] += u32::from(first.0[l]);
        p.infeasible_steps[l] += u32::from(first.1[l]);
    }
    far.normalise(p);
}

/// What one step of a block ([`block_step`]) kept of each lane for the check after the
/// block: the first stage's point ahead and its velocity, how far the later stages moved
/// them (`|x| + |y|`), and whether some lane would have needed the QP.
#[derive(Clone, Copy, Debug)]
pub struct BlockMoves {
    /// The first stage's point ahead.
    pub m1x: Lanes,
    /// The first stage's point ahead, y.
    pub m1y: Lanes,
    /// The first stage's velocity of the point ahead.
    pub u1x: Lanes,
    /// The first stage's velocity of the point ahead, y.
    pub u1y: Lanes,
    /// The farthest a later stage's point ahead was from the first's.
    pub dm: Lanes,
    /// The farthest a later stage's velocity was from the first's.
    pub du: Lanes,
    /// Some used lane's command broke a wall's or the leader's constraint: the step needs
    /// the QP with every neighbour, and the block is run again step by step.
    pub needs_qp: bool,
}

/// Who the lanes of a block's step have as a neighbour: the leader (`(point ahead,
/// velocity)`) where `near_leader`; `used`: the lanes with a robot.
#[derive(Clone, Copy, Debug)]
pub struct BlockLanes {
    /// The leader's point ahead and its velocity over the step.
    pub leader: (Vec2, Vec2),
    /// The lanes whose point ahead is within the sensing radius of the leader's.
    pub near_leader: [bool; LANES],
    /// The lanes with a robot.
    pub used: [bool; LANES],
}

/// One lane's stage in a block's step: its derivative, and its point ahead and velocity.
struct BlockStage {
    d: LaneDeriv,
    mx: f64,
    my: f64,
    ux: f64,
    uy: f64,
    broken: bool,
}

/// One RK4 step of every lane of `p` in a block whose pairs between followers are checked
/// after it: the filter of every stage with the walls, the speed limit and the leader
/// (a neighbour of the lanes where [`BlockLanes::near_leader`]) only, lane by
/// lane in the kernel's form (its `step_lane`, the loop over the lanes vector code);
/// `params` are the filter's, acting when `st.params` is set (else it only measures). Where
/// every other constraint holds (what the check shows), these are the bits of [`step`] with
/// every neighbour. Lanes without a robot are stepped and never read.
pub fn block_step(
    p: &mut Pack,
    st: &SafeStep<'_>,
    params: &SafetyParams,
    lanes: &BlockLanes,
) -> BlockMoves {
    match InstructionSet::detected() {
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx512f => {
            // SAFETY: the CPU has been checked to support AVX-512F.
            #[allow(unsafe_code)]
            unsafe {
                block_step_avx512(p, st, params, lanes)
            }
        }
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx2 => {
            // SAFETY: the CPU has been checked to support AVX2.
            #[allow(unsafe_code)]
            unsafe {
                block_step_avx2(p, st, params, lanes)
            }
        }
        _ => block_step_any(p, st, params, lanes),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn block_step_avx2(
    p: &mut Pack,
    st: &SafeStep<'_>,
    params: &SafetyParams,
    lanes: &BlockLanes,
) -> BlockMoves {
    block_step_any(p, st, params, lanes)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn block_step_avx512(
    p: &mut Pack,
    st: &SafeStep<'_>,
    params: &SafetyParams,
    lanes: &BlockLanes,
) -> BlockMoves {
    block_step_any(p, st, params, lanes)
}

#[inline(always)]
fn block_step_any(
    p: &mut Pack,
    st: &SafeStep<'_>,
    params: &SafetyParams,
    lanes: &BlockLanes,
) -> BlockMoves {
    let limit = st.drive.filter(|d| d.max_wheel_speed_radps.is_finite());
    let d = limit.unwrap_or(st.energy_drive);
    let q = params;
    let near = lanes.near_leader.iter().any(|&n| n);
    let l = lanes;
    match (limit.is_some(), st.params.is_some(), near) {
        (true, true, true) => block_step_with::<true, true, true>(p, st, q, d, l),
        (false, true, true) => block_step_with::<false, true, true>(p, st, q, d, l),
        (true, true, false) => block_step_with::<true, true, false>(p, st, q, d, l),
        (false, true, false) => block_step_with::<false, true, false>(p, st, q, d, l),
        (true, false, _) => block_step_with::<true, false, false>(p, st, q, d, l),
        (false, false, _) => block_step_with::<false, false, false>(p, st, q, d, l),
    }
}

/// `stage` of a step with [`filter_lanes`] for one lane, with the walls, the speed limit
/// and the leader (its point ahead and velocity; a neighbour where `near`) only, as
/// selects (the lane loop stays vector code). A constraint is taken as broken where the
/// rounded slack is negative, without [`admits`]' allowance: the block is then run again
/// step by step, which decides it exactly. With `FILTER` off the filter only measures.
#[inline(always)]
fn block_stage<const LIMIT: bool, const FILTER: bool, const NEAR: bool>(
    k: &LaneParams,
    s: &Lane,
    (lrx, lry): (f64, f64),
    params: &SafetyParams,
    (near, lax, lav): (bool, Vec2, Vec2),
    c: &StepConsts,
) -> BlockStage {
    let ctl = lane_control(k, s, lrx, lry);
    let nu = ctl.nu;
    let (mx, my, sat, ux, uy) = nominal_lane(params, (s.px, s.py, s.rx, s.ry), (nu, ctl.omega));
    let mut broken = false;
    if NEAR {
        let (nx, ny, b) = whole_pair(params, (mx, my), (lax.x, lax.y, lav.x, lav.y));
        broken |= near & negative(slack(nx, ny, b, ux, uy));
    }
    if let Some(a) = &params.arena {
        for (nx, ny, b) in walls(params, a, (mx, my)) {
            broken |= negative(slack(nx, ny, b, ux, uy));
        }
    }
    let nu = if FILTER { sat } else { nu };
    let d = lane_plant::<LIMIT>(s, &ctl, nu, ctl.omega, c.wheels);
    BlockStage {
        d,
        mx,
        my,
        ux,
        uy,
        broken: FILTER & broken,
    }
}

#[inline(always)]
fn block_step_with<const LIMIT: bool, const FILTER: bool, const NEAR: bool>(
    p: &mut Pack,
    st: &SafeStep<'_>,
    params: &SafetyParams,
    d: &DiffDrive,
    lanes: &BlockLanes,
) -> BlockMoves {
    let ((lax, lav), near_leader, used) = (lanes.leader, &lanes.near_leader, &lanes.used);
    let c = StepConsts::new(st.dt, d, st.energy_drive);
    let (dt, h) = (c.dt, c.h);
    let mut out = BlockMoves {
        m1x: [0.0; LANES],
        m1y: [0.0; LANES],
        u1x: [0.0; LANES],
        u1y: [0.0; LANES],
        dm: [0.0; LANES],
        du: [0.0; LANES],
        needs_qp: false,
    };
    let mut broken = [false; LANES];
    let mut far = FarLanes::new();
    for l in 0..LANES {
        let (dx, dy) = (p.px[l] - p.true_x[l], p.py[l] - p.true_y[l]);
        p.push_error(l, dx * dx + dy * dy, st.settled);
        let (rx, ry) = unit(p.rx[l], p.ry[l]);
        let (rdx, rdy) = unit(p.rdx[l], p.rdy[l]);
        let s = Lane {
            px: p.px[l],
            py: p.py[l],
            rx,
            ry,
            xx: p.xix[l],
            xy: p.xiy[l],
        };
        let k = LaneParams::of(p, l);
        let near = near_leader[l];
        let stage = |s: &Lane, lrx: f64, lry: f64| {
            block_stage::<LIMIT, FILTER, NEAR>(&k, s, (lrx, lry), params, (near, lax, lav), &c)
        };
        let k1 = stage(&s, rdx, rdy);
        let k2 = stage(&s.plus(&k1.d.d, h), k1.d.hx, k1.d.hy);
        let k3 = stage(&s.plus(&k2.d.d, h), k2.d.hx, k2.d.hy);
        let k4 = stage(&s.plus(&k3.d.d, dt), k3.d.hx, k3.d.hy);
        finish_lane(p, l, &s, [&k1.d, &k2.d, &k3.d, &k4.d], &c, &mut far);
        let len = |x: f64, y: f64| x.abs() + y.abs();
        let m = [&k2, &k3, &k4].map(|k| len(k.mx - k1.mx, k.my - k1.my));
        let u = [&k2, &k3, &k4].map(|k| len(k.ux - k1.ux, k.uy - k1.uy));
        // The largest, NaN when one is (their sum is NaN exactly then: none is negative).
        let largest = |v: [f64; 3]| {
            let top = v[0].max(v[1]).max(v[2]);
            if (v[0] + v[1] + v[2]).is_nan() {
                f64::NAN
            } else {
                top
            }
        };
        let (dm, du) = (largest(m), largest(u));
        (out.m1x[l], out.m1y[l], out.u1x[l], out.u1y[l]) = (k1.mx, k1.my, k1.ux, k1.uy);
        (out.dm[l], out.du[l]) = (dm, du);
        broken[l] = used[l] & (k1.broken | k2.broken | k3.broken | k4.broken);
    }
    far.normalise(p);
    out.needs_qp = broken.iter().any(|&b| b);
    out
}

#[cfg(test)]
#[path = "safety_pack_tests.rs"]
mod tests;
