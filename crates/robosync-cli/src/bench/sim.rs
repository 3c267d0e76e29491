//! `robosync bench sim`: simulation throughput in robot-steps per second.

use super::sim_report::Measured;
use anyhow::Context;
use clap::Args;
use robosync_scenario::Scenario;
use robosync_sim::engine::{run_reported, EngineReport, RunOptions};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `robosync bench sim`.
#[derive(Args, Debug)]
#[command(
    about = "Measure simulation throughput (robot-steps per second) on a grid fleet or any scenario",
    long_about = "Measure simulation throughput. By default on the paper experiment grown to a fleet: one \
leader on the lemniscate and N followers on a square grid around it (0.5 m apart), each follower's formation \
offset its own grid slot and its start 0.1 m from that slot, in a star, paper gains, RK4 at 1 ms, the chaotic \
mask applied and removed on every frame (every 20 ms). With --scenario FILE, any scenario. --set overrides \
fields of either (for the grid fleet, everything but robots and fleet).\n\nPrints robot-steps per second \
(robots × RK4 steps / wall seconds of the whole run), the integration path every robot took (the scalar RK4 \
step, the vector kernel or, with [realism], the realism packs, and the instruction set it ran with), the worst follower error at the start and \
at the end (the fleet converging), the engine's integration state per robot and how much the resident \
memory grew during the run. A run whose states become non-finite is not timed: the bench exits with \
status 1 and names what became non-finite. Timings depend on the machine and its load: compare runs made \
in the same session, e.g. --threads 1 against --threads 2, and on a shared machine time a few rounds \
(--rounds 3 reports the fastest).\n\nExamples:\n  \
robosync bench sim --robots 100000 --duration 1 --threads 2 --json\n  \
robosync bench sim --robots 10000 --rounds 3   # the fastest of three runs in this process\n  \
robosync bench sim --robots 1000000 --duration 1   # a million robots for 1 s of simulated time\n  \
robosync bench sim --robots 10000 --set realism.odometry=true --set realism.slip_std=0.05\n  \
robosync bench sim --scenario scenarios/chain10.toml --duration 5 --set link.period_s=0.05"
)]
pub struct BenchSimArgs {
    /// Followers on the grid (the leader comes on top; default 10000). Not with --scenario.
    #[arg(long, conflicts_with = "scenario")]
    pub robots: Option<usize>,
    /// Simulated time, s (default 1; with --scenario, the scenario's duration_s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Time this scenario file (TOML) instead of the grid fleet.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Override a scenario field, as in `robosync run`, e.g. --set link.period_s=0.05.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run the fleet this many times in this process and report the fastest round (every
    /// round's wall time is printed; memory is measured on the first). A machine shared with
    /// other work slows single rounds at random; the fastest is the least disturbed.
    /// With --safety: each round runs the fleet without, then with the filter, and each
    /// throughput is its fastest round's.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub rounds: u32,
    /// Print JSON: {"robots", "steps", "seconds", "rounds_s", "robot_steps_per_s", "paths", "state_bytes_per_robot", "peak_rss_delta_bytes", ...}.
    #[arg(long)]
    pub json: bool,
    /// Also run the fleet with the `[safety]` filter (default parameters): the followers on a
    /// line 0.5 m apart keep it as the formation, and the same fleet runs first without the
    /// filter, then with it, in this one process; prints both throughputs and their ratio.
    #[arg(long, conflicts_with_all = ["scenario", "sets"])]
    pub safety: bool,
}

/// Followers of the grid fleet when --robots is not given.
const DEFAULT_FOLLOWERS: usize = 10_000;

/// The default bench fleet (`Scenario::grid_fleet`), `--set` overrides refused where they
/// name what the generator builds itself.
fn grid_fleet(followers: usize, duration_s: f64, sets: &[String]) -> anyhow::Result<Scenario> {
    if let Some(s) = sets.iter().find(|s| {
        let key = s.split('=').next().unwrap_or("").trim();
        key.split('.')
            .next()
            .is_some_and(|k| k == "robots" || k == "fleet")
    }) {
        return Err(crate::ui::usage(format!(
            "--set {s}: the grid fleet builds its own robots; use --robots N for its size, or \
--scenario FILE for robots of your own"
        )));
    }
    let bad = |e: robosync_scenario::ScenarioError| {
        crate::ui::usage(format!("in the bench fleet: {e}\nnothing was run."))
    };
    let mut tree = Scenario::grid_base(followers, duration_s)
        .to_value()
        .map_err(bad)?;
    for s in sets {
        robosync_scenario::apply_set(&mut tree, s).map_err(bad)?;
    }
    let mut s = Scenario::from_value(tree).map_err(bad)?;
    s.place_grid_followers(followers);
    s.validate().map_err(bad)?;
    Ok(s)
}

