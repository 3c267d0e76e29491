//! The run folder: `summary.json`, `timeseries.csv`, the figures and the run page
//! (`index.html`, [`crate::run_page`]).
//!
//! Everything is written into a temporary sibling folder that is renamed into place at the
//! end, so an interrupted or failed write leaves either the previous complete run folder or
//! none — never a half-written one.

use crate::run_files::{color_of, plotted, RUN_PAGE};
pub use crate::run_files::{
    run_files, CIPHER_FILES, MAX_PLOTTED_FOLLOWERS, RUN_FILES, SAFETY_FILES,
};
use robosync_plot::{palette, Figure, Panel, PlotError, Series};
use robosync_records::{RobotMetrics, RobotSeries, RunOutput};
use robosync_scenario::{Mode, Role, Scenario};
use serde_json::{json, Map, Value};
use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Why a run folder could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// A file system operation failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A figure could not be drawn.
    #[error("drawing {name}: {source}")]
    Plot {
        /// The figure.
        name: &'static str,
        /// The underlying error.
        source: PlotError,
    },
    /// JSON encoding failed.
    #[error("encoding summary.json: {0}")]
    Json(#[from] serde_json::Error),
    /// The MCAP recording could not be written.
    #[error("writing run.mcap: {0}")]
    Recording(#[from] robosync_records::mcap::RecordingError),
}

/// What a run folder holds besides the files every run writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecordOptions {
    /// Also write `run.mcap` (see [`robosync_records::mcap`]).
    pub mcap: bool,
}

fn io_err(action: &'static str, path: &Path) -> impl FnOnce(io::Error) -> RecordError {
    let path = path.to_path_buf();
    move |source| RecordError::Io {
        action,
        path,
        source,
    }
}

/// The contents of `summary.json`.
pub fn summary(scenario: &Scenario, out: &RunOutput, wall_time_s: f64) -> Value {
    let mut robots = Map::new();
    for (i, m) in out.metrics.iter().enumerate() {
        let mut v = robot_json(m);
        // With `[realism]`: the odometry drift and limit counters of this robot.
        if let (Some(r), Value::Object(o)) = (out.realism.get(i), &mut v) {
            o.insert(
                "realism".into(),
                serde_json::to_value(r).unwrap_or(Value::Null),
            );
        }
        robots.insert(m.id.clone(), v);
    }
    let mut v = json!({
        "robosync_version": env!("CARGO_PKG_VERSION"),
        "scenario": scenario,
        "robots": robots,
        "steps": out.steps,
        "events": out.events,
        "link": out.link,
        "wall_time_s": wall_time_s,
        "files": run_files(scenario),
    });
    // With `[safety]`: closest approach, time below the radius, the filter's counters.
    if let (Some(sr), Value::Object(o)) = (&out.safety, &mut v) {
        o.insert("safety".into(), json!(sr));
    }
    v
}

fn robot_json(m: &RobotMetrics) -> Value {
    let mut v = serde_json::to_value(m).unwrap_or(Value::Null);
    if let Value::Object(o) = &mut v {
        o.remove("id");
    }
    v
}

/// Writes the complete run folder `dir` (replacing an earlier one) and returns its path.
pub fn write_run(
    dir: &Path,
    scenario: &Scenario,
    out: &RunOutput,
    wall_time_s: f64,
) -> Result<PathBuf, RecordError> {
    write_run_with(dir, scenario, out, wall_time_s, RecordOptions::default())
}

/// [`write_run`] with options (for example the MCAP recording).
pub fn write_run_with(
    dir: &Path,
    scenario: &Scenario,
    out: &RunOutput,
    wall_time_s: f64,
    options: RecordOptions,
) -> Result<PathBuf, RecordError> {
    write_run_with_files(dir, scenario, out, wall_time_s, options, &[])
}

