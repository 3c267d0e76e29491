//! Error statistics of one robot over a run.

use serde::{Deserialize, Serialize};

/// Accumulates an error signal sampled at every integration step. It keeps squared errors
/// (‖Δp‖² needs no square root per step); the statistics take one root each at the end.
#[derive(Clone, Debug, Default)]
pub struct ErrorAccumulator {
    sum_sq: f64,
    count: u64,
    max_sq: f64,
    max_after_settle_sq: f64,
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
        }
        self.last_sq = e2_m2;
    }

    /// An accumulator from its parts (the engine's packs keep them per lane):
    /// Σe², the number of samples, max e², max e² after settling, the last e².
    pub fn from_parts(
        sum_sq: f64,
        count: u64,
        max_sq: f64,
        max_after_settle_sq: f64,
        last_sq: f64,
    ) -> Self {
        ErrorAccumulator {
            sum_sq,
            count,
            max_sq,
            max_after_settle_sq,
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
            error_max_after_settle_m: self.max_after_settle_sq.sqrt(),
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
