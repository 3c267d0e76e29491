//! The crossing swap on real nodes: `robosync fleet` runs the leader and six followers as
//! separate processes over Zenoh on loopback (tcp/127.0.0.1, aead), every node learning its
//! neighbours' poses from their authenticated pose frames and filtering its command. With the
//! filter no two robot centres come closer than the radius minus the tolerance the simulator's
//! tests allow (2·look-ahead + 1 cm: the filter keeps the points ahead apart, centres can be
//! 2·look-ahead closer); measured only (`safety.filter=false`), the same run collides.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{bin, ok_json, run_bounded};
use std::time::Duration;

const SWAP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/swap.toml");

/// The swap of six followers for 8 s of simulated time in real time, recorded every 20 ms,
/// with or without the filter. Returns summary.json with nodes.json under "nodes".
fn fleet_swap(dir: &std::path::Path, filter: bool) -> serde_json::Value {
    let filter = format!("safety.filter={filter}");
    let mut args = vec!["fleet", SWAP];
    for set in [
        "fleet.followers=6",
        "duration_s=8",
        "metrics.settle_s=4",
        "output.record_period_s=0.02",
        filter.as_str(),
    ] {
        args.extend(["--set", set]);
    }
    args.extend([
        "--time-scale",
        "1",
        "--startup-s",
        "2",
        "--out",
        "run",
        "--json",
    ]);
    let out = run_bounded(bin().current_dir(dir).args(&args), Duration::from_secs(120));
    ok_json(&out)
}

#[test]
fn real_nodes_keep_the_swap_apart_with_the_filter_and_collide_without_it() {
    let radius = 0.3;
    let tolerance = 2.0 * 0.05 + 0.01;

    let dir = tempfile::tempdir().unwrap();
    let with = fleet_swap(dir.path(), true);
    let safety = &with["safety"];
    eprintln!("with the filter: {safety}");
    assert_eq!(safety["filter"], true, "{safety}");
    let closest = safety["min_pair_distance_m"].as_f64().unwrap();
    assert!(
        closest >= radius - tolerance,
        "closest pair {closest} m: {safety}"
    );
    assert!(
        safety["filter_interventions"].as_u64().unwrap() > 100,
        "{safety}"
    );
    let by_node = with["nodes"]["by_node"].as_object().unwrap();
    assert_eq!(by_node.len(), 7);
    for (id, n) in by_node {
        let st = &n["stats"];
        // Every node sent its pose once per period (on its cell's key), heard every other
        // one (all within its 5 × 5 cells), and refused nothing.
        let sent = st["pose_frames_sent"].as_u64().unwrap();
        assert!((300..=401).contains(&sent), "{id}: {st}");
        assert!(
            st["pose_frames_accepted"].as_u64().unwrap() >= 6 * 300,
            "{id}: {st}"
        );
        assert_eq!(st["pose_frames_refused"], 0, "{id}: {st}");
    }

    let dir = tempfile::tempdir().unwrap();
    let without = fleet_swap(dir.path(), false);
    let safety = &without["safety"];
    eprintln!("without the filter: {safety}");
    assert_eq!(safety["filter"], false, "{safety}");
    let closest = safety["min_pair_distance_m"].as_f64().unwrap();
    assert!(
        closest < radius - tolerance,
        "closest pair {closest} m: {safety}"
    );
    assert_eq!(safety["filter_interventions"], 0, "{safety}");
    for (id, n) in without["nodes"]["by_node"].as_object().unwrap() {
        assert_eq!(n["stats"]["blind_steps"], 0, "{id}");
    }
}
