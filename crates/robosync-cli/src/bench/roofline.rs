//! `robosync bench roofline`: the engine's step loop next to a minimal kernel of the same
//! controller, with the rungs between them (`robosync_sim::roofline::measure`).

use clap::Args;
use std::process::ExitCode;

/// Arguments of `robosync bench roofline`.
#[derive(Args, Debug)]
#[command(
    long_about = "Measure how close the engine's step loop comes to a minimal kernel of the same controller \
(structure of arrays, lanes of 8, the gains shared, a fixed reference, no frames, no mask, no metrics), on one \
thread in this one process, on the fleet of `robosync bench sim`. Between the two, each rung adds one thing: \
the metrics, the engine's kernel (per-lane gains and references, counters), blocks of one frame period (the \
packs leave the cache), then the engine without the chaotic mask and with a single frame, without the mask, \
with a single frame, and as `bench sim` runs it. Prints robot-steps per second of each rung (the fastest of \
--rounds) and its ratio to the minimal kernel.\n\nExamples:\n  robosync bench roofline\n  \
robosync bench roofline --robots 100000 --duration 0.2 --rounds 3 --json"
)]
pub struct BenchRooflineArgs {
    /// Followers of the grid fleet.
    #[arg(long, default_value_t = 10_000)]
    pub robots: usize,
    /// Simulated time, s.
    #[arg(long, default_value_t = 1.0)]
    pub duration: f64,
    /// Runs per rung; the fastest counts.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub rounds: u32,
    /// Print JSON: {"robots", "steps", "instruction_set", "ratio", "rungs": [{"name", "robot_steps_per_s", "of_minimal"}]}.
    #[arg(long)]
    pub json: bool,
}

/// `robosync bench roofline`.
pub fn bench_roofline(a: BenchRooflineArgs) -> anyhow::Result<ExitCode> {
    if a.robots == 0 || !(a.duration.is_finite() && a.duration > 0.0) {
        return Err(crate::ui::usage(
            "--robots must be ≥ 1 and --duration a positive number of seconds",
        ));
    }
    let r = robosync_sim::roofline::measure(a.robots, a.duration, a.rounds)?;
    let minimal = r.rate("minimal").unwrap_or(f64::NAN);
    if a.json {
        let rungs: Vec<_> = r
            .rungs
            .iter()
            .map(|g| {
                serde_json::json!({
                    "name": g.name,
                    "robot_steps_per_s": g.robot_steps_per_s,
                    "of_minimal": g.robot_steps_per_s / minimal,
                })
            })
            .collect();
        let summary = serde_json::json!({
            "robots": r.robots,
            "steps": r.steps,
            "instruction_set": r.instruction_set.name(),
            "ratio": r.ratio(),
            "rungs": rungs,
        });
        outln!("{}", serde_json::to_string_pretty(&summary)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "{} robots × {} steps, one thread, {}: the engine's step loop at {:.2} of the minimal kernel",
        r.robots,
        r.steps,
        r.instruction_set.name(),
        r.ratio()
    )?;
    for g in &r.rungs {
        outln!(
            "  {:<28} {:>10.3e} robot-steps/s  {:>5.2}",
            g.name,
            g.robot_steps_per_s,
            g.robot_steps_per_s / minimal
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
