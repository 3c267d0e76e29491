//! Chaos analysis: Lyapunov spectrum, Jacobian determinant, bifurcation diagrams, key
//! sensitivity. Pure functions of the key; no I/O.

use alloc::vec::Vec;

use crate::key::{ChaosKey, DIVERGENCE_BOUND};
use crate::map::{jacobian, step, ChaosState};

/// Full Lyapunov spectrum of the key's orbit, in nats per iteration, sorted descending.
///
/// `transient` iterations are discarded, then `iterations` steps of the tangent dynamics
/// `V ← J(x_k)·V` are re-orthonormalised every step by modified Gram–Schmidt (a QR
/// factorisation); exponent `i` is the mean of `ln R_ii`. Returns NaN entries if the orbit
/// diverges or `iterations == 0`.
pub fn lyapunov_spectrum(key: &ChaosKey, iterations: usize, transient: usize) -> [f64; 4] {
    let p = &key.params;
    let mut x = run(key, transient);
    let mut q = [[0.0_f64; 4]; 4]; // q[i] = i-th tangent (column) vector
    for (i, v) in q.iter_mut().enumerate() {
        v[i] = 1.0;
    }
    let mut sums = [0.0_f64; 4];
    for _ in 0..iterations {
        let j = jacobian(p, &x);
        for v in q.iter_mut() {
            *v = mat_vec(&j, v);
        }
        // Modified Gram–Schmidt: q = Q·R with R_ii = the norm removed from vector i.
        for i in 0..4 {
            for k in 0..i {
                let (done, rest) = q.split_at_mut(i);
                let d = dot(&done[k], &rest[0]);
                for (a, b) in rest[0].iter_mut().zip(done[k].iter()) {
                    *a -= d * b;
                }
            }
            let n = libm::sqrt(dot(&q[i], &q[i]));
            sums[i] += libm::log(n);
            for a in q[i].iter_mut() {
                *a /= n;
            }
        }
        x = step(p, &x);
    }
    let n = iterations as f64;
    let mut out = sums.map(|s| s / n);
    out.sort_by(|a, b| b.total_cmp(a));
    out
}

/// Mean of `ln |det J(x_k)|` over the same orbit segment as [`lyapunov_spectrum`] with the same
/// arguments. The exponents' sum equals it (the volume contraction rate) up to rounding.
pub fn mean_log_abs_det_jacobian(key: &ChaosKey, iterations: usize, transient: usize) -> f64 {
    let p = &key.params;
    let mut x = run(key, transient);
    let mut sum = 0.0;
    for _ in 0..iterations {
        sum += libm::log(libm::fabs(det4(jacobian(p, &x))));
        x = step(p, &x);
    }
    sum / iterations as f64
}

/// The parameter a bifurcation diagram sweeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum BifurcationParam {
    /// `b`.
    B,
    /// `c`.
    C,
    /// `eta`.
    Eta,
}

impl BifurcationParam {
    /// The key-file name of the parameter: `"b"`, `"c"` or `"eta"`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::B => "b",
            Self::C => "c",
            Self::Eta => "eta",
        }
    }

    fn set(self, key: &mut ChaosKey, value: f64) {
        match self {
            Self::B => key.params.b = value,
            Self::C => key.params.c = value,
            Self::Eta => key.params.eta = value,
        }
    }
}

/// A bifurcation diagram and the parameter values whose orbit diverged.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BifurcationReport {
    /// `(parameter value, masked component)` points, `samples` per non-diverging parameter value.
    pub points: Vec<(f64, f64)>,
    /// Parameter values skipped because the orbit left `|x| ≤ 1e6` or became non-finite.
    pub diverged: Vec<f64>,
}

/// Bifurcation diagram: for `steps` parameter values evenly spaced over `[from, to]` (both ends
/// included; `steps == 1` gives `from`), iterate the key's initial state `transient` times, then
/// record `samples` values of the masked component. Diverging orbits are skipped and listed in
/// [`BifurcationReport::diverged`], never returned as NaN or ∞.
pub fn bifurcation_report(
    key: &ChaosKey,
    param: BifurcationParam,
    from: f64,
    to: f64,
    steps: usize,
    transient: usize,
    samples: usize,
) -> BifurcationReport {
    let mut report = BifurcationReport {
        points: Vec::with_capacity(steps.saturating_mul(samples).min(1 << 24)),
        diverged: Vec::new(),
    };
    let mut orbit = Vec::with_capacity(samples.min(1 << 20));
    for i in 0..steps {
        let value = if steps == 1 {
            from
        } else {
            from + (to - from) * (i as f64 / (steps - 1) as f64)
        };
        let mut k = *key;
        param.set(&mut k, value);
        let mut x = k.initial;
        let mut bounded = bounded_state(&x);
        for _ in 0..transient {
            if !bounded {
                break;
            }
            x = step(&k.params, &x);
            bounded = bounded_state(&x);
        }
        orbit.clear();
        for _ in 0..samples {
            if !bounded {
                break;
            }
            x = step(&k.params, &x);
            bounded = bounded_state(&x);
            orbit.push((value, k.masked.of(&x)));
        }
        if bounded {
            report.points.extend_from_slice(&orbit);
        } else {
            report.diverged.push(value);
        }
    }
    report
}

