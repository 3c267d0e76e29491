//! What is measured of a robot over a run: error statistics, events, the drive-energy proxy.

use crate::series::RobotSeries;
use robosync_core::{DiffDrive, Twist};
use robosync_scenario::{RobotModel, Role};
use serde::{Deserialize, Serialize};

/// Accumulates an error signal sampled at every integration step. It keeps squared errors
/// (‖Δp‖² needs no square root per step); the statistics take one root each at the end.
#[derive(Clone, Debug, Default)]
pub struct ErrorAccumulator {
    sum_sq: f64,
    count: u64,
    max_sq: f64,
    max_after_settle_sq: f64,
    settled: u64,
    last_sq: f64,
}

impl ErrorAccumulator {
    /// Adds the error `e_m` at time `t_s`; `settled` when `t_s ≥ settle_s`.
    #[inline]
    pub fn push(&mut self, e_m: f64, settled: bool) {
        self.push_sq(e_m * e_m, settled);
    }

    /// Adds a squared error `e2_m2` (m²).
    #[inline]
    pub fn push_sq(&mut self, e2_m2: f64, settled: bool) {
        self.sum_sq += e2_m2;
        self.count += 1;
        self.max_sq = self.max_sq.max(e2_m2);
        if settled {
            self.max_after_settle_sq = self.max_after_settle_sq.max(e2_m2);
            self.settled += 1;
        }
        self.last_sq = e2_m2;
    }

    /// An accumulator from its parts (the engine's packs keep them per lane):
    /// Σe², the number of samples, max e², max e² after settling (`None` when no sample was
    /// taken at t ≥ settle), the last e².
    pub fn from_parts(
        sum_sq: f64,
        count: u64,
        max_sq: f64,
        max_after_settle_sq: Option<f64>,
        last_sq: f64,
    ) -> Self {
        ErrorAccumulator {
            sum_sq,
            count,
            max_sq,
            max_after_settle_sq: max_after_settle_sq.unwrap_or(0.0),
            // The count of settled samples is not kept by the packs; one stands for "some".
            settled: u64::from(max_after_settle_sq.is_some()),
            last_sq,
        }
    }

    /// The statistics so far.
    pub fn finish(&self) -> ErrorMetrics {
        ErrorMetrics {
            error_rms_m: if self.count == 0 {
                0.0
            } else {
                (self.sum_sq / self.count as f64).sqrt()
            },
            error_max_m: self.max_sq.sqrt(),
            error_final_m: self.last_sq.sqrt(),
            error_max_after_settle_m: (self.settled > 0).then(|| self.max_after_settle_sq.sqrt()),
        }
    }
}

/// The error statistics the issue tracker and papers quote.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorMetrics {
    /// Root mean square over every step of the run, m.
    pub error_rms_m: f64,
    /// Largest error over the run, m.
    pub error_max_m: f64,
    /// Error at the end of the run, m.
    pub error_final_m: f64,
    /// Largest error for t ≥ `metrics.settle_s`, m; `None` (JSON `null`) when the run took no
    /// sample at or after that time: an empty window says nothing about tracking, so it is
    /// never reported as 0.
    pub error_max_after_settle_m: Option<f64>,
}

impl ErrorMetrics {
    /// `error_max_after_settle_m` for a table: the value in `{:.3e}`, or the reason it is
    /// missing.
    pub fn max_after_settle_text(&self) -> String {
        match self.error_max_after_settle_m {
            Some(e) => format!("{e:.3e}"),
            None => NO_SETTLED_SAMPLES.to_string(),
        }
    }
}

/// What a table prints for `error_max_after_settle_m` when no sample was taken at or after
/// `metrics.settle_s`.
pub const NO_SETTLED_SAMPLES: &str = "no samples";

/// Counters of exceptional events.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Events {
    /// Steps in which some stage met ‖ξ‖ ≈ 0 and held the desired heading.
    pub singular_steps: u64,
    /// Steps in which the wheel-speed limit scaled a command down.
    pub wheel_limited_steps: u64,
}

/// Metrics of one robot.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotMetrics {
    /// Robot id.
    pub id: String,
    /// Leader or follower.
    pub role: Role,
    /// Error statistics.
    #[serde(flatten)]
    pub errors: ErrorMetrics,
    /// Drive-energy proxy Σ(ω_L² + ω_R²)·dt over the run, rad²/s: the wheel speeds of the
    /// command applied in each step (after any limit), through the robot model. Compares
    /// gain choices: higher gains turn the wheels harder.
    pub energy_rad2_per_s: f64,
}

