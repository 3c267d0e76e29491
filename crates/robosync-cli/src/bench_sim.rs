//! `robosync bench sim`: simulation throughput in robot-steps per second.

use anyhow::Context;
use clap::Args;
use robosync_sim::engine::{run_with, RunOptions};
use robosync_sim::Scenario;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `robosync bench sim`.
#[derive(Args, Debug)]
#[command(
    about = "Measure simulation throughput (robot-steps per second) on a star fleet",
    long_about = "Measure simulation throughput on the paper experiment grown to a fleet: one leader on the \
lemniscate and N followers in a star, paper gains, RK4 at 1 ms, the chaotic mask applied and removed on every \
frame (every 20 ms). Prints robot-steps per second (robots × RK4 steps / wall seconds). Timings depend on the \
machine and its load: compare runs made in the same session, e.g. --threads 1 against --threads 2."
)]
pub struct BenchSimArgs {
    /// Followers in the star (the leader comes on top).
    #[arg(long, default_value_t = 10_000)]
    pub robots: usize,
    /// Simulated time, s.
    #[arg(long, default_value_t = 1.0)]
    pub duration: f64,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print JSON: {"robots", "steps", "seconds", "robot_steps_per_s", ...}.
    #[arg(long)]
    pub json: bool,
}

/// `robosync bench sim`.
pub fn bench_sim(a: BenchSimArgs) -> anyhow::Result<ExitCode> {
    if a.robots == 0 || !(a.duration.is_finite() && a.duration > 0.0) {
        eprintln!("error: --robots must be ≥ 1 and --duration a positive number of seconds");
        return Ok(ExitCode::from(crate::EXIT_USAGE));
    }
    let scenario =
        Scenario::star_fleet(a.robots, a.duration).context("building the bench fleet")?;
    let robots = scenario.robots.len();
    let start = Instant::now();
    let out = run_with(&scenario, &RunOptions { threads: a.threads }, |_, _| {})?;
    let seconds = start.elapsed().as_secs_f64();
    let robot_steps = robots as f64 * out.steps as f64;
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let worst = out
        .metrics
        .iter()
        .skip(1)
        .map(|m| m.errors.error_final_m)
        .fold(0.0, f64::max);
    let summary = serde_json::json!({
        "robots": robots,
        "steps": out.steps,
        "seconds": seconds,
        "robot_steps_per_s": robot_steps / seconds,
        "threads": threads,
        "frames_sent": out.link.frames_sent,
        "cipher": "chaos",
        "worst_follower_final_error_m": worst,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{robots} robots × {} steps in {seconds:.3} s on {threads} threads: {:.3e} robot-steps/s",
            out.steps,
            robot_steps / seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}
