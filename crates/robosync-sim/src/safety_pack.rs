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
use robosync_core::safety::{filter_neighbours, Filtered, Neighbour, SafetyParams};
use robosync_core::{DiffDrive, Vec2};

/// The neighbours of a pack's lanes over one step, slot by slot, and the scratch list the
/// scalar filter reads. Reused from step to step (it grows to the largest neighbourhood).
#[derive(Clone, Debug, Default)]
pub struct PackNeighbours {
    /// Neighbours of each lane.
    count: [usize; LANES],
    /// Lanes with a robot (the filter leaves the others be).
    used: [bool; LANES],
    /// Slot `k`: the `k`-th neighbour's point ahead, its velocity (read when it does not
    /// yield) and whether it yields, per lane.
    ax: Vec<Lanes>,
    ay: Vec<Lanes>,
    vx: Vec<Lanes>,
    vy: Vec<Lanes>,
    yields: Vec<[bool; LANES]>,
    /// One lane's neighbours as [`Neighbour`]s (for the scalar filter).
    list: Vec<Neighbour>,
}

impl PackNeighbours {
    /// The neighbours of every lane's robot (`lanes[l]`, none for an empty lane) at the
    /// step's start, in the order [`SafetyStep::neighbours_of`] gives them.
    pub fn gather(&mut self, sf: &SafetyStep<'_>, lanes: &[Option<usize>; LANES]) {
        self.count = [0; LANES];
        self.used = lanes.map(|i| i.is_some());
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            if i == sf.leader {
                continue;
            }
            let (ahead, leader) = (sf.ahead, sf.leader);
            let count = &mut self.count[l];
            let slots = (
                &mut self.ax,
                &mut self.ay,
                &mut self.vx,
                &mut self.vy,
                &mut self.yields,
            );
            sf.grid.for_each_within(ahead, i, sf.sensing_m, |j, _| {
                let k = *count;
                if k == slots.0.len() {
                    slots.0.push([0.0; LANES]);
                    slots.1.push([0.0; LANES]);
                    slots.2.push([0.0; LANES]);
                    slots.3.push([0.0; LANES]);
                    slots.4.push([true; LANES]);
                }
                let yields = j != leader;
                let v = if yields {
                    Vec2::ZERO
                } else {
                    sf.leader_velocity
                };
                slots.0[k][l] = ahead[j].x;
                slots.1[k][l] = ahead[j].y;
                slots.2[k][l] = v.x;
                slots.3[k][l] = v.y;
                slots.4[k][l] = yields;
                *count += 1;
            });
        }
    }

    /// The neighbours of lane `l`, as a list.
    fn lane(&mut self, l: usize) -> &[Neighbour] {
        self.list.clear();
        for k in 0..self.count[l] {
            self.list.push(Neighbour {
                ahead: Vec2::new(self.ax[k][l], self.ay[k][l]),
                velocity: Vec2::new(self.vx[k][l], self.vy[k][l]),
                yields: self.yields[k][l],
            });
        }
        &self.list
    }

    /// The most neighbours of any lane.
    fn slots(&self) -> usize {
        self.count.into_iter().max().unwrap_or(0)
    }
}

/// `HalfPlane::admits` for lanes: `n·u ≤ b + 1e-12 (1 + |b| + ‖n‖ ‖u‖)`, with `‖u‖` given.
#[inline(always)]
fn admits(nx: f64, ny: f64, b: f64, ux: f64, uy: f64, u_norm: f64) -> bool {
    let n_norm = (nx * nx + ny * ny).sqrt();
    nx * ux + ny * uy <= b + 1e-12 * (1.0 + b.abs() + n_norm * u_norm)
}

