//! The almost-global trajectory-tracking controller with dynamic extension ξ (docs/design.md §1).
//!
//! ```text
//! ξ̇  = −Λ₂ ξ − Λ₃ (p − p_ref) + a_ref + Λ₂ v_ref      (19c), ‖ξ(0)‖ ≠ 0
//! r_d = ξ/‖ξ‖,   ω_d = (ξ₁ξ̇₂ − ξ₂ξ̇₁)/‖ξ‖²             (E2)
//! ν   = ‖ξ‖,     ω   = ω_d + λ₁ r_dᵀ S r              (E3, E4)
//! plant: ṗ = ν r,  ṙ = ω S r
//! ```
//!
//! The leader's reference is the desired trajectory with its acceleration. A follower's is
//! built from what it receives: in [`ControlMode::Paper`] the paper's law (28), which has no
//! acceleration term, and in [`ControlMode::FeedForward`] the sender's ξ̇ as `a_ref` (E7).
//!
//! Near `‖ξ‖ = 0` the desired heading is undefined; the controller then holds the last `r_d`,
//! sets `ω_d = 0` and flags the command, so it never produces NaN.

use crate::geometry::{Heading, Vec2};
use crate::kinematics::{DiffDrive, Twist};
use core::fmt;

/// Below this `‖ξ‖` (m/s) the desired heading is held instead of computed.
pub const XI_SINGULAR_MPS: f64 = 1e-9;

/// A 2×2 matrix, row-major.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Mat2(pub [[f64; 2]; 2]);

impl Mat2 {
    /// The identity.
    pub const IDENTITY: Mat2 = Mat2([[1.0, 0.0], [0.0, 1.0]]);

    /// `k I`.
    pub const fn scalar(k: f64) -> Mat2 {
        Mat2([[k, 0.0], [0.0, k]])
    }

    /// `M v`.
    #[inline]
    pub fn apply(&self, v: Vec2) -> Vec2 {
        let m = &self.0;
        Vec2::new(m[0][0] * v.x + m[0][1] * v.y, m[1][0] * v.x + m[1][1] * v.y)
    }

    /// True when `vᵀ M v > 0` for every `v ≠ 0`, i.e. the symmetric part is positive definite.
    pub fn is_positive_definite(&self) -> bool {
        let m = &self.0;
        let off = (m[0][1] + m[1][0]) / 2.0;
        m[0][0] > 0.0 && m[0][0] * m[1][1] - off * off > 0.0
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().flatten().all(|x| x.is_finite())
    }
}

/// Controller gains: λ₁ > 0 and Λ₂, Λ₃ positive definite (E6).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Gains {
    /// Heading gain λ₁, 1/s.
    pub lambda1: f64,
    /// Velocity-error gain Λ₂, 1/s.
    pub lambda2: Mat2,
    /// Position-error gain Λ₃, 1/s².
    pub lambda3: Mat2,
}

impl Gains {
    /// The paper's gains: λ₁ = 2.5, Λ₂ = 2I, Λ₃ = 3I.
    pub const PAPER: Gains = Gains {
        lambda1: 2.5,
        lambda2: Mat2::scalar(2.0),
        lambda3: Mat2::scalar(3.0),
    };

    /// Checks E6; the error names the offending gain.
    pub fn validate(&self) -> Result<(), GainsError> {
        if !(self.lambda1.is_finite() && self.lambda1 > 0.0) {
            return Err(GainsError::Lambda1NotPositive(self.lambda1));
        }
        for (name, m) in [("lambda2", &self.lambda2), ("lambda3", &self.lambda3)] {
            if !m.is_finite() || !m.is_positive_definite() {
                return Err(GainsError::NotPositiveDefinite { name, matrix: m.0 });
            }
        }
        Ok(())
    }
}

/// Why a set of gains is refused.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum GainsError {
    /// λ₁ must be a finite positive number.
    Lambda1NotPositive(f64),
    /// Λ₂ or Λ₃ is not positive definite (or not finite).
    NotPositiveDefinite {
        /// `lambda2` or `lambda3`.
        name: &'static str,
        /// The matrix given.
        matrix: [[f64; 2]; 2],
    },
}

impl fmt::Display for GainsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GainsError::Lambda1NotPositive(v) => {
                write!(f, "lambda1 = {v} is not allowed: it must be a finite number > 0 (the paper uses 2.5)")
            }
            GainsError::NotPositiveDefinite { name, matrix } => write!(
                f,
                "{name} = {matrix:?} is not positive definite: use a matrix whose symmetric part has positive eigenvalues, e.g. [[2.0, 0.0], [0.0, 2.0]]"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for GainsError {}

/// How a follower builds its reference from the frames it receives (E7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ControlMode {
    /// The paper's law (28): position and velocity only, no acceleration.
    #[default]
    Paper,
    /// (28) plus the sender's ξ̇ as acceleration feed-forward.
    #[cfg_attr(feature = "serde", serde(alias = "feed_forward"))]
    Feedforward,
}

