//! The sweep's figures: sync error and energy against each swept parameter, with whiskers.

use super::*;
use crate::run_files::color_of;

/// A readable axis label for a scenario key.
pub fn key_label(key: &str) -> String {
    let known = [
        ("gains.follower.lambda1", "λ₁ of the follower"),
        ("gains.leader.lambda1", "λ₁ of the leader"),
        ("link.period_s", "link period [s]"),
        ("channel.loss_probability", "frame loss probability"),
        ("channel.fixed_delay_s", "channel delay [s]"),
        ("channel.jitter_s", "channel jitter [s]"),
        ("step_s", "RK4 step [s]"),
    ];
    known
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, l)| format!("{l} ({key})"))
        .unwrap_or_else(|| key.to_string())
}

/// File stem of the figure of range `key`: `sweep_<key with dots as underscores>`.
pub fn figure_stem(key: &str) -> String {
    let safe: String = key
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("sweep_{safe}")
}

/// Whether a metric differs between any two runs.
pub(super) fn varies(points: &[(f64, Spread)]) -> bool {
    let lo = points.iter().map(|p| p.1.min).fold(f64::INFINITY, f64::min);
    let hi = points
        .iter()
        .map(|p| p.1.max)
        .fold(f64::NEG_INFINITY, f64::max);
    hi - lo > 1e-9 * hi.abs().max(lo.abs())
}

/// Vertical min–max bars with caps, as one series broken by non-finite points.
pub(super) fn whiskers(
    points: &[(f64, Spread)],
    cap: f64,
    pick: fn(&Spread) -> (f64, f64),
) -> Vec<(f64, f64)> {
    let gap = (f64::NAN, f64::NAN);
    let mut v = Vec::with_capacity(points.len() * 9);
    for &(x, s) in points {
        let (lo, hi) = pick(&s);
        if hi <= lo {
            continue;
        }
        v.extend([(x - cap, lo), (x + cap, lo), gap, (x, lo), (x, hi), gap]);
        v.extend([(x - cap, hi), (x + cap, hi), gap]);
    }
    v
}

/// One figure per swept parameter: the robots' errors (RMS solid, largest after settling
/// dashed; log scale when they span more than 50×) and energy proxy against the parameter, mean as lines with markers and
/// min–max over seeds and the other parameters as bars, the two panels side by side.
pub fn figures(plan: &SweepPlan, rows: &[SweepRow]) -> Vec<(String, Figure)> {
    let s = &plan.base;
    let others = |k: usize| -> String {
        let mut parts: Vec<String> = plan
            .ranges
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != k)
            .map(|(_, r)| format!("{} {}", r.values.len(), r.key))
            .collect();
        parts.push(format!("{} seeds", plan.seeds.len()));
        parts.join(" × ")
    };
    (0..plan.ranges.len())
        .map(|k| {
            let range = &plan.ranges[k];
            let stats = by_parameter(plan, rows, k);
            let lo = range.values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = range
                .values
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            let span = if hi > lo { hi - lo } else { lo.abs().max(1.0) };
            let cap = span * 0.012;
            let n_robots = s.robots.len();
            let runs = stats.first().map(|p| p.runs).unwrap_or(0);
            let label = key_label(&range.key);
            let mut err_series = Vec::new();
            let mut energy_series = Vec::new();
            let (mut err_const, mut energy_const) = (Vec::new(), Vec::new());
            let (mut err_lo, mut err_hi) = (f64::INFINITY, 0.0f64);
            for (i, cfg) in s.robots.iter().enumerate() {
                let c = color_of(s, i);
                // Spread the robots' bars a little apart so that they do not hide each other.
                let dx = (i as f64 - (n_robots as f64 - 1.0) / 2.0) * cap * 1.5;
                let col = |f: fn(&RobotSpread) -> Spread| -> Vec<(f64, Spread)> {
                    stats
                        .iter()
                        .map(|p| (p.value + dx, f(&p.robots[i])))
                        .collect()
                };
                let rms = col(|r| r.error_rms_m);
                let after = col(|r| r.error_max_after_settle_m);
                let en = col(|r| r.energy_rad2_per_s);
                let means = |v: &[(f64, Spread)]| -> Vec<(f64, f64)> {
                    v.iter().map(|&(x, s)| (x, s.mean)).collect()
                };
                let minmax = |s: &Spread| (s.min, s.max);
                // A robot whose metric is the same in every run (the leader when only
                // follower parameters are swept) is named in the title instead of drawn.
                if varies(&rms) || varies(&after) {
                    for v in rms.iter().chain(&after) {
                        err_lo = err_lo.min(v.1.min);
                        err_hi = err_hi.max(v.1.max);
                    }
                    err_series.push(
                        Series::line(
                            format!("{} RMS (mean, min–max bars)", cfg.id),
                            means(&rms),
                            c,
                        )
                        .with_style(Style::LineWithMarkers),
                    );
                    err_series.push(Series::dashed(
                        format!("{} max for t ≥ {} s (mean)", cfg.id, s.metrics.settle_s),
                        means(&after),
                        c,
                    ));
                    err_series
                        .push(Series::line("", whiskers(&rms, cap, minmax), c).with_width_px(2));
                } else if let Some(&(_, v)) = rms.first() {
                    err_const.push(Series::line(
                        format!("{}: the same in every run, RMS {:.2e} m", cfg.id, v.mean),
                        vec![(f64::NAN, f64::NAN)],
                        c,
                    ));
                }
                if varies(&en) {
                    energy_series.push(
                        Series::line(format!("{} (mean, min–max bars)", cfg.id), means(&en), c)
                            .with_style(Style::LineWithMarkers),
                    );
                    energy_series
                        .push(Series::line("", whiskers(&en, cap, minmax), c).with_width_px(2));
                } else if let Some(&(_, v)) = en.first() {
                    energy_const.push(Series::line(
                        format!("{}: the same in every run, {:.1} rad²/s", cfg.id, v.mean),
                        vec![(f64::NAN, f64::NAN)],
                        c,
                    ));
                }
            }
            let mut err = Panel::new(
                "Synchronisation and tracking errors",
                label.clone(),
                "error [m]",
            );
            if err_hi > 50.0 * err_lo && err_lo > 0.0 {
                err = err.with_log_y();
            }
            err.series = err_series;
            err.series.extend(err_const);
            let mut energy = Panel::new(
                "Energy proxy Σ(ω_L² + ω_R²)·Δt over the integration steps",
                label.clone(),
                "energy proxy [rad²/s]",
            );
            energy.series = energy_series;
            energy.series.extend(energy_const);
            let fig = Figure::new(format!(
                "Sweep of {} ({}): {runs} runs per point ({})",
                range.key,
                s.name,
                others(k)
            ))
            .with_panel(err)
            .with_panel(energy)
            .with_columns(2)
            .with_size_px(2200, 900);
            (figure_stem(&range.key), fig)
        })
        .collect()
}
