//! Parameter sweeps: a cartesian grid of `--set-range key=from:to:n` values × K seeds.
//!
//! A sweep is planned before anything runs: every grid point becomes a full scenario (the
//! base scenario, its `--set` overrides, the point's values, then `channel.seed`), and every
//! one of them is validated. One invalid point refuses the whole sweep with the point's
//! parameters and the field at fault, so a long sweep never stops half-way through.
//!
//! Runs are independent and deterministic (the seed is part of the scenario), so they are
//! run in parallel with rayon and the rows come back in grid order whatever the thread count.
//! Points that share the clock and the path (`step_s`, duration, trajectory, `settle_s`,
//! robot model, `[realism]` table; no `[safety]`) run as lanes of one batched
//! engine run ([`robosync_sim::batch`], split across the threads by packs), each with the
//! metrics of its own run bit for bit; the others run alone ([`Batching`]).
//!
//! Each row carries, per robot, the error statistics of the run and the engine's energy proxy
//! `E = Σ (ω_L² + ω_R²)·step_s` (rad²/s, [`RobotMetrics::energy_rad2_per_s`]: the wheel
//! speeds of the command applied in every integration step, through the scenario's
//! `robot_model`). It is a proxy for battery drain that lets gain choices be compared, not a
//! power model.
//!
//! [`RobotMetrics::energy_rad2_per_s`]: robosync_records::RobotMetrics::energy_rad2_per_s
//!
//! [`by_parameter`] reduces the rows to the mean and the min–max spread of each metric for
//! every value of one swept parameter, over the seeds *and* over the other parameters;
//! [`figures`] draws that as sync error and energy side by side.

mod shard;

pub use shard::{
    merge_shards, read_shard, write_shard, Shard, ShardManifest, SweepDefinition, SweepSource,
    MANIFEST, SHARD_FORMAT,
};

use crate::run_folder::CsvOut;
use rayon::prelude::*;
use robosync_plot::{palette, Figure, Panel, Rgb, Series, Style};
use robosync_records::{RobotMetrics, RunOutput};
use robosync_scenario::{resolve, resolve_like, Role, Scenario, ScenarioError, Source};
use robosync_sim::{batch, run};
use serde::{Deserialize, Serialize};
use std::io::{self, Write};
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The most runs one sweep (or one shard of a sweep) may plan on one machine: a guard against
/// a typo such as `n = 10000`. Larger grids are split with `--shard K/N`.
pub const MAX_RUNS: usize = 100_000;

/// The most runs a whole grid may have, over all its shards.
pub const MAX_GRID_RUNS: usize = 1_000_000_000;

/// One swept parameter: a scenario key and the values it takes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepRange {
    /// Dotted scenario key, as for `--set` (e.g. `gains.follower.lambda1`).
    pub key: String,
    /// The values, evenly spaced from `from` to `to` (both included).
    pub values: Vec<f64>,
}

impl SweepRange {
    /// Parses `key=from:to:n`: `n` evenly spaced values from `from` to `to`, both included
    /// (`n = 1` requires `from = to`).
    pub fn parse(arg: &str) -> Result<Self, SweepError> {
        let bad = |reason: &str| SweepError::BadRange {
            arg: arg.to_string(),
            reason: reason.to_string(),
        };
        let (key, spec) = arg
            .split_once('=')
            .ok_or_else(|| bad("expected key=from:to:n, e.g. gains.follower.lambda1=1:5:5"))?;
        let key = key.trim();
        if key.is_empty() {
            return Err(bad("the key is empty"));
        }
        if key == "channel.seed" {
            return Err(bad(
                "channel.seed is set by --seeds (seed = base channel.seed + 0 … K−1); use --seeds K",
            ));
        }
        let parts: Vec<&str> = spec.split(':').map(str::trim).collect();
        let [from, to, n] = parts.as_slice() else {
            return Err(bad("expected from:to:n (three fields), e.g. 0.01:0.05:5"));
        };
        let num = |s: &str, what: &str| -> Result<f64, SweepError> {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(&format!("{what} = {s:?} is not a finite number")))
        };
        let (from, to) = (num(from, "from")?, num(to, "to")?);
        let n: usize = n
            .parse()
            .ok()
            .filter(|&n| n >= 1)
            .ok_or_else(|| bad(&format!("n = {n:?} is not a whole number ≥ 1")))?;
        if n == 1 && from != to {
            return Err(bad("n = 1 takes one value: give from = to, or n ≥ 2"));
        }
        let values = (0..n)
            .map(|i| {
                if i + 1 == n {
                    to
                } else {
                    tidy(from + (to - from) * i as f64 / (n - 1).max(1) as f64)
                }
            })
            .collect();
        Ok(SweepRange {
            key: key.to_string(),
            values,
        })
    }
}

