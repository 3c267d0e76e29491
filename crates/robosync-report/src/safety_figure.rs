//! Where the safety radius was touched (runs with `[safety]`): the closest distance between
//! two recorded robots against time with the radius as a line (the `safety` figure), and, in
//! the paths figure, circles of half the radius around the closest recorded pair at its
//! closest approach (they overlap exactly when the pair is closer than the radius).

use robosync_plot::{palette, Figure, Panel, Rgb, Series};
use robosync_records::{RobotSeries, RunOutput};
use robosync_scenario::Scenario;

/// The colour of the radius and the circles.
const RADIUS_COLOR: Rgb = palette::LEADER;

/// Points of a drawn circle.
const CIRCLE_POINTS: usize = 72;

/// The recorded robots (those with a time series).
fn recorded(out: &RunOutput) -> Vec<(usize, &RobotSeries)> {
    out.timeseries
        .robots
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.is_empty())
        .collect()
}

/// The closest pair of recorded robot centres at row `k`: `(distance, i, j)`.
fn closest_at(robots: &[(usize, &RobotSeries)], k: usize) -> Option<(f64, usize, usize)> {
    let mut best: Option<(f64, usize, usize)> = None;
    for (a, (i, si)) in robots.iter().enumerate() {
        for (j, sj) in &robots[a + 1..] {
            let (Some(xi), Some(yi), Some(xj), Some(yj)) =
                (si.x_m.get(k), si.y_m.get(k), sj.x_m.get(k), sj.y_m.get(k))
            else {
                continue;
            };
            let d = (xi - xj).hypot(yi - yj);
            if d.is_finite() && best.is_none_or(|b| d < b.0) {
                best = Some((d, *i, *j));
            }
        }
    }
    best
}

/// The closest distance between recorded robots at every recorded instant.
pub fn closest_series(out: &RunOutput) -> Vec<(f64, f64)> {
    let robots = recorded(out);
    out.timeseries
        .t_s
        .iter()
        .enumerate()
        .filter_map(|(k, &t)| closest_at(&robots, k).map(|(d, _, _)| (t, d)))
        .collect()
}

/// A circle of `radius` around `(x, y)` as a closed polyline.
fn circle(x: f64, y: f64, radius: f64) -> Vec<(f64, f64)> {
    (0..=CIRCLE_POINTS)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / CIRCLE_POINTS as f64;
            (x + radius * a.cos(), y + radius * a.sin())
        })
        .collect()
}

/// The circles of half the radius around the closest recorded pair at the recorded instant of
/// its closest approach, as series for the paths panel, and a caption naming the pair, their
/// distance and the time (none, and an empty caption, without `[safety]` or with fewer than
/// two recorded robots).
pub fn closest_pair_circles(scenario: &Scenario, out: &RunOutput) -> (Vec<Series>, String) {
    let Some(sr) = &out.safety else {
        return (Vec::new(), String::new());
    };
    let robots = recorded(out);
    let best = (0..out.timeseries.t_s.len())
        .filter_map(|k| closest_at(&robots, k).map(|c| (k, c)))
        .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0));
    let Some((k, (d, i, j))) = best else {
        return (Vec::new(), String::new());
    };
    let series = &out.timeseries.robots;
    let t = out.timeseries.t_s[k];
    let half = sr.radius_m / 2.0;
    let hidden: Vec<&str> = [i, j]
        .into_iter()
        .filter(|&r| !crate::run_files::plotted(scenario, r))
        .map(|r| scenario.robots[r].id.as_str())
        .collect();
    // The pair may hold robots the figure does not draw (only the first followers are).
    let note = match hidden.as_slice() {
        [] => String::new(),
        [one] => format!("; {one} is not drawn"),
        _ => format!("; {} are not drawn", hidden.join(" and ")),
    };
    let name = format!("R/2 = {half:.2} m");
    let caption = format!(
        "closest pair {} and {}: {d:.3} m apart at t = {t:.1} s{note}",
        scenario.robots[i].id, scenario.robots[j].id
    );
    let circles = [i, j]
        .into_iter()
        .enumerate()
        .map(|(n, r)| {
            let s = &series[r];
            Series::line(
                if n == 0 { name.clone() } else { String::new() },
                circle(s.x_m[k], s.y_m[k], half),
                RADIUS_COLOR,
            )
            .with_width_px(2)
        })
        .collect();
    (circles, caption)
}

/// The `safety` figure: the closest distance between recorded robot centres against time,
/// with the safety radius.
pub fn safety_figure(scenario: &Scenario, out: &RunOutput, title: String) -> Option<Figure> {
    let sr = out.safety.as_ref()?;
    let closest = closest_series(out);
    let (t0, t1) = match (closest.first(), closest.last()) {
        (Some(a), Some(b)) => (a.0, b.0),
        _ => return None,
    };
    let recorded = recorded(out).len();
    let who = if recorded < scenario.robots.len() {
        format!("closest pair of the {recorded} recorded robots")
    } else {
        "closest pair of robots".to_string()
    };
    let panel = Panel::new(
        format!(
            "Closest distance between robot centres ({})",
            if sr.filter {
                "filter on"
            } else {
                "filter off, measured only"
            }
        ),
        "t [s]",
        "distance [m]",
    )
    .with_series(Series::line(who, closest, palette::FOLLOWER))
    .with_series(Series::dashed(
        format!("safety radius R = {:.2} m", sr.radius_m),
        vec![(t0, sr.radius_m), (t1, sr.radius_m)],
        RADIUS_COLOR,
    ));
    Some(Figure::new(title).with_panel(panel).with_size_px(1600, 900))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(points: &[(f64, f64)]) -> RobotSeries {
        let mut s = RobotSeries::default();
        for &(x, y) in points {
            s.x_m.push(x);
            s.y_m.push(y);
            s.theta_rad.push(0.0);
        }
        s
    }

    #[test]
    fn the_closest_pair_is_found_at_every_row() {
        let robots = [
            series(&[(0.0, 0.0), (0.0, 0.0)]),
            series(&[(1.0, 0.0), (0.2, 0.0)]),
            series(&[(0.0, 3.0), (0.0, 0.1)]),
        ];
        let rs: Vec<(usize, &RobotSeries)> = robots.iter().enumerate().collect();
        let (d, i, j) = closest_at(&rs, 0).unwrap();
        assert_eq!((i, j), (0, 1));
        assert!((d - 1.0).abs() < 1e-12);
        let (d, i, j) = closest_at(&rs, 1).unwrap();
        assert_eq!((i, j), (0, 2));
        assert!((d - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_circle_closes_on_itself_at_its_radius() {
        let c = circle(1.0, 2.0, 0.15);
        assert_eq!(c.len(), CIRCLE_POINTS + 1);
        for (x, y) in &c {
            assert!(((x - 1.0).hypot(y - 2.0) - 0.15).abs() < 1e-12);
        }
        assert!((c[0].0 - c[CIRCLE_POINTS].0).abs() < 1e-12);
    }
}
