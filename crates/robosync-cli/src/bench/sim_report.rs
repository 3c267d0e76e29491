//! What `robosync bench sim` prints: the JSON summary and the lines for a person, from one
//! [`Measured`] run (measured by sim.rs).

use robosync_scenario::Scenario;
use robosync_sim::engine::{EngineReport, Integrator};

/// What one `robosync bench sim` measured (the fastest round's output and report).
pub(super) struct Measured {
    /// The scenario timed.
    pub scenario: Scenario,
    /// The fastest round's output.
    pub out: robosync_records::RunOutput,
    /// The fastest round's engine report (paths, phases, packs).
    pub report: EngineReport,
    /// Every round's wall time, s.
    pub rounds_s: Vec<f64>,
    /// Worker threads.
    pub threads: usize,
    /// The worst follower's distance from its reference at the start, m.
    pub start_error_m: f64,
    /// Peak resident set after the first round, bytes.
    pub peak_rss: Option<u64>,
    /// How much the resident set grew during the first round, bytes.
    pub rss_delta: Option<u64>,
}

impl Measured {
    /// The fastest round's wall time, s.
    pub fn seconds(&self) -> f64 {
        self.rounds_s.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Robots × steps.
    pub fn robot_steps(&self) -> f64 {
        self.scenario.robots.len() as f64 * self.out.steps as f64
    }
}

/// The summary of `--json`.
pub(super) fn json(m: &Measured) -> anyhow::Result<serde_json::Value> {
    let (scenario, out, report) = (&m.scenario, &m.out, &m.report);
    let robots = scenario.robots.len();
    let (seconds, robot_steps) = (m.seconds(), m.robot_steps());
    let (worst, leader_final) = final_errors(m);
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
                }
                | Integrator::VectorRealism {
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
    Ok(serde_json::json!({
        "scenario": scenario.name,
        "robots": robots,
        "steps": out.steps,
        "seconds": seconds,
        "rounds_s": m.rounds_s,
        "robot_steps_per_s": robot_steps / seconds,
        "setup_s": report.phases.setup_s,
        "steps_s": report.phases.steps_s,
        "finish_s": report.phases.finish_s,
        "loop_robot_steps_per_s": robot_steps / report.phases.steps_s,
        "threads": m.threads,
        "paths": paths,
        "instruction_set": vector_isa,
        "packs": report.packs,
        "safe_blocks": report.safe_blocks.map(|b| serde_json::json!({
            "held": b.held,
            "steps_held": b.steps_held,
            "replayed": b.replayed,
        })),
        "frames_sent": out.link.frames_sent,
        "cipher": serde_json::to_value(scenario.link.cipher)?,
        "worst_follower_start_error_m": m.start_error_m,
        "worst_follower_final_error_m": worst,
        "leader_final_error_m": leader_final,
        "simulated_s": scenario.duration_s,
        "state_bytes_per_robot": out.memory.state_bytes_per_robot(),
        "series_bytes": out.memory.series_bytes,
        "peak_rss_bytes": m.peak_rss,
        "peak_rss_delta_bytes": m.rss_delta,
        "peak_rss_delta_bytes_per_robot": m.rss_delta.map(|d| d as f64 / robots as f64),
    }))
}

/// The worst follower's final error and the leader's, m.
fn final_errors(m: &Measured) -> (f64, f64) {
    let leader = m.scenario.leader_index();
    let worst = m
        .out
        .metrics
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != leader)
        .map(|(_, m)| m.errors.error_final_m)
        .fold(0.0, f64::max);
    (worst, m.out.metrics[leader].errors.error_final_m)
}

/// The lines for a person: throughput, each path, the phases, tracking and memory.
pub(super) fn print(m: &Measured) -> anyhow::Result<()> {
    let (scenario, out, report) = (&m.scenario, &m.out, &m.report);
    let robots = scenario.robots.len();
    let (seconds, robot_steps) = (m.seconds(), m.robot_steps());
    let (worst, leader_final) = final_errors(m);
    let start_error = m.start_error_m;
    let threads = m.threads;
    let rounds_s = &m.rounds_s;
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
    if let Some(b) = report.safe_blocks {
        outln!(
            "blocks with the filter checked after them: {} held ({} of {} steps), {} run again step by step",
            b.held,
            b.steps_held,
            out.steps,
            b.replayed
        )?;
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
        m.rss_delta
            .map(|b| format!(
                "the resident set grew by {:.1} MiB during the run ({:.0} bytes per robot, \
measured: peak minus the resident set before, metrics and series included)",
                b as f64 / 1048576.0,
                b as f64 / robots as f64
            ))
            .unwrap_or_else(|| "resident set not measured (no /proc on this system)".into())
    )?;
    Ok(())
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
        Integrator::VectorSafety { instruction_set } => format!(
            "[safety] filter over packs ({}), in blocks checked after them where the run allows, else one step at a time",
            instruction_set.name()
        ),
        _ => "scalar RK4".into(),
    }
}
