//! End-to-end tests of the `robosync` binary.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{ok_json, robosync};

#[test]
fn run_writes_the_run_folder_and_json_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(&["run", "--out", "paper-run", "--json"], dir.path());
    let summary = ok_json(&out);
    let leader = &summary["robots"]["leader"];
    assert_eq!(leader["role"], "leader");
    assert!(leader["error_max_after_settle_m"].as_f64().unwrap() < 1e-4);
    assert_eq!(summary["robots"]["follower"]["role"], "follower");
    assert_eq!(summary["scenario"]["name"], "paper");
    for f in [
        "summary.json",
        "timeseries.csv",
        "states.png",
        "states.svg",
        "paths.png",
        "paths.svg",
        "errors.png",
        "errors.svg",
        "index.html",
    ] {
        let p = dir.path().join("paper-run").join(f);
        assert!(
            p.metadata().map(|m| m.len() > 100).unwrap_or(false),
            "{f} missing or empty"
        );
    }
    let csv = std::fs::read_to_string(dir.path().join("paper-run/timeseries.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("t_s,leader.x_m,leader.y_m,leader.theta_rad,leader.nu_mps"));
    assert_eq!(csv.lines().count(), 1 + 5000);
}

#[test]
fn default_run_goes_to_out_paper_and_says_where() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &[
            "run",
            "--set",
            "duration_s=5",
            "--set",
            "metrics.settle_s=2",
        ],
        dir.path(),
    );
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("out/paper"), "{stdout}");
    assert!(stdout.contains("leader") && stdout.contains("follower"));
    assert!(dir.path().join("out/paper/summary.json").exists());
    // Not a terminal: no progress bar on stderr.
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn invalid_scenario_exits_2_names_the_field_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &[
            "run",
            "--out",
            "bad",
            "--set",
            "robots.1.xi0_mps=[0.0, 0.0]",
        ],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("robots[1].xi0_mps") && err.contains("[0.0, 0.0]"),
        "{err}"
    );
    assert!(!dir.path().join("bad").exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "no partial output"
    );
}

#[test]
fn a_missing_scenario_file_exits_2_and_says_what_to_check() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        &["run", "nonexistent.toml"][..],
        &["check", "nonexistent.toml"],
        &[
            "sweep",
            "nonexistent.toml",
            "--set-range",
            "gains.follower.lambda1=1:2:2",
        ],
    ] {
        let out = robosync(args, dir.path());
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("nonexistent.toml") && err.contains("no such file"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("os error"), "{args:?}: {err}");
    }
}

#[test]
fn a_run_whose_settle_time_is_its_end_measures_the_final_instant() {
    let dir = tempfile::tempdir().unwrap();
    // The engine samples the final instant t = 2 s: the window t ≥ 2 s holds it, so the
    // settled error is a number (the empty window is a fleet's, tested in cli_nodes).
    let out = robosync(
        &[
            "run",
            "--set",
            "duration_s=2",
            "--set",
            "metrics.settle_s=2",
            "--out",
            "r",
            "--json",
        ],
        dir.path(),
    );
    let summary = ok_json(&out);
    let e = summary["robots"]["follower"]["error_max_after_settle_m"]
        .as_f64()
        .unwrap();
    assert_eq!(
        e,
        summary["robots"]["follower"]["error_final_m"]
            .as_f64()
            .unwrap()
    );
}

#[test]
fn scenario_file_with_a_typo_is_refused_with_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/paper.toml"
    ))
    .unwrap()
    .replace("period_s = 0.02", "periode_s = 0.02");
    std::fs::write(dir.path().join("s.toml"), text).unwrap();
    let out = robosync(&["run", "s.toml"], dir.path());
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("link") && err.contains("periode_s"), "{err}");
}

#[test]
fn scenario_show_prints_the_preset_and_help_teaches() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(&["scenario", "show"], dir.path());
    assert!(out.status.success());
    let paper = include_str!("../../../scenarios/paper.toml");
    assert_eq!(String::from_utf8_lossy(&out.stdout), paper);
    let help = robosync(&["run", "--help"], dir.path());
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(
        text.contains("--set") && text.contains("summary.json"),
        "{text}"
    );
}

