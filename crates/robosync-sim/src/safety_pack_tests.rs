//! The filtered pack step against the scalar filter.

use super::*;
use crate::kernel::Lcg;
use robosync_core::controller::{ClosedLoop, Reference, TrackingState};
use robosync_core::safety::{
    ahead_velocity, neighbour_constraint, point_ahead, wall_constraint, Arena, Filtered, HalfPlane,
};
use robosync_core::{Gains, Heading, Mat2};

impl PackNeighbours {
    /// Sets lane `l`'s neighbours directly.
    fn set(&mut self, l: usize, ns: &[Neighbour]) {
        self.used[l] = true;
        (self.count[l], self.whole[l]) = (0, 0);
        for n in ns {
            if n.yields {
                let k = self.count[l];
                if k + 1 >= self.ax.len() {
                    self.ax.resize(k + 2, [0.0; LANES]);
                    self.ay.resize(k + 2, [0.0; LANES]);
                    self.jx.resize(k + 2, [0; LANES]);
                }
                (self.ax[k][l], self.ay[k][l]) = (n.ahead.x, n.ahead.y);
                self.count[l] += 1;
            } else {
                self.push_whole(l, n.ahead, n.velocity, self.count[l]);
            }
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
                let energy =
                    robosync_records::wheel_energy(&DiffDrive::ROSBOT_2_PRO, out.command.twist, dt);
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
        let what = filter_lanes::<true>(&params, &mut nb, &s, &mut nu, &mut om);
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

#[test]
fn a_lane_skips_its_neighbours_only_where_every_constraint_holds() {
    // Random neighbourhoods, a first stage, then a later stage moved by steps from 1e-7 to
    // 1e-1: wherever the first stage's margins say the later one holds, every yielding
    // neighbour's HalfPlane admits the later velocity (what the scalar filter checks).
    let mut g = Lcg(77);
    let (mut sure, mut unsure) = (0, 0);
    for case in 0..3000 {
        let params = SafetyParams {
            radius_m: 0.3,
            gain_per_s: 0.5 + 3.0 * g.unit(),
            look_ahead_m: 0.05,
            max_speed_mps: f64::INFINITY,
            arena: None,
            tie_break_rad: 0.2,
        };
        let lane = random_lane(&mut g, &params);
        let yielding: Vec<Neighbour> = lane
            .neighbours
            .iter()
            .copied()
            .filter(|n| n.yields)
            .collect();
        let mut nb = PackNeighbours::default();
        let mut s = Stage::ZERO;
        let r = lane.state.heading.vector();
        let at = |p: Vec2| Lane {
            px: p.x,
            py: p.y,
            rx: r.x,
            ry: r.y,
            xx: 0.0,
            xy: 0.0,
        };
        for l in 0..LANES {
            nb.set(l, &yielding);
            s.set(l, &at(lane.state.position));
        }
        let (nu1, om1) = (g.next() * 0.8, g.next() * 2.0);
        let (mut nu, mut om) = ([nu1; LANES], [om1; LANES]);
        filter_lanes::<true>(&params, &mut nb, &s, &mut nu, &mut om);
        let scale = 10f64.powf(-7.0 + 6.0 * (case % 7) as f64 / 6.0);
        let p = lane.state.position + Vec2::new(g.next(), g.next()) * scale;
        let (nu2, om2) = (nu1 + g.next() * scale, om1 + g.next() * scale);
        let me = point_ahead(p, r, params.look_ahead_m);
        let u = ahead_velocity(
            r,
            Twist {
                linear_mps: nu2,
                angular_radps: om2,
            },
            params.look_ahead_m,
        );
        let moved = nb.margins.moved(3, (me.x, me.y), (u.x, u.y));
        if nb.margins.holds(3, params.gain_per_s, moved) {
            sure += 1;
            for n in &yielding {
                let c: HalfPlane = neighbour_constraint(me, n, &params);
                assert!(c.admits(u), "case {case}: {n:?} at {me:?} with {u:?}");
            }
        } else {
            unsure += 1;
        }
    }
    assert!(sure > 1000 && unsure > 300, "{sure} sure, {unsure} unsure");
}