/// Rounds to 12 significant digits, so that 0.01 + 0.02 is written as 0.03.
fn tidy(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// Why a sweep cannot be planned or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A `--set-range` argument that does not parse.
    #[error("--set-range {arg}: {reason}")]
    BadRange {
        /// The argument as given.
        arg: String,
        /// What is wrong and how to write it.
        reason: String,
    },
    /// The same key is swept twice.
    #[error("--set-range {key} is given twice; sweep each key once")]
    DuplicateKey {
        /// The key.
        key: String,
    },
    /// `--seeds 0` or a grid over [`MAX_RUNS`].
    #[error("{0}")]
    Size(String),
    /// The scenario without the swept values is invalid.
    #[error("the base scenario: {0}")]
    Base(#[source] ScenarioError),
    /// One grid point is invalid: nothing was run.
    #[error("sweep point {index} ({params}) is invalid: {source}")]
    InvalidPoint {
        /// Position of the point in the grid (runs are numbered from 0).
        index: usize,
        /// The point's swept values and seed, as `key=value` pairs.
        params: String,
        /// The validation error, naming the field.
        #[source]
        source: ScenarioError,
    },
    /// A run failed after planning (should not happen: every point was validated).
    #[error("sweep run {index} ({params}): {source}")]
    Run {
        /// Position of the run in the grid.
        index: usize,
        /// The run's swept values and seed.
        params: String,
        /// What failed.
        #[source]
        source: ScenarioError,
    },
    /// A shard argument, manifest or folder that does not fit (the message names the
    /// folder and the fix).
    #[error("{0}")]
    Shard(String),
    /// The thread pool could not be built.
    #[error("cannot start {threads} worker threads: {reason}")]
    Threads {
        /// Threads asked for.
        threads: usize,
        /// The pool's error.
        reason: String,
    },
}

/// One run of the sweep: swept values, seed and the full, validated scenario.
#[derive(Clone, Debug)]
pub struct SweepPoint {
    /// Position in the grid (the first range varies slowest, the seed fastest).
    pub index: usize,
    /// The value of each range, in `SweepPlan::ranges` order.
    pub values: Vec<f64>,
    /// `channel.seed` of this run.
    pub seed: u64,
    /// The scenario this run simulates.
    pub scenario: Scenario,
}

/// A validated sweep, ready to run.
#[derive(Clone, Debug)]
pub struct SweepPlan {
    /// The scenario with `--set` applied and no swept value.
    pub base: Scenario,
    /// The swept parameters.
    pub ranges: Vec<SweepRange>,
    /// The seeds, `base.channel.seed + 0 … K−1`.
    pub seeds: Vec<u64>,
    /// Every run, in grid order.
    pub points: Vec<SweepPoint>,
}

impl SweepPlan {
    /// `key=value` pairs of a point, for messages and file names.
    pub fn describe(&self, values: &[f64], seed: u64) -> String {
        describe(&self.ranges, values, seed)
    }
}

fn describe(ranges: &[SweepRange], values: &[f64], seed: u64) -> String {
    let mut s: Vec<String> = ranges
        .iter()
        .zip(values)
        .map(|(r, v)| format!("{}={v}", r.key))
        .collect();
    s.push(format!("channel.seed={seed}"));
    s.join(", ")
}

/// Plans a sweep: the grid of `ranges` × `seeds` seeds over the scenario of `source` with
/// `sets` applied. Every point is built and validated here; the first invalid one is returned
/// as [`SweepError::InvalidPoint`] and nothing is planned.
pub fn plan(
    source: &Source,
    sets: &[String],
    ranges: &[SweepRange],
    seeds: usize,
) -> Result<SweepPlan, SweepError> {
    plan_runs(source, sets, ranges, seeds, None)
}

/// Number of runs of a grid: the product of the ranges' lengths × `seeds`, refused above
/// [`MAX_GRID_RUNS`] or for no seed, and with a key swept twice.
pub fn run_count(ranges: &[SweepRange], seeds: usize) -> Result<usize, SweepError> {
    if seeds == 0 {
        return Err(SweepError::Size(
            "--seeds 0: a sweep needs at least one seed, e.g. --seeds 1".into(),
        ));
    }
    for (i, r) in ranges.iter().enumerate() {
        if ranges[..i].iter().any(|o| o.key == r.key) {
            return Err(SweepError::DuplicateKey { key: r.key.clone() });
        }
    }
    let total = ranges
        .iter()
        .try_fold(seeds, |n, r| n.checked_mul(r.values.len()))
        .filter(|&n| n <= MAX_GRID_RUNS)
        .ok_or_else(|| {
            SweepError::Size(format!(
                "the sweep has more than {MAX_GRID_RUNS} runs; use fewer values or seeds"
            ))
        })?;
    Ok(total)
}

/// Plans the runs of `only` (run indices; `None`: every run) of the grid of [`plan`]. Only
/// those points are built and validated: a shard of a sweep checks its own slice.
pub fn plan_runs(
    source: &Source,
    sets: &[String],
    ranges: &[SweepRange],
    seeds: usize,
    only: Option<Range<usize>>,
) -> Result<SweepPlan, SweepError> {
    let total = run_count(ranges, seeds)?;
    let grid = total / seeds;
    let only = only.unwrap_or(0..total);
    if only.len() > MAX_RUNS {
        return Err(SweepError::Size(format!(
            "the sweep has {} runs, more than {MAX_RUNS} on one machine; use fewer values or \
             seeds, or split it with --shard K/N (N ≥ {})",
            only.len(),
            only.len().div_ceil(MAX_RUNS)
        )));
    }
    let base = resolve(source, sets).map_err(SweepError::Base)?;
    let seed_list: Vec<u64> = (0..seeds as u64)
        .map(|k| base.channel.seed.wrapping_add(k))
        .collect();
    let mut points = Vec::with_capacity(only.len());
    for g in (only.start / seeds)..grid.min(only.end.div_ceil(seeds)) {
        // Mixed-radix digits of g, the last range fastest.
        let mut rest = g;
        let mut values = vec![0.0; ranges.len()];
        for (slot, r) in values.iter_mut().zip(ranges).rev() {
            *slot = r.values[rest % r.values.len()];
            rest /= r.values.len();
        }
        for (k, &seed) in seed_list.iter().enumerate() {
            let index = g * seeds + k;
            if !only.contains(&index) {
                continue;
            }
            let mut all = sets.to_vec();
            all.extend(
                ranges
                    .iter()
                    .zip(&values)
                    .map(|(r, v)| format!("{}={v}", r.key)),
            );
            all.push(format!("channel.seed={seed}"));
            let scenario =
                resolve_like(source, &all, &base).map_err(|source| SweepError::InvalidPoint {
                    index,
                    params: describe(ranges, &values, seed),
                    source,
                })?;
            points.push(SweepPoint {
                index,
                values: values.clone(),
                seed,
                scenario,
            });
        }
    }
    Ok(SweepPlan {
        base,
        ranges: ranges.to_vec(),
        seeds: seed_list,
        points,
    })
}

/// The metrics of one robot in one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotRow {
    /// Robot id.
    pub id: String,
    /// Leader or follower.
    pub role: Role,
    /// RMS tracking (leader) or synchronisation (follower) error over the run, m.
    pub error_rms_m: f64,
    /// Largest error for t ≥ `metrics.settle_s`, m; `None` (an empty CSV cell) when the run
    /// took no sample in that window.
    pub error_max_after_settle_m: Option<f64>,
    /// Error at the end of the run, m.
    pub error_final_m: f64,
    /// Σ(ω_L² + ω_R²)·step_s over the run's integration steps, rad²/s.
    pub energy_rad2_per_s: f64,
}