/// [`write_run_with`], with `extra` files (name, bytes) written into the folder before it is
/// moved into place, so that they appear with the run or not at all (a fleet's nodes.json).
pub fn write_run_with_files(
    dir: &Path,
    scenario: &Scenario,
    out: &RunOutput,
    wall_time_s: f64,
    options: RecordOptions,
    extra: &[(&str, &[u8])],
) -> Result<PathBuf, RecordError> {
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(parent).map_err(io_err("creating", parent))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io_err("removing", &tmp))?;
    }
    fs::create_dir(&tmp).map_err(io_err("creating", &tmp))?;
    let result = write_into(&tmp, scenario, out, wall_time_s, options).and_then(|()| {
        extra.iter().try_for_each(|(name, bytes)| {
            let path = tmp.join(name);
            fs::write(&path, bytes).map_err(io_err("writing", &path))
        })
    });
    if let Err(e) = result {
        let _ = fs::remove_dir_all(&tmp);
        return Err(e);
    }
    if dir.exists() {
        fs::remove_dir_all(dir).map_err(io_err("replacing", dir))?;
    }
    fs::rename(&tmp, dir).map_err(io_err("moving the run into", dir))?;
    Ok(dir.to_path_buf())
}

fn write_into(
    dir: &Path,
    scenario: &Scenario,
    out: &RunOutput,
    wall_time_s: f64,
    options: RecordOptions,
) -> Result<(), RecordError> {
    let path = dir.join("summary.json");
    let sum = summary(scenario, out, wall_time_s);
    let text = serde_json::to_string_pretty(&sum)?;
    fs::write(&path, text + "\n").map_err(io_err("writing", &path))?;
    if options.mcap {
        robosync_records::mcap::write_run_mcap(
            &dir.join(robosync_records::mcap::RUN_MCAP),
            scenario,
            out,
            &sum,
        )?;
    }
    let path = dir.join("timeseries.csv");
    let f = fs::File::create(&path).map_err(io_err("creating", &path))?;
    write_csv(BufWriter::new(f), scenario, out).map_err(io_err("writing", &path))?;
    for (name, fig) in figures(scenario, out) {
        fig.save(&dir.join(name))
            .map_err(|source| RecordError::Plot { name, source })?;
    }
    let path = dir.join(RUN_PAGE);
    fs::write(&path, crate::run_page::run_page(scenario, out)).map_err(io_err("writing", &path))?;
    Ok(())
}

/// Writes `timeseries.csv`: `t_s`, then per robot `<id>.x_m, .y_m, .theta_rad, .nu_mps,
/// .omega_radps, .xi_x_mps, .xi_y_mps, .error_m, .ref_x_m, .ref_y_m` (RFC 4180: a robot id
/// with a comma or a quote is quoted).
pub fn write_csv(w: impl Write, scenario: &Scenario, out: &RunOutput) -> io::Result<()> {
    let mut csv = CsvOut::new(w);
    csv.field("t_s")?;
    // Robots without a series (beyond `output.recorded_followers`) have no columns.
    let ts = &out.timeseries;
    for (r, _) in scenario
        .robots
        .iter()
        .zip(&ts.robots)
        .filter(|(_, s)| !s.is_empty())
    {
        for c in RobotSeries::COLUMNS {
            csv.field(format_args!("{}.{c}", r.id))?;
        }
    }
    csv.end_row()?;
    for (k, t) in ts.t_s.iter().enumerate() {
        csv.field(t)?;
        for s in ts.robots.iter().filter(|s| !s.is_empty()) {
            for col in s.columns() {
                csv.field(col[k])?;
            }
        }
        csv.end_row()?;
    }
    csv.finish()
}

/// A CSV writer (the `csv` crate: quoting where RFC 4180 needs it) that formats each field
/// with `Display` into one reused buffer.
pub struct CsvOut<W: Write> {
    w: csv::Writer<W>,
    buf: String,
}

impl<W: Write> CsvOut<W> {
    /// A writer of rows of any length.
    pub fn new(w: W) -> Self {
        CsvOut {
            w: csv::WriterBuilder::new().flexible(true).from_writer(w),
            buf: String::new(),
        }
    }

