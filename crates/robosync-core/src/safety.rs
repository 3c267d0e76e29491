//! The safety filter: decentralised control barrier functions for unicycles.
//!
//! The construction is Wang, Ames and Egerstedt's ("Safety barrier certificates for
//! collisions-free multirobot systems", IEEE T-RO 2017), the one Robotarium uses, with every
//! robot solving its own small problem:
//!
//! * **Point ahead.** A unicycle at `p` facing `r` is steered through the point
//!   `p̃ = p + l r` a look-ahead `l` in front of its axle. `ṗ̃ = ν r + l ω S r` is an invertible
//!   map of the twist, so any velocity `u` of that point is reachable:
//!   `ν = r·u`, `ω = (S r)·u / l`.
//! * **Pairwise barrier.** For a neighbour `j`, `h_ij = ‖p̃_i − p̃_j‖² − R²` (`R` the safety
//!   radius). Keeping `ḣ_ij ≥ −γ h_ij` (a linear class-K function with gain `γ`, 1/s) keeps
//!   `h_ij ≥ 0` forever once it holds. The pair's constraint is linear in `u_i − u_j`; each
//!   robot takes half of it: `−2 (p̃_i − p̃_j)·u_i ≤ γ h_ij / 2`.
//! * **Arena.** An optional box `[min, max]`: each wall is a barrier on `p̃` at `R/2` from the
//!   wall, `±u_x ≤ γ·(distance − R/2)`, taken whole by the robot.
//! * **Speed.** With a limit `v_max`, the nominal forward speed is saturated at `±v_max`
//!   before the filter, its turn rate kept (scaling both, as a wheel limit does, leaves a
//!   robot that faces away from its goal unable to turn back), and the QP bounds
//!   `‖u‖ ≤ v_max + l |ω_nom|`, which the saturated nominal velocity satisfies.
//! * **The problem.** `min ‖u − u_nom‖²` subject to those, where `u_nom` is the point-ahead
//!   velocity of the controller's twist. [`solve_qp`] solves it exactly: it is a projection of
//!   a point onto the intersection of half-planes and a disc in R², which the incremental
//!   algorithm of Seidel solves in `O(m²)` with no iteration tolerance (a test checks it against
//!   the enumeration of every vertex and edge of the arrangement on random instances).
//!
//! When the nominal command already satisfies every constraint, it is passed through
//! untouched (the same bits). When the problem has no solution (a neighbour already closer
//! than `R`, the robot outside the arena) the robot stops and the filter says so.
//!
//! **Tie-break.** Barrier certificates deadlock in symmetric crossings: two robots driving
//! head-on shrink their speeds along the line between them and stop, facing each other. When
//! the nominal command violates a pair constraint, the filter projects `u_nom` turned
//! clockwise by a fixed angle ([`SafetyParams::tie_break_rad`], "keep right") instead: the
//! projection then keeps a sideways component and robots pass each other on their left; in an
//! antipodal swap of many robots every one turns the same way and the crowd circulates instead
//! of jamming. When that still leaves the robot blocked — its progress along the nominal,
//! `ρ = u·u_nom / ‖u_nom‖²`, below [`BLOCKED_PROGRESS`] — it keeps further right (the
//! right-hand rule): the turn grows linearly from `tie_break_rad` at `ρ = 0.3` to a quarter
//! turn at `ρ ≤ 0`, so a robot wedged behind others slides sideways round them. Where keeping
//! right presses the robot against an arena wall (a wall constraint active at the solution) it
//! keeps left instead, and where both do, it does not turn. It is a pure function of the
//! state, so runs repeat exactly.
//!
//! **Who yields.** Followers take half of each pair among themselves. The leader does not
//! yield (it keeps to its path, filtered only by the arena and its speed limit): a follower
//! takes the whole of its pair with the leader, with the leader's velocity known
//! ([`Neighbour`], [`filter_neighbours`]).

use crate::geometry::Vec2;
use crate::kinematics::Twist;

/// An axis-aligned arena the robots' points ahead must stay in, m.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Arena {
    /// Lower-left corner, m.
    pub min: Vec2,
    /// Upper-right corner, m.
    pub max: Vec2,
}