/// What a robot tracks at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    /// `p_ref`, m.
    pub position: Vec2,
    /// `v_ref`, m/s.
    pub velocity: Vec2,
    /// `a_ref`, m/s² (zero in paper mode for followers).
    pub acceleration: Vec2,
}

impl From<crate::trajectory::TrajectorySample> for Reference {
    /// The leader's reference: the desired trajectory with its acceleration.
    #[inline]
    fn from(d: crate::trajectory::TrajectorySample) -> Self {
        Reference {
            position: d.position,
            velocity: d.velocity,
            acceleration: d.acceleration,
        }
    }
}

/// The integrated state of one robot with its controller: pose `(p, r)` and ξ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackingState {
    /// Position p, m.
    pub position: Vec2,
    /// Heading r.
    pub heading: Heading,
    /// Dynamic extension ξ, m/s (the commanded velocity vector).
    pub xi: Vec2,
}

/// One evaluation of the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// (ν, ω) sent to the plant.
    pub twist: Twist,
    /// ξ̇, m/s².
    pub xi_dot: Vec2,
    /// Desired heading r_d = ξ/‖ξ‖ (held from the last call when singular).
    pub desired_heading: Heading,
    /// True when ‖ξ‖ was below [`XI_SINGULAR_MPS`] and r_d was held.
    pub singular: bool,
    /// True when the wheel-speed limit scaled the twist down.
    pub wheel_limited: bool,
}

/// Evaluates the controller at position `p`, heading vector `r` (unit, or an RK4 stage value
/// close to unit) and extension `xi` against `reference`; `last_rd` is used when ‖ξ‖ ≈ 0.
#[inline(always)]
pub fn control(
    gains: &Gains,
    p: Vec2,
    r: Vec2,
    xi: Vec2,
    reference: &Reference,
    last_rd: Heading,
) -> Command {
    let xi_dot = reference.acceleration + gains.lambda2.apply(reference.velocity - xi)
        - gains.lambda3.apply(p - reference.position);
    let xi_sq = xi.norm_sq();
    let nu = libm::sqrt(xi_sq);
    // One division: r_d = ξ·(1/‖ξ‖), ω_d = (ξ × ξ̇)·(1/‖ξ‖)².
    let (rd, omega_d, singular) = if nu > XI_SINGULAR_MPS {
        let inv = 1.0 / nu;
        (xi * inv, xi.cross(xi_dot) * (inv * inv), false)
    } else {
        (last_rd.vector(), 0.0, true)
    };
    // r_dᵀ S r = sin(θ_d − θ) (E3).
    let omega = omega_d + gains.lambda1 * rd.dot(r.perp());
    Command {
        twist: Twist {
            linear_mps: nu,
            angular_radps: omega,
        },
        xi_dot,
        // ξ/‖ξ‖ is unit to within an ulp: no second normalisation on the hot path.
        desired_heading: if singular {
            last_rd
        } else {
            Heading::from_unit(rd)
        },
        singular,
        wheel_limited: false,
    }
}

/// Time derivatives `(ṗ, ṙ, ξ̇)` of the closed loop, with the command that produced them.
/// With `drive`, the twist the plant receives is first limited by its wheel-speed limit
/// ([`DiffDrive::limit_twist`]); the returned command is then the limited one.
#[inline(always)]
pub fn closed_loop_derivative(
    gains: &Gains,
    p: Vec2,
    r: Vec2,
    xi: Vec2,
    reference: &Reference,
    last_rd: Heading,
    drive: Option<&DiffDrive>,
) -> ([Vec2; 3], Command) {
    ClosedLoop {
        gains,
        drive,
        dt_s: 0.0,
    }
    .derivative(p, r, xi, reference, last_rd, &mut |_, _, t| t)
}

/// What one robot's closed loop keeps from step to step besides its state and its reference:
/// the controller's gains, the drive whose wheel-speed limit the plant's twist goes through
/// (if any) and the RK4 step. The controller, the safety filter's step and the engines pass
/// this one value where they would pass the three.
#[derive(Clone, Copy, Debug)]
pub struct ClosedLoop<'a> {
    /// The controller's gains.
    pub gains: &'a Gains,
    /// The drive of the robot, when its wheel speeds are limited.
    pub drive: Option<&'a DiffDrive>,
    /// Length of one RK4 step, s (unused by [`ClosedLoop::derivative`]).
    pub dt_s: f64,
}

