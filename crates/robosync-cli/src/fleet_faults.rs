//! `robosync fleet --faults FILE.toml`: the fleet's processes through a fault schedule
//! (robosync_net::faults), and faults.json and faults.md in the run folder.

use crate::ui::usage;
use robosync_net::faults::{self, FaultLog, FaultReport, FaultSchedule};
use robosync_net::fleet::DiedNode;
use robosync_net::{Fleet, FleetPlan, FleetResults, WaitEnd};
use robosync_scenario::Scenario;
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// The schedule of `--faults`, checked against the scenario and the other flags (exit
/// status 2 when it cannot run).
pub fn load(path: &Path, scenario: &Scenario, live: bool) -> anyhow::Result<FaultSchedule> {
    if live {
        return Err(usage(
            "--faults with --live: a restarted node would have no live feed; drop one of them",
        ));
    }
    if scenario.plant.is_physics() {
        return Err(usage(
            "--faults with a physics plant ([plant] kind = \"mujoco\"): the physics process \
             keeps each robot's body and a restarted node would not find it; use a kinematic \
             scenario",
        ));
    }
    FaultSchedule::load(path, scenario).map_err(usage)
}

/// Runs the schedule on the started fleet until it ends (see `faults::run_faults`).
pub fn wait(
    nodes: &mut Fleet,
    plan: &FleetPlan,
    exe: &Path,
    schedule: &FaultSchedule,
    stop: &AtomicBool,
) -> anyhow::Result<(WaitEnd, FaultLog)> {
    Ok(faults::run_faults(nodes, plan, exe, schedule, stop)?)
}

/// Every process's record, one per robot for the run folder, and the fault report.
pub fn gather(
    nodes: &Fleet,
    scenario: &Scenario,
    schedule: &FaultSchedule,
    log: &FaultLog,
    clock: (u64, f64),
) -> anyhow::Result<(FleetResults, FaultReport)> {
    let (all, records, output) = faults::gather(nodes, scenario, log)?;
    let report = FaultReport::new(scenario, schedule, log, &all, &output, clock);
    // A robot died when its newest process left only its flight recording.
    let died = records
        .iter()
        .filter_map(|r| {
            let newest = all.iter().rev().find(|(p, _)| p.index == r.index)?;
            newest.1.then(|| DiedNode {
                id: r.id.clone(),
                last_row_s: newest.0.series.t_s.last().copied(),
            })
        })
        .collect();
    Ok((
        FleetResults {
            records,
            output,
            died,
        },
        report,
    ))
}

/// faults.json and faults.md, for the run folder.
pub fn files(report: &FaultReport) -> anyhow::Result<Vec<(&'static str, Vec<u8>)>> {
    Ok(vec![
        (
            "faults.json",
            (serde_json::to_string_pretty(report)? + "\n").into_bytes(),
        ),
        ("faults.md", report.markdown().into_bytes()),
    ])
}

/// The fault table and the verdicts' details, for the human summary.
pub fn text(report: &FaultReport) -> String {
    let mut s = report.markdown();
    for l in report.detail_lines() {
        s += &format!("  {l}\n");
    }
    s += if report.passed() {
        "faults: every invariant held\n"
    } else {
        "faults: an invariant did not hold (FAIL above)\n"
    };
    s
}