/// The parameters of the filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyParams {
    /// Safety radius R between the points ahead of two robots, m.
    pub radius_m: f64,
    /// Class-K gain γ, 1/s.
    pub gain_per_s: f64,
    /// Look-ahead l of the steered point in front of the axle, m (> 0).
    pub look_ahead_m: f64,
    /// Largest forward speed, m/s (`f64::INFINITY` for none): the nominal ν saturates here.
    pub max_speed_mps: f64,
    /// Optional arena.
    pub arena: Option<Arena>,
    /// Clockwise turn of the nominal velocity when it pushes into a neighbour, rad (up to a
    /// quarter turn when blocked; 0 turns the tie-break off).
    pub tie_break_rad: f64,
}

impl SafetyParams {
    /// The number of arena constraints (four walls or none).
    #[inline]
    fn walls(&self) -> usize {
        if self.arena.is_some() {
            4
        } else {
            0
        }
    }
}

/// A linear constraint `normal · u ≤ bound` on the velocity of the point ahead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfPlane {
    /// The constraint's normal.
    pub normal: Vec2,
    /// Its bound.
    pub bound: f64,
}

impl HalfPlane {
    /// True when `u` satisfies the constraint (within a rounding allowance).
    #[inline]
    pub fn admits(&self, u: Vec2) -> bool {
        self.normal.dot(u) <= self.bound + slack(self.bound, self.normal, u)
    }
}

/// Rounding allowance of a constraint check: a few ulps of the terms involved.
#[inline]
fn slack(bound: f64, n: Vec2, u: Vec2) -> f64 {
    1e-12 * (1.0 + bound.abs() + n.norm() * u.norm())
}

/// The point ahead `p + l r` of a robot at `p` facing `r`.
#[inline]
pub fn point_ahead(p: Vec2, r: Vec2, look_ahead_m: f64) -> Vec2 {
    p + r * look_ahead_m
}

/// The velocity of the point ahead under `twist`: `ν r + l ω S r`.
#[inline]
pub fn ahead_velocity(r: Vec2, twist: Twist, look_ahead_m: f64) -> Vec2 {
    r * twist.linear_mps + r.perp() * (look_ahead_m * twist.angular_radps)
}

/// The twist that moves the point ahead at `u`: `ν = r·u`, `ω = (S r)·u / l`.
#[inline]
pub fn twist_for(r: Vec2, u: Vec2, look_ahead_m: f64) -> Twist {
    Twist {
        linear_mps: r.dot(u),
        angular_radps: r.perp().dot(u) / look_ahead_m,
    }
}

/// Robot `i`'s half of the barrier constraint with a neighbour whose point ahead is at
/// `other`: `−2 (p̃_i − p̃_j)·u ≤ γ h / 2`.
#[inline]
pub fn pair_constraint(me: Vec2, other: Vec2, params: &SafetyParams) -> HalfPlane {
    let d = me - other;
    let h = d.norm_sq() - params.radius_m * params.radius_m;
    HalfPlane {
        normal: d * -2.0,
        bound: params.gain_per_s * h * 0.5,
    }
}

/// A neighbour as the filter sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Neighbour {
    /// Its point ahead, m.
    pub ahead: Vec2,
    /// The velocity of its point ahead, m/s, when it does not yield (read only then).
    pub velocity: Vec2,
    /// It takes its half of the pair (a follower); when it does not (the leader), this robot
    /// takes the whole pair and the neighbour's velocity into account.
    pub yields: bool,
}

impl Neighbour {
    /// A neighbour that takes its half of the pair.
    #[inline]
    pub fn yielding(ahead: Vec2) -> Self {
        Neighbour {
            ahead,
            velocity: Vec2::ZERO,
            yields: true,
        }
    }
}

/// Robot `i`'s constraint with `n`: its half ([`pair_constraint`]) when `n` yields, else the
/// whole barrier with `n`'s velocity `v_j` known: `−2 (p̃_i − p̃_j)·u ≤ γ h − 2 (p̃_i − p̃_j)·v_j`.
#[inline]
pub fn neighbour_constraint(me: Vec2, n: &Neighbour, params: &SafetyParams) -> HalfPlane {
    if n.yields {
        return pair_constraint(me, n.ahead, params);
    }
    let d = me - n.ahead;
    let h = d.norm_sq() - params.radius_m * params.radius_m;
    HalfPlane {
        normal: d * -2.0,
        bound: params.gain_per_s * h - 2.0 * d.dot(n.velocity),
    }
}

