//! Extreme-preserving decimation and splitting of series at non-finite points.

/// Most points a continuous run of a series keeps after decimation.
///
/// A 1600-px-wide panel has well under 1600 columns of plot area, so 4000 points (up to four
/// extremes per bucket) are visually identical to the full data.
pub const MAX_POINTS_PER_SERIES: usize = 4000;

/// Reduces a polyline to at most `max_points` points (clamped to at least 6) while keeping its
/// shape: the first and last point, and for each of `(max_points - 2) / 4` equal index buckets
/// the points with the smallest and largest x and y, in their original order.
///
/// The result is a subsequence of `points`, so the global minimum and maximum of both
/// coordinates survive, and so does every peak wider than one bucket. Works for any drawing
/// order (x need not increase), which matters for x–y trajectories. Non-finite values never
/// win a comparison and are therefore only kept as endpoints; split runs at them first.
pub fn decimate_min_max(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let max_points = max_points.max(6);
    let n = points.len();
    if n <= max_points {
        return points.to_vec();
    }
    let buckets = (max_points - 2) / 4;
    let interior = n - 2;
    let mut out = Vec::with_capacity(max_points);
    out.push(points[0]);
    for b in 0..buckets {
        let start = 1 + b * interior / buckets;
        let end = 1 + (b + 1) * interior / buckets;
        if start >= end {
            continue;
        }
        let (mut x_min, mut x_max, mut y_min, mut y_max) = (start, start, start, start);
        for (i, p) in points.iter().enumerate().take(end).skip(start + 1) {
            if p.0 < points[x_min].0 {
                x_min = i;
            }
            if p.0 > points[x_max].0 {
                x_max = i;
            }
            if p.1 < points[y_min].1 {
                y_min = i;
            }
            if p.1 > points[y_max].1 {
                y_max = i;
            }
        }
        let mut keep = [x_min, x_max, y_min, y_max];
        keep.sort_unstable();
        let mut last = None;
        for i in keep {
            if last != Some(i) {
                out.push(points[i]);
                last = Some(i);
            }
        }
    }
    out.push(points[n - 1]);
    out
}

/// Splits a series into maximal runs of points accepted by `keep` (finite, and y > 0 on a log
/// axis). Rejected points are gaps; runs are returned in order.
pub(crate) fn split_runs(
    points: &[(f64, f64)],
    keep: impl Fn((f64, f64)) -> bool,
) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut current = Vec::new();
    for &p in points {
        if keep(p) {
            current.push(p);
        } else if !current.is_empty() {
            runs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

/// Splits at rejected points and decimates each run; the budget is shared between runs in
/// proportion to their length (at least 2 points each).
pub(crate) fn prepare_series(
    points: &[(f64, f64)],
    keep: impl Fn((f64, f64)) -> bool,
    max_points: usize,
) -> Vec<Vec<(f64, f64)>> {
    let runs = split_runs(points, keep);
    let total: usize = runs.iter().map(Vec::len).sum();
    if total <= max_points {
        return runs;
    }
    runs.iter()
        .map(|run| {
            let share = (max_points * run.len()).div_ceil(total.max(1));
            decimate_min_max(run, share.max(2))
        })
        .collect()
}

/// A point is drawable on a linear axis.
pub(crate) fn finite(p: (f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// A point is drawable with a logarithmic y axis.
pub(crate) fn finite_log_y(p: (f64, f64)) -> bool {
    finite(p) && p.1 > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn is_subsequence(sub: &[(f64, f64)], full: &[(f64, f64)]) -> bool {
        let mut it = full.iter();
        sub.iter().all(|s| it.any(|f| f == s))
    }

    #[test]
    fn short_series_is_unchanged() {
        let pts: Vec<_> = (0..10).map(|i| (f64::from(i), f64::from(i * i))).collect();
        assert_eq!(decimate_min_max(&pts, 100), pts);
    }

    #[test]
    fn single_spike_survives_heavy_decimation() {
        let mut pts: Vec<_> = (0..1_000_000).map(|i| (f64::from(i), 0.0)).collect();
        pts[123_457].1 = 42.0;
        pts[765_431].1 = -7.0;
        let out = decimate_min_max(&pts, 100);
        assert!(out.len() <= 100);
        assert!(out.contains(&(123_457.0, 42.0)));
        assert!(out.contains(&(765_431.0, -7.0)));
    }

    #[test]
    fn runs_break_at_nan_and_inf() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 3.0),
            (f64::INFINITY, 0.0),
            (f64::NAN, f64::NAN),
        ];
        assert_eq!(
            split_runs(&pts, finite),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]
        );
        assert!(split_runs(&[(f64::NAN, 0.0)], finite).is_empty());
    }

    #[test]
    fn log_axis_drops_non_positive_values() {
        let pts = [(0.0, 1.0), (1.0, 0.0), (2.0, -1.0), (3.0, 1e-9)];
        assert_eq!(
            split_runs(&pts, finite_log_y),
            vec![vec![(0.0, 1.0)], vec![(3.0, 1e-9)]]
        );
    }

    #[test]
    fn prepared_runs_respect_the_budget() {
        let mut pts: Vec<_> = (0..100_000)
            .map(|i| (f64::from(i), f64::from(i % 97)))
            .collect();
        pts[50_000].1 = f64::NAN;
        let runs = prepare_series(&pts, finite, 4000);
        assert_eq!(runs.len(), 2);
        let total: usize = runs.iter().map(Vec::len).sum();
        assert!(total <= 4000 + 2 * 6, "total {total}");
    }

    proptest! {
        #[test]
        fn decimation_keeps_extremes_and_endpoints(
            ys in prop::collection::vec(-1e6f64..1e6, 2..3000),
            max_points in 6usize..300,
        ) {
            let pts: Vec<(f64, f64)> = ys
                .iter()
                .enumerate()
                .map(|(i, &y)| ((i as f64 * 0.37).sin() * 10.0, y))
                .collect();
            let out = decimate_min_max(&pts, max_points);
            prop_assert!(out.len() <= max_points.max(pts.len().min(max_points)));
            prop_assert_eq!(out.first(), pts.first());
            prop_assert_eq!(out.last(), pts.last());
            prop_assert!(is_subsequence(&out, &pts));
            let fold = |f: fn(f64, f64) -> f64, init: f64, sel: fn(&(f64, f64)) -> f64, v: &[(f64, f64)]| {
                v.iter().map(sel).fold(init, f)
            };
            for sel in [|p: &(f64, f64)| p.0, |p: &(f64, f64)| p.1] {
                prop_assert_eq!(
                    fold(f64::min, f64::INFINITY, sel, &out),
                    fold(f64::min, f64::INFINITY, sel, &pts)
                );
                prop_assert_eq!(
                    fold(f64::max, f64::NEG_INFINITY, sel, &out),
                    fold(f64::max, f64::NEG_INFINITY, sel, &pts)
                );
            }
        }
    }
}
