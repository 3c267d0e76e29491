//! The safety filter in the engine: the shipped crossing swap and collapsing line collide
//! without it and keep every pair apart with it, for 10 and for 1000 robots; swaps of 10, 50
//! and 1000 complete; the leader keeps its path; filtered runs are bit-identical across
//! thread counts.
//!
//! Tolerance: the filter keeps the *points ahead* (`look_ahead_m` = 0.05 m in front of the
//! axles) at least `radius_m` apart; the meter reports the distance between robot *centres*,
//! which can be up to `2·look_ahead_m` shorter. With the neighbours held over a step, the
//! tests allow `2·look_ahead_m + 0.01 m`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_records::{RunOutput, SafetyReport};
use robosync_scenario::{resolve, Scenario, Source};
use robosync_sim::engine::{run_with, RunOptions};

const RADIUS_M: f64 = 0.3;
const TOLERANCE_M: f64 = 2.0 * 0.05 + 0.01;

fn scenario(file: &str, sets: &[&str]) -> Scenario {
    let text = std::fs::read_to_string(format!(
        "{}/../../scenarios/{file}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Toml { text }, &sets).unwrap()
}

fn go(s: &Scenario) -> RunOutput {
    run_with(s, &RunOptions::default(), |_, _| {}).unwrap()
}

fn report(out: &RunOutput) -> SafetyReport {
    out.safety.expect("a [safety] run reports")
}

fn closest(out: &RunOutput) -> f64 {
    report(out).min_pair_distance_m.unwrap()
}

/// The worst final error of the followers, m.
fn worst_final(out: &RunOutput) -> f64 {
    out.metrics
        .iter()
        .skip(1)
        .map(|m| m.errors.error_final_m)
        .fold(0.0, f64::max)
}

/// The first recorded time from which every follower stays within `tol_m` of its formation
/// point (none: not by the end).
fn completion_s(out: &RunOutput, tol_m: f64) -> Option<f64> {
    let ts = &out.timeseries;
    let rows = ts.t_s.len();
    let mut last_bad = None;
    for k in 0..rows {
        if ts.robots[1..]
            .iter()
            .filter(|r| !r.error_m.is_empty())
            .any(|r| r.error_m[k] > tol_m)
        {
            last_bad = Some(k);
        }
    }
    match last_bad {
        None => Some(ts.t_s[0]),
        Some(k) if k + 1 < rows => Some(ts.t_s[k + 1]),
        Some(_) => None,
    }
}

#[test]
fn ten_robots_crossing_swap_collides_without_the_filter_and_completes_apart_with_it() {
    let off = go(&scenario("swap.toml", &["safety.filter=false"]));
    assert!(closest(&off) < RADIUS_M / 2.0, "{:?}", report(&off));
    let on = go(&scenario("swap.toml", &[]));
    let r = report(&on);
    assert!(closest(&on) >= RADIUS_M - TOLERANCE_M, "{r:?}");
    assert!(
        r.filter_interventions > 0 && r.infeasible_steps == 0,
        "{r:?}"
    );
    // Every follower reaches the far side of the ring.
    assert!(worst_final(&on) < 0.01, "{}", worst_final(&on));
    assert!(completion_s(&on, 0.05).is_some());
}

#[test]
fn ten_robots_collapsing_line_collides_without_the_filter_and_stays_apart_with_it() {
    let off = go(&scenario("collapsing-line.toml", &["safety.filter=false"]));
    assert!(closest(&off) < RADIUS_M / 2.0, "{:?}", report(&off));
    let on = go(&scenario("collapsing-line.toml", &[]));
    assert!(closest(&on) >= RADIUS_M - TOLERANCE_M, "{:?}", report(&on));
    assert!(report(&on).time_below_radius_s < report(&off).time_below_radius_s);
}

#[test]
fn the_arena_holds_every_robot_inside_its_walls() {
    let on = go(&scenario("arena.toml", &["duration_s=30"]));
    assert!(closest(&on) >= RADIUS_M - TOLERANCE_M, "{:?}", report(&on));
    // Points ahead stay radius/2 inside ±3 m; centres within a look-ahead of that.
    let limit = 3.0 - RADIUS_M / 2.0 + 0.05 + 1e-6;
    let off = go(&scenario(
        "arena.toml",
        &["duration_s=30", "safety.filter=false"],
    ));
    let max_coord = |out: &RunOutput| {
        out.timeseries
            .robots
            .iter()
            .flat_map(|r| r.x_m.iter().chain(&r.y_m))
            .fold(0.0f64, |a, v| a.max(v.abs()))
    };
    assert!(max_coord(&on) <= limit, "{}", max_coord(&on));
    assert!(max_coord(&off) > limit, "{}", max_coord(&off));
}

/// A swap is complete when every follower is within this distance of its formation point.
const ARRIVED_M: f64 = 0.05;

/// Runs the swap of `followers` for `duration_s` with every follower recorded at 1 s, and
/// checks it keeps every pair apart and completes: every follower within [`ARRIVED_M`] of
/// its goal from some time on, which it returns.
fn swap_completes(followers: usize, duration_s: f64, extra: &[&str]) -> f64 {
    let sets = [
        format!("fleet.followers={followers}"),
        format!("duration_s={duration_s}"),
        "step_s=0.02".into(),
        "output.record_period_s=1.0".into(),
        format!("output.recorded_followers={followers}"),
        format!("metrics.settle_s={}", duration_s - 10.0),
    ];
    let mut sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    sets.extend_from_slice(extra);
    let on = go(&scenario("swap.toml", &sets));
    let r = report(&on);
    assert!(closest(&on) >= RADIUS_M - TOLERANCE_M, "{r:?}");
    assert!(r.filter && r.filter_interventions > 0, "{r:?}");
    assert!(worst_final(&on) < ARRIVED_M, "{}", worst_final(&on));
    completion_s(&on, ARRIVED_M).expect("every follower arrives and stays")
}

#[test]
fn a_fifty_robot_swap_completes_with_every_pair_apart() {
    let t = swap_completes(50, 60.0, &[]);
    assert!(t < 50.0, "{t}");
}

/// The 1000-follower swap: 0.8 m apart on a ring of radius 127.3 m (robots parked at their
/// goals leave a gap another can pass through), the link in plain mode (the cipher is not
/// what this measures, and sealing 1000 links every 20 ms is most of the run's time).
const SWAP_1000: [&str; 2] = ["fleet.spacing_m=0.8", "link.cipher=plain"];

/// Long enough for the 1000-follower swap to complete, s.
const DURATION_1000_S: f64 = 450.0;

#[test]
fn a_thousand_robot_swap_collides_without_the_filter_and_completes_apart_with_it() {
    // Without the filter they meet at the centre after about 160 s.
    let mut off_sets = vec![
        "fleet.followers=1000",
        "duration_s=170",
        "step_s=0.02",
        "output.record_period_s=1.0",
        "metrics.settle_s=160",
        "safety.filter=false",
    ];
    off_sets.extend_from_slice(&SWAP_1000);
    let off = go(&scenario("swap.toml", &off_sets));
    assert!(closest(&off) < RADIUS_M / 2.0, "{:?}", report(&off));
    let t = swap_completes(1000, DURATION_1000_S, &SWAP_1000);
    assert!(t < DURATION_1000_S - 10.0, "{t}");
}

#[test]
fn a_thousand_robot_collapsing_grid_collides_without_the_filter_and_keeps_apart_with_it() {
    // 1000 followers on a 32 × 32 grid, all tracking the leader's point.
    let grid = [
        "fleet.followers=1000",
        "fleet.layout=grid",
        "duration_s=20",
        "step_s=0.02",
        "link.cipher=plain",
    ];
    let mut off_sets = grid.to_vec();
    off_sets.push("safety.filter=false");
    let off = go(&scenario("collapsing-line.toml", &off_sets));
    assert!(closest(&off) < RADIUS_M / 2.0, "{:?}", report(&off));
    let on = go(&scenario("collapsing-line.toml", &grid));
    assert!(closest(&on) >= RADIUS_M - TOLERANCE_M, "{:?}", report(&on));
}

#[test]
fn filtered_runs_are_bit_identical_whatever_the_thread_count() {
    // 600 followers: above the engine's parallel threshold.
    let s = scenario(
        "swap.toml",
        &[
            "fleet.followers=600",
            "duration_s=3",
            "metrics.settle_s=1",
            "fleet.spacing_m=0.35",
            // Turned from the centre: every robot turns towards it, against its neighbours.
            "fleet.theta_rad=1.2",
        ],
    );
    let runs: Vec<RunOutput> = [1, 2, 3]
        .iter()
        .map(|&t| run_with(&s, &RunOptions { threads: Some(t) }, |_, _| {}).unwrap())
        .collect();
    assert!(report(&runs[0]).filter_interventions > 0);
    for other in &runs[1..] {
        assert_eq!(runs[0].metrics, other.metrics);
        assert_eq!(runs[0].safety, other.safety);
        for (a, b) in runs[0]
            .timeseries
            .robots
            .iter()
            .zip(&other.timeseries.robots)
        {
            let bits = |v: &Vec<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.x_m), bits(&b.x_m));
            assert_eq!(bits(&a.y_m), bits(&b.y_m));
        }
    }
}

#[test]
fn the_leader_does_not_yield_its_followers_take_the_whole_pair() {
    // Every follower of the collapsing line aims at the leader's own point: the leader keeps
    // its path exactly as without the filter, and no follower comes closer than the radius
    // minus the tolerance, to it or to another.
    for file in ["collapsing-line.toml", "swap.toml"] {
        let on = go(&scenario(file, &[]));
        let off = go(&scenario(file, &["safety.filter=false"]));
        let bits = |out: &RunOutput| {
            let l = &out.timeseries.robots[0];
            l.x_m
                .iter()
                .chain(&l.y_m)
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&on), bits(&off), "{file}");
        assert_eq!(on.metrics[0], off.metrics[0], "{file}");
        assert!(
            closest(&on) >= RADIUS_M - TOLERANCE_M,
            "{file}: {:?}",
            report(&on)
        );
        let leader = &on.timeseries.robots[0];
        for f in &on.timeseries.robots[1..] {
            for k in 0..leader.x_m.len() {
                let d = (f.x_m[k] - leader.x_m[k]).hypot(f.y_m[k] - leader.y_m[k]);
                assert!(d >= RADIUS_M - TOLERANCE_M, "{file}: {d} at row {k}");
            }
        }
    }
}
