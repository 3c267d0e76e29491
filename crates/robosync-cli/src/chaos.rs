//! `robosync chaos lyapunov | bifurcation | keystream | sensitivity`: the chaos analysis of
//! robosync-chaos, printed as text or JSON and drawn with robosync-plot.
//!
//! Every command works on one key: the paper key unless `--key FILE` names a TOML key file
//! (the layout of `crates/robosync-chaos/keys/paper.toml`). A key that fails validation is a
//! user mistake: exit status 2 with the library's message, which names the field.

use crate::ui::{emit, usage, with_usage_errors, write_atomic};
use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use robosync_chaos::{
    bifurcation_report, key_sensitivity, load_key_toml, lyapunov_spectrum,
    mean_log_abs_det_jacobian, BifurcationParam, BifurcationReport, ChaosKey, Keystream, MapParams,
    DIVERGENCE_BOUND, KEY_SENSITIVITY_MAX_ITERATIONS,
};
use robosync_plot::{palette, Annotation, Figure, Panel, Series, MAX_POINTS_PER_SERIES};
use serde_json::json;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::PathBuf;
use std::process::ExitCode;

/// Most keystream samples `robosync chaos keystream` prints (the JSON is ~25 bytes a sample).
pub const MAX_KEYSTREAM_COUNT: u64 = 10_000_000;
/// Most points (`--steps` × `--samples`) of a bifurcation diagram.
pub const MAX_BIFURCATION_POINTS: usize = 1_000_000;

/// Which chaos key a command analyses.
#[derive(Args, Clone, Debug)]
pub struct KeyArgs {
    /// Chaos key file (TOML, the layout of crates/robosync-chaos/keys/paper.toml: b, c, eta,
    /// coupling, x_a, x_b, masked, amplitude). Without it: the paper key (b = −0.5, c = 4,
    /// η = −0.5, x_a(0) = (1, 2π), x_b(0) = (1.1, 2.2π), s = x_a1).
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
}

impl KeyArgs {
    /// The key, validated. An unreadable or invalid file is a [`UsageError`](crate::ui::UsageError).
    pub fn load(&self) -> anyhow::Result<ChaosKey> {
        let Some(path) = &self.key else {
            return Ok(ChaosKey::paper());
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| usage(format!("cannot read key file {}: {e}", path.display())))?;
        load_key_toml(&text).map_err(|e| usage(format!("in {}: {e}", path.display())))
    }

    /// `"the paper key"` or `"the key in FILE"`, for human output.
    fn describe(&self) -> String {
        match &self.key {
            Some(p) => format!("the key in {}", p.display()),
            None => "the paper key".into(),
        }
    }
}

/// Long help of `robosync chaos lyapunov`.
const LYAPUNOV_LONG: &str =
    "Lyapunov spectrum of the key's orbit, by QR re-orthonormalisation of the Jacobian \
products (modified Gram–Schmidt every step).\n\n\
The four exponents λ1 ≥ λ2 ≥ λ3 ≥ λ4 are in nats per iteration: along direction i a small \
difference between two orbits grows on average by the factor e^λi each step. One positive \
exponent means chaos; two or more mean hyperchaos (stretching in several independent \
directions), which is what the paper claims for its map. Their sum is the mean of ln|det J| \
along the orbit (the rate at which the map changes volumes); the command prints both as a \
check.";

/// Long help of `robosync chaos bifurcation`.
const BIFURCATION_LONG: &str =
    "Bifurcation diagram: for --steps values of one parameter evenly spaced over \
[--from, --to] (both ends included), the map is iterated from the key's initial state, the first \
--transient iterations are thrown away, and the next --samples values of the masked component \
(x_a1 by default) are plotted above the parameter value.\n\n\
How to read it: a few dots above a parameter value mean the orbit settles on a fixed point or a \
short cycle; a vertical smear means chaos (the keystream never repeats). Parameter values whose \
orbit leaves |x| ≤ 1e6 diverge: they are counted, listed and left empty in the figure. The \
other two parameters stay at the key's values; a dashed line marks the paper's value of the \
swept one.\n\n\
Writes OUT/bifurcation.png, OUT/bifurcation.svg and OUT/bifurcation.csv (one row per point: \
the parameter value, then the masked component).";

