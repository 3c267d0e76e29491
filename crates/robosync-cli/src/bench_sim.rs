//! `robosync bench sim`: simulation throughput in robot-steps per second.

use anyhow::Context;
use clap::Args;
use robosync_scenario::Scenario;
use robosync_sim::engine::{run_reported, run_with, Integrator, RunOptions};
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
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100),
          conflicts_with = "safety")]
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

/// Distance between neighbouring slots of the grid fleet, m.
pub const GRID_SPACING_M: f64 = 0.5;

/// How far each follower of the grid fleet starts from its slot, m.
pub const START_DISPLACEMENT_M: f64 = 0.1;

/// The golden angle, rad: follower k starts displaced from its slot in direction k × this,
/// so neighbours start displaced in well-spread directions.
const GOLDEN_ANGLE_RAD: f64 = 2.399_963_229_728_653;

/// The grid slots of `n` followers around the leader at (0, 0), in units of the spacing:
/// square rings of growing size (Chebyshev distance 1, 2, …), each ring in row-major order,
/// so any `n` fills a square around the leader with at most its outer ring partly empty.
pub fn grid_slots(n: usize) -> Vec<[i64; 2]> {
    let mut slots = Vec::with_capacity(n);
    let mut ring = 1i64;
    while slots.len() < n {
        for row in -ring..=ring {
            let cols: Vec<i64> = if row.abs() == ring {
                (-ring..=ring).collect()
            } else {
                vec![-ring, ring]
            };
            for col in cols {
                if slots.len() < n {
                    slots.push([col, row]);
                }
            }
        }
        ring += 1;
    }
    slots
}