/// One run's parameters and metrics.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepRow {
    /// Position in the grid.
    pub index: usize,
    /// The swept values, in range order.
    pub values: Vec<f64>,
    /// `channel.seed`.
    pub seed: u64,
    /// Per-robot metrics, in scenario order.
    pub robots: Vec<RobotRow>,
}

/// The row of one finished run.
pub fn row_of(point: &SweepPoint, out: &RunOutput) -> SweepRow {
    row_of_metrics(point, &out.metrics)
}

/// The row of a point from its robots' metrics (of its own run or of its lane in a batch).
pub fn row_of_metrics(point: &SweepPoint, metrics: &[RobotMetrics]) -> SweepRow {
    let robots = metrics
        .iter()
        .map(|m| RobotRow {
            id: m.id.clone(),
            role: m.role,
            error_rms_m: m.errors.error_rms_m,
            error_max_after_settle_m: m.errors.error_max_after_settle_m,
            error_final_m: m.errors.error_final_m,
            energy_rad2_per_s: m.energy_rad2_per_s,
        })
        .collect();
    SweepRow {
        index: point.index,
        values: point.values.clone(),
        seed: point.seed,
        robots,
    }
}

/// Runs one point.
pub fn run_point(point: &SweepPoint) -> Result<SweepRow, ScenarioError> {
    run_point_watched(point, &|| {})
}