impl ClosedLoop<'_> {
    /// [`closed_loop_derivative`] with `filter(p, r, twist)` between the controller and the
    /// wheel limit (a safety filter, [`crate::safety`]); the identity filter gives the same
    /// bits.
    #[inline(always)]
    pub fn derivative(
        &self,
        p: Vec2,
        r: Vec2,
        xi: Vec2,
        reference: &Reference,
        last_rd: Heading,
        filter: &mut impl FnMut(Vec2, Vec2, Twist) -> Twist,
    ) -> ([Vec2; 3], Command) {
        let mut c = control(self.gains, p, r, xi, reference, last_rd);
        c.twist = filter(p, r, c.twist);
        if let Some(d) = self.drive {
            let (t, clipped) = d.limit_twist(c.twist);
            c.twist = t;
            c.wheel_limited = clipped;
        }
        let p_dot = r * c.twist.linear_mps;
        let r_dot = r.perp() * c.twist.angular_radps;
        ([p_dot, r_dot, c.xi_dot], c)
    }

    /// One classical RK4 step of length `dt_s` with `filter(p, r, twist)` applied to the
    /// command of every stage before the wheel limit: a safety filter whose inputs other than
    /// the robot's own pose are held over the step (the identity filter gives [`rk4_step`]'s
    /// bits). `reference_at(τ)` gives the reference at `t + τ` for τ ∈ {0, dt/2, dt}.
    pub fn rk4_step(
        &self,
        s: &TrackingState,
        reference_at: impl Fn(f64) -> Reference,
        last_rd: Heading,
        mut filter: impl FnMut(Vec2, Vec2, Twist) -> Twist,
    ) -> StepOutcome {
        let dt_s = self.dt_s;
        let (p, r, xi) = (s.position, s.heading.vector(), s.xi);
        let h = dt_s / 2.0;
        let r0 = reference_at(0.0);
        let ([k1p, k1r, k1x], c1) = self.derivative(p, r, xi, &r0, last_rd, &mut filter);
        let rd1 = c1.desired_heading;
        let r_mid = reference_at(h);
        let ([k2p, k2r, k2x], c2) = self.derivative(
            p + k1p * h,
            r + k1r * h,
            xi + k1x * h,
            &r_mid,
            rd1,
            &mut filter,
        );
        let ([k3p, k3r, k3x], c3) = self.derivative(
            p + k2p * h,
            r + k2r * h,
            xi + k2x * h,
            &r_mid,
            c2.desired_heading,
            &mut filter,
        );
        let r_end = reference_at(dt_s);
        let ([k4p, k4r, k4x], c4) = self.derivative(
            p + k3p * dt_s,
            r + k3r * dt_s,
            xi + k3x * dt_s,
            &r_end,
            c3.desired_heading,
            &mut filter,
        );
        let w = dt_s / 6.0;
        let p_next = p + (k1p + (k2p + k3p) * 2.0 + k4p) * w;
        let r_next = r + (k1r + (k2r + k3r) * 2.0 + k4r) * w;
        let xi_next = xi + (k1x + (k2x + k3x) * 2.0 + k4x) * w;
        StepOutcome {
            state: TrackingState {
                position: p_next,
                heading: Heading::from_near_unit(r_next).unwrap_or(s.heading),
                xi: xi_next,
            },
            command: c1,
            last_rd: c4.desired_heading,
            singular: c1.singular || c2.singular || c3.singular || c4.singular,
            wheel_limited: c1.wheel_limited
                || c2.wheel_limited
                || c3.wheel_limited
                || c4.wheel_limited,
        }
    }
}

/// Result of one RK4 step of a single robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// The state at `t + dt`.
    pub state: TrackingState,
    /// The command evaluated at the start of the step (what a logger records at `t`).
    pub command: Command,
    /// The last desired heading seen (to hold through a later singularity).
    pub last_rd: Heading,
    /// True when any stage hit the ‖ξ‖ ≈ 0 singularity.
    pub singular: bool,
    /// True when any stage was limited by the wheel speeds.
    pub wheel_limited: bool,
}