#[test]
fn the_rosbot_scenario_reports_drift_and_energy() {
    let dir = tempfile::tempdir().unwrap();
    let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/rosbot.toml");
    let out = robosync(
        &[
            "run",
            file,
            "--set",
            "duration_s=10",
            "--out",
            "rb",
            "--json",
        ],
        dir.path(),
    );
    let summary = ok_json(&out);
    for id in ["leader", "follower"] {
        let r = &summary["robots"][id];
        assert!(r["energy_rad2_per_s"].as_f64().unwrap() > 0.0, "{r}");
        let drift = r["realism"]["odometry_drift_max_m"].as_f64().unwrap();
        assert!(drift > 0.0, "{r}");
        assert!(
            r["realism"]["rate_limited_steps"].as_u64().unwrap() > 0,
            "{r}"
        );
    }
    assert_eq!(summary["scenario"]["realism"]["limits"], true);
    // Without realism there is no realism entry, but the energy is there.
    let out = robosync(
        &[
            "run",
            "--set",
            "duration_s=2",
            "--set",
            "metrics.settle_s=1",
            "--out",
            "p",
            "--json",
        ],
        dir.path(),
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let l = &summary["robots"]["leader"];
    assert!(l["realism"].is_null() && l["energy_rad2_per_s"].as_f64().unwrap() > 0.0);
    assert!(summary["scenario"]["realism"].is_null());
}

/// `robosync … | head -1`: a reader that closes the pipe early ends the output quietly
/// (exit 0, no panic), for the printed lines and for a long emitted text alike.
#[test]
fn a_closed_pipe_ends_the_output_without_a_panic() {
    use std::io::{BufRead, BufReader};
    for args in [
        // ~15 lines per robot: far more than a pipe buffer holds.
        &[
            "scenario",
            "show",
            "--resolved",
            "--set",
            "fleet.followers=20000",
        ][..],
        &["scenario", "check", "--set", "fleet.followers=10"][..],
    ] {
        let mut child = common::spawn_piped(common::bin().args(args));
        let mut first = String::new();
        let stdout = child.stdout.take().unwrap();
        BufReader::new(stdout).read_line(&mut first).unwrap();
        // The reader is gone: the rest of the output meets a closed pipe.
        let out = common::wait_bounded(child, std::time::Duration::from_secs(60));
        let err = common::stderr(&out);
        assert!(!first.is_empty(), "{args:?}: no first line; {err}");
        assert!(out.status.success(), "{args:?}: {:?} {err}", out.status);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// The issue's ten-line scenario: everything not written comes from the paper.
const TEN_LINES: &str = "name = \"fleet10\"
duration_s = 12.0

[link]
cipher = \"aead\"

[topology]
kind = \"chain\"

[fleet]
followers = 10
";

#[test]
fn a_ten_line_fleet_scenario_runs_as_written_and_shows_resolved() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("fleet10.toml"), TEN_LINES).unwrap();
    let out = robosync(&["run", "fleet10.toml", "--json"], dir.path());
    let summary = ok_json(&out);
    assert_eq!(summary["robots"].as_object().unwrap().len(), 11);
    assert!(summary["robots"]["f10"].is_object(), "{summary}");
    let out = robosync(
        &["scenario", "show", "--resolved", "fleet10.toml"],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.matches("[[robots]]").count(), 11, "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("cipher = \"aead\" ") && l.ends_with("# paper: \"chaos\"")),
        "{text}"
    );
    assert!(
        text.contains("lambda2 = [[2.0, 0.0], [0.0, 2.0]]"),
        "{text}"
    );
    // What it prints runs as the same scenario.
    std::fs::write(dir.path().join("full.toml"), &text).unwrap();
    let again = robosync(&["scenario", "show", "--resolved", "full.toml"], dir.path());
    assert_eq!(String::from_utf8(again.stdout).unwrap(), text);
    // Without --resolved the fleet stays a [fleet] table.
    let out = robosync(&["scenario", "show", "fleet10.toml"], dir.path());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("[fleet]") && text.matches("[[robots]]").count() == 1,
        "{text}"
    );
}