/// Long help of `robosync chaos keystream`.
const KEYSTREAM_LONG: &str =
    "The unscaled keystream s(k), k = 0 … COUNT−1: the masked component of the map's \
state after k iterations (s(0) is the initial value itself). Frame k of the leader is sent as \
x̃ = x + A·s(k) and recovered as x̂ = x̃ − A·s(k), so these numbers, times the key's amplitude A \
(paper 2000), are what hides the leader's state.\n\n\
Every value is printed in shortest round-trip form: parsing it gives back the exact f64, so \
two machines can compare keystreams bit for bit (the paper key's first 64 bit patterns are in \
docs/chaos.md).";

/// Long help of `robosync chaos sensitivity`.
const SENSITIVITY_LONG: &str =
    "Key sensitivity: the keystream of the key is compared with that of the same key \
with x_a1(0) moved up by one unit in the last place (for 1.0: 1.0000000000000002), the smallest \
possible change of a key.\n\n\
Printed: the first iteration at which the two keystreams differ in any bit, the first one after \
the change has gone through the map, and the first iteration at which they differ by more than \
a threshold: A·|Δs| > 1 mm (a follower with the wrong key is off by a millimetre), |Δs| > 1e-3 \
and |Δs| > 0.1 (the keystreams are unrelated). A horizon of a few dozen iterations means a \
nearly right key is as useless as a random one after a few dozen frames.";

/// `robosync chaos ...`.
#[derive(Subcommand, Debug)]
pub enum ChaosCommand {
    /// Lyapunov spectrum of the key's orbit: how fast nearby orbits separate.
    #[command(long_about = LYAPUNOV_LONG)]
    Lyapunov(LyapunovArgs),
    /// Bifurcation diagram: the masked component's long-run values while b, c or η sweeps a range.
    #[command(long_about = BIFURCATION_LONG)]
    Bifurcation(BifurcationArgs),
    /// The unscaled keystream s(0), s(1), … that masks the leader's frames.
    #[command(long_about = KEYSTREAM_LONG)]
    Keystream(KeystreamArgs),
    /// Key sensitivity: after how many iterations a 1-ulp change of x_a1(0) changes the keystream.
    #[command(long_about = SENSITIVITY_LONG)]
    Sensitivity(SensitivityArgs),
}

/// `robosync chaos`.
pub fn chaos(c: ChaosCommand) -> anyhow::Result<ExitCode> {
    with_usage_errors(|| match c {
        ChaosCommand::Lyapunov(a) => lyapunov(&a),
        ChaosCommand::Bifurcation(a) => bifurcation(&a),
        ChaosCommand::Keystream(a) => keystream(&a),
        ChaosCommand::Sensitivity(a) => sensitivity(&a),
    })
}

/// A finite f64 (clap reports the flag and exits with status 2 otherwise).
fn finite_f64(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

// ---------------------------------------------------------------------------------------------
// lyapunov

/// Arguments of `robosync chaos lyapunov`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync chaos lyapunov                     the paper key, 10⁵ iterations\n  \
robosync chaos lyapunov --iterations 1000000 --json\n  \
robosync chaos lyapunov --key my-key.toml"
)]
pub struct LyapunovArgs {
    #[command(flatten)]
    pub key: KeyArgs,
    /// Iterations averaged over (more: more accurate; the error shrinks like 1/√N).
    #[arg(long, value_name = "N", default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    pub iterations: u64,
    /// Iterations discarded first, so that the orbit has reached its attractor.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub transient: u64,
    /// Print JSON: {"exponents": [λ1..λ4], "sum", "mean_log_abs_det_jacobian", "positive", "iterations", "transient"}.
    #[arg(long)]
    pub json: bool,
}

