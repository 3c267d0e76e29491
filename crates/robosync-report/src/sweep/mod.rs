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
use robosync_plot::{Figure, Panel, Series, Style};
use robosync_records::{RobotMetrics, RunOutput};
use robosync_scenario::{resolve, resolve_like, Role, Scenario, ScenarioError, Source};
use robosync_sim::{batch, run};
use serde::{Deserialize, Serialize};
use std::io::{self, Write};
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};

mod csv;
mod figures;
mod plan;
mod reduce;
mod run;

pub use csv::{write_csv, ROBOT_COLUMNS};
pub use figures::{figure_stem, figures, key_label};
pub use plan::{plan, plan_runs, run_count, SweepPlan, SweepPoint, SweepRange};
pub use reduce::{by_parameter, ParameterPoint, RobotSpread, Spread};
pub use run::{
    row_of, row_of_metrics, run_point, run_sweep, run_sweep_watched, run_sweep_with, Batching,
    RobotRow, SweepRow,
};

/// The most runs one sweep (or one shard of a sweep) may plan on one machine: a guard against
/// a typo such as `n = 10000`. Larger grids are split with `--shard K/N`.
pub const MAX_RUNS: usize = 100_000;

/// The most runs a whole grid may have, over all its shards.
pub const MAX_GRID_RUNS: usize = 1_000_000_000;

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

#[cfg(test)]
mod tests {
    use super::figures::whiskers;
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