/// Wall `k` (0: x ≥ min, 1: x ≤ max, 2: y ≥ min, 3: y ≤ max) of the arena, at `R/2` inside.
#[inline]
pub fn wall_constraint(me: Vec2, arena: &Arena, k: usize, params: &SafetyParams) -> HalfPlane {
    let m = params.radius_m * 0.5;
    let g = params.gain_per_s;
    match k {
        0 => HalfPlane {
            normal: Vec2::new(-1.0, 0.0),
            bound: g * (me.x - arena.min.x - m),
        },
        1 => HalfPlane {
            normal: Vec2::new(1.0, 0.0),
            bound: g * (arena.max.x - me.x - m),
        },
        2 => HalfPlane {
            normal: Vec2::new(0.0, -1.0),
            bound: g * (me.y - arena.min.y - m),
        },
        _ => HalfPlane {
            normal: Vec2::new(0.0, 1.0),
            bound: g * (arena.max.y - me.y - m),
        },
    }
}

/// `v` scaled onto the disc of radius `max` when it lies outside.
#[inline]
fn clamp_to_disc(v: Vec2, max: f64) -> Vec2 {
    let n2 = v.norm_sq();
    if n2 > max * max {
        v * (max / libm::sqrt(n2))
    } else {
        v
    }
}

/// The exact minimiser of `‖u − target‖²` subject to `‖u‖ ≤ max_speed` and
/// `constraint(k)` for `k < count`, or `None` when no `u` satisfies them all.
///
/// Seidel's incremental algorithm: the optimum over the first `k` constraints either
/// satisfies constraint `k` (and stays optimal) or lies on its boundary line, where the
/// problem is one-dimensional: the projection of `target` onto the line, clamped to the
/// interval the earlier constraints and the disc leave. Constraints are visited in index
/// order, so the result is a deterministic function of the inputs.
pub fn solve_qp(
    target: Vec2,
    max_speed: f64,
    count: usize,
    constraint: impl Fn(usize) -> HalfPlane,
) -> Option<Vec2> {
    let mut x = clamp_to_disc(target, max_speed);
    for i in 0..count {
        let c = constraint(i);
        if c.admits(x) {
            continue;
        }
        let n2 = c.normal.norm_sq();
        if n2 == 0.0 {
            // 0 ≤ bound is violated: nothing satisfies it.
            return None;
        }
        let nn = libm::sqrt(n2);
        // The line n·u = b: u = a + t d, a ⟂ d, |d| = 1.
        let a = c.normal * (c.bound / n2);
        let d = c.normal.perp() * (1.0 / nn);
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        if max_speed.is_finite() {
            let rest = max_speed * max_speed - a.norm_sq();
            if rest < -1e-12 * (1.0 + max_speed * max_speed) {
                return None;
            }
            let half = libm::sqrt(rest.max(0.0));
            (lo, hi) = (-half, half);
        }
        for k in 0..i {
            let e = constraint(k);
            let nd = e.normal.dot(d);
            let rhs = e.bound - e.normal.dot(a);
            let tol = slack(e.bound, e.normal, a);
            if nd.abs() <= 1e-12 * (1.0 + e.normal.norm()) {
                if rhs < -tol {
                    return None;
                }
            } else if nd > 0.0 {
                hi = hi.min(rhs / nd);
            } else {
                lo = lo.max(rhs / nd);
            }
        }
        if lo > hi + 1e-12 * (1.0 + lo.abs() + hi.abs()) {
            return None;
        }
        let t = d.dot(target - a);
        let t = if t < lo {
            lo
        } else if t > hi {
            hi.max(lo)
        } else {
            t
        };
        x = a + d * t;
    }
    Some(x)
}

/// What the filter did to one command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Filtered {
    /// The command to apply.
    pub twist: Twist,
    /// The nominal command broke a constraint and was replaced.
    pub intervened: bool,
    /// No command satisfies the constraints: the robot stops (`twist` is zero).
    pub infeasible: bool,
}

/// Filters the nominal twist of a robot at `p` facing `r` against the points ahead of its
/// neighbours (`neighbours`, their points ahead, already within the sensing radius), the arena
/// and the speed limit of `params`.
pub fn filter(
    params: &SafetyParams,
    p: Vec2,
    r: Vec2,
    nominal: Twist,
    neighbours: &[Vec2],
) -> Filtered {
    let me = point_ahead(p, r, params.look_ahead_m);
    filter_with(params, p, r, nominal, neighbours.len(), |k| {
        pair_constraint(me, neighbours[k], params)
    })
}

