//! Error statistics of one robot over a run.

use robosync_core::WheelSpeeds;
use serde::{Deserialize, Serialize};

/// One term of the drive-energy proxy: `(ω_L² + ω_R²)·dt_s`, rad²/s, for wheel speeds held
/// over `dt_s`. Summed over a run it compares how hard gain choices drive the wheels
/// (motor losses grow with the square of speed and torque); it is not a battery model.
#[inline]
pub fn energy_increment(w: WheelSpeeds, dt_s: f64) -> f64 {
    (w.left_radps * w.left_radps + w.right_radps * w.right_radps) * dt_s
}

/// Accumulates an error signal sampled at every integration step.
#[derive(Clone, Debug, Default)]
pub struct ErrorAccumulator {
    sum_sq: f64,
    count: u64,
    max: f64,
    max_after_settle: f64,
    last: f64,
}

impl ErrorAccumulator {
    /// Adds the error `e_m` at time `t_s`; `settled` when `t_s ≥ settle_s`.
    #[inline]
    pub fn push(&mut self, e_m: f64, settled: bool) {
        self.sum_sq += e_m * e_m;
        self.count += 1;
        self.max = self.max.max(e_m);
        if settled {
            self.max_after_settle = self.max_after_settle.max(e_m);
        }
        self.last = e_m;
    }

    /// The statistics so far.
    pub fn finish(&self) -> ErrorMetrics {
        ErrorMetrics {
            error_rms_m: if self.count == 0 {
                0.0
            } else {
                (self.sum_sq / self.count as f64).sqrt()
            },
            error_max_m: self.max,
            error_final_m: self.last,
            error_max_after_settle_m: self.max_after_settle,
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
    /// Largest error for t ≥ `metrics.settle_s`, m.
    pub error_max_after_settle_m: f64,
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
        assert_eq!(m.error_max_after_settle_m, 2.0);
        assert_eq!(m.error_final_m, 2.0);
        assert!((m.error_rms_m - (30.0f64 / 4.0).sqrt()).abs() < 1e-15);
    }
}
