//! `robosync bench sim`: the grid fleet converging, any scenario with --set, the path that
//! ran, and the refusal to time a run that diverges. No timing is asserted.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{ok_json, robosync, stderr};

/// A scenario over the paper preset whose followers' gains make RK4 at 1 ms blow up.
const DIVERGING: &str = r#"
name = "diverging"
duration_s = 0.5

[metrics]
settle_s = 0.2

[fleet]
followers = 12
layout = "grid"

[gains.follower]
lambda1 = 2.5
lambda2 = [[1e6, 0.0], [0.0, 1e6]]
lambda3 = [[1e6, 0.0], [0.0, 1e6]]
"#;

#[test]
fn the_grid_fleet_converges_and_reports_its_path_and_memory() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &[
            "bench",
            "sim",
            "--robots",
            "48",
            "--duration",
            "3",
            "--threads",
            "1",
            "--json",
        ],
        dir.path(),
    );
    let j = ok_json(&out);
    assert_eq!(j["robots"], 49);
    assert_eq!(j["steps"], 3000);
    assert!(j["robot_steps_per_s"].as_f64().unwrap() > 0.0);
    // Every follower starts 0.1 m from its slot and closes in on it.
    let start = j["worst_follower_start_error_m"].as_f64().unwrap();
    let end = j["worst_follower_final_error_m"].as_f64().unwrap();
    assert!((start - 0.1).abs() < 1e-12, "start {start}");
    assert!(end < 0.5 * start, "worst error {start} m → {end} m");
    let paths = j["paths"].as_array().unwrap();
    assert_eq!(paths.len(), 2);
    assert_eq!(paths[0]["role"], "leader");
    assert_eq!(paths[0]["integrator"], "scalar");
    assert_eq!(paths[1]["robots"], 48);
    assert_eq!(paths[1]["vector"], true);
    assert_eq!(paths[1]["blocked"], true);
    let isa = paths[1]["instruction_set"].as_str().unwrap();
    assert!(
        ["avx512f", "avx2", "sse2", "neon", "portable"].contains(&isa),
        "{isa}"
    );
    assert_eq!(j["instruction_set"], isa);
    assert_eq!(j["packs"], 6);
    assert!(j["state_bytes_per_robot"].as_f64().unwrap() > 100.0);
    if cfg!(target_os = "linux") {
        assert!(j["peak_rss_delta_bytes"].as_u64().is_some(), "{j}");
    }
}

#[test]
fn rounds_run_the_fleet_again_and_report_the_fastest() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["bench", "sim", "--robots", "16", "--duration", "0.2"];
    let mut json = args.to_vec();
    json.extend(["--rounds", "3", "--json"]);
    let j = ok_json(&robosync(&json, dir.path()));
    let rounds: Vec<f64> = j["rounds_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(rounds.len(), 3);
    let fastest = rounds.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(j["seconds"].as_f64().unwrap(), fastest);
    let steps = j["robots"].as_f64().unwrap() * j["steps"].as_f64().unwrap();
    let rate = j["robot_steps_per_s"].as_f64().unwrap();
    assert!((rate - steps / fastest).abs() <= 1e-9 * rate, "{j}");
    // One round by default; the human report lists every round.
    assert_eq!(
        ok_json(&robosync(&[&args[..], &["--json"]].concat(), dir.path()))["rounds_s"]
            .as_array()
            .unwrap()
            .len(),
        1
    );
    let human = robosync(&[&args[..], &["--rounds", "2"]].concat(), dir.path());
    assert!(human.status.success());
    let text = String::from_utf8(human.stdout).unwrap();
    assert!(text.contains("the fastest of 2 rounds: "), "{text}");
    for bad in [&["--rounds", "0"][..], &["--rounds", "101"][..]] {
        let refused = robosync(&[&args[..], bad].concat(), dir.path());
        assert!(!refused.status.success());
        let e = stderr(&refused);
        assert!(e.contains("--rounds"), "{e}");
    }
    // With --safety each round runs the fleet without and then with the filter.
    let safe = ok_json(&robosync(
        &[&args[..], &["--rounds", "2", "--safety", "--json"]].concat(),
        dir.path(),
    ));
    let ratio = safe["ratio_with_over_without"].as_f64().unwrap();
    assert!(ratio > 0.0 && ratio.is_finite(), "{safe}");
}

#[test]
fn the_human_report_names_the_path_and_the_convergence() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &["bench", "sim", "--robots", "8", "--duration", "0.2"],
        dir.path(),
    );
    common::assert_success(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("robot-steps/s"), "{text}");
    assert!(text.contains("path: the leader: scalar RK4"), "{text}");
    assert!(
        text.contains("path: 8 followers: vector kernel ("),
        "{text}"
    );
    assert!(
        text.contains("worst follower error 0.1000 m at t = 0 s"),
        "{text}"
    );
    assert!(
        text.contains("bytes of integration state per robot"),
        "{text}"
    );
}

