//! MCAP recordings: what `run.mcap` holds, and that reading it back gives the run's signals.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_records::mcap::{read_recording, write_run_mcap, RUN_MCAP};
use robosync_report::run_folder::{summary, write_run_with, write_run_with_files, RecordOptions};
use robosync_scenario::{resolve, Source};

fn short(sets: &[&str]) -> robosync_scenario::Scenario {
    let mut all = vec![
        "duration_s=2.0".to_string(),
        "metrics.settle_s=1.0".to_string(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    resolve(&Source::Preset("paper".into()), &all).unwrap()
}

#[test]
fn a_run_recording_has_every_channel_and_reads_back_to_the_same_signals() {
    let sc = short(&[]);
    let out = robosync_sim::run(&sc, |_, _| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.mcap");
    write_run_mcap(&path, &sc, &out, &summary(&sc, &out, 0.0)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let rec = read_recording(&bytes).unwrap();
    let rows = out.timeseries.t_s.len() as u64;
    assert!(rows > 10);
    let count = |topic: &str| {
        rec.channels
            .iter()
            .find(|c| c.topic == topic)
            .map(|c| c.messages)
            .unwrap_or(0)
    };
    for id in ["leader", "follower"] {
        assert_eq!(count(&format!("/robots/{id}/pose")), rows);
        assert_eq!(count(&format!("/robots/{id}/reference")), rows);
        assert_eq!(count(&format!("/robots/{id}/state")), rows);
    }
    assert_eq!(count("/tf"), 2 * rows);
    assert_eq!(count("/link/frames"), out.cipher_trace.t_s.len() as u64);
    assert!(count("/link/frames") > 0);
    let pose = rec
        .channels
        .iter()
        .find(|c| c.topic == "/robots/leader/pose")
        .unwrap();
    assert_eq!(pose.schema, "foxglove.PoseInFrame");
    assert_eq!(pose.encoding, "json");
    assert_eq!(rec.scenario.as_ref().unwrap(), &sc);
    assert!(rec.summary.unwrap()["robots"]["leader"].is_object());
    let back = rec.output.unwrap();
    assert_eq!(back.timeseries.t_s.len(), out.timeseries.t_s.len());
    for (a, b) in back.timeseries.robots.iter().zip(&out.timeseries.robots) {
        for (x, y) in a.error_m.iter().zip(&b.error_m) {
            assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0), "{x} vs {y}");
        }
        assert_eq!(a.x_m.len(), b.x_m.len());
    }
    assert_eq!(back.cipher_trace.t_s.len(), out.cipher_trace.t_s.len());
}

#[test]
fn robots_without_a_series_get_no_channels() {
    let sc = short(&["link.cipher=\"none\""]);
    let mut out = robosync_sim::run(&sc, |_, _| {}).unwrap();
    out.timeseries.robots[1] = Default::default();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("y.mcap");
    write_run_mcap(&path, &sc, &out, &serde_json::json!({})).unwrap();
    let rec = read_recording(&std::fs::read(&path).unwrap()).unwrap();
    let topics: Vec<&str> = rec.channels.iter().map(|c| c.topic.as_str()).collect();
    assert!(topics.contains(&"/robots/leader/state"), "{topics:?}");
    assert!(!topics.iter().any(|t| t.contains("follower")), "{topics:?}");
    assert!(!topics.contains(&"/link/frames"), "{topics:?}");
    // Nothing but the recording is left in the folder (no temporary file).
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("y.mcap")]);
}

#[test]
fn the_run_folder_holds_run_mcap_when_asked() {
    let sc = short(&[]);
    let out = robosync_sim::run(&sc, |_, _| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    write_run_with(&run, &sc, &out, 0.0, RecordOptions { mcap: true }).unwrap();
    assert!(run.join(RUN_MCAP).is_file());
    write_run_with(&run, &sc, &out, 0.0, RecordOptions::default()).unwrap();
    assert!(!run.join(RUN_MCAP).exists());
}

#[test]
fn extra_files_move_into_place_with_the_run_or_not_at_all() {
    let sc = short(&[]);
    let out = robosync_sim::run(&sc, |_, _| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let extra: [(&str, &[u8]); 1] = [("nodes.json", b"{}\n")];
    write_run_with_files(&run, &sc, &out, 0.0, RecordOptions::default(), &extra).unwrap();
    assert_eq!(std::fs::read(run.join("nodes.json")).unwrap(), b"{}\n");
    // An extra file that cannot be written leaves the earlier run as it was, and no
    // half-written folder beside it.
    let bad: [(&str, &[u8]); 1] = [("missing/nodes.json", b"{}")];
    assert!(write_run_with_files(&run, &sc, &out, 0.0, RecordOptions::default(), &bad).is_err());
    assert!(run.join("nodes.json").is_file());
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("run")]);
}

#[test]
fn bytes_that_are_not_mcap_get_an_error() {
    assert!(read_recording(b"not an mcap file").is_err());
    assert!(read_recording(&[]).is_err());
}
