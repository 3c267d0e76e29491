//! Planning a sweep: the swept ranges (`--set-range key=from:to:n`), the grid of points
//! × seeds, each point a full validated scenario, and the count of runs before any is made.

use super::*;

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
pub(super) fn tidy(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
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

pub(super) fn describe(ranges: &[SweepRange], values: &[f64], seed: u64) -> String {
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
