//! Desired trajectories `p_d(t)` with analytic velocity and acceleration.
//!
//! The controller needs `p_d`, `ṗ_d` and `p̈_d` and assumes `‖ṗ_d(t)‖ > α > 0` (the paper's
//! §3.1); [`check_speed`] verifies that assumption over a run before anything moves.

use crate::geometry::Vec2;

/// Position, velocity and acceleration of a reference at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrajectorySample {
    /// Position, m.
    pub position: Vec2,
    /// Velocity, m/s.
    pub velocity: Vec2,
    /// Acceleration, m/s².
    pub acceleration: Vec2,
}

/// A twice-differentiable planar path parametrised by time.
pub trait Trajectory {
    /// The reference at time `t_s`.
    fn sample(&self, t_s: f64) -> TrajectorySample;
}

/// The built-in trajectories.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)
)]
pub enum TrajectoryKind {
    /// The paper's lemniscate (11)–(12): `x = c_x + a sin(w₁ t)`, `y = c_y + a sin(w₂ t)`.
    Lemniscate {
        /// Amplitude a, m.
        amplitude_m: f64,
        /// Frequency w₁ of x, rad/s.
        w1_radps: f64,
        /// Frequency w₂ of y, rad/s.
        w2_radps: f64,
        /// Centre (c_x, c_y), m.
        #[cfg_attr(feature = "serde", serde(default))]
        center_m: [f64; 2],
    },
    /// A circle travelled at constant angular speed: `c + R (cos(Ωt+φ), sin(Ωt+φ))`.
    Circle {
        /// Radius R, m.
        radius_m: f64,
        /// Angular speed Ω, rad/s (negative: clockwise).
        angular_speed_radps: f64,
        /// Phase φ at t = 0, rad.
        #[cfg_attr(feature = "serde", serde(default))]
        phase_rad: f64,
        /// Centre, m.
        #[cfg_attr(feature = "serde", serde(default))]
        center_m: [f64; 2],
    },
    /// A straight line at constant velocity: `p₀ + v t`.
    Line {
        /// Start point p₀, m.
        #[cfg_attr(feature = "serde", serde(default))]
        start_m: [f64; 2],
        /// Velocity v, m/s.
        velocity_mps: [f64; 2],
    },
}

impl TrajectoryKind {
    /// The paper's lemniscate: a = 0.8 m, w₁ = 2π/50, w₂ = 2π/25 rad/s, centred at the origin.
    pub fn paper_lemniscate() -> Self {
        TrajectoryKind::Lemniscate {
            amplitude_m: 0.8,
            w1_radps: 2.0 * core::f64::consts::PI / 50.0,
            w2_radps: 2.0 * core::f64::consts::PI / 25.0,
            center_m: [0.0, 0.0],
        }
    }

    /// The numbers of the variant with their field names, for validation messages.
    pub fn fields(&self) -> alloc::vec::Vec<(&'static str, f64)> {
        use alloc::vec;
        match *self {
            TrajectoryKind::Lemniscate {
                amplitude_m,
                w1_radps,
                w2_radps,
                center_m,
            } => vec![
                ("amplitude_m", amplitude_m),
                ("w1_radps", w1_radps),
                ("w2_radps", w2_radps),
                ("center_m[0]", center_m[0]),
                ("center_m[1]", center_m[1]),
            ],
            TrajectoryKind::Circle {
                radius_m,
                angular_speed_radps,
                phase_rad,
                center_m,
            } => vec![
                ("radius_m", radius_m),
                ("angular_speed_radps", angular_speed_radps),
                ("phase_rad", phase_rad),
                ("center_m[0]", center_m[0]),
                ("center_m[1]", center_m[1]),
            ],
            TrajectoryKind::Line {
                start_m,
                velocity_mps,
            } => vec![
                ("start_m[0]", start_m[0]),
                ("start_m[1]", start_m[1]),
                ("velocity_mps[0]", velocity_mps[0]),
                ("velocity_mps[1]", velocity_mps[1]),
            ],
        }
    }
}

