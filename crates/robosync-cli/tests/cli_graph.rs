//! End-to-end tests of `robosync graph`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

mod common;

use common::{assert_success, ok_json, robosync};

/// The paper preset with `followers` followers in a line behind the leader.
fn fleet_toml(followers: usize) -> String {
    let out = robosync_cli_scenario_show();
    let head = &out[..out.find("[[robots]]").unwrap()];
    let mut s = head.replace("name = \"paper\"", "name = \"fleet\"");
    s.push_str(
        "[[robots]]\nid = \"leader\"\nrole = \"leader\"\nx_m = 0.0\ny_m = 0.0\ntheta_rad = 0.0\nxi0_mps = [0.1, 0.1]\n\n",
    );
    for i in 1..=followers {
        s.push_str(&format!(
            "[[robots]]\nid = \"f{i}\"\nrole = \"follower\"\nx_m = {x}\ny_m = 0.0\ntheta_rad = 0.0\nxi0_mps = [0.1, 0.1]\noffset_m = [{x}, 0.0]\n\n",
            x = -0.5 * i as f64
        ));
    }
    s
}

fn robosync_cli_scenario_show() -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(&["scenario", "show"], dir.path());
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn paper_graph_prints_the_star_and_writes_the_drawing() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(&["graph"], dir.path());
    assert_success(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("every follower hears the leader"), "{text}");
    assert!(text.contains("all real parts > 0: yes"), "{text}");
    for f in ["graph.png", "graph.svg"] {
        let p = dir.path().join("out/paper-graph").join(f);
        assert!(p.metadata().map(|m| m.len() > 1000).unwrap_or(false), "{f}");
    }
}

#[test]
fn ring_json_has_complex_eigenvalues_and_the_matrices() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("fleet.toml"), fleet_toml(3)).unwrap();
    let out = robosync(
        &[
            "graph",
            "fleet.toml",
            "--set",
            "topology.kind=ring",
            "--out",
            "g",
            "--json",
        ],
        dir.path(),
    );
    let v = ok_json(&out);
    assert_eq!(v["robots"], 4);
    assert_eq!(v["edges"], 4);
    assert_eq!(v["reachability"]["all_reachable"], true);
    assert_eq!(v["reachability"]["max_depth"], 3);
    assert_eq!(
        v["nodes"][1]["listens_to"],
        serde_json::json!(["leader", "f3"])
    );
    assert_eq!(
        v["matrices"]["pinned"],
        serde_json::json!([[2.0, 0.0, -1.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
    );
    let sp = &v["spectrum"];
    assert_eq!(sp["all_real_parts_positive"], true);
    let min = sp["min_real_part"].as_f64().unwrap();
    assert!((min - 0.245_122_333_753_307).abs() < 1e-12, "{min}");
    let ims: Vec<f64> = sp["pinned_eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["im"].as_f64().unwrap())
        .collect();
    assert!(ims
        .iter()
        .any(|&im| (im.abs() - 0.744_861_766_619_744).abs() < 1e-12));
    assert_eq!(v["files"].as_array().unwrap().len(), 2);
    assert!(dir.path().join("g/graph.png").exists());
}

#[test]
fn chain_of_twelve_is_exact_and_large_fleets_omit_the_matrices() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("fleet.toml"), fleet_toml(11)).unwrap();
    let out = robosync(
        &[
            "graph",
            "fleet.toml",
            "--set",
            "topology.kind=chain",
            "--json",
        ],
        dir.path(),
    );
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["reachability"]["max_depth"], 11);
    for e in v["spectrum"]["pinned_eigenvalues"].as_array().unwrap() {
        assert_eq!((e["re"].as_f64(), e["im"].as_f64()), (Some(1.0), Some(0.0)));
    }
    assert!(dir.path().join("out/fleet-graph/graph.svg").exists());

    std::fs::write(dir.path().join("big.toml"), fleet_toml(60)).unwrap();
    let out = robosync(&["graph", "big.toml", "--json"], dir.path());
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["matrices"].is_null());
    assert_eq!(v["spectrum"]["count"], 60);
    assert!(v["omitted"][0].as_str().unwrap().contains("matrices"));
}

#[test]
fn unreachable_follower_exits_2_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("fleet.toml"), fleet_toml(3)).unwrap();
    let out = robosync(
        &[
            "graph",
            "fleet.toml",
            "--set",
            "topology.kind=edges",
            "--set",
            r#"topology.edges=[["f1", "leader"], ["f2", "f3"], ["f3", "f2"]]"#,
        ],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not reachable: f2, f3"), "{err}");
    assert!(!dir.path().join("out").exists());
}
