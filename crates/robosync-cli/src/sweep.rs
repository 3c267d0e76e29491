//! `robosync sweep`: a grid of parameter values × seeds, run in parallel.

use crate::run::ScenarioArgs;
use anyhow::Context;
use clap::{Args, Subcommand};
use robosync_report::sweep::{
    by_parameter, figure_stem, figures, merge_shards, run_sweep_with, write_csv, write_shard,
    Batching, Shard, ShardManifest, SweepDefinition, SweepError, SweepPlan, SweepRange, SweepRow,
    SweepSource, MANIFEST,
};
use serde_json::json;
use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `robosync sweep`.
#[derive(Args, Debug)]
#[command(
    after_help = "Example (125 runs, about 1 s on two cores, in batches):\n  \
robosync sweep --set-range gains.follower.lambda1=1:5:5 --set-range link.period_s=0.01:0.05:5 \
--seeds 5 --set channel.loss_probability=0.2\n\n\
Seeds go to channel.seed (base seed + 0 … K−1), which seeds the channel model and the [realism] \
noise. The paper preset's channel is ideal and its realism off, so its runs do not depend on the \
seed: give a lossy channel (channel.loss_probability, jitter_s, …) or realism noise \
(scenarios/rosbot.toml) for seeds to matter. Every grid point is validated before anything runs; an invalid one is named with its field \
and the sweep exits with status 2.\n\n\
Writes OUT/sweep.csv (one row per run: run, seed, the swept values, then per robot error_rms_m, \
error_max_after_settle_m, error_final_m and energy_rad2_per_s = Σ(ω_L² + ω_R²)·step_s over the \
applied commands of every integration step) and OUT/sweep_<key>.{png,svg} for each swept key.\n\n\
Past one machine: --shard K/N runs the K-th of N slices of the grid (K = 0 … N−1) and writes its \
rows and a manifest (OUT/sweep.csv, OUT/shard.json); `robosync sweep merge DIR…` joins the \
shards' folders into the sweep.csv and figures of the whole grid. docs/sweep-check.md shows a \
Slurm array job and a Kubernetes indexed Job."
)]
pub struct SweepArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// A swept parameter: KEY=FROM:TO:N, N evenly spaced values with both ends (repeat for a
    /// grid), e.g. --set-range gains.follower.lambda1=1:5:5
    #[arg(long = "set-range", value_name = "KEY=FROM:TO:N", required = true)]
    pub ranges: Vec<String>,
    /// Seeds per grid point (channel.seed = base seed + 0 … K−1).
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder (default: out/sweep-<scenario name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the rows and per-parameter statistics as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Run only the K-th of N contiguous slices of the grid (K = 0 … N−1), e.g. --shard
    /// $SLURM_ARRAY_TASK_ID/16; join the shards with `robosync sweep merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Run every point as its own engine run instead of batching the points that can share
    /// one (the rows are the same, bit for bit; `robosync bench sweep` times both).
    #[arg(long)]
    pub no_batch: bool,
}

/// `robosync sweep`: run a grid, or `merge` the shards of one.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepCommand {
    #[command(subcommand)]
    pub merge: Option<SweepSubcommand>,
    #[command(flatten)]
    pub run: SweepArgs,
}

/// Subcommands of `robosync sweep`.
#[derive(Subcommand, Debug)]
pub enum SweepSubcommand {
    /// Join the folders of `robosync sweep --shard K/N` into the whole sweep's sweep.csv and
    /// figures (identical to one unsharded run); refused unless every shard of one sweep is
    /// there exactly once.
    #[command(
        after_help = "Example:\n  robosync sweep merge out/sweep-paper-shard-*-of-4 --out out/sweep-paper"
    )]
    Merge(MergeArgs),
}

/// Arguments of `robosync sweep merge`.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The shards' output folders (each with sweep.csv and shard.json).
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Output folder (default: out/sweep-<scenario name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the rows and per-parameter statistics as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    crate::ui::usage(format!("{e}\nnothing was run and nothing was written."))
}

/// `robosync sweep` and `robosync sweep merge`.
pub fn sweep(c: SweepCommand) -> anyhow::Result<ExitCode> {
    match c.merge {
        Some(SweepSubcommand::Merge(m)) => merge(m),
        None => run(c.run),
    }
}

fn merge(m: MergeArgs) -> anyhow::Result<ExitCode> {
    let (plan, rows) = merge_shards(&m.dirs).map_err(usage)?;
    let out_dir = m
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("sweep-{}", plan.base.name)));
    let written = write_sweep(&out_dir, &plan, &rows)?;
    report(&plan, &rows, &written, &out_dir, m.json, None)
}

