//! Gathering the records of a run's nodes into the simulator's [`RunOutput`], so that a
//! fleet's run folder has the same `summary.json` and figures as `robosync run`.
//!
//! Rows are aligned by their row number (all nodes share the origin of simulated time).
//! Errors are recomputed from the *recorded true states* as the simulator does: the leader's
//! against `p_d(t)`, a follower's against the reference built from its in-neighbours'
//! recorded positions. Metrics therefore use the recorded instants (every
//! `output.record_period_s`) instead of every integration step; so is the closest approach
//! of two robots with `[safety]` (centres, every pair, at every recorded instant).

use crate::node::{NodeError, NodeRecord};
use robosync_core::controller::Reference;
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::trajectory::Trajectory;
use robosync_core::Vec2;
use robosync_records::metrics::ErrorAccumulator;
use robosync_records::{
    CipherTrace, Events, LinkStats, MemoryUse, RobotMetrics, RobotSeries, RunOutput, SafetyReport,
    Timeseries,
};
use robosync_scenario::Scenario;

/// Why records cannot be merged.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// A robot has no record.
    #[error("no record for robot {0:?}; every node of the run must write one")]
    Missing(String),
    /// The records share no recorded instant.
    #[error("the node records share no recorded instant (did the nodes run at the same time with the same origin?)")]
    NoOverlap,
    /// The scenario is invalid.
    #[error(transparent)]
    Node(#[from] NodeError),
}

/// The records (any order, one per robot) as the simulator's output.
pub fn merge_records(scenario: &Scenario, records: &[NodeRecord]) -> Result<RunOutput, MergeError> {
    let graph = robosync_scenario::graph_of(scenario).map_err(NodeError::from)?;
    let n = scenario.robots.len();
    let mut by_robot: Vec<&NodeRecord> = Vec::with_capacity(n);
    for (i, r) in scenario.robots.iter().enumerate() {
        by_robot.push(
            records
                .iter()
                .find(|rec| rec.index == i && rec.id == r.id)
                .ok_or_else(|| MergeError::Missing(r.id.clone()))?,
        );
    }
    let first = by_robot.iter().map(|r| r.first_row).max().unwrap_or(0);
    let end = by_robot
        .iter()
        .map(|r| r.first_row + r.series.t_s.len() as u64)
        .min()
        .unwrap_or(0);
    if end <= first {
        return Err(MergeError::NoOverlap);
    }
    let row = |i: usize, k: u64| (k - by_robot[i].first_row) as usize;
    let leader = scenario.leader_index();
    let traj = scenario.trajectory;
    let settle = scenario.metrics.settle_s;
    let offsets: Vec<Vec2> = scenario
        .robots
        .iter()
        .map(|r| Vec2::from(r.offset_m))
        .collect();
    let mut ts = Timeseries {
        t_s: Vec::new(),
        robots: vec![RobotSeries::default(); n],
    };
    let mut acc = vec![ErrorAccumulator::default(); n];
    for k in first..end {
        let t = by_robot[leader].series.t_s[row(leader, k)];
        ts.t_s.push(t);
        for i in 0..n {
            let s = &by_robot[i].series.robot;
            let r = row(i, k);
            let p = Vec2::new(s.x_m[r], s.y_m[r]);
            let p_ref = if i == leader {
                traj.sample(t).position
            } else {
                neighbor_reference(
                    &graph,
                    i,
                    |_, j| Reference {
                        position: Vec2::new(
                            by_robot[j].series.robot.x_m[row(j, k)],
                            by_robot[j].series.robot.y_m[row(j, k)],
                        ),
                        ..Default::default()
                    },
                    |j| Offset {
                        position: offsets[j],
                        ..Default::default()
                    },
                )
                .map(|x| x.position)
                .unwrap_or(p)
            };
            let e = (p - p_ref).norm();
            acc[i].push(e, t >= settle);
            let o = &mut ts.robots[i];
            o.x_m.push(p.x);
            o.y_m.push(p.y);
            o.theta_rad.push(s.theta_rad[r]);
            o.nu_mps.push(s.nu_mps[r]);
            o.omega_radps.push(s.omega_radps[r]);
            o.xi_x_mps.push(s.xi_x_mps[r]);
            o.xi_y_mps.push(s.xi_y_mps[r]);
            o.error_m.push(e);
            o.ref_x_m.push(p_ref.x);
            o.ref_y_m.push(p_ref.y);
        }
    }
    let mut events = Events::default();
    let mut link = LinkStats::default();
    for r in &by_robot {
        events.singular_steps += r.stats.singular_steps;
        events.wheel_limited_steps += r.stats.wheel_limited_steps;
        link.frames_sent += r.stats.frames_sent;
        link.frames_delivered += r.stats.frames_received;
        link.frames_accepted += r.stats.frames_accepted;
        link.frames_accepted_twice += r.stats.frames_accepted_twice;
        for (reason, c) in &r.stats.frames_refused {
            *link.frames_refused.entry(reason.clone()).or_default() += c;
        }
    }
    link.frames_lost = link.frames_sent.saturating_sub(link.frames_delivered);
    // The cipher trace: what the leader sent on its first chaos link, and what the first
    // follower listening to it accepted.
    let mut trace = CipherTrace::default();
    let l = by_robot[leader];
    if !l.sent_trace.is_empty() {
        let receiver = graph.out_neighbors(leader).first().map(|&i| by_robot[i]);
        for s in &l.sent_trace {
            trace.t_s.push(s.t_s);
            trace.plain_x_m.push(s.plain_x_m);
            trace.encrypted_x_m.push(s.wire_x_m);
            trace.wrong_key_x_m.push(s.wrong_key_x_m);
            let got = receiver
                .and_then(|r| r.received_x.iter().find(|x| x.sequence == s.sequence))
                .map(|x| x.x_m)
                .unwrap_or(f64::NAN);
            trace.decrypted_x_m.push(got);
            if got.is_finite() {
                link.max_decryption_error =
                    link.max_decryption_error.max((got - s.plain_x_m).abs());
            }
        }
    }
    let metrics = scenario
        .robots
        .iter()
        .zip(&acc)
        .zip(&ts.robots)
        .map(|((cfg, a), series)| RobotMetrics {
            id: cfg.id.clone(),
            role: cfg.role,
            errors: a.finish(),
            // Nodes record their commands every record period, not every step.
            energy_rad2_per_s: robosync_records::recorded_energy(
                series,
                &scenario.robot_model,
                scenario.output.record_period_s,
            ),
        })
        .collect();
    let steps = by_robot.iter().map(|r| r.stats.steps).max().unwrap_or(0);
    let safety = safety_report(scenario, &ts, &by_robot);
    Ok(RunOutput {
        metrics,
        timeseries: ts,
        events,
        link,
        cipher_trace: trace,
        realism: Vec::new(),
        steps,
        memory: MemoryUse {
            robots: n as u64,
            ..MemoryUse::default()
        },
        safety,
    })
}