/// Runs one point, calling `watch()` from the engine's progress (every few thousand steps).
fn run_point_watched(point: &SweepPoint, watch: &impl Fn()) -> Result<SweepRow, ScenarioError> {
    let out = run(&point.scenario, |_, _| watch())?;
    Ok(row_of(point, &out))
}

/// Runs every point of the plan on `threads` worker threads (`None`: one per core), in
/// batches ([`Batching::Batched`]). `on_done(done, total)` is called from the workers after
/// each run. Rows are returned in grid order.
pub fn run_sweep(
    plan: &SweepPlan,
    threads: Option<usize>,
    on_done: impl Fn(usize, usize) + Sync,
) -> Result<Vec<SweepRow>, SweepError> {
    run_sweep_watched(plan, threads, on_done, || {})
}

/// How the points of a sweep go through the engine. Both give the same rows, bit for bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Batching {
    /// Points that can share a batch ([`robosync_sim::batch`]) run as lanes of one engine
    /// run, a large batch split across the threads by packs; the others run alone.
    #[default]
    Batched,
    /// Every point runs alone through [`robosync_sim::run`], points in parallel.
    Unbatched,
}

/// What a worker does: a slice of a batch, or one point alone (indices into the plan's
/// points).
enum Job {
    Batch(Vec<usize>),
    Alone(usize),
}

/// The jobs of `plan` for `threads` threads: every batch split by
/// [`robosync_sim::batch::parts`], every other point alone.
fn jobs(plan: &SweepPlan, threads: usize, batching: Batching) -> Vec<Job> {
    if batching == Batching::Unbatched {
        return (0..plan.points.len()).map(Job::Alone).collect();
    }
    let scenarios: Vec<&Scenario> = plan.points.iter().map(|p| &p.scenario).collect();
    let mut out = Vec::new();
    for g in batch::groups(&scenarios) {
        match g {
            batch::Group::Batch(ix) => {
                let members: Vec<&Scenario> = ix.iter().map(|&k| scenarios[k]).collect();
                for r in batch::parts(&members, threads) {
                    out.push(Job::Batch(ix[r].to_vec()));
                }
            }
            batch::Group::Alone { index, .. } => out.push(Job::Alone(index)),
        }
    }
    out
}

/// [`run_sweep`] with `watch()` called from the workers before each point or batch and from
/// every run's progress (every few thousand steps): where a caller that must stop a long
/// sweep (Ctrl-C in a notebook) looks at its flag, and ends the sweep by unwinding.
pub fn run_sweep_watched(
    plan: &SweepPlan,
    threads: Option<usize>,
    on_done: impl Fn(usize, usize) + Sync,
    watch: impl Fn() + Sync,
) -> Result<Vec<SweepRow>, SweepError> {
    run_sweep_with(plan, threads, Batching::Batched, on_done, watch)
}