/// Filters the stage's nominal twists `(nu, omega)` of the lanes at poses `s` (the filter's
/// inputs of [`SafetyStep::step`]): the twists to apply, and what the filter did per lane.
#[inline(always)]
fn filter_lanes(
    params: &SafetyParams,
    nb: &mut PackNeighbours,
    s: &[Lane; LANES],
    nu: &mut Lanes,
    omega: &mut Lanes,
) -> [Filtered; LANES] {
    let la = params.look_ahead_m;
    let vmax = params.max_speed_mps;
    let r2 = params.radius_m * params.radius_m;
    let g = params.gain_per_s;
    let (mut mex, mut mey, mut ux, mut uy, mut un) = (
        [0.0; LANES],
        [0.0; LANES],
        [0.0; LANES],
        [0.0; LANES],
        [0.0; LANES],
    );
    let mut sat = [0.0; LANES];
    for l in 0..LANES {
        let (rx, ry) = (s[l].rx, s[l].ry);
        // point_ahead, the saturated nominal and its ahead_velocity.
        mex[l] = s[l].px + rx * la;
        mey[l] = s[l].py + ry * la;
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
    let mut ok = [true; LANES];
    for k in 0..nb.slots() {
        let (ax, ay, vx, vy, yields) = (&nb.ax[k], &nb.ay[k], &nb.vx[k], &nb.vy[k], &nb.yields[k]);
        for l in 0..LANES {
            // neighbour_constraint: its half when it yields, else the whole pair.
            let (dx, dy) = (mex[l] - ax[l], mey[l] - ay[l]);
            let h = (dx * dx + dy * dy) - r2;
            let (nx, ny) = (dx * -2.0, dy * -2.0);
            let half = g * h * 0.5;
            let whole = g * h - 2.0 * (dx * vx[l] + dy * vy[l]);
            let b = if yields[l] { half } else { whole };
            let fine = admits(nx, ny, b, ux[l], uy[l], un[l]);
            ok[l] &= fine | (k >= nb.count[l]);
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
                ok[l] &= admits(nx, ny, b, ux[l], uy[l], un[l]);
            }
        }
    }
    let mut what = [Filtered {
        twist: Twist::default(),
        intervened: false,
        infeasible: false,
    }; LANES];
    for l in 0..LANES {
        if ok[l] || !nb.used[l] {
            nu[l] = sat[l];
            what[l].twist = Twist {
                linear_mps: sat[l],
                angular_radps: omega[l],
            };
            continue;
        }
        let nominal = Twist {
            linear_mps: nu[l],
            angular_radps: omega[l],
        };
        let (p, r) = (Vec2::new(s[l].px, s[l].py), Vec2::new(s[l].rx, s[l].ry));
        let f = filter_neighbours(params, p, r, nominal, nb.lane(l));
        nu[l] = f.twist.linear_mps;
        omega[l] = f.twist.angular_radps;
        what[l] = f;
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

/// Every lane's stage: the controller at `s` (held desired headings `rd`), the filter, the
/// plant.
#[inline(always)]
fn stage<const LIMIT: bool>(
    k: &[LaneParams; LANES],
    s: &[Lane; LANES],
    rd: [(f64, f64); LANES],
    params: Option<&SafetyParams>,
    nb: &mut PackNeighbours,
    c: &StepConsts,
) -> ([LaneDeriv; LANES], [Filtered; LANES]) {
    let mut ctl = [LaneControl {
        xdx: 0.0,
        xdy: 0.0,
        hx: 0.0,
        hy: 0.0,
        nu: 0.0,
        omega: 0.0,
        singular: false,
    }; LANES];
    let (mut nu, mut omega) = ([0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        ctl[l] = lane_control(&k[l], &s[l], rd[l].0, rd[l].1);
        (nu[l], omega[l]) = (ctl[l].nu, ctl[l].omega);
    }
    let what = match params {
        Some(params) => filter_lanes(params, nb, s, &mut nu, &mut omega),
        None => {
            [Filtered {
                twist: Twist::default(),
                intervened: false,
                infeasible: false,
            }; LANES]
        }
    };
    let mut d = [LaneDeriv::ZERO; LANES];
    for l in 0..LANES {
        d[l] = lane_plant::<LIMIT>(&s[l], &ctl[l], nu[l], omega[l], c.wheels);
    }
    (d, what)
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
    let mut k = [LaneParams::ZERO; LANES];
    let mut s = [Lane::ZERO; LANES];
    let mut rd = [(0.0, 0.0); LANES];
    for l in 0..LANES {
        let (dx, dy) = (p.px[l] - p.true_x[l], p.py[l] - p.true_y[l]);
        p.push_error(l, dx * dx + dy * dy, st.settled);
        k[l] = LaneParams::of(p, l);
        let (rx, ry) = unit(p.rx[l], p.ry[l]);
        s[l] = Lane {
            px: p.px[l],
            py: p.py[l],
            rx,
            ry,
            xx: p.xix[l],
            xy: p.xiy[l],
        };
        rd[l] = unit(p.rdx[l], p.rdy[l]);
    }
    let (k1, first) = stage::<LIMIT>(&k, &s, rd, st.params, nb, &c);
    let at = |k: &[LaneDeriv; LANES], h: f64| -> ([Lane; LANES], [(f64, f64); LANES]) {
        let mut next = [Lane::ZERO; LANES];
        let mut held = [(0.0, 0.0); LANES];
        for l in 0..LANES {
            next[l] = s[l].plus(&k[l].d, h);
            held[l] = (k[l].hx, k[l].hy);
        }
        (next, held)
    };
    let (s2, rd2) = at(&k1, h);
    let (k2, _) = stage::<LIMIT>(&k, &s2, rd2, st.params, nb, &c);
    let (s3, rd3) = at(&k2, h);
    let (k3, _) = stage::<LIMIT>(&k, &s3, rd3, st.params, nb, &c);
    let (s4, rd4) = at(&k3, dt);
    let (k4, _) = stage::<LIMIT>(&k, &s4, rd4, st.params, nb, &c);
    let mut far = FarLanes::new();
    for l in 0..LANES {
        finish_lane(p, l, &s[l], [&k1[l], &k2[l], &k3[l], &k4[l]], &c, &mut far);
        p.filtered_steps[l] += u32::from(first[l].intervened);
        p.infeasible_steps[l] += u32::from(first[l].infeasible);
    }
    far.normalise(p);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Lcg;
    use robosync_core::controller::{ClosedLoop, Reference, TrackingState};
    use robosync_core::safety::{
        ahead_velocity, neighbour_constraint, point_ahead, wall_constraint, Arena, HalfPlane,
    };
    use robosync_core::{Gains, Heading, Mat2};

    impl PackNeighbours {
        /// Sets lane `l`'s neighbours directly.
        fn set(&mut self, l: usize, ns: &[Neighbour]) {
            self.used[l] = true;
            self.count[l] = ns.len();
            for (k, n) in ns.iter().enumerate() {
                if k == self.ax.len() {
                    self.ax.push([0.0; LANES]);
                    self.ay.push([0.0; LANES]);
                    self.vx.push([0.0; LANES]);
                    self.vy.push([0.0; LANES]);
                    self.yields.push([true; LANES]);
                }
                self.ax[k][l] = n.ahead.x;
                self.ay[k][l] = n.ahead.y;
                self.vx[k][l] = n.velocity.x;
                self.vy[k][l] = n.velocity.y;
                self.yields[k][l] = n.yields;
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
        let mut s = [Lane::ZERO; LANES];
        for (l, lane) in s.iter_mut().enumerate() {
            nb.set(l, &ns);
            *lane = Lane {
                px: pos.x,
                py: pos.y,
                rx: r.x,
                ry: r.y,
                xx: 0.0,
                xy: 0.0,
            };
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
            assert_eq!(what[3], scalar, "u = {u}");
            assert_eq!(nu[5].to_bits(), scalar.twist.linear_mps.to_bits());
            if scalar.intervened {
                stopped += 1;
            } else {
                passed += 1;
            }
        }
        assert!(passed == 201 && stopped == 199, "{passed} {stopped}");
    }
}
