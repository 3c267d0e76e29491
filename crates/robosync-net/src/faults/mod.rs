//! Fault schedules (`robosync fleet SCENARIO --faults FILE.toml`): a fleet's processes
//! killed and restarted, frozen (SIGSTOP) and let run again (SIGCONT), starved of CPU, at
//! stated simulated times, and the invariants the fleet must keep through all of it,
//! checked on the records the processes left.
//!
//! * [`schedule`]: the file, checked against the scenario (each error names the fault, the
//!   field and the fix).
//! * [`run`]: the faults carried out on the processes of a [`crate::Fleet`], every
//!   process's resident set sampled from `/proc/PID/status`, the records gathered.
//! * [`check`]: the invariants, each a [`check::Verdict`] with its bound and its measured
//!   figure; [`FaultReport`] is what `faults.json` and `faults.md` hold.
//!
//! CPU starvation is duty-cycled SIGSTOP/SIGCONT (frozen for `1 - cpu_share` of every
//! 50 ms): the share the node gets is then the stated one whatever else the machine runs.
//! A niced competitor pinned to the node's CPU would not do that: a nice-19 competitor
//! takes a few per cent of a CPU from a nice-0 node, raising the competitor's priority
//! needs privileges, and the node's threads (its Zenoh runtime among them) move to the
//! other CPUs unless the node itself is pinned, which changes the node under test.

pub mod check;
pub mod run;
pub mod schedule;

pub use check::{check, Bounds, Process, Recovery, Verdict};
pub use run::{gather, run_faults, splice, Executed, FaultLog, ProcessLog};
pub use schedule::{Action, Fault, FaultSchedule, ScheduleError};

use crate::node::NodeRecord;
use robosync_records::RunOutput;
use robosync_scenario::{Role, Scenario};
use serde::Serialize;

/// The tolerance the simulator's safety tests allow below the radius: the filter keeps the
/// points ahead apart, so centres can come 2·look-ahead closer, plus 1 cm.
pub fn safety_bound_m(scenario: &Scenario) -> Option<f64> {
    let s = scenario.safety.as_ref()?;
    Some(s.radius_m - (2.0 * s.look_ahead_m + 0.01))
}

/// What `faults.json` holds: the schedule, what was done when, each process, each
/// invariant's verdict.
#[derive(Clone, Debug, Serialize)]
pub struct FaultReport {
    /// The schedule as loaded.
    pub schedule: FaultSchedule,
    /// The faults as carried out.
    pub executed: Vec<Executed>,
    /// The recoveries the tracking invariant measured from.
    pub recoveries: Vec<Recovery>,
    /// Every process: robot, pid, rows, whether it was killed.
    pub processes: Vec<ProcessLine>,
    /// The invariants.
    pub verdicts: Vec<Verdict>,
}

/// One process of the run, for the report.
#[derive(Clone, Debug, Serialize)]
pub struct ProcessLine {
    /// The robot id.
    pub id: String,
    /// Its pid.
    pub pid: u32,
    /// Simulated time of its first and last recorded row, s.
    pub rows_s: Option<(f64, f64)>,
    /// Killed by a fault (its record rebuilt from its flight recording).
    pub killed: bool,
}

impl FaultReport {
    /// The report of a fault run: `records` are every process's (record, rebuilt from its
    /// flight recording), in the order of `log.processes`.
    pub fn new(
        scenario: &Scenario,
        schedule: &FaultSchedule,
        log: &FaultLog,
        records: &[(NodeRecord, bool)],
        output: &RunOutput,
        clock: (u64, f64),
    ) -> Self {
        let processes: Vec<Process> = records
            .iter()
            .zip(&log.processes)
            .map(|((rec, flight), p)| Process {
                record: rec.clone(),
                follower: scenario.robots[rec.index].role == Role::Follower,
                from_flight: *flight,
                memory: p.memory.clone(),
            })
            .collect();
        let recoveries = recoveries(scenario, log, records);
        let bounds = Bounds {
            timeout_s: scenario.link.timeout_s,
            slack_s: schedule.slack_s,
            recovery_s: schedule.recovery_s,
            memory_growth_kib: schedule.memory_growth_kib,
            origin_unix_ns: clock.0,
            time_scale: clock.1,
            memory_warmup_s: 2.0,
        };
        let safety = output
            .safety
            .as_ref()
            .filter(|s| s.filter)
            .zip(safety_bound_m(scenario));
        let verdicts = check(&processes, &recoveries, &bounds, safety);
        let lines = records
            .iter()
            .zip(&log.processes)
            .map(|((rec, _), p)| ProcessLine {
                id: p.id.clone(),
                pid: p.pid,
                rows_s: rec
                    .series
                    .t_s
                    .first()
                    .copied()
                    .zip(rec.series.t_s.last().copied()),
                killed: p.killed,
            })
            .collect();
        Self {
            schedule: schedule.clone(),
            executed: log.executed.clone(),
            recoveries,
            processes: lines,
            verdicts,
        }
    }