/// [`filter`] against neighbours that may not yield ([`Neighbour`]): the leader does not
/// yield, so a follower takes the whole of its pair with the leader.
pub fn filter_neighbours(
    params: &SafetyParams,
    p: Vec2,
    r: Vec2,
    nominal: Twist,
    neighbours: &[Neighbour],
) -> Filtered {
    let me = point_ahead(p, r, params.look_ahead_m);
    filter_with(params, p, r, nominal, neighbours.len(), |k| {
        neighbour_constraint(me, &neighbours[k], params)
    })
}

/// The filter over `pairs` pair constraints, `pair(k)` for `k < pairs`.
fn filter_with(
    params: &SafetyParams,
    p: Vec2,
    r: Vec2,
    nominal: Twist,
    pairs: usize,
    pair: impl Fn(usize) -> HalfPlane,
) -> Filtered {
    let l = params.look_ahead_m;
    let me = point_ahead(p, r, l);
    let vmax = params.max_speed_mps;
    // The forward speed saturates; the turn rate is kept, so a saturated robot still turns
    // towards its goal.
    let nominal = if nominal.linear_mps.abs() > vmax {
        Twist {
            linear_mps: vmax.copysign(nominal.linear_mps),
            ..nominal
        }
    } else {
        nominal
    };
    // The disc bounds the filtered velocity by the scale of the saturated nominal one.
    let disc = vmax + l * nominal.angular_radps.abs();
    let u_nom = ahead_velocity(r, nominal, l);
    let walls = params.walls();
    let constraint = |k: usize| -> HalfPlane {
        if k < pairs {
            pair(k)
        } else {
            match &params.arena {
                Some(a) => wall_constraint(me, a, k - pairs, params),
                None => HalfPlane {
                    normal: Vec2::ZERO,
                    bound: 0.0,
                },
            }
        }
    };
    let count = pairs + walls;
    let mut pushes_into_neighbour = false;
    let mut feasible = true;
    for k in 0..count {
        if !constraint(k).admits(u_nom) {
            feasible = false;
            pushes_into_neighbour |= k < pairs;
        }
    }
    if feasible {
        return Filtered {
            twist: nominal,
            intervened: false,
            infeasible: false,
        };
    }
    let solve = |target: Vec2| solve_qp(target, disc, count, constraint);
    let solution = if pushes_into_neighbour && params.tie_break_rad != 0.0 {
        // Keep right; when that presses the robot against a wall, keep left; when that does
        // too, no turn.
        let at_wall = |u: &Vec2| {
            (pairs..count).any(|k| {
                let c = constraint(k);
                c.normal.dot(*u) >= c.bound - slack(c.bound, c.normal, *u) - 1e-9
            })
        };
        let right = solve(turned(u_nom, -params.tie_break_rad)).map(|u| {
            // Blocked (little progress along the nominal): the right-hand rule, a turn that
            // grows to a quarter turn as the progress falls to zero.
            let n2 = u_nom.norm_sq();
            let rho = if n2 > 0.0 { u.dot(u_nom) / n2 } else { 1.0 };
            let k = BLOCKED_PROGRESS;
            if rho >= k {
                return u;
            }
            let w = ((k - rho) / k).min(1.0);
            let angle =
                params.tie_break_rad + (core::f64::consts::FRAC_PI_2 - params.tie_break_rad) * w;
            solve(turned(u_nom, -angle)).unwrap_or(u)
        });
        match right {
            Some(u) if !at_wall(&u) => Some(u),
            _ => match solve(turned(u_nom, params.tie_break_rad)) {
                Some(u) if !at_wall(&u) => Some(u),
                _ => solve(u_nom).or(right),
            },
        }
    } else {
        solve(u_nom)
    };
    match solution {
        Some(u) => Filtered {
            twist: twist_for(r, u, l),
            intervened: true,
            infeasible: false,
        },
        None => Filtered {
            twist: Twist::default(),
            intervened: true,
            infeasible: true,
        },
    }
}