/// The measured spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// λ1 ≥ … ≥ λ4, nats per iteration.
    pub exponents: [f64; 4],
    /// Σλ.
    pub sum: f64,
    /// Mean ln|det J| over the same orbit segment.
    pub mean_log_abs_det_jacobian: f64,
    /// Number of exponents > 0.
    pub positive: usize,
    /// Iterations averaged over.
    pub iterations: u64,
    /// Iterations discarded first.
    pub transient: u64,
}

impl Spectrum {
    /// Runs both analyses on the same orbit segment.
    pub fn measure(key: &ChaosKey, iterations: u64, transient: u64) -> anyhow::Result<Self> {
        let n = usize::try_from(iterations).context("--iterations does not fit this machine")?;
        let t = usize::try_from(transient).context("--transient does not fit this machine")?;
        let exponents = lyapunov_spectrum(key, n, t);
        let det = mean_log_abs_det_jacobian(key, n, t);
        if exponents.iter().any(|l| !l.is_finite()) {
            return Err(usage(format!(
                "the Lyapunov spectrum is not finite ({exponents:?}): the orbit left every bound \
                 within {transient} + {iterations} iterations; check the key"
            )));
        }
        Ok(Self {
            exponents,
            sum: exponents.iter().sum(),
            mean_log_abs_det_jacobian: det,
            positive: exponents.iter().filter(|&&l| l > 0.0).count(),
            iterations,
            transient,
        })
    }

    /// The JSON document of `--json`.
    pub fn to_json(&self) -> serde_json::Value {
        json!({
            "exponents": self.exponents,
            "sum": self.sum,
            "mean_log_abs_det_jacobian": self.mean_log_abs_det_jacobian,
            "positive": self.positive,
            "iterations": self.iterations,
            "transient": self.transient,
            "unit": "nats per iteration",
        })
    }

    /// The human report.
    pub fn human(&self, key: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Lyapunov spectrum of {key} ({} iterations after {} transient), nats per iteration:",
            self.iterations, self.transient
        );
        let line: Vec<String> = self
            .exponents
            .iter()
            .enumerate()
            .map(|(i, l)| format!("λ{} = {l:+.4}", i + 1))
            .collect();
        let _ = writeln!(s, "  {}", line.join("   "));
        let _ = writeln!(
            s,
            "  Σλ = {:.12}   mean ln|det J| = {:.12}   (difference {:.1e}; they must agree)",
            self.sum,
            self.mean_log_abs_det_jacobian,
            (self.sum - self.mean_log_abs_det_jacobian).abs()
        );
        let verdict = match self.positive {
            0 => "no positive exponent: the orbit is not chaotic (it settles or is periodic)",
            1 => "one positive exponent: chaotic, but not hyperchaotic",
            _ => "hyperchaotic (≥ 2 positive exponents: nearby orbits separate in several directions)",
        };
        let _ = writeln!(s, "  {} positive: {verdict}", self.positive);
        let _ = writeln!(
            s,
            "  a difference between two orbits grows by about e^λ1 = {:.3}× per iteration",
            self.exponents[0].exp()
        );
        s
    }
}

fn lyapunov(a: &LyapunovArgs) -> anyhow::Result<()> {
    let key = a.key.load()?;
    let spectrum = Spectrum::measure(&key, a.iterations, a.transient)?;
    if a.json {
        emit(|w| writeln!(w, "{}", pretty(&spectrum.to_json())))
    } else {
        emit(|w| w.write_all(spectrum.human(&a.key.describe()).as_bytes()))
    }
}

// ---------------------------------------------------------------------------------------------
// bifurcation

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

