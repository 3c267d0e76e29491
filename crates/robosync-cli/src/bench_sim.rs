//! `robosync bench sim`: simulation throughput in robot-steps per second.

use anyhow::Context;
use clap::Args;
use robosync_scenario::Scenario;
use robosync_sim::engine::{run_with, RunOptions};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `robosync bench sim`.
#[derive(Args, Debug)]
#[command(
    about = "Measure simulation throughput (robot-steps per second) on a star fleet",
    long_about = "Measure simulation throughput on the paper experiment grown to a fleet: one leader on the \
lemniscate and N followers in a star, paper gains, RK4 at 1 ms, the chaotic mask applied and removed on every \
frame (every 20 ms). Prints robot-steps per second (robots × RK4 steps / wall seconds), the vector instruction \
set the follower kernel chose on this CPU, the integration state per robot and the peak resident memory. \
Timings depend on the machine and its load: compare runs made in the same session, e.g. --threads 1 against \
--threads 2.\n\nExamples:\n  robosync bench sim --robots 100000 --duration 1 --threads 2 --json\n  \
robosync bench sim --robots 1000000 --duration 1   # a million robots for 1 s of simulated time"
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
    /// Print JSON: {"robots", "steps", "seconds", "robot_steps_per_s", "state_bytes_per_robot", "peak_rss_bytes", ...}.
    #[arg(long)]
    pub json: bool,
    /// Also run the fleet with the `[safety]` filter (default parameters): the followers keep
    /// their line as the formation, and the same fleet runs first without the filter, then with
    /// it, in this one process; prints both throughputs and their ratio.
    #[arg(long)]
    pub safety: bool,
}

/// The bench fleet with its line kept as the formation, and the same with `[safety]` on.
fn safety_pair(robots: usize, duration: f64) -> anyhow::Result<(Scenario, Scenario)> {
    let mut plain = Scenario::star_fleet(robots, duration).context("building the bench fleet")?;
    let leader = plain.leader_index();
    let origin = [plain.robots[leader].x_m, plain.robots[leader].y_m];
    for r in plain.robots.iter_mut() {
        r.offset_m = [r.x_m - origin[0], r.y_m - origin[1]];
    }
    let mut safe = plain.clone();
    safe.safety = Some(robosync_scenario::SafetyConfig::default());
    Ok((plain, safe))
}

/// Runs `s` and returns its output and wall seconds.
fn timed(
    s: &Scenario,
    threads: Option<usize>,
) -> anyhow::Result<(robosync_records::RunOutput, f64)> {
    let start = Instant::now();
    let out = run_with(s, &RunOptions { threads }, |_, _| {})?;
    Ok((out, start.elapsed().as_secs_f64()))
}

/// `robosync bench sim --safety`.
fn bench_safety(a: &BenchSimArgs) -> anyhow::Result<ExitCode> {
    let (plain, safe) = safety_pair(a.robots, a.duration)?;
    let robots = plain.robots.len() as f64;
    let (p_out, p_s) = timed(&plain, a.threads)?;
    let (s_out, s_s) = timed(&safe, a.threads)?;
    let (p_rate, s_rate) = (
        robots * p_out.steps as f64 / p_s,
        robots * s_out.steps as f64 / s_s,
    );
    let report = s_out.safety.unwrap_or_default();
    let summary = serde_json::json!({
        "robots": plain.robots.len(),
        "steps": p_out.steps,
        "robot_steps_per_s_without_filter": p_rate,
        "robot_steps_per_s_with_filter": s_rate,
        "ratio_with_over_without": s_rate / p_rate,
        "seconds_without_filter": p_s,
        "seconds_with_filter": s_s,
        "safety": report,
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    } else {
        outln!(
            "{} robots × {} steps: {p_rate:.3e} robot-steps/s without the filter, {s_rate:.3e} with it (ratio {:.3})",
            plain.robots.len(),
            p_out.steps,
            s_rate / p_rate
        )?;
        outln!("{}", report.describe())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `robosync bench sim`.
pub fn bench_sim(a: BenchSimArgs) -> anyhow::Result<ExitCode> {
    if a.robots == 0 || !(a.duration.is_finite() && a.duration > 0.0) {
        return Err(crate::ui::usage(
            "--robots must be ≥ 1 and --duration a positive number of seconds",
        ));
    }
    if a.safety {
        return bench_safety(&a);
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
    let peak_rss = peak_rss_bytes();
    let summary = serde_json::json!({
        "robots": robots,
        "steps": out.steps,
        "seconds": seconds,
        "robot_steps_per_s": robot_steps / seconds,
        "threads": threads,
        "instruction_set": robosync_sim::kernel::instruction_set(),
        "frames_sent": out.link.frames_sent,
        "cipher": "chaos",
        "worst_follower_final_error_m": worst,
        "state_bytes_per_robot": out.memory.state_bytes_per_robot(),
        "series_bytes": out.memory.series_bytes,
        "peak_rss_bytes": peak_rss,
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    } else {
        outln!(
            "{robots} robots × {} steps in {seconds:.3} s on {threads} threads ({}): {:.3e} robot-steps/s",
            out.steps,
            robosync_sim::kernel::instruction_set(),
            robot_steps / seconds
        )?;
        outln!(
            "memory: {:.0} bytes of integration state per robot; peak resident set {}",
            out.memory.state_bytes_per_robot(),
            peak_rss
                .map(|b| format!(
                    "{:.1} MiB ({:.0} bytes per robot, scenario and metrics included)",
                    b as f64 / 1048576.0,
                    b as f64 / robots as f64
                ))
                .unwrap_or_else(|| "unknown on this system".into())
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The process's peak resident set size (Linux `VmHWM`), bytes.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
