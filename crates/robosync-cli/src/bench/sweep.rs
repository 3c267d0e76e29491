//! `robosync bench sweep`: a sweep's wall time batched against unbatched, in one process.

use crate::run::ScenarioArgs;
use anyhow::Context;
use clap::Args;
use robosync_report::sweep::{run_sweep_with, Batching, SweepDefinition, SweepRange, SweepSource};
use serde_json::json;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `robosync bench sweep`.
#[derive(Args, Debug)]
#[command(
    about = "Time a sweep batched (points as lanes of one engine run) against unbatched (one run per point)",
    long_about = "Time a sweep both ways in this one process: unbatched (every point its own engine run, \
points in parallel) and batched (points that share step, duration, trajectory, settle time and robot model \
as lanes of one engine run, split across the threads by packs). Without --set-range it is the sweep of docs/sweep-check.md: \
--set-range gains.follower.lambda1=1:5:5 --set-range link.period_s=0.01:0.05:5 --seeds 5 --set \
channel.loss_probability=0.2 (125 two-robot paper runs of 50 s at 1 ms). The two ways alternate over \
--rounds rounds so that a change of load hits both alike; prints every round's wall times, the fastest of \
each and their ratio, and checks that both gave the same rows, bit for bit (exit status 1 otherwise). \
Planning the sweep (resolving and validating every point) is not timed; running it is, rows included.\n\n\
Examples:\n  robosync bench sweep\n  robosync bench sweep --rounds 5 --threads 2 --json\n  \
robosync bench sweep --set-range gains.follower.lambda1=1:5:9 --seeds 3 --set duration_s=10"
)]
pub struct BenchSweepArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// A swept parameter, KEY=FROM:TO:N (default: the two ranges of docs/sweep-check.md).
    #[arg(long = "set-range", value_name = "KEY=FROM:TO:N")]
    pub ranges: Vec<String>,
    /// Seeds per grid point (default 5 with those ranges, else 1).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Rounds of both ways.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Print JSON: {"runs", "unbatched_s", "batched_s", "best_unbatched_s", "best_batched_s", "ratio", "unbatched_cpu_s", "batched_cpu_s", "same_rows"}.
    #[arg(long)]
    pub json: bool,
}

/// The sweep of docs/sweep-check.md.
const README_RANGES: [&str; 2] = ["gains.follower.lambda1=1:5:5", "link.period_s=0.01:0.05:5"];

/// `robosync bench sweep`.
pub fn bench_sweep(a: BenchSweepArgs) -> anyhow::Result<ExitCode> {
    if a.rounds == 0 {
        return Err(crate::ui::usage("--rounds 0: give at least one round"));
    }
    if a.threads == Some(0) {
        return Err(crate::ui::usage(
            "--threads 0: give at least one worker thread",
        ));
    }
    let readme = a.ranges.is_empty();
    let texts: Vec<String> = if readme {
        README_RANGES.iter().map(|s| s.to_string()).collect()
    } else {
        a.ranges.clone()
    };
    let ranges = texts
        .iter()
        .map(|r| SweepRange::parse(r))
        .collect::<Result<Vec<_>, _>>()
        .map_err(crate::ui::usage)?;
    let mut sets = a.scenario.sets.clone();
    if readme
        && !sets
            .iter()
            .any(|s| s.starts_with("channel.loss_probability"))
    {
        sets.insert(0, "channel.loss_probability=0.2".into());
    }
    let seeds = a.seeds.unwrap_or(if readme { 5 } else { 1 });
    let definition = SweepDefinition {
        scenario: SweepSource::of(&a.scenario.source()?),
        sets,
        ranges,
        seeds,
    };
    let plan = definition.plan(None).map_err(crate::ui::usage)?;
    let mut times = [Vec::new(), Vec::new()];
    let mut cpu: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut rows = [None, None];
    for _ in 0..a.rounds {
        for (k, batching) in [Batching::Unbatched, Batching::Batched]
            .into_iter()
            .enumerate()
        {
            let (start, cpu0) = (Instant::now(), cpu_s());
            let r = run_sweep_with(&plan, a.threads, batching, |_, _| {}, || {})
                .context("running the sweep")?;
            times[k].push(start.elapsed().as_secs_f64());
            if let (Some(c0), Some(c1)) = (cpu0, cpu_s()) {
                cpu[k].push(c1 - c0);
            }
            rows[k] = Some(r);
        }
    }
    let same = rows[0] == rows[1];
    let best = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let (bu, bb) = (best(&times[0]), best(&times[1]));
    let ratio = bu / bb;
    if a.json {
        let v = json!({
            "scenario": plan.base.name,
            "runs": plan.points.len(),
            "threads": a.threads,
            "unbatched_s": times[0],
            "batched_s": times[1],
            "best_unbatched_s": bu,
            "best_batched_s": bb,
            "ratio": ratio,
            "unbatched_cpu_s": cpu[0],
            "batched_cpu_s": cpu[1],
            "same_rows": same,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        outln!(
            "sweep of scenario {}: {} runs, {} round(s), {} thread(s)",
            plan.base.name,
            plan.points.len(),
            a.rounds,
            a.threads
                .map_or_else(|| "one per core".to_string(), |t| t.to_string())
        )?;
        for (k, name) in ["unbatched", "batched"].iter().enumerate() {
            let each: Vec<String> = times[k].iter().map(|s| format!("{s:.3}")).collect();
            let used: Vec<String> = cpu[k].iter().map(|s| format!("{s:.2}")).collect();
            outln!(
                "  {name:>9}: {} s wall per round{}",
                each.join(", "),
                if used.is_empty() {
                    String::new()
                } else {
                    format!(" (CPU time of the process: {} s)", used.join(", "))
                }
            )?;
        }
        outln!(
            "  fastest: unbatched {bu:.3} s, batched {bb:.3} s: batched is {ratio:.1}× faster; rows {}",
            if same {
                "identical"
            } else {
                "DIFFER"
            }
        )?;
    }
    Ok(if same {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The CPU time this process has used, s (user + system, from `/proc/self/stat` in the
/// kernel's fixed 100 ticks per second; `None` where there is no such file).
fn cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name in parentheses; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i)?.parse::<f64>().ok();
    Some((ticks(11)? + ticks(12)?) / 100.0)
}