impl Trajectory for TrajectoryKind {
    fn sample(&self, t: f64) -> TrajectorySample {
        match *self {
            TrajectoryKind::Lemniscate {
                amplitude_m: a,
                w1_radps: w1,
                w2_radps: w2,
                center_m,
            } => {
                let (s1, c1) = (libm::sin(w1 * t), libm::cos(w1 * t));
                let (s2, c2) = (libm::sin(w2 * t), libm::cos(w2 * t));
                TrajectorySample {
                    position: Vec2::new(center_m[0] + a * s1, center_m[1] + a * s2),
                    velocity: Vec2::new(a * w1 * c1, a * w2 * c2),
                    acceleration: Vec2::new(-a * w1 * w1 * s1, -a * w2 * w2 * s2),
                }
            }
            TrajectoryKind::Circle {
                radius_m: r,
                angular_speed_radps: w,
                phase_rad,
                center_m,
            } => {
                let u = w * t + phase_rad;
                let (s, c) = (libm::sin(u), libm::cos(u));
                TrajectorySample {
                    position: Vec2::new(center_m[0] + r * c, center_m[1] + r * s),
                    velocity: Vec2::new(-r * w * s, r * w * c),
                    acceleration: Vec2::new(-r * w * w * c, -r * w * w * s),
                }
            }
            TrajectoryKind::Line {
                start_m,
                velocity_mps,
            } => {
                let v = Vec2::from(velocity_mps);
                TrajectorySample {
                    position: Vec2::from(start_m) + v * t,
                    velocity: v,
                    acceleration: Vec2::ZERO,
                }
            }
        }
    }
}

/// The slowest point of a trajectory over a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedMinimum {
    /// Time of the minimum, s.
    pub t_s: f64,
    /// `‖ṗ_d‖` there, m/s.
    pub speed_mps: f64,
}

/// The minimum of `‖ṗ_d(t)‖` over `t = 0, step, 2·step, …, duration` (both ends included).
pub fn min_speed(traj: &impl Trajectory, duration_s: f64, step_s: f64) -> SpeedMinimum {
    let n = libm::ceil(duration_s / step_s) as u64;
    let mut best = SpeedMinimum {
        t_s: 0.0,
        speed_mps: f64::INFINITY,
    };
    for k in 0..=n {
        let t = (k as f64 * step_s).min(duration_s);
        let s = traj.sample(t).velocity.norm();
        // A NaN speed must surface as a violation, so it wins over any number.
        if s.is_nan() || s < best.speed_mps {
            best = SpeedMinimum {
                t_s: t,
                speed_mps: s,
            };
        }
    }
    best
}

/// Checks the assumption `‖ṗ_d(t)‖ > α` on the grid of [`min_speed`]; `Err` carries the
/// slowest point when it fails.
pub fn check_speed(
    traj: &impl Trajectory,
    duration_s: f64,
    step_s: f64,
    alpha_mps: f64,
) -> Result<SpeedMinimum, SpeedMinimum> {
    let m = min_speed(traj, duration_s, step_s);
    if m.speed_mps > alpha_mps {
        Ok(m)
    } else {
        Err(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> [TrajectoryKind; 3] {
        [
            TrajectoryKind::paper_lemniscate(),
            TrajectoryKind::Circle {
                radius_m: 1.5,
                angular_speed_radps: -0.4,
                phase_rad: 0.3,
                center_m: [1.0, -2.0],
            },
            TrajectoryKind::Line {
                start_m: [1.0, 2.0],
                velocity_mps: [0.3, -0.1],
            },
        ]
    }

    #[test]
    fn derivatives_match_central_differences() {
        let h = 1e-5;
        for traj in all() {
            for i in 0..200 {
                let t = i as f64 * 0.37;
                let (m, c, p) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
                let v_fd = (p.position - m.position) / (2.0 * h);
                let a_fd = (p.velocity - m.velocity) / (2.0 * h);
                assert!(
                    (v_fd - c.velocity).norm() < 1e-8,
                    "{traj:?} velocity at t={t}"
                );
                assert!(
                    (a_fd - c.acceleration).norm() < 1e-8,
                    "{traj:?} acceleration at t={t}"
                );
            }
        }
    }

    #[test]
    fn paper_lemniscate_speed_stays_above_alpha() {
        let m = check_speed(&TrajectoryKind::paper_lemniscate(), 50.0, 0.001, 0.01).unwrap();
        assert!(m.speed_mps > 0.05 && m.speed_mps < 0.1, "{m:?}");
    }

    #[test]
    fn a_stopping_line_violates_the_assumption() {
        let line = TrajectoryKind::Line {
            start_m: [0.0, 0.0],
            velocity_mps: [0.0, 0.0],
        };
        let e = check_speed(&line, 10.0, 0.1, 0.01).unwrap_err();
        assert_eq!(e.speed_mps, 0.0);
    }
}