/// The scenario the bench times: the file with `--set` (and `--duration`, the settling time
/// clipped to it), or the grid fleet.
fn bench_scenario(a: &BenchSimArgs) -> anyhow::Result<Scenario> {
    let Some(path) = &a.scenario else {
        return grid_fleet(
            a.robots.unwrap_or(DEFAULT_FOLLOWERS),
            a.duration.unwrap_or(1.0),
            &a.sets,
        );
    };
    let args = crate::run::ScenarioArgs {
        scenario: Some(path.clone()),
        preset: "paper".into(),
        sets: a.sets.clone(),
    };
    let s = robosync_scenario::load(&args.source()?, &a.sets)
        .and_then(|mut s| {
            if let Some(d) = a.duration {
                s.duration_s = d;
                s.metrics.settle_s = s.metrics.settle_s.min(d);
            }
            s.expand_fleet()?;
            Ok(s)
        })
        .map_err(|e| crate::ui::usage(format!("in {}: {e}\nnothing was run.", path.display())))?;
    s.validate()
        .map_err(|e| crate::ui::usage(format!("in {}: {e}\nnothing was run.", path.display())))?;
    Ok(s)
}

/// The largest distance of a follower from its reference point at the start (the
/// in-neighbours' starts minus their offsets, averaged, plus its own offset), m.
fn worst_start_error_m(s: &Scenario) -> anyhow::Result<f64> {
    let graph = s
        .graph()
        .map_err(|e| crate::ui::usage(format!("{}: {e}", e.field)))?;
    let leader = s.leader_index();
    let mut worst = 0.0f64;
    for (i, r) in s.robots.iter().enumerate() {
        let nbrs = graph.in_neighbors(i);
        if i == leader || nbrs.is_empty() {
            continue;
        }
        let mut sum = [0.0, 0.0];
        for &j in nbrs {
            let q = &s.robots[j];
            sum[0] += q.x_m - q.offset_m[0];
            sum[1] += q.y_m - q.offset_m[1];
        }
        let k = 1.0 / nbrs.len() as f64;
        let target = [sum[0] * k + r.offset_m[0], sum[1] * k + r.offset_m[1]];
        worst = worst.max((r.x_m - target[0]).hypot(r.y_m - target[1]));
    }
    Ok(worst)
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

/// Runs `s` and returns its output, the engine's report and wall seconds.
fn timed(
    s: &Scenario,
    threads: Option<usize>,
) -> anyhow::Result<(robosync_records::RunOutput, EngineReport, f64)> {
    let start = Instant::now();
    let (out, report) = run_reported(s, &RunOptions { threads }, |_, _| {})?;
    Ok((out, report, start.elapsed().as_secs_f64()))
}

/// `robosync bench sim --safety`.
fn bench_safety(a: &BenchSimArgs) -> anyhow::Result<ExitCode> {
    let (plain, safe) = safety_pair(
        a.robots.unwrap_or(DEFAULT_FOLLOWERS),
        a.duration.unwrap_or(1.0),
    )?;
    let robots = plain.robots.len() as f64;
    let (mut p_out, _, mut p_s) = timed(&plain, a.threads)?;
    let (mut s_out, mut s_report, mut s_s) = timed(&safe, a.threads)?;
    for _ in 1..a.rounds {
        let (p, s) = (timed(&plain, a.threads)?, timed(&safe, a.threads)?);
        if p.2 < p_s {
            (p_out, _, p_s) = p;
        }
        if s.2 < s_s {
            (s_out, s_report, s_s) = s;
        }
    }
    let (p_rate, s_rate) = (
        robots * p_out.steps as f64 / p_s,
        robots * s_out.steps as f64 / s_s,
    );
    let report = s_out.safety.unwrap_or_default();
    let blocks = s_report.safe_blocks.unwrap_or_default();
    let summary = serde_json::json!({
        "robots": plain.robots.len(),
        "steps": p_out.steps,
        "robot_steps_per_s_without_filter": p_rate,
        "robot_steps_per_s_with_filter": s_rate,
        "ratio_with_over_without": s_rate / p_rate,
        "seconds_without_filter": p_s,
        "seconds_with_filter": s_s,
        "safety": report,
        "safe_blocks": {
            "held": blocks.held,
            "steps_held": blocks.steps_held,
            "replayed": blocks.replayed,
        },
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
        outln!(
            "blocks with the filter checked after them: {} held ({} of {} steps), {} run again step by step",
            blocks.held,
            blocks.steps_held,
            s_out.steps,
            blocks.replayed
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `robosync bench sim`: parse → measure → print.
pub fn bench_sim(a: BenchSimArgs) -> anyhow::Result<ExitCode> {
    if a.robots == Some(0) || a.duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        return Err(crate::ui::usage(
            "--robots must be ≥ 1 and --duration a positive number of seconds",
        ));
    }
    if a.safety {
        return bench_safety(&a);
    }
    let m = measure(bench_scenario(&a)?, a.threads, a.rounds)?;
    if a.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&super::sim_report::json(&m)?)?
        )?;
    } else {
        super::sim_report::print(&m)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `scenario` `rounds` times and keeps the fastest round (every round must give the
/// same metrics); memory is measured on the first.
fn measure(scenario: Scenario, threads: Option<usize>, rounds: u32) -> anyhow::Result<Measured> {
    let start_error_m = worst_start_error_m(&scenario)?;
    let rss_before = reset_peak_rss();
    let options = RunOptions { threads };
    let start = Instant::now();
    let (mut out, mut report) = run_reported(&scenario, &options, |_, _| {})?;
    let mut rounds_s = vec![start.elapsed().as_secs_f64()];
    let peak_rss = peak_rss_bytes();
    if let Some(nf) = &report.non_finite {
        anyhow::bail!(
            "{}: not timed: {}. Lower the gains or the step (step_s = {} s), or check the start states.",
            scenario.name,
            nf.describe(),
            scenario.step_s
        );
    }
    for _ in 1..rounds {
        let start = Instant::now();
        let (o, r) = run_reported(&scenario, &options, |_, _| {})?;
        let s = start.elapsed().as_secs_f64();
        // A deterministic run: every round computes the same metrics.
        anyhow::ensure!(
            o.metrics == out.metrics,
            "{}: round {} gave other metrics than round 1",
            scenario.name,
            rounds_s.len() + 1
        );
        if s < rounds_s.iter().copied().fold(f64::INFINITY, f64::min) {
            (out, report) = (o, r);
        }
        rounds_s.push(s);
    }
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    Ok(Measured {
        scenario,
        out,
        report,
        rounds_s,
        threads,
        start_error_m,
        peak_rss,
        rss_delta: rss_before.zip(peak_rss).map(|(b, p)| p.saturating_sub(b)),
    })
}

/// Resets the process's peak resident set to the current one (Linux `clear_refs`) and
/// returns the current resident set (`VmRSS`), bytes; `None` when either is unavailable.
fn reset_peak_rss() -> Option<u64> {
    std::fs::write("/proc/self/clear_refs", "5").ok()?;
    robosync_net::proc::vm_rss_bytes(std::process::id())
}

/// The process's peak resident set size (Linux `VmHWM`), bytes.
fn peak_rss_bytes() -> Option<u64> {
    robosync_net::proc::vm_hwm_bytes(std::process::id())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;
    use robosync_scenario::presets::START_DISPLACEMENT_M;

    #[test]
    fn the_grid_fleet_starts_every_follower_its_displacement_from_its_reference() {
        let s = grid_fleet(30, 1.0, &[]).unwrap();
        assert!((worst_start_error_m(&s).unwrap() - START_DISPLACEMENT_M).abs() < 1e-12);
    }

    #[test]
    fn set_overrides_reach_the_grid_fleet_but_not_its_robots() {
        for bad in ["fleet.followers=3", "robots.0.x_m=1"] {
            assert!(grid_fleet(5, 1.0, &[bad.into()]).is_err(), "{bad}");
        }
        let s = grid_fleet(5, 2.0, &["link.period_s=0.05".into()]).unwrap();
        assert_eq!(
            (s.link.period_s, s.duration_s, s.robots.len()),
            (0.05, 2.0, 6)
        );
        assert!(grid_fleet(5, 1.0, &["link.period_s=-1".into()]).is_err());
    }
}
