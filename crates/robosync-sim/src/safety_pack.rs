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
use robosync_core::safety::{filter_neighbours, Neighbour, SafetyParams};
use robosync_core::{DiffDrive, Vec2};

/// The neighbours of a pack's lanes over one step, slot by slot, and the scratch list the
/// scalar filter reads. Reused from step to step (it grows to the largest neighbourhood).
#[derive(Clone, Debug)]
pub struct PackNeighbours {
    /// Neighbours of each lane.
    count: [usize; LANES],
    /// Lanes with a robot (the filter leaves the others be).
    used: [bool; LANES],
    /// Slot `k`: the `k`-th neighbour's point ahead, its velocity (read when it does not
    /// yield), whether it yields and whether the lane has a `k`-th neighbour, per lane; the
    /// last two as masks (all ones or zero), so that the loops over the lanes select bits
    /// instead of branching and stay vector code.
    ax: Vec<Lanes>,
    ay: Vec<Lanes>,
    vx: Vec<Lanes>,
    vy: Vec<Lanes>,
    yields: Vec<Masks>,
    live: Vec<Masks>,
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
            ax: Vec::new(),
            ay: Vec::new(),
            vx: Vec::new(),
            vy: Vec::new(),
            yields: Vec::new(),
            live: Vec::new(),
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
    pub fn gather(
        &mut self,
        sf: &SafetyStep<'_>,
        lanes: &[Option<usize>; LANES],
        centres: &[Vec2],
    ) {
        for k in 0..self.slots() {
            self.live[k] = [0; LANES];
        }
        self.count = [0; LANES];
        self.used = lanes.map(|i| i.is_some());
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            if i == sf.leader {
                continue;
            }
            let (ahead, leader) = (sf.ahead, sf.leader);
            let mut closest = self.closest_sq;
            sf.grid.for_each_within(ahead, i, sf.sensing_m, |j, _| {
                if j > i || j == leader {
                    closest = closest.min((centres[j] - centres[i]).norm_sq());
                }
                let n = if j == leader {
                    Neighbour {
                        ahead: ahead[j],
                        velocity: sf.leader_velocity,
                        yields: false,
                    }
                } else {
                    Neighbour::yielding(ahead[j])
                };
                self.push(l, &n);
            });
            self.closest_sq = closest;
        }
    }

    /// Appends `n` to lane `l`'s neighbours.
    #[inline]
    fn push(&mut self, l: usize, n: &Neighbour) {
        let k = self.count[l];
        if k == self.ax.len() {
            self.ax.push([0.0; LANES]);
            self.ay.push([0.0; LANES]);
            self.vx.push([0.0; LANES]);
            self.vy.push([0.0; LANES]);
            self.yields.push([ALL; LANES]);
            self.live.push([0; LANES]);
        }
        self.ax[k][l] = n.ahead.x;
        self.ay[k][l] = n.ahead.y;
        self.vx[k][l] = n.velocity.x;
        self.vy[k][l] = n.velocity.y;
        self.yields[k][l] = mask(n.yields);
        self.live[k][l] = ALL;
        self.count[l] += 1;
    }

    /// The neighbours of lane `l`, as a list.
    fn lane(&mut self, l: usize) -> &[Neighbour] {
        self.list.clear();
        for k in 0..self.count[l] {
            self.list.push(Neighbour {
                ahead: Vec2::new(self.ax[k][l], self.ay[k][l]),
                velocity: Vec2::new(self.vx[k][l], self.vy[k][l]),
                yields: self.yields[k][l] != 0,
            });
        }
        &self.list
    }

    /// The most neighbours of any lane.
    fn slots(&self) -> usize {
        self.count.into_iter().max().unwrap_or(0)
    }
}

/// One mask per lane: all ones (true) or zero.
type Masks = [u64; LANES];

/// The mask of true.
const ALL: u64 = u64::MAX;

/// The mask of `b`.
#[inline(always)]
fn mask(b: bool) -> u64 {
    (b as u64).wrapping_neg()
}

