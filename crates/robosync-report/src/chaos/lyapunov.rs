//! The Lyapunov spectrum of a key's orbit, with its check (Σλ = mean ln|det J|) and verdict.

use super::ChaosReportError;
use robosync_chaos::{lyapunov_spectrum, mean_log_abs_det_jacobian, ChaosKey};
use serde_json::json;
use std::fmt::Write as _;

/// The measured spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// λ1 ≥ … ≥ λ4, nats per iteration.
    pub exponents: [f64; 4],
    /// Σλ.
    pub sum: f64,
    /// Mean ln|det J| over the same orbit segment.
    pub mean_log_abs_det_jacobian: f64,
    /// Number of exponents > 0.
    pub positive: usize,
    /// Iterations averaged over.
    pub iterations: u64,
    /// Iterations discarded first.
    pub transient: u64,
}

impl Spectrum {
    /// Runs both analyses on the same orbit segment.
    pub fn measure(
        key: &ChaosKey,
        iterations: u64,
        transient: u64,
    ) -> Result<Self, ChaosReportError> {
        let fits = |n: u64, flag: &str| {
            usize::try_from(n)
                .map_err(|_| ChaosReportError(format!("{flag} {n} does not fit this machine")))
        };
        let n = fits(iterations, "--iterations")?;
        let t = fits(transient, "--transient")?;
        let exponents = lyapunov_spectrum(key, n, t);
        let det = mean_log_abs_det_jacobian(key, n, t);
        if exponents.iter().any(|l| !l.is_finite()) {
            return Err(ChaosReportError(format!(
                "the Lyapunov spectrum is not finite ({exponents:?}): the orbit left every bound \
                 within {transient} + {iterations} iterations; check the key"
            )));
        }
        Ok(Self {
            exponents,
            sum: exponents.iter().sum(),
            mean_log_abs_det_jacobian: det,
            positive: exponents.iter().filter(|&&l| l > 0.0).count(),
            iterations,
            transient,
        })
    }

    /// The JSON document of `--json`.
    pub fn to_json(&self) -> serde_json::Value {
        json!({
            "exponents": self.exponents,
            "sum": self.sum,
            "mean_log_abs_det_jacobian": self.mean_log_abs_det_jacobian,
            "positive": self.positive,
            "iterations": self.iterations,
            "transient": self.transient,
            "unit": "nats per iteration",
        })
    }

    /// The human report.
    pub fn human(&self, key: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Lyapunov spectrum of {key} ({} iterations after {} transient), nats per iteration:",
            self.iterations, self.transient
        );
        let line: Vec<String> = self
            .exponents
            .iter()
            .enumerate()
            .map(|(i, l)| format!("λ{} = {l:+.4}", i + 1))
            .collect();
        let _ = writeln!(s, "  {}", line.join("   "));
        let _ = writeln!(
            s,
            "  Σλ = {:.12}   mean ln|det J| = {:.12}   (difference {:.1e}; they must agree)",
            self.sum,
            self.mean_log_abs_det_jacobian,
            (self.sum - self.mean_log_abs_det_jacobian).abs()
        );
        let verdict = match self.positive {
            0 => "no positive exponent: the orbit is not chaotic (it settles or is periodic)",
            1 => "one positive exponent: chaotic, but not hyperchaotic",
            _ => "hyperchaotic (≥ 2 positive exponents: nearby orbits separate in several directions)",
        };
        let _ = writeln!(s, "  {} positive: {verdict}", self.positive);
        let _ = writeln!(
            s,
            "  a difference between two orbits grows by about e^λ1 = {:.3}× per iteration",
            self.exponents[0].exp()
        );
        s
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

    use super::*;

    #[test]
    fn spectrum_sum_matches_det_and_json_names() {
        let sp = Spectrum::measure(&ChaosKey::paper(), 2000, 100).unwrap();
        assert!((sp.sum - sp.mean_log_abs_det_jacobian).abs() < 1e-9);
        assert!(sp.exponents.windows(2).all(|w| w[0] >= w[1]));
        let j = sp.to_json();
        assert_eq!(j["exponents"].as_array().unwrap().len(), 4);
        assert_eq!(j["iterations"], 2000);
        assert!(sp.human("the paper key").contains("hyperchaotic"));
    }
}
