//! End-to-end tests of the session modes: `robosync keygen` for identities and a roster,
//! `robosync fleet` in session mode, and the exit status of a node with a missing key.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{assert_success, bin, ok_json, run_bounded};
use std::time::Duration;

#[test]
fn keygen_writes_identities_and_a_roster_and_never_overwrites() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    let out = run_bounded(
        bin()
            .args([
                "keygen",
                "--fleet",
                "paper",
                "--nodes",
                "leader,follower",
                "--out",
            ])
            .arg(&keys),
        Duration::from_secs(30),
    );
    assert_success(&out);
    for f in ["leader.key", "follower.key"] {
        let mode = std::fs::metadata(keys.join(f))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "{f}");
    }
    let roster = std::fs::read_to_string(keys.join("roster.toml")).unwrap();
    assert!(roster.contains("fleet = \"paper\""), "{roster}");
    let again = run_bounded(
        bin()
            .args(["keygen", "--node", "follower", "--out"])
            .arg(&keys),
        Duration::from_secs(30),
    );
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
}

#[test]
fn a_session_follower_without_keys_exits_2_with_the_fix() {
    let out = run_bounded(
        bin().args([
            "follower",
            "--id",
            "follower",
            "--set",
            "link.cipher=\"session\"",
            "--connect",
            "tcp/127.0.0.1:9",
        ]),
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--roster") && stderr.contains("robosync keygen"),
        "{stderr}"
    );
}

#[test]
fn fleet_runs_end_to_end_in_session_mode() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_bounded(
        bin()
            .args([
                "fleet",
                "--set",
                "link.cipher=\"session\"",
                "--set",
                "duration_s=3",
                "--set",
                "metrics.settle_s=1",
                "--time-scale",
                "2",
                "--startup-s",
                "2",
                "--json",
                "--out",
            ])
            .arg(dir.path().join("run")),
        Duration::from_secs(120),
    );
    let s = ok_json(&out);
    let f = &s["nodes"]["by_node"]["follower"]["stats"];
    let l = &s["nodes"]["by_node"]["leader"]["stats"];
    // Real processes on the machine's clock: a loaded machine may stall a node for longer than
    // link.timeout_s (0.25 s of wall time here), and the follower then rightly shakes hands
    // again; so the checks are what holds however fast the machine is.
    assert!(f["handshakes_completed"].as_u64().unwrap() >= 1, "{f}");
    assert!(l["handshakes_completed"].as_u64().unwrap() >= 1, "{l}");
    assert_eq!(f["handshakes_refused"], 0, "{f}");
    // 3 s at 50 Hz: 150 frames; a generous share of them whatever the machine does.
    assert!(f["frames_accepted"].as_u64().unwrap() > 50, "{f}");
    assert!(f["frames_refused"].as_object().unwrap().is_empty(), "{f}");
    assert_eq!(f["frames_accepted_twice"], 0);
    println!(
        "fleet in session mode: follower accepted {} frames",
        f["frames_accepted"]
    );
}

#[test]
fn a_fleet_runs_on_the_users_own_roster_and_keys_and_takes_the_rosters_fleet_name() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    assert_success(&run_bounded(
        bin()
            .args(["keygen", "--fleet", "mine", "--nodes", "leader,follower"])
            .arg("--out")
            .arg(&keys),
        Duration::from_secs(30),
    ));
    let fleet = |roster: &std::path::Path| {
        run_bounded(
            bin()
                .args(["fleet", "--set", "link.cipher=\"session\""])
                .args(["--set", "duration_s=2", "--set", "metrics.settle_s=1"])
                .args(["--time-scale", "2", "--startup-s", "2", "--json"])
                .arg("--roster")
                .arg(roster)
                .arg("--identity-dir")
                .arg(&keys)
                .arg("--out")
                .arg(dir.path().join("run")),
            Duration::from_secs(120),
        )
    };
    let out = fleet(&keys.join("roster.toml"));
    let s = ok_json(&out);
    let f = &s["nodes"]["by_node"]["follower"]["stats"];
    assert!(f["handshakes_completed"].as_u64().unwrap() >= 1, "{f}");
    assert!(f["frames_accepted"].as_u64().unwrap() > 20, "{f}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("follower: fleet mine,"), "{stderr}");
    // A roster without one of the scenario's robots is refused before any node starts.
    let partial = dir.path().join("partial.toml");
    let text = std::fs::read_to_string(keys.join("roster.toml")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("\"follower\""))
        .collect();
    std::fs::write(&partial, kept.join("\n") + "\n").unwrap();
    let out = fleet(&partial);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("follower"), "{stderr}");
}
