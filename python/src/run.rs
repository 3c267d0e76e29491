//! `robosync.run`, `robosync.Run` and `robosync.sweep`: the simulation engine in-process.

use crate::convert::{json_to_py, py_to_toml};
use crate::interrupt::{run_interruptible, Interrupted};
use crate::{ScenarioError as PyScenarioError, SweepError as PySweepError};
use numpy::PyArray1;
use pyo3::exceptions::{PyKeyError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use robosync_records::{RobotSeries, RunOutput};
use robosync_report::run_folder::{summary, write_run_with, RecordOptions};
use robosync_report::sweep::{
    plan, run_sweep_watched, SweepError, SweepPlan, SweepRange, SweepRow,
};
use robosync_scenario::{resolve, Role, Scenario, ScenarioError, Source};
use robosync_sim::engine::{run_with, RunOptions};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Where a scenario comes from, with the words the CLI uses for it in messages.
pub struct ScenarioSource {
    source: Source,
    origin: String,
    sets: Vec<String>,
}

impl ScenarioSource {
    /// From the arguments of `run` and `sweep`: `scenario` is `None` (the preset), a path
    /// (`str` naming an existing file, or `os.PathLike`), TOML text (`str`) or a `dict`.
    pub fn from_args(
        scenario: Option<&Bound<'_, PyAny>>,
        preset: &str,
        set: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (source, origin) = match scenario {
            None => (
                Source::Preset(preset.to_string()),
                format!("preset {preset}"),
            ),
            Some(s) => source_of(s)?,
        };
        Ok(Self {
            source,
            origin,
            sets: sets_of(set)?,
        })
    }

    /// The validated scenario (validation runs with the GIL released: it samples the
    /// trajectory over the whole run), or the CLI's message as a `robosync.ScenarioError`.
    pub fn resolve(&self, py: Python<'_>) -> PyResult<Scenario> {
        py.detach(|| resolve(&self.source, &self.sets))
            .map_err(|e| scenario_error(&self.origin, &e))
    }
}

fn source_of(s: &Bound<'_, PyAny>) -> PyResult<(Source, String)> {
    let read = |path: PathBuf| -> PyResult<(Source, String)> {
        let text = std::fs::read_to_string(&path).map_err(|e| {
            PyOSError::new_err(format!("reading scenario file {}: {e}", path.display()))
        })?;
        let label = path.display().to_string();
        // A file's `extends = "…"` is relative to the file's folder.
        Ok((Source::File { path, text }, label))
    };
    if let Ok(d) = s.cast::<PyDict>() {
        let tree = py_to_toml(d.as_any(), "")?;
        let text = toml::to_string(&tree)
            .map_err(|e| PyValueError::new_err(format!("the scenario dict is not TOML: {e}")))?;
        return Ok((Source::Toml { text }, "the scenario dict".into()));
    }
    if let Ok(text) = s.cast::<PyString>() {
        let text = text.to_str()?;
        let path = PathBuf::from(text);
        if !text.contains('\n') && !text.contains('=') {
            // One line without `=` cannot be a scenario: it is a file name.
            return read(path);
        }
        return Ok((
            Source::Toml {
                text: text.to_string(),
            },
            "the scenario text".into(),
        ));
    }
    if s.hasattr("__fspath__")? {
        let path: PathBuf = s.extract()?;
        return read(path);
    }
    Err(PyTypeError::new_err(format!(
        "scenario = {}: give a path, TOML text, a dict or None (the preset)",
        s.repr()?
    )))
}

/// `set` as `--set` arguments: a dict `{"link.period_s": 0.05}` or a list of `"key=value"`.
fn sets_of(set: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    let Some(set) = set else {
        return Ok(Vec::new());
    };
    if set.is_none() {
        return Ok(Vec::new());
    }
    if let Ok(d) = set.cast::<PyDict>() {
        let mut out = Vec::with_capacity(d.len());
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err("every key of `set` must be a str"))?;
            let value = py_to_toml(&v, &key)?;
            out.push(format!("{key}={value}"));
        }
        return Ok(out);
    }
    if set.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err(
            "set: give a dict {\"key\": value} or a list of \"key=value\" strings",
        ));
    }
    set.try_iter()?
        .map(|x| x?.extract::<String>())
        .collect::<PyResult<Vec<_>>>()
        .map_err(|_| {
            PyTypeError::new_err(
                "set: give a dict {\"key\": value} or a list of \"key=value\" strings",
            )
        })
}

/// The CLI's message (`in ORIGIN: …`) as a `robosync.ScenarioError` whose `fields` lists
/// `(field, value, allowed)` of every invalid field.
pub fn scenario_error(origin: &str, e: &ScenarioError) -> PyErr {
    let tail = if matches!(e, ScenarioError::Invalid(_)) {
        "\nnothing was run and nothing was written."
    } else {
        ""
    };
    let err = PyScenarioError::new_err(format!("in {origin}: {e}{tail}"));
    Python::attach(|py| {
        let fields: Vec<(String, String, String)> = match e {
            ScenarioError::Invalid(v) => v
                .iter()
                .map(|f| (f.field.clone(), f.value.clone(), f.allowed.clone()))
                .collect(),
            ScenarioError::Field { path, message } => {
                vec![(path.clone(), String::new(), message.clone())]
            }
            _ => Vec::new(),
        };
        let _ = err.value(py).setattr("fields", fields);
    });
    err
}

