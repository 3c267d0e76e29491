//! Running a planned sweep: a row of metrics per run, the points as lanes of batched engine
//! runs where they share the clock and the path, alone otherwise, in parallel, in grid order.

use super::*;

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
pub(super) fn run_point_watched(
    point: &SweepPoint,
    watch: &impl Fn(),
) -> Result<SweepRow, ScenarioError> {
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
pub(super) enum Job {
    Batch(Vec<usize>),
    Alone(usize),
}

/// The jobs of `plan` for `threads` threads: every batch split by
/// [`robosync_sim::batch::parts`], every other point alone.
pub(super) fn jobs(plan: &SweepPlan, threads: usize, batching: Batching) -> Vec<Job> {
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
