//! The crossing swap of 10 and of 30 real follower processes with `[safety]`: `robosync
//! fleet` runs the leader and the followers as separate processes over Zenoh on loopback
//! (tcp/127.0.0.1, aead). Each robot publishes its pose once per link period on its pose-grid
//! cell's key, whatever the fleet's size, so the pose frames a robot sends per period are the
//! same for 10 and 30 followers (one: with the pair-wise links of before they were `n − 1`),
//! and no two robot centres come closer than the simulator's bound (the radius minus
//! 2·look-ahead + 1 cm).
//!
//! Time: the 30-follower fleet is 31 processes on a shared 2-core machine, each needing about
//! 0.14 s of CPU per simulated second (benchmarks/fleet_scale.sh), so it runs its 6 simulated
//! seconds at a quarter of real time (`--time-scale 0.25`: 24 s of wall-clock time after a
//! 10 s start-up; at half speed the nodes need more than the two cores and fall behind, and
//! late poses are refused as not fresh); each run is bounded by 150 s of wall-clock time (the
//! fleet's own deadline is start-up + duration / time scale + 30 s = 64 s).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{bin, ok_json, run_bounded};
use std::time::Duration;

const SWAP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/swap.toml");
const DURATION_S: f64 = 6.0;
const PERIOD_S: f64 = 0.02;

/// The swap of `followers` followers for [`DURATION_S`] of simulated time at a quarter speed.
/// Returns summary.json with nodes.json under "nodes".
fn fleet_swap(dir: &std::path::Path, followers: usize) -> serde_json::Value {
    let followers = format!("fleet.followers={followers}");
    let duration = format!("duration_s={DURATION_S}");
    let mut args = vec!["fleet", SWAP];
    for set in [
        followers.as_str(),
        duration.as_str(),
        "metrics.settle_s=4",
        "output.record_period_s=0.02",
    ] {
        args.extend(["--set", set]);
    }
    args.extend([
        "--time-scale",
        "0.25",
        "--startup-s",
        "10",
        "--out",
        "run",
        "--json",
    ]);
    let out = run_bounded(bin().current_dir(dir).args(&args), Duration::from_secs(150));
    ok_json(&out)
}

/// Pose frames each node sent per link period, and the closest pair of centres.
fn frames_per_period(followers: usize) -> (Vec<f64>, f64) {
    let dir = tempfile::tempdir().unwrap();
    let run = fleet_swap(dir.path(), followers);
    let safety = &run["safety"];
    eprintln!("{followers} followers: {safety}");
    let by_node = run["nodes"]["by_node"].as_object().unwrap();
    assert_eq!(by_node.len(), followers + 1);
    let periods = DURATION_S / PERIOD_S;
    let per_period: Vec<f64> = by_node
        .values()
        .map(|n| n["stats"]["pose_frames_sent"].as_u64().unwrap() as f64 / periods)
        .collect();
    let received: Vec<u64> = by_node
        .values()
        .map(|n| n["stats"]["pose_frames_accepted"].as_u64().unwrap())
        .collect();
    let refused: u64 = by_node
        .values()
        .map(|n| n["stats"]["pose_frames_refused"].as_u64().unwrap())
        .sum();
    eprintln!(
        "{followers} followers: pose frames sent per node and period {per_period:?}, accepted per node {received:?}, refused in all {refused}"
    );
    // A pose whose time stamp is more than `link.timeout_s` from the receiver's own clock is
    // refused as not fresh, and 31 debug processes on two cores fall behind their schedule now
    // and then (3 refused of about 300 000 accepted in a run at load 6). Forged, replayed and
    // unknown-sender poses are refused by the node loop in robosync-net's pose_attacks tests;
    // here nobody forges, so refusals must stay rare (at most one per thousand).
    let accepted: u64 = received.iter().sum();
    assert!(
        refused * 1000 <= accepted,
        "{refused} pose frames refused of {accepted} accepted"
    );
    (per_period, safety["min_pair_distance_m"].as_f64().unwrap())
}

#[test]
fn thirty_real_followers_send_as_many_pose_frames_each_as_ten_and_keep_apart() {
    let bound = 0.3 - (2.0 * 0.05 + 0.01);
    let mut means = Vec::new();
    for followers in [10, 30] {
        let (per_period, closest) = frames_per_period(followers);
        // One frame per period per robot (a node that starts a step late sends its frame
        // late, never twice; the last period may or may not be in).
        for f in &per_period {
            assert!(
                (0.95..=1.0 + PERIOD_S / DURATION_S).contains(f),
                "{followers}: {per_period:?}"
            );
        }
        means.push(per_period.iter().sum::<f64>() / per_period.len() as f64);
        assert!(
            closest >= bound,
            "{followers} followers: closest pair {closest} m, bound {bound} m"
        );
    }
    assert!((means[0] - means[1]).abs() < 0.02, "{means:?}");
}