/// Key sensitivity of a keystream against the same key with `x_a1(0)` moved up by one ulp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KeySensitivity {
    /// First iteration at which the two keystreams differ in any bit. For `masked = xa1` this is
    /// 0 by construction (`s(0)` is the perturbed value itself).
    pub first_bit_difference: Option<u64>,
    /// First iteration `k ≥ 1` at which they differ in any bit: when the perturbation has gone
    /// through the map and reached the keystream.
    pub first_propagated_difference: Option<u64>,
    /// First iteration at which they differ by more than the threshold.
    pub horizon: Option<u64>,
}

/// Default search bound of [`key_sensitivity_horizon`].
pub const KEY_SENSITIVITY_MAX_ITERATIONS: u64 = 100_000;

/// First iteration `k` at which `|s'(k) − s(k)| > threshold`, where `s'` is the keystream of the
/// key with `x_a1(0)` moved up by 1 ulp; `None` if that does not happen within
/// [`KEY_SENSITIVITY_MAX_ITERATIONS`].
pub fn key_sensitivity_horizon(key: &ChaosKey, threshold: f64) -> Option<u64> {
    key_sensitivity(key, threshold, KEY_SENSITIVITY_MAX_ITERATIONS).horizon
}

/// Both the first bit difference and the threshold horizon of a 1-ulp change of `x_a1(0)`,
/// searched over `k = 0..=max_iterations`.
pub fn key_sensitivity(key: &ChaosKey, threshold: f64, max_iterations: u64) -> KeySensitivity {
    let moved = key.with_xa1_ulps_up(1);
    let mut a = key.initial;
    let mut b = moved.initial;
    let mut out = KeySensitivity {
        first_bit_difference: None,
        first_propagated_difference: None,
        horizon: None,
    };
    for k in 0..=max_iterations {
        let sa = key.masked.of(&a);
        let sb = key.masked.of(&b);
        if out.first_bit_difference.is_none() && sa.to_bits() != sb.to_bits() {
            out.first_bit_difference = Some(k);
        }
        if k >= 1 && out.first_propagated_difference.is_none() && sa.to_bits() != sb.to_bits() {
            out.first_propagated_difference = Some(k);
        }
        if out.horizon.is_none() && libm::fabs(sa - sb) > threshold {
            out.horizon = Some(k);
        }
        if out.horizon.is_some() && out.first_propagated_difference.is_some() {
            break;
        }
        a = step(&key.params, &a);
        b = step(&moved.params, &b);
    }
    out
}

fn bounded_state(x: &ChaosState) -> bool {
    x.max_abs() <= DIVERGENCE_BOUND
}

fn run(key: &ChaosKey, iterations: usize) -> ChaosState {
    let mut x = key.initial;
    for _ in 0..iterations {
        x = step(&key.params, &x);
    }
    x
}

fn dot(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

fn mat_vec(m: &[[f64; 4]; 4], v: &[f64; 4]) -> [f64; 4] {
    [dot(&m[0], v), dot(&m[1], v), dot(&m[2], v), dot(&m[3], v)]
}

/// Determinant by Gaussian elimination with partial pivoting.
fn det4(mut m: [[f64; 4]; 4]) -> f64 {
    let mut det = 1.0;
    for col in 0..4 {
        let mut pivot = col;
        for row in col + 1..4 {
            if libm::fabs(m[row][col]) > libm::fabs(m[pivot][col]) {
                pivot = row;
            }
        }
        if m[pivot][col] == 0.0 {
            return 0.0;
        }
        if pivot != col {
            m.swap(pivot, col);
            det = -det;
        }
        det *= m[col][col];
        let (upper, lower) = m.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        for row in lower.iter_mut() {
            let f = row[col] / pivot_row[col];
            for (a, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *a -= f * p;
            }
        }
    }
    det
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn det4_known_values() {
        let id = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        assert_eq!(det4(id), 1.0);
        let perm = [id[1], id[0], id[2], id[3]];
        assert_eq!(det4(perm), -1.0);
        let m = [
            [2.0, 1.0, 0.0, 3.0],
            [1.0, -1.0, 4.0, 0.0],
            [0.0, 2.0, 1.0, 1.0],
            [5.0, 0.0, 0.0, 1.0],
        ];
        // Cofactor expansion in exact rational arithmetic gives 96.
        assert!((det4(m) - 96.0).abs() < 1e-12, "{}", det4(m));
    }

    #[test]
    fn bifurcation_skips_and_counts_diverging_orbits() {
        let key = ChaosKey::paper();
        // b in [0.5, 1.5]: |b| >= 1 diverges with the paper's C.
        let r = bifurcation_report(&key, BifurcationParam::B, 0.5, 1.5, 11, 200, 20);
        assert!(r.points.iter().all(|(p, x)| p.is_finite() && x.is_finite()));
        assert!(!r.diverged.is_empty());
        assert!(r.diverged.iter().all(|&b| b > 1.0));
        assert_eq!(r.points.len() + 20 * r.diverged.len(), 11 * 20);
    }
}
