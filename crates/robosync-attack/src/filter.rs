//! Estimating the leader's path from ciphertext alone: a centred moving average and a
//! Rauch–Tung–Striebel (Kalman) smoother with a constant-velocity model.
//!
//! The mask adds `A·s(k)` with `s` bounded and irregular, so to an eavesdropper who does not
//! have the key it is noise of standard deviation `A·σ_s` on a smooth signal. Averaging `W`
//! frames shrinks it by about `√W`; the path itself bends on a scale of seconds. With `A = 1`
//! the residual noise is centimetres; with `A = 2000` it is tens of metres, far more than the
//! path (a 0.8 m lemniscate), so the best the filter can do is no better than a guess.

/// Centred moving average over `window` samples (shortened at the ends).
pub fn moving_average(x: &[f64], window: usize) -> Vec<f64> {
    let n = x.len();
    let half = window.max(1) / 2;
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for v in x {
        let last = prefix.last().copied().unwrap_or(0.0);
        prefix.push(last + v);
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(n);
            (prefix[hi] - prefix[lo]) / (hi - lo) as f64
        })
        .collect()
}

/// RTS smoother of `z` (one coordinate, samples `dt_s` apart) with a constant-velocity model:
/// white acceleration of spectral density `q`, measurement variance `r`.
pub fn rts_smoother(z: &[f64], dt_s: f64, q: f64, r: f64) -> Vec<f64> {
    let n = z.len();
    if n == 0 {
        return Vec::new();
    }
    type M = [[f64; 2]; 2];
    let f: M = [[1.0, dt_s], [0.0, 1.0]];
    let (dt2, dt3) = (dt_s * dt_s, dt_s * dt_s * dt_s);
    let qm: M = [[q * dt3 / 3.0, q * dt2 / 2.0], [q * dt2 / 2.0, q * dt_s]];
    let mul = |a: &M, b: &M| -> M {
        let mut c = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j];
            }
        }
        c
    };
    let tr = |a: &M| -> M { [[a[0][0], a[1][0]], [a[0][1], a[1][1]]] };
    let add = |a: &M, b: &M| -> M {
        [
            [a[0][0] + b[0][0], a[0][1] + b[0][1]],
            [a[1][0] + b[1][0], a[1][1] + b[1][1]],
        ]
    };
    let mut xf = vec![[0.0; 2]; n];
    let mut pf = vec![[[0.0; 2]; 2]; n];
    let mut xp = vec![[0.0; 2]; n];
    let mut pp = vec![[[0.0; 2]; 2]; n];
    let mut x = [z[0], 0.0];
    let mut p: M = [[r, 0.0], [0.0, 1.0]];
    for k in 0..n {
        if k > 0 {
            x = [x[0] + dt_s * x[1], x[1]];
            p = add(&mul(&mul(&f, &p), &tr(&f)), &qm);
        }
        xp[k] = x;
        pp[k] = p;
        let s = p[0][0] + r;
        let kg = [p[0][0] / s, p[1][0] / s];
        let innov = z[k] - x[0];
        x = [x[0] + kg[0] * innov, x[1] + kg[1] * innov];
        p = [
            [(1.0 - kg[0]) * p[0][0], (1.0 - kg[0]) * p[0][1]],
            [p[1][0] - kg[1] * p[0][0], p[1][1] - kg[1] * p[0][1]],
        ];
        xf[k] = x;
        pf[k] = p;
    }
    let mut xs = xf.clone();
    for k in (0..n - 1).rev() {
        let ppn = pp[k + 1];
        let det = ppn[0][0] * ppn[1][1] - ppn[0][1] * ppn[1][0];
        if det.abs() < 1e-300 {
            continue;
        }
        let inv: M = [
            [ppn[1][1] / det, -ppn[0][1] / det],
            [-ppn[1][0] / det, ppn[0][0] / det],
        ];
        let c = mul(&mul(&pf[k], &tr(&f)), &inv);
        let d = [xs[k + 1][0] - xp[k + 1][0], xs[k + 1][1] - xp[k + 1][1]];
        xs[k] = [
            xf[k][0] + c[0][0] * d[0] + c[0][1] * d[1],
            xf[k][1] + c[1][0] * d[0] + c[1][1] * d[1],
        ];
    }
    xs.iter().map(|v| v[0]).collect()
}

/// Root-mean-square distance between estimated and true 2-D positions.
pub fn rmse_2d(est: &[[f64; 2]], truth: &[[f64; 2]]) -> f64 {
    let n = est.len().min(truth.len());
    if n == 0 {
        return f64::NAN;
    }
    let sum: f64 = est
        .iter()
        .zip(truth)
        .map(|(e, t)| (e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2))
        .sum();
    (sum / n as f64).sqrt()
}

/// Sample variance of `x` around its moving average (the attacker's own estimate of the mask
/// noise, needing no key).
pub fn residual_variance(x: &[f64], window: usize) -> f64 {
    let ma = moving_average(x, window);
    let n = x.len().max(1) as f64;
    x.iter().zip(&ma).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_keeps_a_line_and_the_smoother_beats_the_raw_noise() {
        let n = 2000;
        let dt = 0.02;
        let truth: Vec<f64> = (0..n).map(|k| 0.1 * k as f64 * dt).collect();
        let ma = moving_average(&truth, 51);
        for (a, b) in ma.iter().zip(&truth).skip(30).take(n - 60) {
            assert!((a - b).abs() < 1e-12);
        }
        // Bounded deterministic "noise" of amplitude 1.
        let noisy: Vec<f64> = truth
            .iter()
            .enumerate()
            .map(|(k, t)| t + libm::sin(k as f64 * 12.9898))
            .collect();
        let r = residual_variance(&noisy, 51);
        assert!((0.3..0.7).contains(&r), "{r}");
        let sm = rts_smoother(&noisy, dt, 1e-3, r);
        let err = |e: &[f64]| {
            (e.iter()
                .zip(&truth)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                / n as f64)
                .sqrt()
        };
        assert!(
            err(&sm) < 0.1 * err(&noisy),
            "{} vs {}",
            err(&sm),
            err(&noisy)
        );
    }
}
