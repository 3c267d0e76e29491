//! Axis ranges and tick-label formatting.

/// Fraction of the data span added on each side of an automatic range.
pub(crate) const MARGIN_FRACTION: f64 = 0.05;

/// Smallest and largest coordinates of the accepted points, `None` if there is none.
pub(crate) fn bounds(points: impl IntoIterator<Item = (f64, f64)>) -> Option<[(f64, f64); 2]> {
    let mut acc: Option<[(f64, f64); 2]> = None;
    for (x, y) in points {
        acc = Some(match acc {
            None => [(x, x), (y, y)],
            Some([(x0, x1), (y0, y1)]) => [(x0.min(x), x1.max(x)), (y0.min(y), y1.max(y))],
        });
    }
    acc
}

/// Pads a data extent by [`MARGIN_FRACTION`]; a (nearly) constant extent gets a non-zero span.
pub(crate) fn pad_linear((lo, hi): (f64, f64)) -> (f64, f64) {
    let span = hi - lo;
    let magnitude = lo.abs().max(hi.abs());
    if span <= magnitude * 1e-9 || span.is_nan() || span == 0.0 {
        let mid = 0.5 * (lo + hi);
        let half = if magnitude > 0.0 {
            magnitude * 0.1
        } else {
            1.0
        };
        return (mid - half, mid + half);
    }
    let pad = span * MARGIN_FRACTION;
    (lo - pad, hi + pad)
}

/// Pads a positive extent multiplicatively (the same margin in log space).
pub(crate) fn pad_log((lo, hi): (f64, f64)) -> (f64, f64) {
    let (l, h) = (lo.log10(), hi.log10());
    let (l, h) = if h - l < 1e-9 {
        (l - 0.5, h + 0.5)
    } else {
        let pad = (h - l) * MARGIN_FRACTION;
        (l - pad, h + pad)
    };
    (10f64.powf(l), 10f64.powf(h))
}

/// Widens one of the ranges so that a data unit spans as many pixels on x as on y.
pub(crate) fn equalize(
    x: (f64, f64),
    y: (f64, f64),
    plot_w_px: u32,
    plot_h_px: u32,
) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(plot_w_px.max(1)), f64::from(plot_h_px.max(1)));
    let units_per_px = ((x.1 - x.0) / w).max((y.1 - y.0) / h);
    let widen = |(lo, hi): (f64, f64), px: f64| {
        let mid = 0.5 * (lo + hi);
        let half = 0.5 * units_per_px * px;
        (mid - half, mid + half)
    };
    (widen(x, w), widen(y, h))
}

/// The tick step plotters chooses for `max_ticks` labels on a linear range: the finest of
/// 1, 2, 5 × 10^k that yields at most `max_ticks` multiples inside the range.
pub(crate) fn tick_step((lo, hi): (f64, f64), max_ticks: usize) -> f64 {
    let span = (hi - lo).abs();
    if span.is_nan() || span <= 0.0 || !span.is_finite() {
        return 1.0;
    }
    let mut step = 10f64.powf(span.log10().ceil() + 1.0);
    loop {
        let mut finer = None;
        for div in [2.0, 5.0, 10.0] {
            let s = step / div;
            let count = (hi / s).floor() - (lo / s).ceil() + 1.0;
            if count > max_ticks as f64 {
                break;
            }
            finer = Some(s);
        }
        match finer {
            Some(s) if (step / s - 10.0).abs() < 1e-9 => step = s,
            Some(s) => return s,
            None => return step,
        }
    }
}

/// Formats a linear-axis tick value with as many decimals as the tick step needs.
pub(crate) fn format_linear(value: f64, step: f64, magnitude: f64) -> String {
    let value = if value.abs() < step * 1e-6 {
        0.0
    } else {
        value
    };
    let step_exp = step.log10().floor();
    if step >= 1e-4 && magnitude < 1e6 {
        let decimals = (-step_exp).max(0.0) as usize;
        format!("{value:.decimals$}")
    } else {
        let value_exp = magnitude.log10().floor();
        let decimals = (value_exp - step_exp).clamp(0.0, 6.0) as usize;
        format!("{value:.decimals$e}")
    }
}

/// Formats a log-axis tick value: plain in [1e-3, 1e5), otherwise scientific.
pub(crate) fn format_log(value: f64) -> String {
    let a = value.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{value:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        let s = format!("{value:.3e}");
        match s.split_once('e') {
            Some((m, e)) => {
                let m = m.trim_end_matches('0').trim_end_matches('.');
                format!("{m}e{e}")
            }
            None => s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_extent_gets_a_span() {
        let (lo, hi) = pad_linear((2.0, 2.0));
        assert!(lo < 2.0 && hi > 2.0);
        let (lo, hi) = pad_linear((0.0, 0.0));
        assert_eq!((lo, hi), (-1.0, 1.0));
        let (lo, hi) = pad_log((3.0, 3.0));
        assert!(lo < 3.0 && hi > 3.0 && lo > 0.0);
    }

    #[test]
    fn margin_is_five_percent() {
        let (lo, hi) = pad_linear((0.0, 10.0));
        assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
    }

    #[test]
    fn equalize_gives_equal_units_per_pixel() {
        let (x, y) = equalize((0.0, 1.0), (0.0, 4.0), 800, 400);
        let ux = (x.1 - x.0) / 800.0;
        let uy = (y.1 - y.0) / 400.0;
        assert!((ux - uy).abs() < 1e-12);
        assert!(x.0 <= 0.0 && x.1 >= 1.0 && y.0 <= 0.0 && y.1 >= 4.0);
    }

    #[test]
    fn tick_steps_are_nice() {
        assert_eq!(tick_step((0.0, 50.0), 10), 10.0);
        assert_eq!(tick_step((0.0, 50.0), 11), 5.0);
        assert_eq!(tick_step((-0.9, 0.9), 10), 0.2);
        assert_eq!(tick_step((0.0, 1.0), 10), 0.2);
    }

    #[test]
    fn tick_labels() {
        assert_eq!(format_linear(5.0, 5.0, 50.0), "5");
        assert_eq!(format_linear(-0.4, 0.2, 0.9), "-0.4");
        assert_eq!(format_linear(1e-18, 0.2, 0.9), "0.0");
        assert_eq!(format_linear(2e-6, 1e-6, 5e-6), "2e-6");
        assert_eq!(format_log(1e-6), "1e-6");
        assert_eq!(format_log(0.01), "0.01");
        assert_eq!(format_log(100.0), "100");
    }
}