/// One finished simulation: the scenario as run, the engine's output and the wall time.
#[pyclass(module = "robosync", frozen)]
pub struct Run {
    scenario: Scenario,
    output: RunOutput,
    wall_time_s: f64,
}

#[pymethods]
impl Run {
    /// The contents of `summary.json` as a dict: the resolved scenario, per-robot metrics
    /// (errors in m, energy proxy in rad²/s), events, link counters and `wall_time_s` (s).
    #[getter]
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &summary(&self.scenario, &self.output, self.wall_time_s))
    }

    /// Robot ids in scenario order.
    #[getter]
    fn robot_ids(&self) -> Vec<String> {
        self.scenario.robots.iter().map(|r| r.id.clone()).collect()
    }

    /// Wall-clock time the engine took, s.
    #[getter]
    fn wall_time_s(&self) -> f64 {
        self.wall_time_s
    }

    /// The resolved scenario as TOML (what `robosync scenario show` prints).
    #[getter]
    fn scenario_toml(&self) -> PyResult<String> {
        self.scenario
            .to_toml()
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Integration steps simulated.
    #[getter]
    fn steps(&self) -> u64 {
        self.output.steps
    }

    /// The recorded time series of one robot, as in `timeseries.csv`: a dict of 1-D float64
    /// arrays `t_s` (s), `x_m`, `y_m` (m), `theta_rad` (rad), `nu_mps` (m/s), `omega_radps`
    /// (rad/s), `xi_x_mps`, `xi_y_mps` (m/s), `error_m` (m), `ref_x_m`, `ref_y_m` (m).
    /// Raises `KeyError` for an unknown id or a follower beyond `output.recorded_followers`.
    fn series<'py>(&self, py: Python<'py>, robot_id: &str) -> PyResult<Bound<'py, PyDict>> {
        let i = self
            .scenario
            .robots
            .iter()
            .position(|r| r.id == robot_id)
            .ok_or_else(|| {
                PyKeyError::new_err(format!(
                    "no robot {robot_id:?} in scenario {}; the robots are: {}",
                    self.scenario.name,
                    self.robot_ids().join(", ")
                ))
            })?;
        let ts = &self.output.timeseries;
        let s = ts.robots.get(i).filter(|s| !s.is_empty()).ok_or_else(|| {
            PyKeyError::new_err(format!(
                "robot {robot_id:?} has no time series: only the leader and the first \
                 output.recorded_followers = {} followers are recorded; raise it with \
                 set={{\"output.recorded_followers\": N}}",
                self.scenario.output.recorded_followers
            ))
        })?;
        let d = PyDict::new(py);
        d.set_item("t_s", PyArray1::from_slice(py, &ts.t_s))?;
        for (name, col) in RobotSeries::COLUMNS.iter().zip(s.columns()) {
            d.set_item(*name, PyArray1::from_slice(py, col))?;
        }
        Ok(d)
    }

    /// The cipher figure's data (runs with `link.cipher = "chaos"`; empty otherwise): a dict
    /// of float64 arrays `t_s` (s), `plain_x_m` (the leader's x as sent, m), `encrypted_x_m`
    /// (on the wire, m), `decrypted_x_m` (unmasked by the follower, m) and `wrong_key_x_m`
    /// (unmasked with the key's x_a1(0) moved by `link.wrong_key_relative`, m).
    fn cipher_trace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.output.cipher_trace;
        let d = PyDict::new(py);
        d.set_item("t_s", PyArray1::from_slice(py, &c.t_s))?;
        d.set_item("plain_x_m", PyArray1::from_slice(py, &c.plain_x_m))?;
        d.set_item("encrypted_x_m", PyArray1::from_slice(py, &c.encrypted_x_m))?;
        d.set_item("decrypted_x_m", PyArray1::from_slice(py, &c.decrypted_x_m))?;
        d.set_item("wrong_key_x_m", PyArray1::from_slice(py, &c.wrong_key_x_m))?;
        Ok(d)
    }

    /// Writes the run folder `folder` (replacing an earlier one) as `robosync run --out`
    /// does: `summary.json`, `timeseries.csv` and the figures (PNG and SVG), with
    /// `mcap=True` also `run.mcap`. Returns the folder's path.
    #[pyo3(signature = (folder, *, mcap = false))]
    fn write(&self, py: Python<'_>, folder: PathBuf, mcap: bool) -> PyResult<PathBuf> {
        py.detach(|| {
            write_run_with(
                &folder,
                &self.scenario,
                &self.output,
                self.wall_time_s,
                RecordOptions { mcap },
            )
        })
        .map_err(|e| PyOSError::new_err(e.to_string()))
    }

    fn __repr__(&self) -> String {
        format!(
            "<robosync.Run {:?}: {} robots, {} steps, {:.3} s wall>",
            self.scenario.name,
            self.scenario.robots.len(),
            self.output.steps,
            self.wall_time_s
        )
    }
}

