//! Running a fault schedule on the processes of a [`Fleet`]: each fault at its simulated
//! time, every node's resident set sampled, and the records of all the processes gathered
//! (one robot's processes spliced into one record for the run folder).

use super::schedule::{Action, Fault, FaultSchedule, STARVE_PERIOD_S};
use crate::clock::unix_ns;
use crate::fleet::{read_node_record, signal, Fleet, FleetError, FleetPlan, Sig};
use crate::merge::merge_records;
use crate::node::NodeRecord;
use crate::WaitEnd;
use robosync_records::RobotSeries;
use robosync_scenario::Scenario;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// How often the run looks at its clock, its faults and its nodes.
const TICK: Duration = Duration::from_millis(5);
/// How often each node's resident set is read, wall clock.
const MEMORY_EVERY: Duration = Duration::from_millis(250);

/// A fault as it was carried out.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Executed {
    /// The fault of the schedule.
    #[serde(flatten)]
    pub fault: Fault,
    /// Simulated time it was carried out, s.
    pub t_s: f64,
    /// The pid it was done to (for a restart: the new process's).
    pub pid: u32,
}

/// One process the run started: which robot, its pid, and its resident-set samples.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProcessLog {
    /// The robot id.
    pub id: String,
    /// Its position in the plan's nodes.
    pub pos: usize,
    /// The pid.
    pub pid: u32,
    /// Killed by a fault.
    pub killed: bool,
    /// (simulated time s, VmRSS KiB) samples.
    pub memory: Vec<(f64, u64)>,
}

/// What a fault run did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FaultLog {
    /// The faults, as carried out.
    pub executed: Vec<Executed>,
    /// Every process, in start order (the order of the fleet's records).
    pub processes: Vec<ProcessLog>,
}

/// A starvation under way: the process is frozen for all but `share` of every period.
struct Starving {
    pid: u32,
    until_s: f64,
    share: f64,
    frozen: bool,
}

/// Runs `schedule` on the nodes of `fleet` (started from `plan` with the node binary
/// `exe`) until every node has exited, a node failed on its own, `stop` is set or the
/// deadline passed. Killed processes are taken out of the fleet's running ones; a frozen
/// one is let run again before this returns.
pub fn run_faults(
    fleet: &mut Fleet,
    plan: &FleetPlan,
    exe: &Path,
    schedule: &FaultSchedule,
    stop: &AtomicBool,
) -> Result<(WaitEnd, FaultLog), FleetError> {
    let time_scale = plan.time_scale();

    let origin = fleet.origin_unix_ns;
    let sim_now = || (unix_ns() as f64 - origin as f64) / 1e9 * time_scale;
    let mut log = FaultLog {
        executed: Vec::new(),
        processes: fleet
            .children
            .iter()
            .enumerate()
            .map(|(pos, (id, c))| ProcessLog {
                id: id.clone(),
                pos,
                pid: c.id(),
                killed: false,
                memory: Vec::new(),
            })
            .collect(),
    };
    let mut next = 0;
    let mut starving: Vec<Starving> = Vec::new();
    let mut frozen: Vec<u32> = Vec::new();
    let mut sampled = Instant::now() - MEMORY_EVERY;
    let wall0 = Instant::now();
    let end = loop {
        let now = sim_now();
        while next < schedule.faults.len() && schedule.faults[next].at_s <= now {
            let f = &schedule.faults[next];
            let pid = carry_out(fleet, plan, exe, f, &mut log, &mut frozen)?;
            if f.action == Action::Starve {
                starving.push(Starving {
                    pid,
                    until_s: f.at_s + f.for_s.unwrap_or(0.0),
                    share: f.cpu_share.unwrap_or(0.2),
                    frozen: false,
                });
            }
            log.executed.push(Executed {
                fault: f.clone(),
                t_s: now,
                pid,
            });
            next += 1;
        }
        duty_cycle(&mut starving, now, wall0.elapsed().as_secs_f64());
        if sampled.elapsed() >= MEMORY_EVERY {
            sampled = Instant::now();
            sample_memory(&mut log, now);
        }
        if let Some(end) = fleet.ended(stop) {
            break end;
        }
        std::thread::sleep(TICK);
    };
    for s in &mut starving {
        s.until_s = f64::NEG_INFINITY;
    }
    duty_cycle(&mut starving, f64::INFINITY, 0.0);
    for pid in frozen {
        signal(pid, Sig::Cont);
    }
    Ok((end, log))
}

