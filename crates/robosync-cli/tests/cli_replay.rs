//! End-to-end tests of `robosync run --mcap` and `robosync replay`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{assert_success, ok_json, robosync};

#[test]
fn a_recorded_run_replays_with_its_channels_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &[
            "run",
            "--mcap",
            "--out",
            "r",
            "--set",
            "duration_s=3",
            "--set",
            "metrics.settle_s=1",
        ],
        dir.path(),
    );
    assert_success(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("run.mcap"));
    let out = robosync(
        &["replay", "r/run.mcap", "--figures", "again", "--json"],
        dir.path(),
    );
    let v = ok_json(&out);
    assert_eq!(v["scenario"], "paper");
    let rows = std::fs::read_to_string(dir.path().join("r/timeseries.csv"))
        .unwrap()
        .lines()
        .count() as u64
        - 1;
    let channels = v["channels"].as_array().unwrap();
    let count = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .and_then(|c| c["messages"].as_u64())
    };
    assert_eq!(count("/robots/follower/state"), Some(rows));
    assert_eq!(count("/tf"), Some(2 * rows));
    assert!(count("/link/frames").unwrap() > 0);
    assert!(v["robots"]["leader"]["error_rms_m"].is_number());
    for f in ["states.png", "paths.svg", "errors.png", "cipher.png"] {
        assert!(dir.path().join("again").join(f).is_file(), "{f}");
    }
    // Drawn from the recording alone, the figures are the run's own, byte for byte.
    for f in ["states.svg", "paths.svg", "errors.svg", "cipher.svg"] {
        let a = std::fs::read(dir.path().join("r").join(f)).unwrap();
        let b = std::fs::read(dir.path().join("again").join(f)).unwrap();
        assert!(a == b, "{f} drawn from run.mcap differs from the run's");
    }
}

#[test]
fn replay_of_a_file_that_is_not_mcap_says_so() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("x.mcap"), b"hello").unwrap();
    let out = robosync(&["replay", "x.mcap"], dir.path());
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a readable MCAP recording"), "{err}");
}