/// The default bench fleet: the paper preset with `duration_s` (the metrics' settling time
/// clipped to it, one recorded row at the start and one at the end), then `sets`, then
/// `followers` followers on [`grid_slots`] [`GRID_SPACING_M`] apart around the leader's start,
/// each follower's formation offset its slot and its start [`START_DISPLACEMENT_M`] from it,
/// with the leader's heading and ξ(0).
pub fn grid_fleet(followers: usize, duration_s: f64, sets: &[String]) -> anyhow::Result<Scenario> {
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
    let mut base = Scenario::paper();
    base.name = format!("bench-grid-{followers}");
    base.description = format!(
        "robosync bench sim: {followers} followers on a {GRID_SPACING_M} m grid around the leader, \
each tracking its own slot"
    );
    base.duration_s = duration_s;
    base.metrics.settle_s = base.metrics.settle_s.min(duration_s);
    base.output.record_period_s = duration_s;
    let bad = |e: robosync_scenario::ScenarioError| {
        crate::ui::usage(format!("in the bench fleet: {e}\nnothing was run."))
    };
    let mut tree = base.to_value().map_err(bad)?;
    for s in sets {
        robosync_scenario::apply_set(&mut tree, s).map_err(bad)?;
    }
    let mut s = Scenario::from_value(tree).map_err(bad)?;
    let leader = s.robots[s.leader_index()].clone();
    let mut robots = Vec::with_capacity(followers + 1);
    robots.push(leader.clone());
    for (k, [col, row]) in grid_slots(followers).into_iter().enumerate() {
        let slot = [GRID_SPACING_M * col as f64, GRID_SPACING_M * row as f64];
        let angle = (k + 1) as f64 * GOLDEN_ANGLE_RAD;
        robots.push(robosync_scenario::RobotConfig {
            id: format!("f{}", k + 1),
            role: robosync_scenario::Role::Follower,
            x_m: leader.x_m + slot[0] + START_DISPLACEMENT_M * angle.cos(),
            y_m: leader.y_m + slot[1] + START_DISPLACEMENT_M * angle.sin(),
            offset_m: [leader.offset_m[0] + slot[0], leader.offset_m[1] + slot[1]],
            gains: None,
            wrong_key_relative: None,
            ..leader.clone()
        });
    }
    s.robots = robots;
    s.fleet = None;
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
    let (plain, safe) = safety_pair(
        a.robots.unwrap_or(DEFAULT_FOLLOWERS),
        a.duration.unwrap_or(1.0),
    )?;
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

/// A path's description for a person, e.g. "vector kernel (avx2), whole blocks".
fn describe_path(i: &Integrator) -> String {
    match i {
        Integrator::Vector {
            instruction_set,
            blocked,
        } => format!(
            "vector kernel ({}), {}",
            instruction_set.name(),
            if *blocked {
                "whole blocks between frames"
            } else {
                "one step at a time"
            }
        ),
        Integrator::ScalarRealism => "scalar path through the [realism] model".into(),
        Integrator::VectorRealism {
            instruction_set,
            blocked,
        } => format!(
            "[realism] model over packs ({}), {}",
            instruction_set.name(),
            if *blocked {
                "whole blocks between frames"
            } else {
                "one step at a time"
            }
        ),
        Integrator::ScalarSafety => "scalar RK4 through the [safety] filter".into(),
        _ => "scalar RK4".into(),
    }
}

/// `robosync bench sim`.
pub fn bench_sim(a: BenchSimArgs) -> anyhow::Result<ExitCode> {
    if a.robots == Some(0) || a.duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        return Err(crate::ui::usage(
            "--robots must be ≥ 1 and --duration a positive number of seconds",
        ));
    }
    if a.safety {
        return bench_safety(&a);
    }
    let scenario = bench_scenario(&a)?;
    let robots = scenario.robots.len();
    let start_error = worst_start_error_m(&scenario)?;
    let rss_before = reset_peak_rss();
    let options = RunOptions { threads: a.threads };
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
    for _ in 1..a.rounds {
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
    let seconds = rounds_s.iter().copied().fold(f64::INFINITY, f64::min);
    let robot_steps = robots as f64 * out.steps as f64;
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let leader = scenario.leader_index();
    let worst = out
        .metrics
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != leader)
        .map(|(_, m)| m.errors.error_final_m)
        .fold(0.0, f64::max);
    let leader_final = out.metrics[leader].errors.error_final_m;
    let rss_delta = rss_before.zip(peak_rss).map(|(b, p)| p.saturating_sub(b));
    let vector_isa = report.paths.iter().find_map(|p| match p.integrator {
        Integrator::Vector {
            instruction_set, ..
        }
        | Integrator::VectorRealism {
            instruction_set, ..
        } => Some(instruction_set.name()),
        _ => None,
    });
    let paths: Vec<serde_json::Value> = report
        .paths
        .iter()
        .map(|p| {
            let (isa, blocked) = match p.integrator {
                Integrator::Vector {
                    instruction_set,
                    blocked,
                } => (Some(instruction_set.name()), Some(blocked)),
                Integrator::VectorRealism {
                    instruction_set,
                    blocked,
                } => (Some(instruction_set.name()), Some(blocked)),
                _ => (None, None),
            };
            serde_json::json!({
                "role": p.role,
                "robots": p.robots,
                "integrator": p.integrator.name(),
                "vector": p.integrator.is_vector(),
                "instruction_set": isa,
                "blocked": blocked,
            })
        })
        .collect();
    let summary = serde_json::json!({
        "scenario": scenario.name,
        "robots": robots,
        "steps": out.steps,
        "seconds": seconds,
        "rounds_s": rounds_s,
        "robot_steps_per_s": robot_steps / seconds,
        "setup_s": report.phases.setup_s,
        "steps_s": report.phases.steps_s,
        "finish_s": report.phases.finish_s,
        "loop_robot_steps_per_s": robot_steps / report.phases.steps_s,
        "threads": threads,
        "paths": paths,
        "instruction_set": vector_isa,
        "packs": report.packs,
        "frames_sent": out.link.frames_sent,
        "cipher": serde_json::to_value(scenario.link.cipher)?,
        "worst_follower_start_error_m": start_error,
        "worst_follower_final_error_m": worst,
        "leader_final_error_m": leader_final,
        "simulated_s": scenario.duration_s,
        "state_bytes_per_robot": out.memory.state_bytes_per_robot(),
        "series_bytes": out.memory.series_bytes,
        "peak_rss_bytes": peak_rss,
        "peak_rss_delta_bytes": rss_delta,
        "peak_rss_delta_bytes_per_robot": rss_delta.map(|d| d as f64 / robots as f64),
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let of_rounds = if rounds_s.len() > 1 {
        let each: Vec<String> = rounds_s.iter().map(|s| format!("{s:.3}")).collect();
        format!(
            " (the fastest of {} rounds: {} s)",
            rounds_s.len(),
            each.join(", ")
        )
    } else {
        String::new()
    };
    outln!(
        "{}: {robots} robots × {} steps in {seconds:.3} s{of_rounds} on {threads} threads: {:.3e} robot-steps/s",
        scenario.name,
        out.steps,
        robot_steps / seconds
    )?;
    for p in &report.paths {
        let who = match (p.role, p.robots) {
            ("leader", _) => "the leader".to_string(),
            (_, 1) => "1 follower".to_string(),
            (_, n) => format!("{n} followers"),
        };
        outln!("path: {who}: {}", describe_path(&p.integrator))?;
    }
    let ph = report.phases;
    outln!(
        "time: setup {:.3} s, step loop {:.3} s ({:.3e} robot-steps/s), metrics and output {:.3} s",
        ph.setup_s,
        ph.steps_s,
        robot_steps / ph.steps_s,
        ph.finish_s
    )?;
    outln!(
        "tracking: worst follower error {start_error:.4} m at t = 0 s, {worst:.4} m at t = {} s \
(leader {leader_final:.2e} m from its path)",
        scenario.duration_s
    )?;
    outln!(
        "memory: {:.0} bytes of integration state per robot (the engine's packs, frames and \
offsets / robots); {}",
        out.memory.state_bytes_per_robot(),
        rss_delta
            .map(|b| format!(
                "the resident set grew by {:.1} MiB during the run ({:.0} bytes per robot, \
measured: peak minus the resident set before, metrics and series included)",
                b as f64 / 1048576.0,
                b as f64 / robots as f64
            ))
            .unwrap_or_else(|| "resident set not measured (no /proc on this system)".into())
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Resets the process's peak resident set to the current one (Linux `clear_refs`) and
/// returns the current resident set (`VmRSS`), bytes; `None` when either is unavailable.
fn reset_peak_rss() -> Option<u64> {
    std::fs::write("/proc/self/clear_refs", "5").ok()?;
    proc_status_bytes("VmRSS:")
}

/// The process's peak resident set size (Linux `VmHWM`), bytes.
fn peak_rss_bytes() -> Option<u64> {
    proc_status_bytes("VmHWM:")
}

/// A `kB` field of `/proc/self/status`, bytes.
fn proc_status_bytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    #[test]
    fn grid_slots_fill_square_rings_around_the_leader() {
        let s = grid_slots(24);
        let mut unique = s.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 24, "every slot once");
        // 24 = the 5 × 5 square without its centre, the inner ring first.
        assert!(s
            .iter()
            .all(|&[c, r]| c.abs() <= 2 && r.abs() <= 2 && [c, r] != [0, 0]));
        assert!(s[..8].iter().all(|&[c, r]| c.abs().max(r.abs()) == 1));
        assert_eq!(grid_slots(3), vec![[-1, -1], [0, -1], [1, -1]]);
        assert_eq!(grid_slots(1_000_000).len(), 1_000_000);
    }

    #[test]
    fn every_grid_follower_tracks_its_own_slot_from_near_it() {
        let s = grid_fleet(30, 1.0, &[]).unwrap();
        assert_eq!(s.robots.len(), 31);
        let leader = &s.robots[s.leader_index()];
        assert_eq!(leader.offset_m, [0.0, 0.0]);
        let mut slots: Vec<[i64; 2]> = Vec::new();
        for r in s.robots.iter().filter(|r| r.id != leader.id) {
            let target = [leader.x_m + r.offset_m[0], leader.y_m + r.offset_m[1]];
            let d = (r.x_m - target[0]).hypot(r.y_m - target[1]);
            assert!((d - START_DISPLACEMENT_M).abs() < 1e-12, "{}: {d}", r.id);
            let slot = r.offset_m.map(|o| (o / GRID_SPACING_M).round() as i64);
            assert_eq!(slot.map(|k| k as f64 * GRID_SPACING_M), r.offset_m);
            slots.push(slot);
        }
        slots.sort_unstable();
        slots.dedup();
        assert_eq!(slots.len(), 30, "no two followers share a slot");
        // Starts 0.1 m off slots 0.5 m apart: no two robots closer than 0.3 m.
        for (i, a) in s.robots.iter().enumerate() {
            for b in &s.robots[i + 1..] {
                assert!((a.x_m - b.x_m).hypot(a.y_m - b.y_m) >= 0.3 - 1e-12);
            }
        }
        assert!((worst_start_error_m(&s).unwrap() - START_DISPLACEMENT_M).abs() < 1e-12);
    }

    #[test]
    fn set_overrides_reach_the_grid_fleet_but_not_its_robots() {
        let s = grid_fleet(5, 2.0, &["link.period_s=0.05".into()]).unwrap();
        assert_eq!(s.link.period_s, 0.05);
        assert_eq!(s.duration_s, 2.0);
        for bad in ["fleet.followers=3", "robots.0.x_m=1"] {
            assert!(grid_fleet(5, 1.0, &[bad.into()]).is_err(), "{bad}");
        }
    }
}
