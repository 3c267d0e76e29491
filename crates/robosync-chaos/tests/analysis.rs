//! The paper key is hyperchaotic, volume-consistent and key-sensitive: measured numbers pinned.

use robosync_chaos::{
    bifurcation_report, key_sensitivity, key_sensitivity_horizon, lyapunov_spectrum,
    mean_log_abs_det_jacobian, step, BifurcationParam, ChaosKey,
};

const ITERATIONS: usize = 200_000;
const TRANSIENT: usize = 1_000;

#[test]
fn paper_key_spectrum_is_hyperchaotic_and_sums_to_mean_log_det() {
    let key = ChaosKey::paper();
    let l = lyapunov_spectrum(&key, ITERATIONS, TRANSIENT);
    assert!(
        l.windows(2).all(|w| w[0] >= w[1]),
        "sorted descending: {l:?}"
    );
    let positive = l.iter().filter(|&&x| x > 0.0).count();
    assert!(
        positive >= 2,
        "hyperchaos needs >= 2 positive exponents: {l:?}"
    );
    // Measured (2e5 iterations after 1e3 transient; 1e6 iterations give
    // [0.5306, 0.4226, 0.2132, -0.0662]): three positive exponents.
    let measured = [0.5301, 0.4224, 0.2157, -0.0649];
    for (got, want) in l.iter().zip(measured) {
        assert!(
            (got - want).abs() < 1e-3,
            "spectrum {l:?} vs measured {measured:?}"
        );
    }
    // The product of the QR diagonals is |det J| at every step, so the exponents' sum equals the
    // mean log|det J| along the same orbit up to rounding (measured difference ~2e-14).
    let sum: f64 = l.iter().sum();
    let det = mean_log_abs_det_jacobian(&key, ITERATIONS, TRANSIENT);
    assert!(
        (sum - det).abs() < 1e-10,
        "sum {sum} vs mean log|det J| {det}"
    );
    // With the paper's C, |det J| = c²·|η² − 1|·|cos x_a2·cos x_b2| = 12·|cos x_a2·cos x_b2|, so the
    // rate is ln 12 + 2·E[ln|cos x2|] ≈ ln 12 − 2 ln 2 = ln 3 for well-spread x2.
    assert!((det - 3f64.ln()).abs() < 0.02, "mean log|det J| = {det}");
}

#[test]
fn paper_key_orbit_is_bounded() {
    // |x_1| <= 1 (a sine) and |x_2| <= |c|·(|η| + 1)/(1 − |b|) = 12 for k >= 1; measured max ≈ 10.19.
    let key = ChaosKey::paper();
    let mut s = key.initial;
    for _ in 0..100_000 {
        s = step(&key.params, &s);
        assert!(s.0[0].abs() <= 1.0 && s.0[2].abs() <= 1.0, "{s:?}");
        assert!(s.0[1].abs() <= 12.0 && s.0[3].abs() <= 12.0, "{s:?}");
    }
}

#[test]
fn key_sensitivity_horizon_of_paper_key_is_pinned() {
    let key = ChaosKey::paper();
    // Measured: a 1-ulp change of x_a1(0) (1.0 → 1.0000000000000002) reaches the keystream at
    // s(2) and exceeds these thresholds at:
    assert_eq!(key_sensitivity_horizon(&key, 5e-7), Some(39)); // A·Δs > 1 mm with A = 2000
    assert_eq!(key_sensitivity_horizon(&key, 1e-3), Some(58));
    assert_eq!(key_sensitivity_horizon(&key, 1e-1), Some(67));
    let s = key_sensitivity(&key, 1e-3, 1_000);
    assert_eq!(s.first_bit_difference, Some(0), "s(0) is x_a1(0) itself");
    assert_eq!(s.first_propagated_difference, Some(2));
    assert_eq!(s.horizon, Some(58));
    // s(1) = sin(x_a2(0)) does not depend on x_a1(0).
    assert_eq!(
        key_sensitivity(&key, 0.0, 1).first_propagated_difference,
        None
    );
}

#[test]
fn bifurcation_in_eta_around_the_paper_value_is_finite_and_chaotic() {
    let key = ChaosKey::paper();
    let r = bifurcation_report(&key, BifurcationParam::Eta, -1.0, 0.0, 21, 500, 100);
    assert!(r.diverged.is_empty(), "{:?}", r.diverged);
    assert_eq!(r.points.len(), 21 * 100);
    assert!(r
        .points
        .iter()
        .all(|&(p, x)| (-1.0..=0.0).contains(&p) && x.abs() <= 1.0));
    // At the paper's η = -0.5 the masked component visits many distinct values (not periodic).
    let mut at_paper: Vec<f64> = r
        .points
        .iter()
        .filter(|(p, _)| *p == -0.5)
        .map(|&(_, x)| x)
        .collect();
    at_paper.sort_by(f64::total_cmp);
    at_paper.dedup();
    assert_eq!(at_paper.len(), 100);
}
