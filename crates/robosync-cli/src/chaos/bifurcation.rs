//! `robosync chaos bifurcation`: the diagram, its CSV and its report.

use super::output::pretty;
use super::{finite_f64, KeyArgs, MAX_BIFURCATION_POINTS};
use crate::ui::{emit, usage, write_atomic};
use anyhow::Context;
use clap::{Args, ValueEnum};
use robosync_chaos::{
    bifurcation_report, BifurcationParam, BifurcationReport, ChaosKey, MapParams, DIVERGENCE_BOUND,
};
use robosync_plot::{palette, Annotation, Figure, Panel, Series, MAX_POINTS_PER_SERIES};
use serde_json::json;
use std::fmt::Write as _;
use std::path::PathBuf;

/// A parameter of the map that a bifurcation diagram sweeps.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamName {
    /// b: the gain of the second state of each 2-D map (paper −0.5; |b| < 1 keeps it bounded).
    B,
    /// c: the coupling strength (paper 4).
    C,
    /// η: the bifurcation parameter of the coupling (paper −0.5).
    Eta,
}

impl ParamName {
    fn library(self) -> BifurcationParam {
        match self {
            Self::B => BifurcationParam::B,
            Self::C => BifurcationParam::C,
            Self::Eta => BifurcationParam::Eta,
        }
    }

    /// The name as the key file spells it.
    fn name(self) -> &'static str {
        self.library().name()
    }

    /// The name as a figure prints it.
    fn symbol(self) -> &'static str {
        match self {
            Self::B => "b",
            Self::C => "c",
            Self::Eta => "η",
        }
    }

    fn of(self, p: &MapParams) -> f64 {
        match self {
            Self::B => p.b,
            Self::C => p.c,
            Self::Eta => p.eta,
        }
    }
}

/// Arguments of `robosync chaos bifurcation`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync chaos bifurcation --param b --from -1.5 --to 1.5 --steps 601\n  \
robosync chaos bifurcation --param eta --from -1 --to 0 --steps 401 --out out/eta\n  \
robosync chaos bifurcation --param c --from -10 --to 10 --steps 801 --json"
)]
pub struct BifurcationArgs {
    /// The parameter to sweep.
    #[arg(long, value_enum)]
    pub param: ParamName,
    /// First parameter value.
    #[arg(long, value_name = "X", allow_hyphen_values = true, value_parser = finite_f64)]
    pub from: f64,
    /// Last parameter value (greater than --from).
    #[arg(long, value_name = "Y", allow_hyphen_values = true, value_parser = finite_f64)]
    pub to: f64,
    /// Number of parameter values, both ends included (at least 1; 2 gives just --from and --to).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub steps: u64,
    #[command(flatten)]
    pub key: KeyArgs,
    /// Output folder; created if missing, earlier bifurcation.* files there are replaced.
    #[arg(long, value_name = "DIR", default_value = "out/bifurcation")]
    pub out: PathBuf,
    /// Iterations thrown away at each parameter value before sampling.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub transient: u64,
    /// Values of the masked component recorded at each parameter value.
    #[arg(long, value_name = "N", default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub samples: u64,
    /// Print a JSON report (files, points, diverged parameter values) instead of the text one.
    #[arg(long)]
    pub json: bool,
}

/// A checked bifurcation request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sweep {
    /// The swept parameter.
    pub param: ParamName,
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

impl Sweep {
    /// Checks the flags: `from < to` (unless one step), the point budget.
    pub fn new(a: &BifurcationArgs) -> anyhow::Result<Self> {
        if a.from >= a.to {
            return Err(usage(format!(
                "--from {} must be less than --to {} (the diagram sweeps {} upwards from --from to --to)",
                a.from,
                a.to,
                a.param.name()
            )));
        }
        let steps = usize::try_from(a.steps).context("--steps")?;
        let samples = usize::try_from(a.samples).context("--samples")?;
        let transient = usize::try_from(a.transient).context("--transient")?;
        let points = steps.saturating_mul(samples);
        if points > MAX_BIFURCATION_POINTS {
            return Err(usage(format!(
                "--steps {steps} × --samples {samples} = {points} points; at most \
                 {MAX_BIFURCATION_POINTS} are drawn: lower --steps or --samples"
            )));
        }
        Ok(Self {
            param: a.param,
            from: a.from,
            to: a.to,
            steps,
            transient,
            samples,
        })
    }

    /// Runs the sweep.
    pub fn run(&self, key: &ChaosKey) -> BifurcationReport {
        bifurcation_report(
            key,
            self.param.library(),
            self.from,
            self.to,
            self.steps,
            self.transient,
            self.samples,
        )
    }
}