/// [`run_sweep_watched`] with the [`Batching`] chosen.
pub fn run_sweep_with(
    plan: &SweepPlan,
    threads: Option<usize>,
    batching: Batching,
    on_done: impl Fn(usize, usize) + Sync,
    watch: impl Fn() + Sync,
) -> Result<Vec<SweepRow>, SweepError> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        builder = builder.num_threads(n);
    }
    let pool = builder.build().map_err(|e| SweepError::Threads {
        threads: threads.unwrap_or(0),
        reason: e.to_string(),
    })?;
    let total = plan.points.len();
    let done = AtomicUsize::new(0);
    let jobs = jobs(plan, pool.current_num_threads(), batching);
    let failed = |k: usize, source: ScenarioError| {
        let p = &plan.points[k];
        SweepError::Run {
            index: p.index,
            params: plan.describe(&p.values, p.seed),
            source,
        }
    };
    let rows: Vec<Vec<(usize, SweepRow)>> = pool.install(|| {
        jobs.par_iter()
            .map(|job| {
                watch();
                let rows: Vec<(usize, SweepRow)> = match job {
                    Job::Alone(k) => {
                        let row = run_point_watched(&plan.points[*k], &watch)
                            .map_err(|source| failed(*k, source))?;
                        vec![(*k, row)]
                    }
                    Job::Batch(ix) => {
                        let members: Vec<&Scenario> =
                            ix.iter().map(|&k| &plan.points[k].scenario).collect();
                        let outs =
                            batch::run_batch_here(&members, &watch).map_err(|e| match e {
                                batch::BatchError::Scenario { index, source } => {
                                    failed(ix[index], source)
                                }
                                other => failed(
                                    ix[0],
                                    ScenarioError::Invalid(vec![robosync_scenario::FieldError {
                                        field: "sweep".into(),
                                        value: "a batch of points".into(),
                                        allowed: other.to_string(),
                                    }]),
                                ),
                            })?;
                        ix.iter()
                            .zip(outs)
                            .map(|(&k, o)| (k, row_of_metrics(&plan.points[k], &o.metrics)))
                            .collect()
                    }
                };
                for _ in &rows {
                    on_done(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                }
                Ok(rows)
            })
            .collect::<Result<Vec<_>, SweepError>>()
    })?;
    let mut rows: Vec<(usize, SweepRow)> = rows.into_iter().flatten().collect();
    rows.sort_by_key(|(k, _)| *k);
    Ok(rows.into_iter().map(|(_, r)| r).collect())
}

/// The per-robot metric columns of the CSV, after `<id>.`.
pub const ROBOT_COLUMNS: [&str; 4] = [
    "error_rms_m",
    "error_max_after_settle_m",
    "error_final_m",
    "energy_rad2_per_s",
];

/// Writes the CSV: `run, seed, <swept keys…>`, then per robot
/// `<id>.error_rms_m, <id>.error_max_after_settle_m, <id>.error_final_m, <id>.energy_rad2_per_s`.
pub fn write_csv(w: impl Write, plan: &SweepPlan, rows: &[SweepRow]) -> io::Result<()> {
    let mut csv = CsvOut::new(w);
    csv.field("run")?;
    csv.field("seed")?;
    for r in &plan.ranges {
        csv.field(&r.key)?;
    }
    for r in &plan.base.robots {
        for c in ROBOT_COLUMNS {
            csv.field(format_args!("{}.{c}", r.id))?;
        }
    }
    csv.end_row()?;
    for row in rows {
        csv.field(row.index)?;
        csv.field(row.seed)?;
        for v in &row.values {
            csv.field(v)?;
        }
        for r in &row.robots {
            for v in [
                Some(r.error_rms_m),
                r.error_max_after_settle_m,
                Some(r.error_final_m),
                Some(r.energy_rad2_per_s),
            ] {
                match v {
                    Some(v) => csv.field(v)?,
                    None => csv.field("")?, // no sample at t ≥ settle_s
                }
            }
        }
        csv.end_row()?;
    }
    csv.finish()
}

/// Mean and min–max of one metric over a group of runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// Arithmetic mean.
    pub mean: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Spread {
    fn of(values: impl Iterator<Item = f64>) -> Self {
        let (mut n, mut sum, mut min, mut max) = (0usize, 0.0, f64::INFINITY, f64::NEG_INFINITY);
        for v in values {
            n += 1;
            sum += v;
            min = min.min(v);
            max = max.max(v);
        }
        if n == 0 {
            return Spread {
                mean: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        Spread {
            mean: sum / n as f64,
            min,
            max,
        }
    }
}

/// One robot's metrics at one value of a swept parameter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotSpread {
    /// Robot id.
    pub id: String,
    /// RMS error, m.
    pub error_rms_m: Spread,
    /// Largest error after settling, m, over the runs that took samples after settling (all
    /// fields NaN, JSON `null`, when none did).
    pub error_max_after_settle_m: Spread,
    /// Energy proxy, rad²/s.
    pub energy_rad2_per_s: Spread,
}

/// The runs that share one value of a swept parameter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParameterPoint {
    /// The parameter's value.
    pub value: f64,
    /// Runs in the group (seeds × the other parameters' values).
    pub runs: usize,
    /// Per robot, in scenario order.
    pub robots: Vec<RobotSpread>,
}