/// Carries out fault `f`; returns the pid it was done to.
fn carry_out(
    fleet: &mut Fleet,
    plan: &FleetPlan,
    exe: &Path,
    f: &Fault,
    log: &mut FaultLog,
    frozen: &mut Vec<u32>,
) -> Result<u32, FleetError> {
    let running = fleet.children.iter().position(|(id, _)| *id == f.node);
    let pid = running.map(|i| fleet.children[i].1.id()).unwrap_or(0);
    match f.action {
        Action::Kill => {
            if let Some(i) = running {
                fleet.kill_node(i);
                frozen.retain(|p| *p != pid);
                if let Some(p) = log.processes.iter_mut().rev().find(|p| p.pid == pid) {
                    p.killed = true;
                }
            }
            Ok(pid)
        }
        Action::Restart => {
            let pos = plan
                .nodes
                .iter()
                .position(|n| n.id == f.node)
                .unwrap_or_default();
            let generation = log.processes.iter().filter(|p| p.pos == pos).count();
            let mut node = plan.nodes[pos].clone();
            let work = node
                .record
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default();
            node.record = work.join(format!("node-{}-{generation}.json", node.index));
            node.mcap = work.join(format!("node-{}-{generation}.mcap", node.index));
            let mut again = plan.clone();
            again.nodes[pos] = node.clone();
            let args = again.node_args(pos, fleet.origin_unix_ns);
            let pid = fleet.start_node(exe, &node, args, false)?;
            log.processes.push(ProcessLog {
                id: node.id.clone(),
                pos,
                pid,
                killed: false,
                memory: Vec::new(),
            });
            Ok(pid)
        }
        Action::Stop => {
            signal(pid, Sig::Stop);
            frozen.push(pid);
            Ok(pid)
        }
        Action::Cont => {
            signal(pid, Sig::Cont);
            frozen.retain(|p| *p != pid);
            Ok(pid)
        }
        Action::Starve => Ok(pid),
    }
}

/// Freezes each starving process for `1 - share` of every [`STARVE_PERIOD_S`] of wall time
/// and lets it run for the rest; one whose starvation ended runs again.
fn duty_cycle(starving: &mut Vec<Starving>, now_s: f64, wall_s: f64) {
    let phase = (wall_s % STARVE_PERIOD_S) / STARVE_PERIOD_S;
    for s in starving.iter_mut() {
        let freeze = now_s < s.until_s && phase < 1.0 - s.share;
        if freeze != s.frozen {
            signal(s.pid, if freeze { Sig::Stop } else { Sig::Cont });
            s.frozen = freeze;
        }
    }
    starving.retain(|s| now_s < s.until_s || s.frozen);
}

/// VmRSS of every process not killed, KiB, from /proc/PID/status (Linux; nothing elsewhere).
fn sample_memory(log: &mut FaultLog, now_s: f64) {
    for p in log.processes.iter_mut().filter(|p| !p.killed) {
        if let Some(bytes) = crate::proc::vm_rss_bytes(p.pid) {
            p.memory.push((now_s, bytes / 1024));
        }
    }
}

/// What [`gather`] returns: every process's record with whether it came from its flight
/// recording, one record per robot for the run folder, and the run folder's output.
pub type Gathered = (
    Vec<(NodeRecord, bool)>,
    Vec<NodeRecord>,
    robosync_records::RunOutput,
);