/// Σ(ω_L² + ω_R²)·dt of one step's command: the drive-energy proxy of [`RobotMetrics`].
/// With `ω_{R,L} = (ν ± ωℓ/2)/r`, `ω_L² + ω_R² = 2(ν² + (ωℓ/2)²)/r²`, computed in that form
/// (no division per step; the follower kernel uses the same operations).
#[inline]
pub fn wheel_energy(drive: &DiffDrive, twist: Twist, dt_s: f64) -> f64 {
    let half_turn = twist.angular_radps * (drive.wheel_separation_m / 2.0);
    (twist.linear_mps * twist.linear_mps + half_turn * half_turn) * wheel_energy_scale(drive, dt_s)
}

/// `2·dt/r²`, the constant factor of [`wheel_energy`].
#[inline]
pub fn wheel_energy_scale(drive: &DiffDrive, dt_s: f64) -> f64 {
    2.0 * dt_s / (drive.wheel_radius_m * drive.wheel_radius_m)
}

/// The energy proxy `Σ (ω_L² + ω_R²)·dt_s` of recorded commands sampled every `dt_s`,
/// rad²/s, for records without the engine's per-step sum (real nodes): the same
/// [`wheel_energy`] per recorded command.
pub fn recorded_energy(series: &RobotSeries, model: &RobotModel, dt_s: f64) -> f64 {
    let drive = model.drive(); // the conversion does not depend on the wheel limit
    series
        .nu_mps
        .iter()
        .zip(&series.omega_radps)
        .map(|(&linear_mps, &angular_radps)| {
            wheel_energy(
                &drive,
                robosync_core::Twist {
                    linear_mps,
                    angular_radps,
                },
                dt_s,
            )
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_a_known_signal() {
        let mut a = ErrorAccumulator::default();
        for (i, e) in [3.0, 4.0, 1.0, 2.0].into_iter().enumerate() {
            a.push(e, i >= 2);
        }
        let m = a.finish();
        assert_eq!(m.error_max_m, 4.0);
        assert_eq!(m.error_max_after_settle_m, Some(2.0));
        assert_eq!(m.error_final_m, 2.0);
        assert!((m.error_rms_m - (30.0f64 / 4.0).sqrt()).abs() < 1e-15);
    }

    #[test]
    fn an_empty_settle_window_has_no_maximum_not_zero() {
        let mut a = ErrorAccumulator::default();
        for e in [3.0, 4.0] {
            a.push(e, false);
        }
        let m = a.finish();
        assert_eq!(m.error_max_after_settle_m, None);
        assert_eq!(m.max_after_settle_text(), NO_SETTLED_SAMPLES);
        let json = serde_json::to_value(m).unwrap();
        assert!(json["error_max_after_settle_m"].is_null(), "{json}");
        // One settled sample of error 0 is a real 0.
        a.push(0.0, true);
        assert_eq!(a.finish().error_max_after_settle_m, Some(0.0));
        let parts = ErrorAccumulator::from_parts(25.0, 2, 16.0, None, 16.0).finish();
        assert_eq!(parts.error_max_after_settle_m, None);
    }

    #[test]
    fn energy_of_a_straight_run_is_twice_the_wheel_speed_squared() {
        let model = RobotModel {
            wheel_radius_m: 0.05,
            wheel_separation_m: 0.2,
            max_wheel_speed_radps: None,
        };
        let series = RobotSeries {
            nu_mps: vec![0.1; 10],
            omega_radps: vec![0.0; 10],
            ..Default::default()
        };
        // ω_L = ω_R = ν/r = 2 rad/s: (4 + 4)·0.01 per sample, 10 samples.
        let e = recorded_energy(&series, &model, 0.01);
        assert!((e - 0.8).abs() < 1e-12, "{e}");
        // Turning on the spot: ω_R = −ω_L = ωℓ/(2r) = 2 rad/s for ω = 1 rad/s.
        let spin = RobotSeries {
            nu_mps: vec![0.0; 10],
            omega_radps: vec![1.0; 10],
            ..Default::default()
        };
        assert!((recorded_energy(&spin, &model, 0.01) - 0.8).abs() < 1e-12);
    }
}