#[test]
fn any_scenario_runs_with_set_and_duration_and_reports_the_path_it_took() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("chain.toml");
    std::fs::write(
        &file,
        "name = \"chain\"\n[fleet]\nfollowers = 9\n[topology]\nkind = \"chain\"\n",
    )
    .unwrap();
    let f = file.to_str().unwrap();
    let args = |extra: &[&'static str]| {
        let mut v = vec![
            "bench",
            "sim",
            "--scenario",
            f,
            "--duration",
            "0.3",
            "--json",
        ];
        v.extend_from_slice(extra);
        v
    };
    let j = ok_json(&robosync(&args(&[]), dir.path()));
    assert_eq!(j["scenario"], "chain");
    assert_eq!(j["robots"], 10, "the leader and the fleet's 9");
    assert_eq!(j["steps"], 300);
    assert_eq!(j["paths"][1]["vector"], true);
    assert_eq!(
        j["paths"][1]["blocked"], false,
        "a chain steps one step at a time"
    );

    let j = ok_json(&robosync(
        &args(&["--set", "realism.odometry=true"]),
        dir.path(),
    ));
    assert_eq!(j["paths"][0]["integrator"], "scalar+realism");
    let isa = robosync_sim::kernel::instruction_set();
    assert_eq!(
        j["paths"][1]["integrator"],
        format!("vector-realism-{isa}").as_str()
    );
    assert_eq!(j["paths"][1]["vector"], true);
    assert_eq!(j["paths"][1]["blocked"], false);
    assert_eq!(j["paths"][1]["robots"], 9);
    assert_eq!(j["instruction_set"], isa);

    // The grid fleet takes --set too.
    let j = ok_json(&robosync(
        &[
            "bench",
            "sim",
            "--robots",
            "10",
            "--duration",
            "0.2",
            "--set",
            "link.period_s=0.05",
            "--json",
        ],
        dir.path(),
    ));
    assert_eq!(j["frames_sent"], 4);
}

#[test]
fn a_diverging_run_is_not_timed_and_the_message_names_what_became_non_finite() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("diverging.toml");
    std::fs::write(&file, DIVERGING).unwrap();
    for json in [false, true] {
        let mut args = vec!["bench", "sim", "--scenario", file.to_str().unwrap()];
        if json {
            args.push("--json");
        }
        let out = robosync(&args, dir.path());
        assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
        assert!(out.stdout.is_empty(), "no rate printed");
        let err = stderr(&out);
        assert!(err.contains("diverging: not timed"), "{err}");
        assert!(err.contains("12 robot(s)"), "{err}");
        assert!(err.contains("the first, f1, has non-finite x, y"), "{err}");
    }
    // The same fleet with the paper gains is timed.
    let out = robosync(
        &[
            "bench",
            "sim",
            "--scenario",
            file.to_str().unwrap(),
            "--set",
            "gains.follower.lambda2=[[2.0, 0.0], [0.0, 2.0]]",
            "--set",
            "gains.follower.lambda3=[[3.0, 0.0], [0.0, 3.0]]",
            "--json",
        ],
        dir.path(),
    );
    assert!(ok_json(&out)["robot_steps_per_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn the_grid_fleet_refuses_robot_overrides_and_robots_with_a_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &["bench", "sim", "--robots", "4", "--set", "robots.1.x_m=3"],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--scenario FILE"), "{}", stderr(&out));
    let out = robosync(
        &["bench", "sim", "--robots", "4", "--scenario", "x.toml"],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    let out = robosync(
        &["bench", "sim", "--robots", "4", "--set", "link.period_s=-1"],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("link.period_s"), "{}", stderr(&out));
}

#[test]
fn bench_sweep_times_the_readme_sweep_both_ways_with_the_same_rows() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &[
            "bench",
            "sweep",
            "--set",
            "duration_s=0.5",
            "--set",
            "metrics.settle_s=0.2",
            "--rounds",
            "1",
            "--threads",
            "2",
            "--json",
        ],
        dir.path(),
    );
    let j = ok_json(&out);
    assert_eq!(j["runs"], 125);
    assert_eq!(j["same_rows"], true);
    assert_eq!(j["unbatched_s"].as_array().unwrap().len(), 1);
    assert!(j["ratio"].as_f64().unwrap() > 0.0);
    let out = robosync(&["bench", "sweep", "--rounds", "0"], dir.path());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

#[test]
fn bench_roofline_reports_every_rung_and_the_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let v = ok_json(&robosync(
        &[
            "bench",
            "roofline",
            "--robots",
            "40",
            "--duration",
            "0.05",
            "--rounds",
            "1",
            "--json",
        ],
        dir.path(),
    ));
    assert_eq!(v["robots"], 41);
    assert_eq!(v["steps"], 50);
    let rungs = v["rungs"].as_array().unwrap();
    let names: Vec<&str> = rungs.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names.first(), Some(&"minimal"));
    assert_eq!(names.last(), Some(&"engine"));
    assert_eq!(names.len(), 8);
    assert!(rungs
        .iter()
        .all(|r| r["robot_steps_per_s"].as_f64().unwrap() > 0.0));
    assert!(v["ratio"].as_f64().unwrap() > 0.0);
    assert_eq!(rungs[0]["of_minimal"].as_f64(), Some(1.0));
}