/// Every process's record (`(record, from its flight recording)`, in start order) and one
/// record per robot for the run folder: the rows of a robot's processes one after the
/// other, the rows no process of it recorded (between a kill and the restart's first row)
/// holding its last row, stopped; counters and traces of its newest process.
pub fn gather(fleet: &Fleet, scenario: &Scenario, log: &FaultLog) -> Result<Gathered, FleetError> {
    let mut all: Vec<(NodeRecord, bool)> = Vec::new();
    for (k, (r, m)) in fleet.records.iter().enumerate() {
        let killed = log.processes.get(k).filter(|p| p.killed);
        match (read_node_record(scenario, r, m), killed) {
            (Ok(rec), _) => all.push(rec),
            // Killed before its first chunk: no rows; the robot's next process has them.
            (Err(_), Some(p)) => all.push((
                NodeRecord {
                    id: p.id.clone(),
                    index: plan_index(scenario, &p.id),
                    stop_reason: "died".into(),
                    ..Default::default()
                },
                true,
            )),
            (Err(e), None) => return Err(e),
        }
    }
    let mut robots: Vec<NodeRecord> = Vec::new();
    for (rec, _) in &all {
        match robots.iter_mut().find(|r| r.index == rec.index) {
            Some(r) => splice(r, rec),
            None => robots.push(rec.clone()),
        }
    }
    let output = merge_records(scenario, &robots)?;
    Ok((all, robots, output))
}

/// The index of robot `id` in the scenario (0 when it is none).
fn plan_index(scenario: &Scenario, id: &str) -> usize {
    scenario
        .robots
        .iter()
        .position(|r| r.id == id)
        .unwrap_or_default()
}

/// `then`'s rows after `into`'s (cut where `then` starts; a gap filled with `into`'s last
/// row, stopped), and `then`'s counters and traces.
pub fn splice(into: &mut NodeRecord, then: &NodeRecord) {
    let mut s = std::mem::take(&mut into.series);
    let keep = then.first_row.saturating_sub(into.first_row) as usize;
    let len = s.t_s.len();
    if keep < len {
        s.t_s.truncate(keep);
        s.stopped.truncate(keep);
        for c in s.robot.columns_mut() {
            c.truncate(keep);
        }
    } else if let Some(last) = len.checked_sub(1) {
        let period = if len >= 2 {
            s.t_s[last] - s.t_s[last - 1]
        } else {
            0.0
        };
        for k in 1..=(keep - len) {
            s.t_s.push(s.t_s[last] + period * k as f64);
            s.stopped.push(true);
            for (c, name) in s.robot.columns_mut().into_iter().zip(RobotSeries::COLUMNS) {
                // A dead robot commands nothing; it stands where it was.
                let v = match name {
                    "nu_mps" | "omega_radps" => 0.0,
                    _ => c.get(last).copied().unwrap_or(f64::NAN),
                };
                c.push(v);
            }
        }
    }
    let first_row = if s.t_s.is_empty() {
        then.first_row
    } else {
        into.first_row
    };
    s.t_s.extend_from_slice(&then.series.t_s);
    s.stopped.extend_from_slice(&then.series.stopped);
    for (c, from) in s
        .robot
        .columns_mut()
        .into_iter()
        .zip(then.series.robot.columns())
    {
        c.extend_from_slice(from);
    }
    *into = NodeRecord {
        first_row,
        series: s,
        ..then.clone()
    };
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    fn rows(first_row: u64, n: usize, stopped: bool) -> NodeRecord {
        let mut r = NodeRecord {
            id: "f1".into(),
            index: 1,
            first_row,
            ..Default::default()
        };
        for k in 0..n {
            r.series.t_s.push((first_row + k as u64) as f64 * 0.01);
            r.series.stopped.push(stopped);
            for c in r.series.robot.columns_mut() {
                c.push(1.0);
            }
        }
        r
    }

    #[test]
    fn a_restarted_process_s_rows_follow_the_killed_one_s_with_the_gap_held_and_stopped() {
        let mut into = rows(0, 100, false);
        let mut then = rows(150, 50, false);
        then.stats.steps = 7;
        splice(&mut into, &then);
        assert_eq!(into.first_row, 0);
        assert_eq!(into.series.t_s.len(), 200);
        assert!((into.series.t_s[120] - 1.2).abs() < 1e-9);
        assert!(into.series.stopped[100..150].iter().all(|s| *s));
        assert!(!into.series.stopped[150]);
        assert_eq!(into.series.robot.nu_mps[120], 0.0);
        assert_eq!(into.series.robot.x_m[120], 1.0);
        assert_eq!(into.stats.steps, 7);
        // A process that left no rows: the next one's rows alone.
        let mut empty = rows(0, 0, false);
        splice(&mut empty, &then);
        assert_eq!((empty.first_row, empty.series.t_s.len()), (150, 50));
    }
}