    /// Appends a field to the current row.
    pub fn field(&mut self, v: impl std::fmt::Display) -> io::Result<()> {
        use std::fmt::Write as _;
        self.buf.clear();
        let _ = write!(self.buf, "{v}");
        self.w.write_field(&self.buf).map_err(io::Error::other)
    }

    /// Ends the current row.
    pub fn end_row(&mut self) -> io::Result<()> {
        self.w.write_record(None::<&[u8]>).map_err(io::Error::other)
    }

    /// Flushes everything written.
    pub fn finish(mut self) -> io::Result<()> {
        self.w.flush()
    }
}

fn fleet_note(scenario: &Scenario) -> String {
    let followers = scenario.robots.len() - 1;
    if followers > MAX_PLOTTED_FOLLOWERS {
        format!(" (first {MAX_PLOTTED_FOLLOWERS} of {followers} followers)")
    } else {
        String::new()
    }
}

/// Removes the 2π jumps of a wrapped angle signal so that a plot shows the heading turning.
pub fn unwrap_angles(theta: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(theta.len());
    let mut shift = 0.0;
    let mut prev: Option<f64> = None;
    for &a in theta {
        if let Some(p) = prev {
            let d = a - p;
            if d > std::f64::consts::PI {
                shift -= std::f64::consts::TAU;
            } else if d < -std::f64::consts::PI {
                shift += std::f64::consts::TAU;
            }
        }
        prev = Some(a);
        out.push(a + shift);
    }
    out
}

fn zip(t: &[f64], v: &[f64]) -> Vec<(f64, f64)> {
    t.iter().copied().zip(v.iter().copied()).collect()
}

/// The three figures of a run: `states` (the paper's Fig. 4), `paths` (Fig. 5), `errors` (Fig. 6).
pub fn figures(scenario: &Scenario, out: &RunOutput) -> Vec<(&'static str, Figure)> {
    let ts = &out.timeseries;
    let leader = scenario.leader_index();
    let t = &ts.t_s;
    let label = |i: usize| {
        let r = &scenario.robots[i];
        match r.role {
            Role::Leader if !r.id.contains("leader") => format!("{} (leader)", r.id),
            _ => r.id.clone(),
        }
    };
    let ls = &ts.robots[leader];
    let mut px = Panel::new("Position x", "t [s]", "x [m]").with_series(Series::dashed(
        "desired",
        zip(t, &ls.ref_x_m),
        palette::DESIRED,
    ));
    let mut py = Panel::new("Position y", "t [s]", "y [m]").with_series(Series::dashed(
        "desired",
        zip(t, &ls.ref_y_m),
        palette::DESIRED,
    ));
    let mut pth = Panel::new("Heading θ (unwrapped)", "t [s]", "θ [rad]");
    let mut paths = Panel::new("Paths in the plane", "x [m]", "y [m]")
        .with_equal_aspect()
        .with_series(Series::dashed(
            "desired",
            zip(&ls.ref_x_m, &ls.ref_y_m),
            palette::DESIRED,
        ));
    let mut err_lin = Panel::new("Position error", "t [s]", "error [m]");
    let mut err_log = Panel::new("Position error (log scale)", "t [s]", "error [m]").with_log_y();
    for (i, s) in ts
        .robots
        .iter()
        .enumerate()
        .filter(|(i, s)| plotted(scenario, *i) && !s.is_empty())
    {
        let (c, name) = (color_of(scenario, i), label(i));
        px = px.with_series(Series::line(name.clone(), zip(t, &s.x_m), c));
        py = py.with_series(Series::line(name.clone(), zip(t, &s.y_m), c));
        pth = pth.with_series(Series::line(
            name.clone(),
            zip(t, &unwrap_angles(&s.theta_rad)),
            c,
        ));
        paths = paths.with_series(Series::line(name.clone(), zip(&s.x_m, &s.y_m), c));
        let what = if i == leader {
            format!("{name}: ‖p − p_d‖")
        } else {
            format!("{name}: ‖p − p_ref‖")
        };
        err_lin = err_lin.with_series(Series::line(what.clone(), zip(t, &s.error_m), c));
        err_log = err_log.with_series(Series::line(what, zip(t, &s.error_m), c));
    }
    let (circles, caption) = crate::safety_figure::closest_pair_circles(scenario, out);
    for c in circles {
        paths = paths.with_series(c);
    }
    if !caption.is_empty() {
        paths.title = format!("Paths in the plane; {caption}");
    }
    let title = |what: &str| format!("{what}{}", fleet_note(scenario));
    let mut figs = vec![
        (
            "states",
            Figure::new(title("Robot states versus time"))
                .with_panel(px)
                .with_panel(py)
                .with_panel(pth)
                .with_columns(1)
                .with_size_px(1600, 1800),
        ),
        (
            "paths",
            Figure::new(title("Trajectories in the x–y plane"))
                .with_panel(paths)
                .with_size_px(1600, 1400),
        ),
        (
            "errors",
            Figure::new(title("Tracking and synchronisation errors"))
                .with_panel(err_lin)
                .with_panel(err_log)
                .with_columns(1)
                .with_size_px(1600, 1400),
        ),
    ];
    if scenario.link.cipher == Mode::Chaos {
        figs.push(("cipher", cipher_figure(scenario, out)));
    }
    if let Some(f) = crate::safety_figure::safety_figure(scenario, out, title("Closest approach")) {
        figs.push(("safety", f));
    }
    figs
}