/// One classical RK4 step of the closed loop over `dt_s`. `reference_at(τ)` gives the
/// reference at `t + τ` for τ ∈ {0, dt/2, dt} (a held reference ignores τ). The heading is
/// integrated as a vector of R² (whose exact flow keeps it on S¹) and projected back at the end
/// ([`Heading::from_near_unit`]).
/// `drive` applies a wheel-speed limit (see [`closed_loop_derivative`]).
pub fn rk4_step(
    gains: &Gains,
    s: &TrackingState,
    dt_s: f64,
    reference_at: impl Fn(f64) -> Reference,
    last_rd: Heading,
    drive: Option<&DiffDrive>,
) -> StepOutcome {
    ClosedLoop { gains, drive, dt_s }.rk4_step(s, reference_at, last_rd, |_, _, t| t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{Trajectory, TrajectoryKind};

    fn track(traj: TrajectoryKind, theta0: f64, p0: Vec2, duration_s: f64) -> f64 {
        let dt = 0.001;
        let mut s = TrackingState {
            position: p0,
            heading: Heading::from_angle(theta0),
            xi: Vec2::new(0.1, 0.1),
        };
        let mut rd = Heading::from_vector(s.xi).unwrap();
        let n = (duration_s / dt) as usize;
        let mut worst_late = 0.0f64;
        for k in 0..n {
            let t = k as f64 * dt;
            let reference = |tau: f64| {
                let d = traj.sample(t + tau);
                Reference {
                    position: d.position,
                    velocity: d.velocity,
                    acceleration: d.acceleration,
                }
            };
            let out = rk4_step(&Gains::PAPER, &s, dt, reference, rd, None);
            assert!(out.state.position.is_finite() && out.state.xi.is_finite());
            s = out.state;
            rd = out.last_rd;
            if t + dt >= duration_s - 10.0 {
                let e = (s.position - traj.sample(t + dt).position).norm();
                worst_late = worst_late.max(e);
            }
        }
        worst_late
    }

    #[test]
    fn leader_converges_on_lemniscate_from_many_headings() {
        // Includes headings nearly opposite to the initial desired direction (almost-global).
        for theta0 in [
            0.0,
            1.0,
            -2.0,
            3.0,
            core::f64::consts::PI - 1e-3,
            -core::f64::consts::PI + 1e-3,
        ] {
            let e = track(TrajectoryKind::paper_lemniscate(), theta0, Vec2::ZERO, 40.0);
            assert!(e < 1e-4, "theta0 = {theta0}: late error {e}");
        }
    }

    #[test]
    fn leader_converges_on_circle_from_far_and_opposite() {
        let circle = TrajectoryKind::Circle {
            radius_m: 1.0,
            angular_speed_radps: 0.3,
            phase_rad: 0.0,
            center_m: [0.0, 0.0],
        };
        for (theta0, p0) in [
            (0.0, Vec2::new(0.0, 0.0)),
            (3.1, Vec2::new(2.0, -1.0)),
            (-1.5, Vec2::new(-3.0, 3.0)),
        ] {
            let e = track(circle, theta0, p0, 40.0);
            assert!(e < 1e-4, "theta0 = {theta0}, p0 = {p0:?}: late error {e}");
        }
    }

    #[test]
    fn singular_xi_holds_heading_without_nan() {
        let rd = Heading::from_angle(0.7);
        let c = control(
            &Gains::PAPER,
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            Vec2::ZERO,
            &Reference::default(),
            rd,
        );
        assert!(c.singular);
        assert_eq!(c.desired_heading, rd);
        assert!(c.twist.linear_mps == 0.0 && c.twist.angular_radps.is_finite());
    }

    #[test]
    fn gains_validation_names_the_gain() {
        assert!(Gains::PAPER.validate().is_ok());
        let g = Gains {
            lambda1: 0.0,
            ..Gains::PAPER
        };
        assert!(g.validate().unwrap_err().to_string().contains("lambda1"));
        let g = Gains {
            lambda3: Mat2([[1.0, 0.0], [0.0, -1.0]]),
            ..Gains::PAPER
        };
        assert!(g.validate().unwrap_err().to_string().contains("lambda3"));
        let g = Gains {
            lambda2: Mat2([[f64::NAN, 0.0], [0.0, 1.0]]),
            ..Gains::PAPER
        };
        assert!(g.validate().unwrap_err().to_string().contains("lambda2"));
    }

    #[test]
    fn e2_sign_gives_the_rotation_rate_of_r_d() {
        // d/dt(ξ/‖ξ‖) = ω_d S r_d: check numerically for an arbitrary ξ, ξ̇.
        let xi = Vec2::new(0.3, -0.2);
        let xi_dot = Vec2::new(-0.5, 0.9);
        let h = 1e-7;
        let rd0 = xi / xi.norm();
        let xi1 = xi + xi_dot * h;
        let rd1 = xi1 / xi1.norm();
        let omega_d = xi.cross(xi_dot) / xi.norm_sq();
        let fd = (rd1 - rd0) / h;
        assert!((fd - rd0.perp() * omega_d).norm() < 1e-6);
    }
}
