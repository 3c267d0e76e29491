//! Sweeps past one machine. `robosync sweep --shard K/N` runs the K-th of N contiguous,
//! disjoint slices of the grid (K = 0 … N−1, the index a Slurm array task or a Kubernetes
//! indexed Job is given) and writes its rows as `sweep.csv` with a manifest, `shard.json`,
//! that holds everything that defines the sweep. `robosync sweep merge DIR…` checks that the
//! shards belong to one sweep and cover every run exactly once, and writes the same
//! `sweep.csv` and figures a single run of the whole grid gives: every number goes through
//! the CSV in shortest round-trip form, so the merged file is identical to the byte.

use super::{
    plan_runs, run_count, write_csv, RobotRow, SweepError, SweepPlan, SweepRange, SweepRow,
};
use robosync_scenario::{resolve, Source};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// The `format` of a shard manifest.
pub const SHARD_FORMAT: &str = "robosync-sweep-shard/1";

/// File name of a shard's manifest, beside its `sweep.csv`.
pub const MANIFEST: &str = "shard.json";

/// One slice of a sweep: `index` of `count`, numbered from 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which slice, 0 … count − 1.
    pub index: usize,
    /// Number of slices.
    pub count: usize,
}

impl Shard {
    /// Parses `K/N` with 0 ≤ K < N.
    pub fn parse(arg: &str) -> Result<Self, SweepError> {
        let bad = |why: String| SweepError::Shard(format!("--shard {arg}: {why}"));
        let (k, n) = arg.split_once('/').ok_or_else(|| {
            bad("expected K/N, e.g. --shard 0/4 (slices are numbered from 0)".into())
        })?;
        let whole = |s: &str, what: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| bad(format!("{what} = {s:?} is not a whole number")))
        };
        let (index, count) = (whole(k, "K")?, whole(n, "N")?);
        if count == 0 || index >= count {
            return Err(bad(format!(
                "K must be 0 … N−1 and N ≥ 1 (got K = {index}, N = {count}); a Slurm array \
                 --array=0-{} passes K as $SLURM_ARRAY_TASK_ID",
                count.max(1) - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// The run indices of this slice of `total` runs: contiguous, disjoint, and together
    /// covering `0..total`; their lengths differ by at most one.
    pub fn runs(&self, total: usize) -> Range<usize> {
        let at = |k: usize| (k as u128 * total as u128 / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }
}

/// Where the base scenario of a sweep comes from, as a manifest stores it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepSource {
    /// A built-in preset, by name.
    Preset(String),
    /// TOML text.
    Toml(String),
    /// A scenario file: where it was read from (an `extends` in it is relative to its
    /// folder) and its text.
    File {
        /// The file's path.
        path: PathBuf,
        /// Its text.
        text: String,
    },
}

impl SweepSource {
    /// The manifest form of a scenario source.
    pub fn of(source: &Source) -> Self {
        match source {
            Source::Preset(name) => Self::Preset(name.clone()),
            Source::Toml { text } => Self::Toml(text.clone()),
            Source::File { path, text } => Self::File {
                path: path.clone(),
                text: text.clone(),
            },
        }
    }

    /// The scenario source again.
    pub fn source(&self) -> Source {
        match self {
            Self::Preset(name) => Source::Preset(name.clone()),
            Self::Toml(text) => Source::Toml { text: text.clone() },
            Self::File { path, text } => Source::File {
                path: path.clone(),
                text: text.clone(),
            },
        }
    }
}

/// Everything that defines a sweep: the base scenario, the `--set` overrides, the swept
/// ranges and the number of seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepDefinition {
    /// The base scenario.
    pub scenario: SweepSource,
    /// `--set` overrides, in order.
    pub sets: Vec<String>,
    /// The swept parameters.
    pub ranges: Vec<SweepRange>,
    /// Seeds per grid point.
    pub seeds: usize,
}

impl SweepDefinition {
    /// The plan of `shard` (`None`: the whole grid); only its runs are built and validated.
    pub fn plan(&self, shard: Option<Shard>) -> Result<SweepPlan, SweepError> {
        let total = run_count(&self.ranges, self.seeds)?;
        let source = self.scenario.source();
        let only = shard.map(|s| s.runs(total));
        plan_runs(&source, &self.sets, &self.ranges, self.seeds, only)
    }

    /// The plan without any run: the base scenario, ranges and seeds, enough to write the
    /// CSV and the figures of rows run elsewhere.
    pub fn header_plan(&self) -> Result<SweepPlan, SweepError> {
        run_count(&self.ranges, self.seeds)?;
        let base = resolve(&self.scenario.source(), &self.sets).map_err(SweepError::Base)?;
        let seeds = (0..self.seeds as u64)
            .map(|k| base.channel.seed.wrapping_add(k))
            .collect();
        Ok(SweepPlan {
            base,
            ranges: self.ranges.clone(),
            seeds,
            points: Vec::new(),
        })
    }
}

/// `shard.json`: which slice a folder holds and what sweep it belongs to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// The slice.
    pub shard: Shard,
    /// Runs in the whole grid.
    pub total_runs: usize,
    /// The slice's run indices, `[first, end)`.
    pub runs: [usize; 2],
    /// The sweep.
    pub definition: SweepDefinition,
}

impl ShardManifest {
    /// The manifest of `shard` of `definition`.
    pub fn new(definition: SweepDefinition, shard: Shard) -> Result<Self, SweepError> {
        let total_runs = run_count(&definition.ranges, definition.seeds)?;
        let r = shard.runs(total_runs);
        Ok(Self {
            format: SHARD_FORMAT.into(),
            shard,
            total_runs,
            runs: [r.start, r.end],
            definition,
        })
    }
}

/// Writes a shard's folder: `sweep.csv` with its rows, then `shard.json` (last, so that a
/// folder with a manifest holds a finished CSV; [`read_shard`] checks the rows anyway).
pub fn write_shard(
    dir: &Path,
    manifest: &ShardManifest,
    plan: &SweepPlan,
    rows: &[SweepRow],
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut csv = Vec::new();
    write_csv(&mut csv, plan, rows)?;
    std::fs::write(dir.join("sweep.csv"), csv)?;
    let json = serde_json::to_string_pretty(manifest).map_err(std::io::Error::other)?;
    std::fs::write(dir.join(MANIFEST), json + "\n")
}

fn shard_error(dir: &Path, why: impl std::fmt::Display) -> SweepError {
    SweepError::Shard(format!("{}: {why}", dir.display()))
}

/// Reads a shard folder: its manifest and its rows, checked against the manifest (the CSV's
/// header is the sweep's, the rows are exactly the slice's runs in order).
pub fn read_shard(dir: &Path) -> Result<(ShardManifest, Vec<SweepRow>), SweepError> {
    let text = std::fs::read_to_string(dir.join(MANIFEST)).map_err(|e| {
        shard_error(dir, format!("cannot read {MANIFEST} ({e}); is this a folder written by `robosync sweep --shard`?"))
    })?;
    let m: ShardManifest = serde_json::from_str(&text)
        .map_err(|e| shard_error(dir, format!("{MANIFEST} is not a shard manifest: {e}")))?;
    if m.format != SHARD_FORMAT {
        return Err(shard_error(
            dir,
            format!(
                "format {:?}, this robosync reads {SHARD_FORMAT:?}",
                m.format
            ),
        ));
    }
    let plan = m.definition.header_plan()?;
    let mut expected = Vec::new();
    write_csv(&mut expected, &plan, &[]).map_err(|e| shard_error(dir, e))?;
    let csv_path = dir.join("sweep.csv");
    let bytes = std::fs::read(&csv_path)
        .map_err(|e| shard_error(dir, format!("cannot read sweep.csv: {e}")))?;
    let header = |b: &[u8]| b.split(|&c| c == b'\n').next().map(<[u8]>::to_vec);
    if header(&bytes) != header(&expected) {
        return Err(shard_error(dir, "sweep.csv's header is not the sweep's"));
    }
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_reader(bytes.as_slice());
    let mut rows = Vec::new();
    for (line, record) in reader.records().enumerate() {
        let record = record.map_err(|e| shard_error(dir, format!("sweep.csv: {e}")))?;
        let row = parse_row(&plan, &record)
            .map_err(|why| shard_error(dir, format!("sweep.csv row {}: {why}", line + 1)))?;
        rows.push(row);
    }
    let indices: Vec<usize> = rows.iter().map(|r| r.index).collect();
    if indices != (m.runs[0]..m.runs[1]).collect::<Vec<_>>() {
        return Err(shard_error(
            dir,
            format!(
                "sweep.csv holds {} rows, not the runs {}…{} its manifest names: the shard did not finish; run it again",
                rows.len(),
                m.runs[0],
                m.runs[1]
            ),
        ));
    }
    Ok((m, rows))
}

fn parse_row(plan: &SweepPlan, record: &csv::StringRecord) -> Result<SweepRow, String> {
    let num = |i: usize| -> Result<f64, String> {
        let f = record
            .get(i)
            .ok_or(format!("{} fields, too few", record.len()))?;
        f.parse::<f64>()
            .map_err(|_| format!("field {} = {f:?} is not a number", i + 1))
    };
    let whole = |i: usize| -> Result<u64, String> {
        let f = record
            .get(i)
            .ok_or(format!("{} fields, too few", record.len()))?;
        f.parse::<u64>()
            .map_err(|_| format!("field {} = {f:?} is not a whole number", i + 1))
    };
    let k = plan.ranges.len();
    let robots = plan.base.robots.len();
    if record.len() != 2 + k + 4 * robots {
        return Err(format!(
            "{} fields, the sweep has {}",
            record.len(),
            2 + k + 4 * robots
        ));
    }
    let values = (0..k).map(|i| num(2 + i)).collect::<Result<_, _>>()?;
    let robots = plan
        .base
        .robots
        .iter()
        .enumerate()
        .map(|(j, cfg)| {
            let at = 2 + k + 4 * j;
            Ok(RobotRow {
                id: cfg.id.clone(),
                role: cfg.role,
                error_rms_m: num(at)?,
                // An empty cell: the run took no sample at t ≥ settle_s.
                error_max_after_settle_m: if record.get(at + 1).is_some_and(|f| f.trim().is_empty())
                {
                    None
                } else {
                    Some(num(at + 1)?)
                },
                error_final_m: num(at + 2)?,
                energy_rad2_per_s: num(at + 3)?,
            })
        })
        .collect::<Result<_, String>>()?;
    Ok(SweepRow {
        index: usize::try_from(whole(0)?).map_err(|e| e.to_string())?,
        seed: whole(1)?,
        values,
        robots,
    })
}

/// Joins shard folders into the whole sweep: the plan (without runs) and every row in grid
/// order. Refused unless the folders hold one sweep's shards, each slice exactly once.
pub fn merge_shards(dirs: &[PathBuf]) -> Result<(SweepPlan, Vec<SweepRow>), SweepError> {
    let Some(first) = dirs.first() else {
        return Err(SweepError::Shard("no shard folder given".into()));
    };
    let mut shards: Vec<(ShardManifest, Vec<SweepRow>, &PathBuf)> = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let (m, rows) = read_shard(dir)?;
        if let Some((m0, _, d0)) = shards.first() {
            if m.definition != m0.definition || m.shard.count != m0.shard.count {
                return Err(shard_error(
                    dir,
                    format!("belongs to another sweep than {} (scenario, --set, ranges, seeds or N differ)", d0.display()),
                ));
            }
        }
        if let Some((_, _, d)) = shards
            .iter()
            .find(|(o, _, _)| o.shard.index == m.shard.index)
        {
            return Err(shard_error(
                dir,
                format!(
                    "shard {}/{} is also in {}",
                    m.shard.index,
                    m.shard.count,
                    d.display()
                ),
            ));
        }
        shards.push((m, rows, dir));
    }
    let count = shards[0].0.shard.count;
    let missing: Vec<String> = (0..count)
        .filter(|k| !shards.iter().any(|(m, _, _)| m.shard.index == *k))
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(shard_error(
            first,
            format!(
                "the sweep has {count} shards; missing: {}",
                missing.join(", ")
            ),
        ));
    }
    shards.sort_by_key(|(m, _, _)| m.shard.index);
    let plan = shards[0].0.definition.header_plan()?;
    let rows = shards.into_iter().flat_map(|(_, rows, _)| rows).collect();
    Ok((plan, rows))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

    use super::*;

    #[test]
    fn shards_cover_every_run_once_and_differ_by_at_most_one() {
        for total in [0, 1, 7, 125, 1000] {
            for count in [1, 2, 3, 8, 200] {
                let slices: Vec<_> = (0..count)
                    .map(|index| Shard { index, count }.runs(total))
                    .collect();
                let flat: Vec<usize> = slices.iter().flat_map(|r| r.clone()).collect();
                assert_eq!(flat, (0..total).collect::<Vec<_>>(), "{total} / {count}");
                let lens: Vec<usize> = slices.iter().map(|r| r.len()).collect();
                let (lo, hi) = (lens.iter().min().unwrap(), lens.iter().max().unwrap());
                assert!(hi - lo <= 1, "{lens:?}");
            }
        }
    }

    #[test]
    fn a_run_without_settled_samples_is_an_empty_cell_that_reads_back_as_none() {
        let ranges = [crate::sweep::SweepRange::parse("gains.follower.lambda1=1:2:2").unwrap()];
        let plan = crate::sweep::plan(&Source::Preset("paper".into()), &[], &ranges, 1).unwrap();
        let robot = |id: &str, role, settled| crate::sweep::RobotRow {
            id: id.into(),
            role,
            error_rms_m: 0.5,
            error_max_after_settle_m: settled,
            error_final_m: 0.25,
            energy_rad2_per_s: 2.0,
        };
        let rows: Vec<SweepRow> = plan
            .points
            .iter()
            .zip([None, Some(0.125)])
            .map(|(p, settled)| SweepRow {
                index: p.index,
                values: p.values.clone(),
                seed: p.seed,
                robots: vec![
                    robot("leader", robosync_scenario::Role::Leader, settled),
                    robot("follower", robosync_scenario::Role::Follower, settled),
                ],
            })
            .collect();
        let mut csv_bytes = Vec::new();
        crate::sweep::write_csv(&mut csv_bytes, &plan, &rows).unwrap();
        let text = String::from_utf8(csv_bytes.clone()).unwrap();
        let first = text.lines().nth(1).unwrap();
        assert!(first.contains(",0.5,,0.25,"), "{first}");
        let mut reader = csv::ReaderBuilder::new().from_reader(csv_bytes.as_slice());
        let back: Vec<SweepRow> = reader
            .records()
            .map(|r| parse_row(&plan, &r.unwrap()).unwrap())
            .collect();
        assert_eq!(back, rows);
        // The reduction over runs skips a missing value instead of counting it as 0.
        let stats = crate::sweep::by_parameter(&plan, &rows, 0);
        assert!(stats[0].robots[1].error_max_after_settle_m.mean.is_nan());
        assert_eq!(stats[1].robots[1].error_max_after_settle_m.mean, 0.125);
    }

    #[test]
    fn shard_arguments_are_checked() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        for bad in ["4/4", "1/0", "x/2", "3", "-1/2"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("--shard {bad}:")), "{e}");
        }
    }
}