fn run(a: SweepArgs) -> anyhow::Result<ExitCode> {
    let mut ranges = Vec::new();
    for r in &a.ranges {
        match SweepRange::parse(r) {
            Ok(r) => ranges.push(r),
            Err(e) => return Err(usage(e)),
        }
    }
    if a.threads == Some(0) {
        return Err(usage("--threads 0: give at least one worker thread"));
    }
    let shard = a
        .shard
        .as_deref()
        .map(Shard::parse)
        .transpose()
        .map_err(usage)?;
    let source = a.scenario.source()?;
    let definition = SweepDefinition {
        scenario: SweepSource::of(&source),
        sets: a.scenario.sets.clone(),
        ranges,
        seeds: a.seeds,
    };
    let plan = match definition.plan(shard) {
        Ok(p) => p,
        Err(e @ (SweepError::Threads { .. } | SweepError::Run { .. })) => return Err(e.into()),
        Err(e) => return Err(usage(e)),
    };
    let total = plan.points.len();
    let out_dir = a.out.clone().unwrap_or_else(|| {
        let name = match shard {
            Some(s) => format!("sweep-{}-shard-{}-of-{}", plan.base.name, s.index, s.count),
            None => format!("sweep-{}", plan.base.name),
        };
        PathBuf::from("out").join(name)
    });
    let bar = crate::progress::Progress::counting("sweep", "runs", Duration::ZERO);
    bar.update(0, total as u64);
    let start = Instant::now();
    let batching = if a.no_batch {
        Batching::Unbatched
    } else {
        Batching::Batched
    };
    let rows = run_sweep_with(
        &plan,
        a.threads,
        batching,
        |done, _| bar.update(done as u64, total as u64),
        || {},
    )?;
    let wall = start.elapsed().as_secs_f64();
    let Some(shard) = shard else {
        let written = write_sweep(&out_dir, &plan, &rows)?;
        return report(&plan, &rows, &written, &out_dir, a.json, Some(wall));
    };
    // A shard: its rows and the manifest, no figures (a slice's figures would mislead).
    let manifest = ShardManifest::new(definition, shard).map_err(usage)?;
    write_shard(&out_dir, &manifest, &plan, &rows)
        .with_context(|| format!("writing the shard into {}", out_dir.display()))?;
    if a.json {
        let v = json!({ "shard": manifest, "runs": rows.len(), "wall_time_s": wall, "rows": rows });
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        outln!(
            "shard {}/{} of the sweep of scenario {}: runs {}…{} of {} in {wall:.1} s; wrote \
             {}/sweep.csv and {MANIFEST}\njoin every shard with: robosync sweep merge DIR…",
            shard.index,
            shard.count,
            plan.base.name,
            manifest.runs[0],
            manifest.runs[1],
            manifest.total_runs,
            out_dir.display()
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes OUT/sweep.csv and one figure per swept key; returns the files written.
fn write_sweep(
    out_dir: &std::path::Path,
    plan: &SweepPlan,
    rows: &[SweepRow],
) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let csv = out_dir.join("sweep.csv");
    let f = std::fs::File::create(&csv).with_context(|| format!("creating {}", csv.display()))?;
    write_csv(BufWriter::new(f), plan, rows)
        .with_context(|| format!("writing {}", csv.display()))?;
    let mut written = vec![csv.display().to_string()];
    // One thread per figure: each is drawn and encoded on its own.
    let figs = figures(plan, rows);
    let saved: Vec<anyhow::Result<_>> = std::thread::scope(|scope| {
        let handles: Vec<_> = figs
            .iter()
            .map(|(stem, fig)| {
                scope.spawn(move || {
                    fig.save(&out_dir.join(stem))
                        .with_context(|| format!("drawing {stem}"))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("drawing a figure panicked")))
            })
            .collect()
    });
    for s in saved {
        let s = s?;
        written.push(s.png.display().to_string());
        written.push(s.svg.display().to_string());
    }
    Ok(written)
}

/// Prints the sweep's statistics (JSON or a table). `wall`: the run's wall time (`None` for
/// a merge).
fn report(
    plan: &SweepPlan,
    rows: &[SweepRow],
    written: &[String],
    out_dir: &std::path::Path,
    json: bool,
    wall: Option<f64>,
) -> anyhow::Result<ExitCode> {
    let total = rows.len();
    if json {
        let stats: Vec<_> = (0..plan.ranges.len())
            .map(|k| json!({"key": plan.ranges[k].key, "points": by_parameter(plan, rows, k)}))
            .collect();
        let v = json!({
            "scenario": plan.base.name,
            "ranges": plan.ranges,
            "seeds": plan.seeds,
            "runs": rows.len(),
            "wall_time_s": wall,
            "rows": rows,
            "by_parameter": stats,
            "files": written,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "sweep of scenario {}: {} runs ({} × {} seeds){}",
        plan.base.name,
        rows.len(),
        plan.ranges
            .iter()
            .map(|r| format!("{} values of {}", r.values.len(), r.key))
            .collect::<Vec<_>>()
            .join(" × "),
        plan.seeds.len(),
        match wall {
            Some(w) => format!(" in {w:.1} s wall time"),
            None => " (merged from shards)".into(),
        }
    )?;
    for k in 0..plan.ranges.len() {
        outln!(
            "  by {} (mean [min … max] over {} runs per value):",
            plan.ranges[k].key,
            total / plan.ranges[k].values.len().max(1)
        )?;
        let stats = by_parameter(plan, rows, k);
        out!("    {:>10}", "value")?;
        for r in &plan.base.robots {
            out!(
                "  {:>34}  {:>30}",
                format!("{} rms error [m]", r.id),
                format!("{} energy [rad²/s]", r.id)
            )?;
        }
        outln!()?;
        for p in &stats {
            out!("    {:>10}", p.value)?;
            for r in &p.robots {
                let e = r.error_rms_m;
                let en = r.energy_rad2_per_s;
                out!(
                    "  {:>34}  {:>30}",
                    format!("{:.3e} [{:.2e} … {:.2e}]", e.mean, e.min, e.max),
                    format!("{:.1} [{:.1} … {:.1}]", en.mean, en.min, en.max)
                )?;
            }
            outln!()?;
        }
    }
    outln!(
        "wrote sweep.csv and {} figure(s) in {}/ ({}, each also as .svg)",
        plan.ranges.len(),
        out_dir.display(),
        plan.ranges
            .iter()
            .map(|r| format!("{}.png", figure_stem(&r.key)))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    Ok(ExitCode::SUCCESS)
}