/// With `[safety]`: the closest pair of robot centres over the recorded instants, the time
/// with some pair closer than the radius (recorded instants times the record period), and
/// the nodes' filter counters.
fn safety_report(
    scenario: &Scenario,
    ts: &Timeseries,
    records: &[&NodeRecord],
) -> Option<SafetyReport> {
    let cfg = scenario.safety?;
    let r2 = cfg.radius_m * cfg.radius_m;
    let mut closest: Option<(f64, f64)> = None;
    let mut below_rows = 0u64;
    for (k, &t) in ts.t_s.iter().enumerate() {
        let p = |i: usize| Vec2::new(ts.robots[i].x_m[k], ts.robots[i].y_m[k]);
        let mut row_min = f64::INFINITY;
        for i in 0..ts.robots.len() {
            for j in i + 1..ts.robots.len() {
                row_min = row_min.min((p(j) - p(i)).norm_sq());
            }
        }
        if row_min < closest.map_or(f64::INFINITY, |c| c.0) {
            closest = Some((row_min, t));
        }
        below_rows += u64::from(row_min < r2);
    }
    Some(SafetyReport {
        filter: cfg.filter,
        radius_m: cfg.radius_m,
        min_pair_distance_m: closest.map(|c| c.0.sqrt()),
        min_pair_t_s: closest.map(|c| c.1),
        time_below_radius_s: below_rows as f64 * scenario.output.record_period_s,
        filter_interventions: records.iter().map(|r| r.stats.filter_interventions).sum(),
        infeasible_steps: records.iter().map(|r| r.stats.infeasible_steps).sum(),
    })
}