/// Groups the rows by the value of range `k` and reduces each group (over seeds and the other
/// parameters) to mean and min–max per robot and metric, in the range's value order.
pub fn by_parameter(plan: &SweepPlan, rows: &[SweepRow], k: usize) -> Vec<ParameterPoint> {
    let Some(range) = plan.ranges.get(k) else {
        return Vec::new();
    };
    range
        .values
        .iter()
        .map(|&value| {
            let group: Vec<&SweepRow> = rows.iter().filter(|r| r.values[k] == value).collect();
            let robots = plan
                .base
                .robots
                .iter()
                .enumerate()
                .map(|(i, cfg)| {
                    let pick =
                        |f: fn(&RobotRow) -> f64| Spread::of(group.iter().map(|r| f(&r.robots[i])));
                    RobotSpread {
                        id: cfg.id.clone(),
                        error_rms_m: pick(|r| r.error_rms_m),
                        error_max_after_settle_m: Spread::of(
                            group
                                .iter()
                                .filter_map(|r| r.robots[i].error_max_after_settle_m),
                        ),
                        energy_rad2_per_s: pick(|r| r.energy_rad2_per_s),
                    }
                })
                .collect();
            ParameterPoint {
                value,
                runs: group.len(),
                robots,
            }
        })
        .collect()
}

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
fn varies(points: &[(f64, Spread)]) -> bool {
    let lo = points.iter().map(|p| p.1.min).fold(f64::INFINITY, f64::min);
    let hi = points
        .iter()
        .map(|p| p.1.max)
        .fold(f64::NEG_INFINITY, f64::max);
    hi - lo > 1e-9 * hi.abs().max(lo.abs())
}

/// Vertical min–max bars with caps, as one series broken by non-finite points.
fn whiskers(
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

fn robot_color(scenario: &Scenario, i: usize) -> Rgb {
    let leader = scenario.leader_index();
    if i == leader {
        palette::LEADER
    } else {
        palette::follower(if i < leader { i + 1 } else { i })
    }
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
                let c = robot_color(s, i);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_include_both_ends() {
        let r = SweepRange::parse("link.period_s=0.01:0.05:5").unwrap();
        assert_eq!(r.key, "link.period_s");
        assert_eq!(r.values, vec![0.01, 0.02, 0.03, 0.04, 0.05]);
        let r = SweepRange::parse("gains.leader.lambda1=2:2:1").unwrap();
        assert_eq!(r.values, vec![2.0]);
        let r = SweepRange::parse("x=5:1:3").unwrap();
        assert_eq!(r.values, vec![5.0, 3.0, 1.0]);
    }

    #[test]
    fn bad_ranges_say_what_is_wrong() {
        for (arg, needle) in [
            ("gains", "key=from:to:n"),
            ("a=1:2", "three fields"),
            ("a=1:x:3", "to = \"x\""),
            ("a=1:2:0", "n = \"0\""),
            ("a=1:2:1", "n = 1"),
            ("a=nan:2:2", "from"),
            ("channel.seed=0:4:5", "--seeds"),
        ] {
            let e = SweepRange::parse(arg).unwrap_err().to_string();
            assert!(e.contains(needle), "{arg}: {e}");
        }
    }

    #[test]
    fn spread_of_values() {
        let s = Spread::of([3.0, 1.0, 2.0].into_iter());
        assert_eq!((s.mean, s.min, s.max), (2.0, 1.0, 3.0));
    }

    #[test]
    fn whiskers_skip_groups_without_spread() {
        let s = Spread {
            mean: 1.0,
            min: 1.0,
            max: 1.0,
        };
        assert!(whiskers(&[(0.0, s)], 0.1, |s| (s.min, s.max)).is_empty());
    }
}