/// Runs a scenario in the engine (`robosync run` without the files).
#[pyfunction]
#[pyo3(signature = (scenario = None, *, preset = "paper", set = None, threads = None))]
pub fn run(
    py: Python<'_>,
    scenario: Option<&Bound<'_, PyAny>>,
    preset: &str,
    set: Option<&Bound<'_, PyAny>>,
    threads: Option<usize>,
) -> PyResult<Run> {
    let src = ScenarioSource::from_args(scenario, preset, set)?;
    let sc = src.resolve(py)?;
    let options = RunOptions { threads };
    let (sc, result, wall) = run_interruptible(py, move |stop| {
        let start = Instant::now();
        let r = run_with(&sc, &options, |_, _| {
            if stop.load(Ordering::Relaxed) {
                std::panic::resume_unwind(Box::new(Interrupted));
            }
        });
        let wall = start.elapsed().as_secs_f64();
        (sc, r, wall)
    })?;
    let output = result.map_err(|e| scenario_error(&src.origin, &e))?;
    Ok(Run {
        scenario: sc,
        output,
        wall_time_s: wall,
    })
}

/// The points of a planned sweep through the engine's own parallel sweep, stoppable: every
/// run looks at `stop` before it starts and in the engine's progress callback, so Ctrl-C ends
/// a sweep within a few thousand steps.
fn run_points(
    plan: &SweepPlan,
    threads: Option<usize>,
    stop: &AtomicBool,
) -> Result<Vec<SweepRow>, SweepError> {
    run_sweep_watched(
        plan,
        threads,
        |_, _| {},
        || {
            if stop.load(Ordering::Relaxed) {
                std::panic::resume_unwind(Box::new(Interrupted));
            }
        },
    )
}

/// A parameter sweep: the engine's sweep plan (`robosync sweep`), its points run in parallel.
#[pyfunction]
#[pyo3(signature = (grid, *, seeds = 1, scenario = None, preset = "paper", set = None, threads = None))]
pub fn sweep<'py>(
    py: Python<'py>,
    grid: &Bound<'py, PyDict>,
    seeds: usize,
    scenario: Option<&Bound<'py, PyAny>>,
    preset: &str,
    set: Option<&Bound<'py, PyAny>>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyList>> {
    let src = ScenarioSource::from_args(scenario, preset, set)?;
    let mut ranges = Vec::with_capacity(grid.len());
    for (k, v) in grid.iter() {
        let key: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("every key of the grid must be a str"))?;
        if key == "channel.seed" {
            return Err(PySweepError::new_err(
                "grid key channel.seed: the seeds are set by seeds=K (seed = base channel.seed + 0 … K−1)",
            ));
        }
        let values: Vec<f64> = v
            .extract()
            .map_err(|_| PyTypeError::new_err(format!("grid[{key:?}]: give a list of numbers")))?;
        if values.is_empty() {
            return Err(PySweepError::new_err(format!(
                "grid[{key:?}] is empty: give at least one value"
            )));
        }
        ranges.push(SweepRange { key, values });
    }
    let origin = src.origin.clone();
    let sweep_err = move |e: SweepError| PySweepError::new_err(format!("in {origin}: {e}"));
    let p = py
        .detach(|| plan(&src.source, &src.sets, &ranges, seeds))
        .map_err(&sweep_err)?;
    let (p, rows) = run_interruptible(py, move |stop| {
        let rows = run_points(&p, threads, stop);
        (p, rows)
    })?;
    let rows = rows.map_err(&sweep_err)?;
    let out = PyList::empty(py);
    for row in rows {
        let d = PyDict::new(py);
        d.set_item("index", row.index)?;
        d.set_item("seed", row.seed)?;
        let params = PyDict::new(py);
        for (r, v) in p.ranges.iter().zip(&row.values) {
            params.set_item(&r.key, *v)?;
        }
        d.set_item("params", params)?;
        let robots = PyDict::new(py);
        for r in &row.robots {
            let m = PyDict::new(py);
            m.set_item(
                "role",
                match r.role {
                    Role::Leader => "leader",
                    Role::Follower => "follower",
                },
            )?;
            m.set_item("error_rms_m", r.error_rms_m)?;
            m.set_item("error_max_after_settle_m", r.error_max_after_settle_m)?;
            m.set_item("error_final_m", r.error_final_m)?;
            m.set_item("energy_rad2_per_s", r.energy_rad2_per_s)?;
            robots.set_item(&r.id, m)?;
        }
        d.set_item("robots", robots)?;
        out.append(d)?;
    }
    Ok(out)
}