fn bifurcation(a: &BifurcationArgs) -> anyhow::Result<()> {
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

// ---------------------------------------------------------------------------------------------
// keystream

/// Arguments of `robosync chaos keystream`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:\n  robosync chaos keystream --count 10\n  \
robosync chaos keystream --count 64 --bits          with the f64 bit patterns\n  \
robosync chaos keystream --key my-key.toml --count 1000 --json")]
pub struct KeystreamArgs {
    #[command(flatten)]
    pub key: KeyArgs,
    /// Number of samples, s(0) … s(COUNT−1) (at most 10⁷).
    #[arg(long, value_name = "COUNT")]
    pub count: u64,
    /// Also print each sample's IEEE-754 bit pattern (f64::to_bits, hex).
    #[arg(long)]
    pub bits: bool,
    /// Print JSON: {"keystream": [s(0), …]} (and "bits": ["0x…", …] with --bits).
    #[arg(long)]
    pub json: bool,
}

/// `s(0) … s(count−1)`.
pub fn keystream_values(key: &ChaosKey, count: u64) -> anyhow::Result<Vec<f64>> {
    let mut ks = Keystream::new(key, 0);
    let mut out = Vec::with_capacity(usize::try_from(count).unwrap_or(0));
    for k in 0..count {
        out.push(ks.sample(k).map_err(|e| usage(e.to_string()))?);
    }
    Ok(out)
}

fn keystream(a: &KeystreamArgs) -> anyhow::Result<()> {
    if a.count == 0 || a.count > MAX_KEYSTREAM_COUNT {
        return Err(usage(format!(
            "--count {} is out of range: give 1 … {MAX_KEYSTREAM_COUNT} samples (10⁷ samples are \
             already ~250 MB of JSON; the keystream is a pure function of the key, so compute a \
             window in the library with Keystream::sample if you need more)",
            a.count
        )));
    }
    let key = a.key.load()?;
    let values = keystream_values(&key, a.count)?;
    emit(|w| {
        if a.json {
            w.write_all(b"{\n  \"keystream\": [")?;
            write_json_list(w, values.iter().map(serde_json::to_string))?;
            if a.bits {
                w.write_all(b"],\n  \"bits\": [")?;
                write_json_list(
                    w,
                    values
                        .iter()
                        .map(|v| Ok(format!("\"{:#018x}\"", v.to_bits()))),
                )?;
            }
            w.write_all(b"]\n}\n")
        } else {
            for (k, v) in values.iter().enumerate() {
                if a.bits {
                    writeln!(w, "{k}\t{:#018x}\t{v:?}", v.to_bits())?;
                } else {
                    writeln!(w, "{k}\t{v:?}")?;
                }
            }
            Ok(())
        }
    })
}

fn write_json_list(
    w: &mut dyn Write,
    items: impl Iterator<Item = serde_json::Result<String>>,
) -> io::Result<()> {
    for (i, item) in items.enumerate() {
        let text = item.map_err(io::Error::other)?;
        w.write_all(if i == 0 { b"\n    " } else { b",\n    " })?;
        w.write_all(text.as_bytes())?;
    }
    w.write_all(b"\n  ")
}

// ---------------------------------------------------------------------------------------------
// sensitivity

/// Arguments of `robosync chaos sensitivity`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync chaos sensitivity\n  robosync chaos sensitivity --key my-key.toml --json"
)]
pub struct SensitivityArgs {
    #[command(flatten)]
    pub key: KeyArgs,
    /// Print JSON: {"first_bit_difference", "first_propagated_difference", "horizons": [{"threshold", "iteration", "meaning"}], …}.
    #[arg(long)]
    pub json: bool,
}

/// The thresholds reported, with what each means.
fn sensitivity_thresholds(key: &ChaosKey) -> [(f64, String); 3] {
    [
        (
            1e-3 / key.amplitude.abs(),
            format!("A·|Δs| > 1 mm (|Δs| > 1e-3 m / A, A = {})", key.amplitude),
        ),
        (1e-3, "|Δs| > 1e-3".into()),
        (0.1, "|Δs| > 0.1: the keystreams are unrelated".into()),
    ]
}

