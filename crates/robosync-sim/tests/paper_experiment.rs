//! The paper experiment end to end through the library: convergence in both follower modes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_records::RunOutput;
use robosync_scenario::Scenario;
use robosync_scenario::{resolve, Source};
use robosync_sim::run;

fn paper_with(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Preset("paper".into()), &sets).unwrap()
}

fn errors(out: &RunOutput, id: &str) -> robosync_records::metrics::ErrorMetrics {
    out.metrics.iter().find(|m| m.id == id).unwrap().errors
}

#[test]
fn leader_tracks_the_lemniscate_below_1e_4_after_settling() {
    let out = run(&Scenario::paper(), |_, _| {}).unwrap();
    let e = errors(&out, "leader");
    assert!(e.error_max_after_settle_m.unwrap() < 1e-4, "{e:?}");
    assert!(e.error_final_m < 1e-9, "{e:?}");
    assert_eq!(out.events.singular_steps, 0);
    assert_eq!(out.steps, 50_000);
    // A frame every 20 ms over 50 s from the one sender.
    assert_eq!(out.link.frames_sent, 2500);
}

#[test]
fn follower_in_paper_mode_keeps_the_small_steady_lag_of_law_28() {
    let out = run(&Scenario::paper(), |_, _| {}).unwrap();
    let e = errors(&out, "follower");
    // Law (28) has no acceleration term: a lag of centimetres remains (docs/design.md, E7).
    assert!(e.error_max_after_settle_m.unwrap() < 0.03, "{e:?}");
    assert!(e.error_max_after_settle_m.unwrap() > 0.005, "{e:?}");
}

#[test]
fn feedforward_removes_the_lag_down_to_the_sample_and_hold_delay() {
    let ff = run(&paper_with(&["follower.mode=feedforward"]), |_, _| {}).unwrap();
    let paper = run(&Scenario::paper(), |_, _| {}).unwrap();
    let (f, p) = (errors(&ff, "follower"), errors(&paper, "follower"));
    assert!(
        f.error_max_after_settle_m.unwrap() < p.error_max_after_settle_m.unwrap() / 4.0,
        "{f:?} vs {p:?}"
    );
    // With a frame every step the remaining error is the half-step hold delay only.
    let fast = run(
        &paper_with(&["follower.mode=feedforward", "link.period_s=0.001"]),
        |_, _| {},
    )
    .unwrap();
    assert!(errors(&fast, "follower").error_max_after_settle_m.unwrap() < 2e-4);
}

#[test]
fn follower_converges_from_an_opposite_heading_and_offset_start() {
    let s = paper_with(&[
        "follower.mode=feedforward",
        "robots.1.theta_rad=3.1",
        "robots.1.x_m=-1.0",
        "robots.1.y_m=0.5",
        "robots.1.xi0_mps=[-0.2, 0.05]",
        "duration_s=40",
    ]);
    let out = run(&s, |_, _| {}).unwrap();
    assert!(errors(&out, "follower").error_final_m < 5e-3);
}

#[test]
fn timeseries_has_one_row_per_record_period() {
    let out = run(
        &paper_with(&["duration_s=2", "metrics.settle_s=1"]),
        |_, _| {},
    )
    .unwrap();
    assert_eq!(out.timeseries.t_s.len(), 200);
    assert!(out.timeseries.robots.iter().all(|r| r.x_m.len() == 200));
}
