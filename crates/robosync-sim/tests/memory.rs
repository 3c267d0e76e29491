//! The state a run will hold, counted from its scenario before it runs
//! (`planned_state`, what `robosync run` checks against free memory), equals what the
//! run itself reports at its end, for every kind of run that changes the count: broadcast and
//! per-link channels, lossy links, every link mode, realism, the safety filter, chains.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_scenario::{resolve, Source};
use robosync_sim::engine::planned_state;

fn check(sets: &[&str]) {
    let sets: Vec<String> = std::iter::once("metrics.settle_s=0.5")
        .chain(sets.iter().copied())
        .map(String::from)
        .collect();
    let s =
        resolve(&Source::Preset("paper".into()), &sets).unwrap_or_else(|e| panic!("{sets:?}: {e}"));
    let planned = planned_state(&s).unwrap().at_end as f64;
    let out = robosync_sim::run(&s, |_, _| {}).unwrap();
    let measured = out.memory.state_bytes as f64;
    // Lossy links set accepted bits only up to the last frame they accepted.
    assert!(
        (planned - measured).abs() <= 0.001 * measured,
        "{sets:?}: planned {planned} B, the run held {measured} B"
    );
}

#[test]
fn the_planned_state_is_what_the_run_holds() {
    check(&["duration_s=2"]);
    check(&["duration_s=2", "fleet.followers=300"]);
    check(&[
        "duration_s=1",
        "fleet.followers=40",
        "topology.kind=\"chain\"",
        "link.cipher=\"aead\"",
        "channel.loss_probability=0.1",
    ]);
    check(&[
        "duration_s=1",
        "fleet.followers=20",
        "topology.kind=\"ring\"",
        "topology.pinned=[\"f1\"]",
        "link.cipher=\"session\"",
    ]);
    check(&[
        "duration_s=1",
        "fleet.followers=30",
        "realism.odometry=true",
        "realism.slip_std=0.05",
    ]);
    check(&[
        "duration_s=1",
        "fleet.followers=30",
        "fleet.layout=\"grid\"",
        "safety.radius_m=0.2",
    ]);
}
