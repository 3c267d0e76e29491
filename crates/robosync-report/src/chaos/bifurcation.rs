//! The bifurcation diagram of the chaos map: the checked request, its CSV, its figure and
//! the text that describes which parameter values diverged.

use super::ChaosReportError;
use robosync_chaos::{
    bifurcation_report, BifurcationParam, BifurcationReport, ChaosKey, MapParams, DIVERGENCE_BOUND,
};
use robosync_plot::{palette, Annotation, Figure, Panel, Series, MAX_POINTS_PER_SERIES};
use std::fmt::Write as _;

/// Most points (steps × samples) of a bifurcation diagram.
pub const MAX_BIFURCATION_POINTS: usize = 1_000_000;

/// The parameter as a figure prints it.
pub fn symbol(p: BifurcationParam) -> &'static str {
    match p {
        BifurcationParam::B => "b",
        BifurcationParam::C => "c",
        BifurcationParam::Eta => "η",
    }
}

fn value_of(p: BifurcationParam, m: &MapParams) -> f64 {
    match p {
        BifurcationParam::B => m.b,
        BifurcationParam::C => m.c,
        BifurcationParam::Eta => m.eta,
    }
}

/// A checked bifurcation request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BifurcationSweep {
    /// The swept parameter.
    pub param: BifurcationParam,
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// Number of values.
    pub steps: usize,
    /// Iterations discarded per value.
    pub transient: usize,
    /// Samples per value.
    pub samples: usize,
}

impl BifurcationSweep {
    /// Checks a request: `from < to`, and at most [`MAX_BIFURCATION_POINTS`] points
    /// (`steps × samples`). The messages name the CLI's flags.
    pub fn new(
        param: BifurcationParam,
        (from, to): (f64, f64),
        steps: usize,
        samples: usize,
        transient: usize,
    ) -> Result<Self, ChaosReportError> {
        if from >= to {
            return Err(ChaosReportError(format!(
                "--from {from} must be less than --to {to} (the diagram sweeps {} upwards from --from to --to)",
                param.name()
            )));
        }
        let points = steps.saturating_mul(samples);
        if points > MAX_BIFURCATION_POINTS {
            return Err(ChaosReportError(format!(
                "--steps {steps} × --samples {samples} = {points} points; at most \
                 {MAX_BIFURCATION_POINTS} are drawn: lower --steps or --samples"
            )));
        }
        Ok(Self {
            param,
            from,
            to,
            steps,
            transient,
            samples,
        })
    }

    /// Runs the sweep.
    pub fn run(&self, key: &ChaosKey) -> BifurcationReport {
        bifurcation_report(
            key,
            self.param,
            self.from,
            self.to,
            self.steps,
            self.transient,
            self.samples,
        )
    }

    /// The `--json` document (without the files written).
    pub fn json(&self, key: &ChaosKey, report: &BifurcationReport) -> serde_json::Value {
        serde_json::json!({
            "param": self.param.name(),
            "from": self.from,
            "to": self.to,
            "steps": self.steps,
            "transient": self.transient,
            "samples": self.samples,
            "component": key.masked.name(),
            "points": report.points.len(),
            "diverged_count": report.diverged.len(),
            "diverged": report.diverged,
        })
    }

    /// The text report: what was swept, how many points, which values diverged.
    pub fn human(&self, key: &ChaosKey, report: &BifurcationReport) -> String {
        let name = self.param.name();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "bifurcation of {} over {name} ∈ [{}, {}] ({} values, {} samples each after {} transient iterations):",
            component_symbol(key),
            self.from,
            self.to,
            self.steps,
            self.samples,
            self.transient
        );
        let _ = writeln!(s, "  {} points", report.points.len());
        if report.diverged.is_empty() {
            let _ = writeln!(s, "  no value of {name} diverged");
        } else {
            let _ = writeln!(
                s,
                "  {} of {} values of {name} diverged (orbit left |x| ≤ {DIVERGENCE_BOUND:e}; left empty in the figure): {name} = {}",
                report.diverged.len(),
                self.steps,
                describe_runs(self, &report.diverged)
            );
        }
        s
    }

    /// `bifurcation.csv`; see [`bifurcation_csv`].
    pub fn csv(&self, key: &ChaosKey, report: &BifurcationReport) -> String {
        bifurcation_csv(self, key, report)
    }

    /// The diagram; see [`bifurcation_figure`].
    pub fn figure(&self, key: &ChaosKey, report: &BifurcationReport) -> Figure {
        bifurcation_figure(self, key, report)
    }
}