/// `bifurcation.csv`: a header naming the two columns, then one `param,value` row per point,
/// every number in shortest round-trip form.
pub fn bifurcation_csv(sweep: &Sweep, key: &ChaosKey, report: &BifurcationReport) -> String {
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
pub fn bifurcation_figure(sweep: &Sweep, key: &ChaosKey, report: &BifurcationReport) -> Figure {
    let p = &key.params;
    let component = component_symbol(key);
    let mut fixed: Vec<String> = [ParamName::B, ParamName::C, ParamName::Eta]
        .into_iter()
        .filter(|&q| q != sweep.param)
        .map(|q| format!("{} = {}", q.symbol(), fig_num(q.of(p))))
        .collect();
    if p.coupling != MapParams::PAPER_COUPLING {
        let [[c00, c01], [c10, c11]] = p.coupling.map(|row| row.map(fig_num));
        fixed.push(format!("C = [[{c00}, {c01}], [{c10}, {c11}]]"));
    }
    let title = format!(
        "Bifurcation diagram of {component} over {}  ({})",
        sweep.param.symbol(),
        fixed.join(", "),
    );
    let diverged = if report.diverged.is_empty() {
        "none diverged".to_string()
    } else {
        format!("{} diverged", report.diverged.len())
    };
    let paper = sweep.param.of(&MapParams::paper());
    let paper_in_range = (sweep.from..=sweep.to).contains(&paper);
    let outside = if paper_in_range {
        String::new()
    } else {
        format!(
            " (paper: {} = {}, outside)",
            sweep.param.symbol(),
            fig_num(paper)
        )
    };
    let panel_title = format!(
        "{} values of {}{outside}, {} samples each after {} transient iterations; {diverged}",
        sweep.steps,
        sweep.param.symbol(),
        sweep.samples,
        sweep.transient,
    );
    let mut panel = Panel::new(
        panel_title,
        format!("{} (swept parameter)", sweep.param.symbol()),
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
            format!("paper: {} = {}", sweep.param.symbol(), fig_num(paper)),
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
fn diverged_runs(sweep: &Sweep, diverged: &[f64]) -> Vec<(f64, f64)> {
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

fn component_symbol(key: &ChaosKey) -> &'static str {
    match key.masked.name() {
        "xa1" => "x_a1",
        "xa2" => "x_a2",
        "xb1" => "x_b1",
        _ => "x_b2",
    }
}

/// `b = −1.5 … −1.1 (5 values), 1.1 … 1.5 (5 values)`: the diverged values, compactly.
fn describe_runs(sweep: &Sweep, diverged: &[f64]) -> String {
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

pub(super) fn bifurcation(a: &BifurcationArgs) -> anyhow::Result<()> {
    let sweep = Sweep::new(a)?;
    let key = a.key.load()?;
    let report = sweep.run(&key);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating output folder {}", a.out.display()))?;
    let csv_path = a.out.join("bifurcation.csv");
    write_atomic(&csv_path, bifurcation_csv(&sweep, &key, &report).as_bytes())?;
    let saved = bifurcation_figure(&sweep, &key, &report)
        .save(&a.out.join("bifurcation"))
        .context("drawing the bifurcation diagram")?;
    let name = sweep.param.name();
    if a.json {
        let doc = json!({
            "param": name,
            "from": sweep.from,
            "to": sweep.to,
            "steps": sweep.steps,
            "transient": sweep.transient,
            "samples": sweep.samples,
            "component": key.masked.name(),
            "points": report.points.len(),
            "diverged_count": report.diverged.len(),
            "diverged": report.diverged,
            "files": {
                "png": saved.png,
                "svg": saved.svg,
                "csv": csv_path,
            },
        });
        emit(|w| writeln!(w, "{}", pretty(&doc)))
    } else {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "bifurcation of {} over {name} ∈ [{}, {}] ({} values, {} samples each after {} transient iterations):",
            component_symbol(&key),
            sweep.from,
            sweep.to,
            sweep.steps,
            sweep.samples,
            sweep.transient
        );
        let _ = writeln!(s, "  {} points", report.points.len());
        if report.diverged.is_empty() {
            let _ = writeln!(s, "  no value of {name} diverged");
        } else {
            let _ = writeln!(
                s,
                "  {} of {} values of {name} diverged (orbit left |x| ≤ {DIVERGENCE_BOUND:e}; left empty in the figure): {name} = {}",
                report.diverged.len(),
                sweep.steps,
                describe_runs(&sweep, &report.diverged)
            );
        }
        let _ = writeln!(
            s,
            "wrote {}, {} and {}",
            saved.png.display(),
            saved.svg.display(),
            csv_path.display()
        );
        emit(|w| w.write_all(s.as_bytes()))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

    use super::*;

    fn sweep(param: ParamName, from: f64, to: f64, steps: usize) -> Sweep {
        Sweep {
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
        let s = sweep(ParamName::B, -1.5, 1.5, 31);
        let report = s.run(&ChaosKey::paper());
        let runs = diverged_runs(&s, &report.diverged);
        assert_eq!(runs.len(), 2, "{:?}", report.diverged);
        assert!((runs[0].0 + 1.5).abs() < 1e-12 && runs[1].1 == 1.5);
        let text = describe_runs(&s, &report.diverged);
        assert!(text.contains("values"), "{text}");
    }

    #[test]
    fn csv_has_a_header_and_one_row_per_point() {
        let s = sweep(ParamName::Eta, -1.0, 0.0, 5);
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
        let s = Sweep {
            samples: 1000,
            ..sweep(ParamName::B, -0.9, 0.9, 10)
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
