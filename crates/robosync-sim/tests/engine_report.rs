//! The engine's report: which integration path every robot took, and the check that every
//! state stayed finite.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_scenario::{resolve, Scenario, Source};
use robosync_sim::engine::{run_reported, run_with, EngineReport, Integrator, RunOptions};
use robosync_sim::kernel::InstructionSet;

fn scenario(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Preset("paper".into()), &sets).unwrap()
}

fn report(sets: &[&str]) -> EngineReport {
    let s = scenario(sets);
    run_reported(&s, &RunOptions::default(), |_, _| {})
        .unwrap()
        .1
}

/// The (role, robots, integrator) of every path.
fn paths(r: &EngineReport) -> Vec<(&'static str, usize, Integrator)> {
    r.paths
        .iter()
        .map(|p| (p.role, p.robots, p.integrator))
        .collect()
}

const SHORT: &[&str] = &["duration_s=0.5", "metrics.settle_s=0.2"];

fn with(extra: &[&'static str]) -> Vec<&'static str> {
    SHORT.iter().chain(extra).copied().collect()
}

#[test]
fn the_paper_run_is_finite_and_its_follower_takes_the_blocked_vector_kernel() {
    let r = report(SHORT);
    assert_eq!(r.non_finite, None);
    assert_eq!(r.packs, 1);
    assert_eq!(
        paths(&r),
        vec![
            ("leader", 1, Integrator::ScalarRk4),
            (
                "followers",
                1,
                Integrator::Vector {
                    instruction_set: InstructionSet::detected(),
                    blocked: true
                }
            ),
        ]
    );
}

#[test]
fn a_chain_steps_the_vector_kernel_one_step_at_a_time() {
    let r = report(&with(&["fleet.followers=10", "topology.kind=chain"]));
    assert_eq!(r.non_finite, None);
    assert_eq!(r.packs, 2, "10 followers in packs of 8");
    assert_eq!(
        r.paths[1].integrator,
        Integrator::Vector {
            instruction_set: InstructionSet::detected(),
            blocked: false
        }
    );
    assert_eq!(r.paths[1].robots, 10);
}

#[test]
fn realism_takes_the_realism_packs_and_safety_the_scalar_path() {
    let r = report(&with(&["realism.odometry=true"]));
    assert_eq!(
        paths(&r),
        vec![
            ("leader", 1, Integrator::ScalarRealism),
            (
                "followers",
                1,
                Integrator::VectorRealism {
                    instruction_set: InstructionSet::detected(),
                    blocked: true,
                }
            ),
        ]
    );
    assert_eq!(
        r.paths[1].integrator.name(),
        format!("vector-realism-{}", InstructionSet::detected().name())
    );
    let r = report(&with(&["fleet.followers=4", "safety.radius_m=0.3"]));
    assert_eq!(
        paths(&r),
        vec![
            ("leader", 1, Integrator::ScalarSafety),
            (
                "followers",
                4,
                Integrator::VectorSafety {
                    instruction_set: InstructionSet::detected()
                }
            ),
        ]
    );
    assert_eq!(
        r.paths[1].integrator.name(),
        format!("vector-safety-{}", InstructionSet::detected().name())
    );
    assert_eq!(r.non_finite, None);
}

#[test]
fn absurd_gains_of_one_follower_are_reported_as_non_finite_with_its_id() {
    let g = "robots.1.gains={lambda1 = 2.5, lambda2 = [[1e6, 0.0], [0.0, 1e6]], \
             lambda3 = [[1e6, 0.0], [0.0, 1e6]]}";
    let nf = report(&with(&[g]))
        .non_finite
        .expect("the follower diverges");
    assert_eq!(nf.robots, 1, "the leader stays finite");
    assert_eq!(nf.first_id, "follower");
    for q in ["x", "y", "error", "energy"] {
        assert!(nf.quantities.contains(&q), "{q} in {:?}", nf.quantities);
    }
    // Recorded every 10 ms: the blow-up shows in the series well before the end.
    let t = nf.first_recorded_t_s.expect("seen in the recorded rows");
    assert!(t > 0.0 && t < 0.5, "t = {t}");
    assert!(nf.describe().contains("follower"), "{}", nf.describe());
}

#[test]
fn a_diverging_fleet_is_reported_whatever_the_path() {
    let g = "gains.follower.lambda3=[[1e8, 0.0], [0.0, 1e8]]";
    for extra in [
        &["fleet.followers=20"][..],
        &["fleet.followers=20", "topology.kind=chain"],
        &["fleet.followers=20", "realism.odometry=true"],
    ] {
        let mut sets = with(extra);
        sets.push(g);
        let nf = report(&sets).non_finite.expect("the followers diverge");
        assert_eq!(nf.robots, 20, "{extra:?}: every follower, not the leader");
    }
}

#[test]
fn the_report_does_not_change_the_output() {
    let s = scenario(&with(&["fleet.followers=30"]));
    let plain = run_with(&s, &RunOptions::default(), |_, _| {}).unwrap();
    let (reported, _) = run_reported(&s, &RunOptions::default(), |_, _| {}).unwrap();
    assert_eq!(plain.metrics, reported.metrics);
    assert_eq!(plain.timeseries.robots, reported.timeseries.robots);
}
