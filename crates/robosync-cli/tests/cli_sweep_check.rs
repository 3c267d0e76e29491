//! End-to-end tests of `robosync sweep` and `robosync check`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

mod common;

use common::{ok_json, robosync};

const SHORT: [&str; 4] = ["--set", "duration_s=5", "--set", "metrics.settle_s=2"];

#[test]
fn sweep_writes_csv_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec![
        "sweep",
        "--set-range",
        "gains.follower.lambda1=1:3:3",
        "--seeds",
        "2",
        "--set",
        "channel.loss_probability=0.2",
        "--out",
        "sw",
        "--json",
    ];
    args.extend(SHORT);
    let out = robosync(&args, dir.path());
    let v = ok_json(&out);
    assert_eq!(v["runs"], 6);
    assert_eq!(v["rows"].as_array().unwrap().len(), 6);
    let csv = std::fs::read_to_string(dir.path().join("sw/sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    for f in [
        "sweep_gains_follower_lambda1.png",
        "sweep_gains_follower_lambda1.svg",
    ] {
        assert!(
            dir.path().join("sw").join(f).metadata().unwrap().len() > 1000,
            "{f}"
        );
    }
}

#[test]
fn shards_merged_give_the_unsharded_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let grid = [
        "sweep",
        "--set-range",
        "gains.follower.lambda1=1:3:3",
        "--seeds",
        "2",
        "--set",
        "channel.loss_probability=0.2",
    ];
    let run = |extra: &[&str]| {
        let mut args = grid.to_vec();
        args.extend(SHORT);
        args.extend(extra);
        let out = robosync(&args, dir.path());
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&["--out", "whole"]);
    for k in ["0/2", "1/2"] {
        run(&["--shard", k, "--out", &format!("s{}", &k[..1])]);
    }
    assert!(!dir
        .path()
        .join("s0/sweep_gains_follower_lambda1.png")
        .exists());
    let out = robosync(
        &["sweep", "merge", "s1", "s0", "--out", "merged"],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read = |f: &str| std::fs::read(dir.path().join(f)).unwrap();
    assert_eq!(read("whole/sweep.csv"), read("merged/sweep.csv"));
    assert_eq!(
        read("whole/sweep_gains_follower_lambda1.svg"),
        read("merged/sweep_gains_follower_lambda1.svg")
    );
    // One shard alone is refused with the missing one named, exit status 2.
    let out = robosync(&["sweep", "merge", "s0"], dir.path());
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing: 1/2"));
}

#[test]
fn sweep_refuses_an_invalid_point_before_running() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec![
        "sweep",
        "--set-range",
        "link.period_s=0.01:0.0155:2",
        "--out",
        "sw",
    ];
    args.extend(SHORT);
    let out = robosync(&args, dir.path());
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sweep point 1") && err.contains("link.period_s=0.0155"),
        "{err}"
    );
    assert!(!dir.path().join("sw").exists());
    let out = robosync(&["sweep", "--set-range", "a=1:2"], dir.path());
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn check_flags_the_paper_start_and_passes_a_fixed_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["check"];
    args.extend(SHORT);
    let out = robosync(&args, dir.path());
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("DISTANCE  leader and follower come within 0.000 m at t = 0.00 s"),
        "{text}"
    );
    assert!(text.contains("--set 'robots.1.x_m=-0.5'"), "{text}");
    assert!(text.contains("verified in simulation"), "{text}");

    let mut args = vec![
        "check",
        "--json",
        "--set",
        "robots.1.x_m=-0.5",
        "--set",
        "robots.1.offset_m=[-0.5, 0.0]",
        "--set",
        "gains.leader.lambda1=2",
        "--set",
        "follower.mode=feedforward",
    ];
    args.extend(SHORT);
    let out = robosync(&args, dir.path());
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["violates"], false);

    let out = robosync(&["check", "--set", "duration_s=-1"], dir.path());
    assert_eq!(out.status.code(), Some(2));
}
