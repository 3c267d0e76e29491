//! Filtering: the eavesdropper smooths the wire values.

use robosync_link::Mode;

use super::{meters, positions, usable_values, Bench, Cell, Row};
use crate::filter::{moving_average, residual_variance, rmse_2d, rts_smoother};
use crate::lab::{capture, MODES};
use crate::LabError;

/// Filtering with the key's amplitude set to `amplitude`: moving average and RTS smoother of
/// the wire positions, RMSE against the truth.
pub fn filtering(bench: &Bench, amplitude: f64) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let truth_p = positions(&bench.truth);
    // The attacker's prior without any data: the path's centre (the origin).
    let prior = rmse_2d(&vec![[0.0, 0.0]; truth_p.len()], &truth_p);
    let window = ((5.0 / cfg.period_s).round() as usize).max(3) | 1;
    let mut key = cfg.key;
    key.amplitude = amplitude;
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = capture(cfg, &cfg.secret_with(mode, key)?, &bench.truth)?;
        let Some(v) = usable_values(&cap) else {
            cells.push(
                Cell::new(
                    mode,
                    false,
                    format!(
                        "fails: payload is ChaCha20 ciphertext; best guess is the prior, RMSE {}",
                        meters(prior)
                    ),
                )
                .fig("rmse_prior_m", prior)
                .fig("rmse_best_m", prior),
            );
            continue;
        };
        let raw: Vec<[f64; 2]> = v.iter().map(|x| [x[0], x[1]]).collect();
        let xs: Vec<f64> = v.iter().map(|x| x[0]).collect();
        let ys: Vec<f64> = v.iter().map(|x| x[1]).collect();
        let ma: Vec<[f64; 2]> = moving_average(&xs, window)
            .into_iter()
            .zip(moving_average(&ys, window))
            .map(|(a, b)| [a, b])
            .collect();
        // Measurement variance estimated from the data, acceleration density of a slow robot.
        let r = 0.5 * (residual_variance(&xs, window) + residual_variance(&ys, window));
        let r = r.max(1e-12);
        let q = 1e-3;
        let ks: Vec<[f64; 2]> = rts_smoother(&xs, cfg.period_s, q, r)
            .into_iter()
            .zip(rts_smoother(&ys, cfg.period_s, q, r))
            .map(|(a, b)| [a, b])
            .collect();
        let (e_raw, e_ma, e_ks) = (
            rmse_2d(&raw, &truth_p),
            rmse_2d(&ma, &truth_p),
            rmse_2d(&ks, &truth_p),
        );
        let best = e_raw.min(e_ma).min(e_ks);
        let wins = best < 0.5 * prior;
        let summary = if mode == Mode::None {
            format!("reads the path directly, RMSE {}", meters(e_raw))
        } else {
            format!(
                "{}: Kalman RMSE {}, moving average {} (prior {})",
                if wins { "path recovered" } else { "fails" },
                meters(e_ks),
                meters(e_ma),
                meters(prior)
            )
        };
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("rmse_raw_m", e_raw)
                .fig("rmse_moving_average_m", e_ma)
                .fig("rmse_kalman_m", e_ks)
                .fig("rmse_prior_m", prior)
                .fig("rmse_best_m", best)
                .fig("window_frames", window as f64),
        );
    }
    Ok(Row {
        id: if amplitude == 1.0 {
            "filter_a1".into()
        } else {
            format!("filter_a{amplitude}")
        },
        attack: format!("filtering, A = {amplitude}"),
        how: format!(
            "Eavesdropper without the key smooths the wire positions ({}-frame moving average; \
             constant-velocity Kalman/RTS smoother with the noise variance estimated from the \
             data); succeeds when its RMSE is below half that of the prior guess (the origin).",
            window
        ),
        cells,
    })
}