/// Below this progress along the nominal velocity (`u·u_nom / ‖u_nom‖²`) a robot counts as
/// blocked and keeps further right, up to a quarter turn at no progress.
pub const BLOCKED_PROGRESS: f64 = 0.3;

/// `v` turned counter-clockwise by `angle_rad`.
#[inline]
fn turned(v: Vec2, angle_rad: f64) -> Vec2 {
    let (s, c) = (libm::sin(angle_rad), libm::cos(angle_rad));
    Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;

    /// A small deterministic generator in [−1, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// The reference solver: every candidate the optimum can be (the target, its projection
    /// on each line and on the circle, every line–line and line–circle intersection), the
    /// feasible one closest to the target.
    fn brute_force(target: Vec2, vmax: f64, cs: &[HalfPlane]) -> Option<Vec2> {
        let mut cands: Vec<Vec2> = alloc::vec![target];
        if vmax.is_finite() {
            cands.push(clamp_to_disc(target, vmax));
        }
        for (i, c) in cs.iter().enumerate() {
            let n2 = c.normal.norm_sq();
            let a = c.normal * (c.bound / n2);
            let d = c.normal.perp() * (1.0 / libm::sqrt(n2));
            cands.push(a + d * d.dot(target - a));
            if vmax.is_finite() {
                let rest = vmax * vmax - a.norm_sq();
                if rest >= 0.0 {
                    let half = libm::sqrt(rest);
                    cands.push(a + d * half);
                    cands.push(a - d * half);
                }
            }
            for e in &cs[..i] {
                let det = c.normal.cross(e.normal);
                if det.abs() > 1e-14 {
                    // Cramer's rule for c.n·u = c.b, e.n·u = e.b.
                    let x = (c.bound * e.normal.y - e.bound * c.normal.y) / det;
                    let y = (c.normal.x * e.bound - e.normal.x * c.bound) / det;
                    cands.push(Vec2::new(x, y));
                }
            }
        }
        let ok = |u: Vec2| {
            u.norm() <= vmax * (1.0 + 1e-9) + 1e-9
                && cs
                    .iter()
                    .all(|c| c.normal.dot(u) <= c.bound + 1e-9 * (1.0 + c.bound.abs()))
        };
        cands
            .into_iter()
            .filter(|&u| ok(u))
            .min_by(|a, b| (*a - target).norm_sq().total_cmp(&(*b - target).norm_sq()))
    }

    fn random_instance(g: &mut Lcg) -> (Vec2, f64, Vec<HalfPlane>) {
        let target = Vec2::new(g.next() * 3.0, g.next() * 3.0);
        let vmax = if g.next() > 0.0 {
            0.5 + g.next().abs() * 2.0
        } else {
            f64::INFINITY
        };
        let m = ((g.next() + 1.0) * 4.0) as usize;
        let cs = (0..m)
            .map(|_| {
                let n = Vec2::new(g.next(), g.next());
                HalfPlane {
                    normal: if n.norm_sq() < 1e-6 {
                        Vec2::new(1.0, 0.0)
                    } else {
                        n
                    },
                    bound: g.next() * 1.5,
                }
            })
            .collect();
        (target, vmax, cs)
    }

    #[test]
    fn the_incremental_solver_matches_the_enumeration_of_candidates_on_random_instances() {
        let mut g = Lcg(42);
        let (mut feasible, mut infeasible, mut active) = (0, 0, 0);
        for case in 0..20_000 {
            let (target, vmax, cs) = random_instance(&mut g);
            let fast = solve_qp(target, vmax, cs.len(), |k| cs[k]);
            let slow = brute_force(target, vmax, &cs);
            match (fast, slow) {
                (Some(a), Some(b)) => {
                    feasible += 1;
                    active += usize::from((a - target).norm() > 1e-9);
                    let (ca, cb) = ((a - target).norm_sq(), (b - target).norm_sq());
                    assert!(
                        (a - b).norm() < 1e-6 * (1.0 + b.norm()),
                        "case {case}: {a:?} vs {b:?} (costs {ca} {cb})"
                    );
                    assert!(a.norm() <= vmax * (1.0 + 1e-9) + 1e-12, "case {case}");
                    for c in &cs {
                        assert!(c.normal.dot(a) <= c.bound + 1e-9, "case {case}");
                    }
                }
                (None, None) => infeasible += 1,
                (a, b) => panic!("case {case}: solver {a:?}, reference {b:?}"),
            }
        }
        // The instances exercise both outcomes and active constraints.
        assert!(feasible > 2000 && infeasible > 2000 && active > 2000);
    }

    fn params() -> SafetyParams {
        SafetyParams {
            radius_m: 0.5,
            gain_per_s: 2.0,
            look_ahead_m: 0.05,
            max_speed_mps: 1.0,
            arena: None,
            tie_break_rad: 0.2,
        }
    }

    #[test]
    fn the_twist_map_of_the_point_ahead_is_invertible() {
        let r = Vec2::new(0.6, 0.8);
        let tw = Twist {
            linear_mps: 0.3,
            angular_radps: -1.2,
        };
        let back = twist_for(r, ahead_velocity(r, tw, 0.05), 0.05);
        assert!((back.linear_mps - 0.3).abs() < 1e-12);
        assert!((back.angular_radps + 1.2).abs() < 1e-12);
    }

    #[test]
    fn a_safe_nominal_command_passes_through_bit_for_bit() {
        let tw = Twist {
            linear_mps: 0.4,
            angular_radps: 0.1,
        };
        let f = filter(
            &params(),
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            tw,
            &[Vec2::new(-3.0, 0.0)],
        );
        assert_eq!(f.twist, tw);
        assert!(!f.intervened && !f.infeasible);
    }

    #[test]
    fn head_on_robots_slow_down_and_turn_right_instead_of_stopping() {
        let p = params();
        let tw = Twist {
            linear_mps: 1.0,
            angular_radps: 0.0,
        };
        // Me at the origin facing +x; a neighbour's point ahead 0.6 m in front.
        let f = filter(
            &p,
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            tw,
            &[Vec2::new(0.65, 0.0)],
        );
        assert!(f.intervened && !f.infeasible);
        let u = ahead_velocity(Vec2::new(1.0, 0.0), f.twist, p.look_ahead_m);
        // The barrier bound: −2 d·u ≤ γ h / 2 with d = (−0.6, 0), h = 0.36 − 0.25.
        assert!(1.2 * u.x <= 2.0 * 0.11 / 2.0 + 1e-12);
        // Keep right: the sideways component is clockwise (−y) and not zero.
        assert!(u.y < -0.05, "{u:?}");
        // Without the tie-break the projection goes straight at the neighbour, slowly.
        let none = SafetyParams {
            tie_break_rad: 0.0,
            ..p
        };
        let g = filter(
            &none,
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            tw,
            &[Vec2::new(0.65, 0.0)],
        );
        let v = ahead_velocity(Vec2::new(1.0, 0.0), g.twist, p.look_ahead_m);
        assert!(v.y.abs() < 1e-12);
    }

    #[test]
    fn a_blocked_robot_keeps_right_by_up_to_a_quarter_turn() {
        let p = SafetyParams {
            max_speed_mps: 0.8,
            ..params()
        };
        let r = Vec2::new(1.0, 0.0);
        let tw = Twist {
            linear_mps: 0.8,
            angular_radps: 0.0,
        };
        // A neighbour's point ahead right in front at the radius: no progress is possible.
        let me = Vec2::ZERO - r * p.look_ahead_m;
        let f = filter(&p, me, r, tw, &[Vec2::new(0.5, 0.0)]);
        let u = ahead_velocity(r, f.twist, p.look_ahead_m);
        assert!(f.intervened && !f.infeasible);
        // A quarter turn: sideways to the right at the nominal speed, no closer.
        assert!(u.x.abs() < 1e-9 && (u.y + 0.8).abs() < 1e-9, "{u:?}");
        // With a little room ahead (progress above BLOCKED_PROGRESS) only tie_break_rad.
        let g = filter(&p, me, r, tw, &[Vec2::new(0.9, 0.0)]);
        let v = ahead_velocity(r, g.twist, p.look_ahead_m);
        let n = ahead_velocity(r, tw, p.look_ahead_m);
        assert!(v.dot(n) / n.norm_sq() >= BLOCKED_PROGRESS, "{v:?}");
        assert!(v.y < 0.0 && v.y > -0.8 * 0.2f64.sin() - 1e-9, "{v:?}");
    }

    #[test]
    fn against_a_leader_that_does_not_yield_a_follower_takes_the_whole_pair() {
        let p = params();
        let r = Vec2::new(1.0, 0.0);
        let me = Vec2::ZERO - r * p.look_ahead_m;
        let still = Twist::default();
        // The leader's point ahead at the radius, driving at the follower at 0.5 m/s.
        let leader = Neighbour {
            ahead: Vec2::new(0.5, 0.0),
            velocity: Vec2::new(-0.5, 0.0),
            yields: false,
        };
        let c = neighbour_constraint(Vec2::ZERO, &leader, &p);
        assert!((c.bound + 0.5).abs() < 1e-12 && (c.normal.x - 1.0).abs() < 1e-12);
        let f = filter_neighbours(&p, me, r, still, &[leader]);
        let u = ahead_velocity(r, f.twist, p.look_ahead_m);
        // The follower backs away at the leader's speed.
        assert!(u.x <= -0.5 + 1e-9, "{u:?}");
        // A follower in its place would take its half and leave the standing robot be.
        let g = filter_neighbours(&p, me, r, still, &[Neighbour::yielding(leader.ahead)]);
        assert_eq!(g.twist, still);
        assert!(!g.intervened);
        // filter and filter_neighbours agree on yielding neighbours, bit for bit.
        let tw = Twist {
            linear_mps: 0.7,
            angular_radps: 0.3,
        };
        let pts = [Vec2::new(0.6, 0.1), Vec2::new(0.2, -0.5)];
        let ns = pts.map(Neighbour::yielding);
        assert_eq!(
            filter(&p, me, r, tw, &pts),
            filter_neighbours(&p, me, r, tw, &ns)
        );
    }

    #[test]
    fn a_robot_already_inside_the_radius_of_two_neighbours_on_both_sides_stops() {
        let p = SafetyParams {
            max_speed_mps: 0.1,
            ..params()
        };
        let f = filter(
            &p,
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            Twist {
                linear_mps: 0.5,
                angular_radps: 0.0,
            },
            &[Vec2::new(0.35, 0.0), Vec2::new(-0.25, 0.0)],
        );
        assert!(f.infeasible && f.intervened);
        assert_eq!(f.twist, Twist::default());
    }

    #[test]
    fn at_a_wall_the_tie_break_keeps_left_so_the_robot_can_still_turn_away() {
        let p = SafetyParams {
            arena: Some(Arena {
                min: Vec2::new(-3.0, -3.0),
                max: Vec2::new(3.0, 3.0),
            }),
            ..params()
        };
        // Against the top wall facing −x, a neighbour 0.5 m ahead along the wall.
        let r = Vec2::new(-1.0, 0.0);
        let me = Vec2::new(0.42, 2.85) - r * p.look_ahead_m;
        let tw = Twist {
            linear_mps: 0.95,
            angular_radps: 0.45,
        };
        let f = filter(&p, me, r, tw, &[Vec2::new(-0.13, 2.85)]);
        let u = ahead_velocity(r, f.twist, p.look_ahead_m);
        assert!(u.y < -0.1, "{u:?}");
        assert!(f.twist.angular_radps > 2.0, "{f:?}");
    }

    #[test]
    fn the_arena_walls_and_the_speed_limit_hold() {
        let p = SafetyParams {
            arena: Some(Arena {
                min: Vec2::new(-1.0, -1.0),
                max: Vec2::new(1.0, 1.0),
            }),
            ..params()
        };
        let r = Vec2::new(1.0, 0.0);
        let f = filter(
            &p,
            Vec2::new(0.6, 0.0),
            r,
            Twist {
                linear_mps: 3.0,
                angular_radps: 0.0,
            },
            &[],
        );
        let u = ahead_velocity(r, f.twist, p.look_ahead_m);
        // p̃ = 0.65: the wall at 1 − R/2 = 0.75 allows u_x ≤ γ·0.1 = 0.2.
        assert!(u.x <= 0.2 + 1e-12 && u.x > 0.19, "{u:?}");
        // Far from the wall, the forward speed saturates at 1 m/s and the turn is kept.
        let g = filter(
            &p,
            Vec2::ZERO,
            r,
            Twist {
                linear_mps: 3.0,
                angular_radps: 2.0,
            },
            &[],
        );
        assert_eq!(g.twist.linear_mps, 1.0);
        assert_eq!(g.twist.angular_radps, 2.0);
        assert!(!g.intervened);
    }
}