/// The paper's Fig. 7: the leader's x as measured, as sent (masked), as decrypted by the
/// follower, and as decrypted with a key whose x_a1(0) is off by `link.wrong_key_relative`.
pub fn cipher_figure(scenario: &Scenario, out: &RunOutput) -> Figure {
    let c = &out.cipher_trace;
    let t = &c.t_s;
    let a = scenario.link.key.amplitude;
    let plain = Panel::new("Leader x: plain and decrypted", "t [s]", "x [m]")
        .with_series(
            Series::line("plain x", zip(t, &c.plain_x_m), palette::LEADER).with_width_px(6),
        )
        .with_series(Series::dashed(
            "decrypted (right key)",
            zip(t, &c.decrypted_x_m),
            palette::FOLLOWER,
        ));
    let enc = Panel::new(
        format!("On the wire: x + A·s(k), A = {a}"),
        "t [s]",
        "sent value [m]",
    )
    .with_series(
        Series::line("encrypted x", zip(t, &c.encrypted_x_m), palette::GREY).with_width_px(1),
    );
    let wrong = Panel::new(
        format!(
            "Decrypted with a wrong key: x_a1(0)·(1 + {:e})",
            scenario.link.wrong_key_relative
        ),
        "t [s]",
        "recovered x [m]",
    )
    .with_series(Series::line(
        "plain x",
        zip(t, &c.plain_x_m),
        palette::LEADER,
    ))
    .with_series(
        Series::line(
            "decrypted, wrong key",
            zip(t, &c.wrong_key_x_m),
            palette::follower(2),
        )
        .with_width_px(1),
    );
    Figure::new("Leader's x under the chaotic mask")
        .with_panel(plain)
        .with_panel(enc)
        .with_panel(wrong)
        .with_columns(1)
        .with_size_px(1600, 1800)
}