/// The `--json` document of `robosync chaos sensitivity`.
pub fn sensitivity_json(key: &ChaosKey) -> serde_json::Value {
    let max = KEY_SENSITIVITY_MAX_ITERATIONS;
    let moved = key.with_xa1_ulps_up(1);
    let results: Vec<_> = sensitivity_thresholds(key)
        .into_iter()
        .map(|(threshold, meaning)| (threshold, meaning, key_sensitivity(key, threshold, max)))
        .collect();
    let horizons: Vec<serde_json::Value> = results
        .iter()
        .map(|(threshold, meaning, r)| {
            json!({ "threshold": threshold, "iteration": r.horizon, "meaning": meaning })
        })
        .collect();
    // The bit differences do not depend on the threshold.
    let first = results[0].2;
    json!({
        "perturbation": "x_a1(0) moved up by 1 ulp",
        "x_a1_0": key.initial.0[0],
        "x_a1_0_perturbed": moved.initial.0[0],
        "first_bit_difference": first.first_bit_difference,
        "first_propagated_difference": first.first_propagated_difference,
        "horizons": horizons,
        "max_iterations": max,
    })
}

fn sensitivity(a: &SensitivityArgs) -> anyhow::Result<()> {
    let key = a.key.load()?;
    let doc = sensitivity_json(&key);
    if a.json {
        return emit(|w| writeln!(w, "{}", pretty(&doc)));
    }
    let at = |v: &serde_json::Value| match v.as_u64() {
        Some(k) => format!("iteration {k}"),
        None => format!("not within {KEY_SENSITIVITY_MAX_ITERATIONS} iterations"),
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "key sensitivity of {}: x_a1(0) = {:?} against {:?} (one ulp up)",
        a.key.describe(),
        key.initial.0[0],
        key.with_xa1_ulps_up(1).initial.0[0]
    );
    let _ = writeln!(
        s,
        "  first bit difference of s:                    {}",
        at(&doc["first_bit_difference"])
    );
    let _ = writeln!(
        s,
        "  first difference after going through the map: {}",
        at(&doc["first_propagated_difference"])
    );
    if let Some(hs) = doc["horizons"].as_array() {
        for h in hs {
            let _ = writeln!(
                s,
                "  {:<45} {}",
                format!("{}:", h["meaning"].as_str().unwrap_or("")),
                at(&h["iteration"])
            );
        }
    }
    emit(|w| w.write_all(s.as_bytes()))
}

// ---------------------------------------------------------------------------------------------
// output

fn pretty(v: &serde_json::Value) -> String {
    serde_json::to_string_pretty(v).unwrap_or_else(|_| v.to_string())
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
    fn finite_f64_refuses_nan_and_infinity() {
        assert_eq!(finite_f64("-1.5"), Ok(-1.5));
        assert!(finite_f64("nan").is_err());
        assert!(finite_f64("inf").is_err());
        assert!(finite_f64("-infinity").is_err());
        assert!(finite_f64("one").is_err());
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

    #[test]
    fn spectrum_sum_matches_det_and_json_names() {
        let sp = Spectrum::measure(&ChaosKey::paper(), 2000, 100).unwrap();
        assert!((sp.sum - sp.mean_log_abs_det_jacobian).abs() < 1e-9);
        assert!(sp.exponents.windows(2).all(|w| w[0] >= w[1]));
        let j = sp.to_json();
        assert_eq!(j["exponents"].as_array().unwrap().len(), 4);
        assert_eq!(j["iterations"], 2000);
        assert!(sp.human("the paper key").contains("hyperchaotic"));
    }

    #[test]
    fn sensitivity_matches_the_documented_horizons() {
        let j = sensitivity_json(&ChaosKey::paper());
        assert_eq!(j["first_bit_difference"], 0);
        assert_eq!(j["first_propagated_difference"], 2);
        let its: Vec<u64> = j["horizons"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["iteration"].as_u64().unwrap())
            .collect();
        assert_eq!(its, [39, 58, 67]); // docs/chaos.md
    }
}