/// `bifurcation.csv`: a header naming the two columns, then one `param,value` row per point,
/// every number in shortest round-trip form.
pub fn bifurcation_csv(
    sweep: &BifurcationSweep,
    key: &ChaosKey,
    report: &BifurcationReport,
) -> String {
    let mut s = String::with_capacity(40 * (report.points.len() + 1));
    let _ = writeln!(s, "{},{}", sweep.param.name(), key.masked.name());
    for (p, x) in &report.points {
        let _ = writeln!(s, "{p:?},{x:?}");
    }
    s
}

/// A parameter value for people: at most 12 decimals, trailing zeros dropped, so that
/// `1.0099999999999998` (a sweep value) reads `1.01`.
fn short(x: f64) -> String {
    let s = format!("{x:.12}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

/// A number as a figure prints it: [`short`], with a real minus sign.
fn fig_num(x: f64) -> String {
    short(x).replace('-', "−")
}

/// The diagram as a figure.
pub fn bifurcation_figure(
    sweep: &BifurcationSweep,
    key: &ChaosKey,
    report: &BifurcationReport,
) -> Figure {
    let p = &key.params;
    let component = component_symbol(key);
    let mut fixed: Vec<String> = [
        BifurcationParam::B,
        BifurcationParam::C,
        BifurcationParam::Eta,
    ]
    .into_iter()
    .filter(|&q| q != sweep.param)
    .map(|q| format!("{} = {}", symbol(q), fig_num(value_of(q, p))))
    .collect();
    if p.coupling != MapParams::PAPER_COUPLING {
        let [[c00, c01], [c10, c11]] = p.coupling.map(|row| row.map(fig_num));
        fixed.push(format!("C = [[{c00}, {c01}], [{c10}, {c11}]]"));
    }
    let title = format!(
        "Bifurcation diagram of {component} over {}  ({})",
        symbol(sweep.param),
        fixed.join(", "),
    );
    let diverged = if report.diverged.is_empty() {
        "none diverged".to_string()
    } else {
        format!("{} diverged", report.diverged.len())
    };
    let paper = value_of(sweep.param, &MapParams::paper());
    let paper_in_range = (sweep.from..=sweep.to).contains(&paper);
    let outside = if paper_in_range {
        String::new()
    } else {
        format!(
            " (paper: {} = {}, outside)",
            symbol(sweep.param),
            fig_num(paper)
        )
    };
    let panel_title = format!(
        "{} values of {}{outside}, {} samples each after {} transient iterations; {diverged}",
        sweep.steps,
        symbol(sweep.param),
        sweep.samples,
        sweep.transient,
    );
    let mut panel = Panel::new(
        panel_title,
        format!("{} (swept parameter)", symbol(sweep.param)),
        format!("{component} (masked component, after the transient)"),
    );
    let pad = 0.01 * (sweep.to - sweep.from);
    panel = panel.with_x_range(sweep.from - pad, sweep.to + pad);

    // Several series of at most MAX_POINTS_PER_SERIES points each: the plot library decimates
    // longer series, and a bifurcation diagram must show every point.
    for chunk in report.points.chunks(MAX_POINTS_PER_SERIES) {
        panel = panel
            .with_series(Series::points("", chunk.to_vec(), palette::FOLLOWER).with_width_px(1));
    }

    let (y_lo, y_hi) = report
        .points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    let (y_lo, y_hi) = if y_lo.is_finite() {
        (y_lo, y_hi)
    } else {
        (-1.0, 1.0)
    };
    if paper_in_range {
        panel = panel.with_series(Series::dashed(
            format!("paper: {} = {}", symbol(sweep.param), fig_num(paper)),
            vec![(paper, y_lo), (paper, y_hi)],
            palette::LEADER,
        ));
    }
    // Label each wide run of diverged values where the data is missing.
    let y_mid = 0.5 * (y_lo + y_hi);
    for (lo, hi) in diverged_runs(sweep, &report.diverged) {
        if hi - lo >= 0.08 * (sweep.to - sweep.from) {
            panel = panel.with_annotation(Annotation::text(
                (0.5 * (lo + hi), y_mid),
                "orbit diverges",
                palette::GREY,
            ));
        }
    }
    Figure::new(title).with_panel(panel)
}

/// Contiguous runs (in sweep order) of diverged parameter values, as `(first, last)`.
fn diverged_runs(sweep: &BifurcationSweep, diverged: &[f64]) -> Vec<(f64, f64)> {
    let dx = if sweep.steps > 1 {
        (sweep.to - sweep.from) / (sweep.steps - 1) as f64
    } else {
        0.0
    };
    let mut runs: Vec<(f64, f64)> = Vec::new();
    for &v in diverged {
        match runs.last_mut() {
            Some((_, hi)) if v - *hi <= 1.5 * dx => *hi = v,
            _ => runs.push((v, v)),
        }
    }
    runs
}

/// The masked component as a figure prints it (`x_a1` …).
pub fn component_symbol(key: &ChaosKey) -> &'static str {
    match key.masked.name() {
        "xa1" => "x_a1",
        "xa2" => "x_a2",
        "xb1" => "x_b1",
        _ => "x_b2",
    }
}

/// `b = −1.5 … −1.1 (5 values), 1.1 … 1.5 (5 values)`: the diverged values, compactly.
pub fn describe_runs(sweep: &BifurcationSweep, diverged: &[f64]) -> String {
    let parts: Vec<String> = diverged_runs(sweep, diverged)
        .into_iter()
        .map(|(lo, hi)| {
            let n = diverged.iter().filter(|&&v| v >= lo && v <= hi).count();
            if n == 1 {
                short(lo)
            } else {
                format!("{} … {} ({n} values)", short(lo), short(hi))
            }
        })
        .collect();
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

    use super::*;

    fn sweep(param: BifurcationParam, from: f64, to: f64, steps: usize) -> BifurcationSweep {
        BifurcationSweep {
            param,
            from,
            to,
            steps,
            transient: 200,
            samples: 10,
        }
    }

    #[test]
    fn diverged_runs_group_neighbours() {
        let s = sweep(BifurcationParam::B, -1.5, 1.5, 31);
        let report = s.run(&ChaosKey::paper());
        let runs = diverged_runs(&s, &report.diverged);
        assert_eq!(runs.len(), 2, "{:?}", report.diverged);
        assert!((runs[0].0 + 1.5).abs() < 1e-12 && runs[1].1 == 1.5);
        let text = describe_runs(&s, &report.diverged);
        assert!(text.contains("values"), "{text}");
    }

    #[test]
    fn csv_has_a_header_and_one_row_per_point() {
        let s = sweep(BifurcationParam::Eta, -1.0, 0.0, 5);
        let key = ChaosKey::paper();
        let report = s.run(&key);
        let csv = bifurcation_csv(&s, &key, &report);
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("eta,xa1"));
        assert_eq!(lines.count(), report.points.len());
        assert_eq!(report.points.len(), 5 * 10);
    }

    #[test]
    fn figure_keeps_every_point_and_marks_the_paper_value() {
        let s = BifurcationSweep {
            samples: 1000,
            ..sweep(BifurcationParam::B, -0.9, 0.9, 10)
        };
        let key = ChaosKey::paper();
        let report = s.run(&key);
        let fig = bifurcation_figure(&s, &key, &report);
        let panel = &fig.panels[0];
        let drawn: usize = panel
            .series
            .iter()
            .filter(|x| x.name.is_empty())
            .map(|x| x.points.len())
            .sum();
        assert_eq!(drawn, 10_000);
        assert!(panel
            .series
            .iter()
            .all(|x| x.points.len() <= MAX_POINTS_PER_SERIES));
        assert!(panel.series.iter().any(|x| x.name == "paper: b = −0.5"));
        assert!(fig.title.contains("c = 4") && fig.title.contains("η = −0.5"));
    }
}