    /// Whether every invariant that was measured held.
    pub fn passed(&self) -> bool {
        self.verdicts.iter().all(|v| v.pass != Some(false))
    }

    /// The faults and the invariants as Markdown tables (`faults.md`).
    pub fn markdown(&self) -> String {
        let mut s = String::from("| t (s) | fault | node | pid |\n|---:|---|---|---:|\n");
        for e in &self.executed {
            let extra = match e.fault.action {
                Action::Starve => format!(
                    " for {} s at {:.0} % CPU",
                    e.fault.for_s.unwrap_or(0.0),
                    100.0 * e.fault.cpu_share.unwrap_or(0.2)
                ),
                _ => String::new(),
            };
            s += &format!(
                "| {:.2} | {}{extra} | {} | {} |\n",
                e.t_s,
                e.fault.action.name(),
                e.fault.node,
                e.pid
            );
        }
        s += "\n| invariant | bound | measured | result |\n|---|---|---|---|\n";
        for v in &self.verdicts {
            let result = match v.pass {
                Some(true) => "pass",
                Some(false) => "FAIL",
                None => "not measured",
            };
            s += &format!(
                "| {} | {} | {} | {result} |\n",
                v.invariant, v.bound, v.measured
            );
        }
        s
    }

    /// The verdicts' details, a line each (what the human summary prints).
    pub fn detail_lines(&self) -> Vec<String> {
        self.verdicts
            .iter()
            .flat_map(|v| {
                v.details
                    .iter()
                    .map(move |d| format!("{}: {d}", short(&v.invariant)))
            })
            .collect()
    }
}

/// The invariant's first words, for a detail line.
fn short(invariant: &str) -> String {
    invariant
        .split_whitespace()
        .take(4)
        .collect::<Vec<_>>()
        .join(" ")
}

/// The recoveries of the executed faults: a restart at its new process's first recorded row
/// (its first step), a `cont` when it was sent, a starvation at its end; each concerns the
/// node itself if it is a follower and the followers that listen to it.
pub fn recoveries(
    scenario: &Scenario,
    log: &FaultLog,
    records: &[(NodeRecord, bool)],
) -> Vec<Recovery> {
    let graph = robosync_scenario::graph_of(scenario).ok();
    let concerned = |id: &str| -> Vec<String> {
        let Some(i) = scenario.robots.iter().position(|r| r.id == id) else {
            return Vec::new();
        };
        let mut v = Vec::new();
        if scenario.robots[i].role == Role::Follower {
            v.push(id.to_string());
        }
        if let Some(g) = &graph {
            for &j in g.out_neighbors(i) {
                if scenario.robots[j].role == Role::Follower && j != i {
                    v.push(scenario.robots[j].id.clone());
                }
            }
        }
        v
    };
    let mut out = Vec::new();
    for e in &log.executed {
        let (label, at_s) = match e.fault.action {
            Action::Restart => {
                let first = log
                    .processes
                    .iter()
                    .position(|p| p.pid == e.pid)
                    .and_then(|k| records.get(k))
                    .and_then(|(r, _)| r.series.t_s.first().copied());
                match first {
                    Some(t) => (
                        format!(
                            "{} restarted (spawned at t = {:.2} s, first step)",
                            e.fault.node, e.t_s
                        ),
                        t,
                    ),
                    None => continue,
                }
            }
            Action::Cont => (format!("{} cont", e.fault.node), e.t_s),
            Action::Starve => (
                format!("{} starvation ended", e.fault.node),
                e.t_s + e.fault.for_s.unwrap_or(0.0),
            ),
            Action::Kill | Action::Stop => continue,
        };
        out.push(Recovery {
            label,
            at_s,
            followers: concerned(&e.fault.node),
        });
    }
    out
}