/// `a` where `m` is set, else `b` (bit for bit, no branch).
#[inline(always)]
fn pick(m: u64, a: f64, b: f64) -> f64 {
    f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// `HalfPlane::admits` for lanes: `n·u ≤ b + 1e-12 (1 + |b| + ‖n‖ ‖u‖)`, with `‖u‖` given.
#[inline(always)]
fn admits(nx: f64, ny: f64, b: f64, ux: f64, uy: f64, u_norm: f64) -> bool {
    let n_norm = (nx * nx + ny * ny).sqrt();
    nx * ux + ny * uy <= b + 1e-12 * (1.0 + b.abs() + n_norm * u_norm)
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

/// Filters the stage's nominal twists `(nu, omega)` of the lanes at the poses of `s` (the
/// filter's inputs of [`SafetyStep::step`]) in place, and says what it did per lane.
#[inline(always)]
fn filter_lanes(
    params: &SafetyParams,
    nb: &mut PackNeighbours,
    s: &Stage,
    nu: &mut Lanes,
    omega: &mut Lanes,
) -> Verdicts {
    let la = params.look_ahead_m;
    let vmax = params.max_speed_mps;
    let r2 = params.radius_m * params.radius_m;
    let g = params.gain_per_s;
    let (mut mex, mut mey) = ([0.0; LANES], [0.0; LANES]);
    let (mut ux, mut uy, mut un, mut sat) =
        ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        let (rx, ry) = (s.rx[l], s.ry[l]);
        // point_ahead, the saturated nominal and its ahead_velocity.
        mex[l] = s.px[l] + rx * la;
        mey[l] = s.py[l] + ry * la;
        sat[l] = if nu[l].abs() > vmax {
            vmax.copysign(nu[l])
        } else {
            nu[l]
        };
        let turn = la * omega[l];
        ux[l] = rx * sat[l] + -ry * turn;
        uy[l] = ry * sat[l] + rx * turn;
        un[l] = (ux[l] * ux[l] + uy[l] * uy[l]).sqrt();
    }
    // Set where a lane's nominal command breaks a constraint (`!admits`, NaN included).
    let mut broken: Masks = [0; LANES];
    for k in 0..nb.slots() {
        let (ax, ay, vx, vy) = (&nb.ax[k], &nb.ay[k], &nb.vx[k], &nb.vy[k]);
        let (yields, live) = (&nb.yields[k], &nb.live[k]);
        for l in 0..LANES {
            // neighbour_constraint: its half when it yields, else the whole pair.
            let (dx, dy) = (mex[l] - ax[l], mey[l] - ay[l]);
            let h = (dx * dx + dy * dy) - r2;
            let (nx, ny) = (dx * -2.0, dy * -2.0);
            let half = g * h * 0.5;
            let whole = g * h - 2.0 * (dx * vx[l] + dy * vy[l]);
            let b = pick(yields[l], half, whole);
            broken[l] |= live[l] & !mask(admits(nx, ny, b, ux[l], uy[l], un[l]));
        }
    }
    if let Some(a) = &params.arena {
        let m = params.radius_m * 0.5;
        for l in 0..LANES {
            // wall_constraint 0 to 3.
            let walls = [
                (-1.0, 0.0, g * (mex[l] - a.min.x - m)),
                (1.0, 0.0, g * (a.max.x - mex[l] - m)),
                (0.0, -1.0, g * (mey[l] - a.min.y - m)),
                (0.0, 1.0, g * (a.max.y - mey[l] - m)),
            ];
            for (nx, ny, b) in walls {
                broken[l] |= !mask(admits(nx, ny, b, ux[l], uy[l], un[l]));
            }
        }
    }
    let ok = broken.map(|b| b == 0);
    let mut what = ([false; LANES], [false; LANES]);
    for l in 0..LANES {
        nu[l] = if ok[l] { sat[l] } else { nu[l] };
    }
    if ok.iter().zip(&nb.used).all(|(&ok, &used)| ok || !used) {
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
fn stage<const LIMIT: bool>(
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
        Some(params) => filter_lanes(params, nb, s, &mut nu, &mut omega),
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
    let (k1, first) = stage::<LIMIT>(p, &s, (&rdx, &rdy), st.params, nb, &c);
    let (k2, _) = stage::<LIMIT>(p, &s.plus(&k1.d, h), (&k1.hx, &k1.hy), st.params, nb, &c);
    let (k3, _) = stage::<LIMIT>(p, &s.plus(&k2.d, h), (&k2.hx, &k2.hy), st.params, nb, &c);
    let (k4, _) = stage::<LIMIT>(p, &s.plus(&k3.d, dt), (&k3.hx, &k3.hy), st.params, nb, &c);
    let mut far = FarLanes::new();
    for l in 0..LANES {
        let k = [k1.lane(l), k2.lane(l), k3.lane(l), k4.lane(l)];
        finish_lane(p, l, &s.lane(l), [&k[0], &k[1], &k[2], &k[3]], &c, &mut far);
        p.filtered_steps[l] += u32::from(first.0[l]);
        p.infeasible_steps[l] += u32::from(first.1[l]);
    }
    far.normalise(p);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Lcg;
    use robosync_core::controller::{ClosedLoop, Reference, TrackingState};
    use robosync_core::safety::{
        ahead_velocity, neighbour_constraint, point_ahead, wall_constraint, Arena, Filtered,
        HalfPlane,
    };
    use robosync_core::{Gains, Heading, Mat2};

    impl PackNeighbours {
        /// Sets lane `l`'s neighbours directly.
        fn set(&mut self, l: usize, ns: &[Neighbour]) {
            self.used[l] = true;
            self.count[l] = 0;
            for n in ns {
                self.push(l, n);
            }
        }
    }

    /// How the first stage's command of a lane came out.
    #[derive(Default, Debug)]
    struct Tally {
        passed: usize,
        one_active: usize,
        two_active: usize,
        infeasible: usize,
    }

    struct Lane8 {
        state: TrackingState,
        rd: Heading,
        gains: Gains,
        reference: Reference,
        neighbours: Vec<Neighbour>,
    }

    /// A random robot with a random neighbourhood around its point ahead: neighbours from
    /// well outside the radius to inside it, now and then the leader (which does not yield),
    /// now and then two neighbours placed to bind at once, ahead on either side.
    fn random_lane(g: &mut Lcg, params: &SafetyParams) -> Lane8 {
        let heading = Heading::from_angle(g.next() * 3.1);
        let state = TrackingState {
            position: Vec2::new(g.next() * 2.0, g.next() * 2.0),
            heading,
            xi: Vec2::new(g.next() * 1.2, g.next() * 1.2),
        };
        let me = point_ahead(state.position, heading.vector(), params.look_ahead_m);
        let mut neighbours = Vec::new();
        let r = heading.vector();
        if g.next() > 0.5 {
            // A wedge ahead: two neighbours at ±0.6 rad from the heading.
            let d = params.radius_m * (1.02 + 0.3 * g.unit());
            for side in [-1.0, 1.0] {
                let a = 0.6 * side + 0.1 * g.next();
                let dir = Vec2::new(r.x * a.cos() - r.y * a.sin(), r.x * a.sin() + r.y * a.cos());
                neighbours.push(Neighbour::yielding(me + dir * d));
            }
        }
        for _ in 0..(g.unit() * 6.0) as usize {
            let a = g.next() * std::f64::consts::PI;
            let d = params.radius_m * (0.9 + 2.5 * g.unit());
            let at = me + Vec2::new(a.cos(), a.sin()) * d;
            neighbours.push(if g.next() > 0.8 {
                Neighbour {
                    ahead: at,
                    velocity: Vec2::new(g.next() * 0.5, g.next() * 0.5),
                    yields: false,
                }
            } else {
                Neighbour::yielding(at)
            });
        }
        Lane8 {
            state,
            rd: Heading::from_angle(g.next() * 3.0),
            gains: Gains {
                lambda1: 1.0 + g.unit() * 4.0,
                lambda2: Mat2([[2.0 + g.next(), 0.2 * g.next()], [0.0, 2.0]]),
                lambda3: Mat2([[1.0 + g.unit(), 0.0], [0.1 * g.next(), 1.0 + g.unit()]]),
            },
            reference: Reference {
                position: me + Vec2::new(g.next() * 2.0, g.next() * 2.0),
                velocity: Vec2::new(g.next() * 0.6, g.next() * 0.6),
                acceleration: Vec2::new(g.next() * 0.1, g.next() * 0.1),
            },
            neighbours,
        }
    }

    /// The constraints binding at the filtered first-stage command `f` of `lane`.
    fn active(params: &SafetyParams, lane: &Lane8, f: &Filtered) -> usize {
        let r = lane.state.heading.vector();
        let me = point_ahead(lane.state.position, r, params.look_ahead_m);
        let u = ahead_velocity(r, f.twist, params.look_ahead_m);
        let mut cs: Vec<HalfPlane> = lane
            .neighbours
            .iter()
            .map(|n| neighbour_constraint(me, n, params))
            .collect();
        if let Some(a) = &params.arena {
            cs.extend((0..4).map(|k| wall_constraint(me, a, k, params)));
        }
        cs.iter()
            .filter(|c| (c.normal.dot(u) - c.bound).abs() <= 1e-9 * (1.0 + c.bound.abs()))
            .count()
    }

    #[test]
    fn a_filtered_pack_steps_exactly_like_the_scalar_filtered_step_lane_by_lane() {
        let limited = DiffDrive {
            max_wheel_speed_radps: 12.0,
            ..DiffDrive::ROSBOT_2_PRO
        };
        let mut tally = Tally::default();
        let mut g = Lcg(2026);
        for case in 0..600 {
            let params = SafetyParams {
                radius_m: 0.3,
                gain_per_s: 0.5 + 3.0 * g.unit(),
                look_ahead_m: 0.05,
                max_speed_mps: if case % 3 == 0 {
                    f64::INFINITY
                } else {
                    0.3 + g.unit()
                },
                arena: (case % 4 == 1).then_some(Arena {
                    min: Vec2::new(-2.3, -2.3),
                    max: Vec2::new(2.3, 2.3),
                }),
                tie_break_rad: if case % 5 == 0 { 0.0 } else { 0.2 },
            };
            let drive = (case % 2 == 0).then_some(&limited);
            let dt = [0.01, 0.001, 0.05][case % 3];
            let active_filter = case % 7 != 6;
            let lanes: Vec<Lane8> = (0..LANES).map(|_| random_lane(&mut g, &params)).collect();
            let mut p = Pack::default();
            let mut nb = PackNeighbours::default();
            for (l, lane) in lanes.iter().enumerate() {
                p.set_robot(l, &lane.state, lane.rd, &lane.gains);
                p.set_reference(l, &lane.reference);
                p.set_true(l, lane.reference.position);
                nb.set(l, &lane.neighbours);
            }
            let st = SafeStep {
                params: active_filter.then_some(&params),
                dt,
                settled: case % 2 == 1,
                drive,
                energy_drive: &DiffDrive::ROSBOT_2_PRO,
            };
            let (mut q, start) = (p.clone(), p.clone());
            step(&mut p, &mut nb, &st);
            step_portable(&mut q, &mut nb, &st);
            for (l, lane) in lanes.iter().enumerate() {
                let closed_loop = ClosedLoop {
                    gains: &lane.gains,
                    drive,
                    dt_s: dt,
                };
                let mut first: Option<Filtered> = None;
                // What the engine's scalar filtered step reads of the lane.
                let out = closed_loop.rk4_step(
                    &start.state(l),
                    |_| lane.reference,
                    start.last_rd(l),
                    |pos, r, t| {
                        if !active_filter {
                            return t;
                        }
                        let f = filter_neighbours(&params, pos, r, t, &lane.neighbours);
                        first.get_or_insert(f);
                        f.twist
                    },
                );
                let ctx = format!("case {case}, lane {l}");
                let s = out.state;
                let bits = |v: f64| v.to_bits();
                for pk in [&p, &q] {
                    assert_eq!(bits(pk.px[l]), bits(s.position.x), "{ctx}");
                    assert_eq!(bits(pk.py[l]), bits(s.position.y), "{ctx}");
                    assert_eq!(bits(pk.rx[l]), bits(s.heading.vector().x), "{ctx}");
                    assert_eq!(bits(pk.ry[l]), bits(s.heading.vector().y), "{ctx}");
                    assert_eq!(bits(pk.xix[l]), bits(s.xi.x), "{ctx}");
                    assert_eq!(bits(pk.xiy[l]), bits(s.xi.y), "{ctx}");
                    assert_eq!(bits(pk.rdx[l]), bits(out.last_rd.vector().x), "{ctx}");
                    assert_eq!(bits(pk.rdy[l]), bits(out.last_rd.vector().y), "{ctx}");
                    let energy = robosync_records::wheel_energy(
                        &DiffDrive::ROSBOT_2_PRO,
                        out.command.twist,
                        dt,
                    );
                    assert_eq!(bits(pk.energy[l]), bits(energy), "{ctx}");
                    let e = lane.state.position - lane.reference.position;
                    assert_eq!(bits(pk.sum_sq[l]), bits(e.norm_sq()), "{ctx}");
                    assert_eq!(pk.singular_steps[l], u32::from(out.singular), "{ctx}");
                    assert_eq!(pk.limited_steps[l], u32::from(out.wheel_limited), "{ctx}");
                    let (fs, inf) = first.map_or((false, false), |f| (f.intervened, f.infeasible));
                    assert_eq!(pk.filtered_steps[l], u32::from(fs), "{ctx}");
                    assert_eq!(pk.infeasible_steps[l], u32::from(inf), "{ctx}");
                }
                match first {
                    Some(f) if f.infeasible => tally.infeasible += 1,
                    Some(f) if f.intervened => match active(&params, lane, &f) {
                        1 => tally.one_active += 1,
                        2 => tally.two_active += 1,
                        _ => {}
                    },
                    Some(_) => tally.passed += 1,
                    None => {}
                }
            }
        }
        // Every kind of first stage occurred, many times.
        let Tally {
            passed,
            one_active,
            two_active,
            infeasible,
        } = tally;
        assert!(
            passed > 200 && one_active > 200 && two_active > 200 && infeasible > 30,
            "{tally:?}"
        );
    }

    #[test]
    fn commands_at_the_edge_of_a_constraint_pass_or_not_as_the_scalar_filter_says() {
        // A robot at rest driving straight at a neighbour whose distance puts the nominal
        // command within a few ulps of the barrier's bound, on both sides of it.
        let params = SafetyParams {
            radius_m: 0.3,
            gain_per_s: 2.0,
            look_ahead_m: 0.05,
            max_speed_mps: f64::INFINITY,
            arena: None,
            tie_break_rad: 0.2,
        };
        let r = Vec2::new(1.0, 0.0);
        let me = Vec2::ZERO;
        let pos = me - r * params.look_ahead_m;
        let (mut passed, mut stopped) = (0, 0);
        // A neighbour at distance d ahead: −2 d·u ≤ γ (d² − R²) / 2 (plus the rounding
        // allowance) holds up to about u = γ (d² − R²) / (4 d). Find the last speed that
        // passes by bisection on the scalar filter, then try every speed within 200 ulps of it.
        let d: f64 = 0.45;
        let ns = [Neighbour::yielding(me + r * d)];
        let passes = |u: f64| {
            let tw = Twist {
                linear_mps: u,
                angular_radps: 0.0,
            };
            !filter_neighbours(&params, pos, r, tw, &ns).intervened
        };
        let u0 = params.gain_per_s * (d * d - 0.09) / (4.0 * d);
        let (mut lo, mut hi) = (u0 * 0.999, u0 * 1.001);
        assert!(passes(lo) && !passes(hi));
        while f64::from_bits(lo.to_bits() + 1) < hi {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if passes(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut nb = PackNeighbours::default();
        let mut s = Stage::ZERO;
        for l in 0..LANES {
            nb.set(l, &ns);
            s.set(
                l,
                &Lane {
                    px: pos.x,
                    py: pos.y,
                    rx: r.x,
                    ry: r.y,
                    xx: 0.0,
                    xy: 0.0,
                },
            );
        }
        for k in 0..400u64 {
            let u = f64::from_bits(lo.to_bits() - 200 + k);
            let tw = Twist {
                linear_mps: u,
                angular_radps: 0.0,
            };
            let scalar = filter_neighbours(&params, pos, r, tw, &ns);
            let (mut nu, mut om) = ([u; LANES], [0.0; LANES]);
            let what = filter_lanes(&params, &mut nb, &s, &mut nu, &mut om);
            assert_eq!(
                (what.0[3], what.1[3]),
                (scalar.intervened, scalar.infeasible)
            );
            assert_eq!(
                nu[5].to_bits(),
                scalar.twist.linear_mps.to_bits(),
                "u = {u}"
            );
            assert_eq!(
                om[5].to_bits(),
                scalar.twist.angular_radps.to_bits(),
                "u = {u}"
            );
            if scalar.intervened {
                stopped += 1;
            } else {
                passed += 1;
            }
        }
        assert!(passed == 201 && stopped == 199, "{passed} {stopped}");
    }
}