/// A short human summary of a run for the terminal.
pub fn human_summary(scenario: &Scenario, out: &RunOutput, wall_time_s: f64) -> String {
    let mut s = format!(
        "scenario {}: {} robots, {:.1} s simulated in {} {} of {} s, {:.2} s wall time\n",
        scenario.name,
        scenario.robots.len(),
        scenario.duration_s,
        out.steps,
        if scenario.realism.is_on() {
            "sampled-data steps ([realism] on)"
        } else {
            "RK4 steps"
        },
        scenario.step_s,
        wall_time_s
    );
    s.push_str(&format!(
        "  {:<14} {:<9} {:>12} {:>12} {:>12} {:>16}\n",
        "robot", "role", "rms [m]", "max [m]", "final [m]", "max t≥settle [m]"
    ));
    for m in &out.metrics {
        let role = match m.role {
            Role::Leader => "leader",
            Role::Follower => "follower",
        };
        s.push_str(&format!(
            "  {:<14} {:<9} {:>12.3e} {:>12.3e} {:>12.3e} {:>16}\n",
            m.id,
            role,
            m.errors.error_rms_m,
            m.errors.error_max_m,
            m.errors.error_final_m,
            m.errors.max_after_settle_text()
        ));
    }
    if out
        .metrics
        .iter()
        .any(|m| m.errors.error_max_after_settle_m.is_none())
    {
        s.push_str(&format!(
            "  max t≥settle: {} at t ≥ metrics.settle_s = {} s (duration_s = {} s); lower \
             metrics.settle_s to measure the settled error\n",
            robosync_records::metrics::NO_SETTLED_SAMPLES,
            scenario.metrics.settle_s,
            scenario.duration_s
        ));
    }
    {
        let l = &out.link;
        let refused: Vec<String> = l
            .frames_refused
            .iter()
            .map(|(k, v)| format!("{v} {k}"))
            .collect();
        s.push_str(&format!(
            "  link ({}): {} frames sent, {} delivered, {} accepted, refused: {}; largest decryption error {:.3e}\n",
            scenario.link.cipher.as_str(),
            l.frames_sent,
            l.frames_delivered,
            l.frames_accepted,
            if refused.is_empty() { "none".to_string() } else { refused.join(", ") },
            l.max_decryption_error
        ));
        if out.link.max_wrong_key_error > 0.0 {
            s.push_str(&format!(
                "  link: a follower with a wrong key decrypted values off by up to {:.3e}\n",
                out.link.max_wrong_key_error
            ));
        }
    }
    if let Some(sr) = &out.safety {
        s.push_str(&format!("  {}\n", sr.describe()));
    }
    for (m, r) in out.metrics.iter().zip(&out.realism) {
        s.push_str(&format!(
            "  realism {}: odometry drift {:.3e} m at the end (max {:.3e} m); limited steps: speed {}, rate {}, wheel {}; energy proxy {:.1} rad²/s\n",
            m.id,
            r.odometry_drift_final_m,
            r.odometry_drift_max_m,
            r.speed_limited_steps,
            r.rate_limited_steps,
            r.wheel_limited_steps,
            m.energy_rad2_per_s
        ));
    }
    if out.events.singular_steps > 0 {
        s.push_str(&format!(
            "  note: {} steps held r_d at ‖ξ‖ ≈ 0\n",
            out.events.singular_steps
        ));
    }
    if out.events.wheel_limited_steps > 0 {
        s.push_str(&format!(
            "  note: {} steps were limited by the wheel speeds\n",
            out.events.wheel_limited_steps
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::unwrap_angles;
    use std::f64::consts::PI;

    #[test]
    fn a_robot_id_with_a_comma_or_a_quote_is_one_quoted_csv_field() {
        let mut s = robosync_scenario::Scenario::paper();
        s.duration_s = 0.02;
        s.metrics.settle_s = 0.0;
        s.robots[1].id = "f,1 \"east\"".into();
        let out = robosync_sim::run(&s, |_, _| {}).unwrap();
        let mut bytes = Vec::new();
        super::write_csv(&mut bytes, &s, &out).unwrap();
        let text = String::from_utf8(bytes).unwrap();
        let header = text.lines().next().unwrap();
        assert!(header.contains(r#","f,1 ""east"".x_m","#), "{header}");
        // Every row has as many fields as the header, read back by a CSV parser.
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let n = r.headers().unwrap().len();
        assert_eq!(n, 1 + 2 * 10);
        assert_eq!(r.headers().unwrap().get(11), Some("f,1 \"east\".x_m"));
        for row in r.records() {
            assert_eq!(row.unwrap().len(), n);
        }
    }

    #[test]
    fn unwrap_removes_jumps() {
        let wrapped = [3.0, PI - 0.01, -PI + 0.02, -3.0, 3.1];
        let u = unwrap_angles(&wrapped);
        for w in u.windows(2) {
            assert!((w[1] - w[0]).abs() < 0.5, "{u:?}");
        }
    }
}
