//! `robosync certs`, `robosync acl` and a fleet over mutual TLS with access control, end to
//! end (loopback, ephemeral ports, every child bounded).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{assert_success, bin, ok_json, run_bounded};
use std::time::Duration;

#[test]
fn certs_writes_a_ca_and_node_certificates_and_refuses_to_overwrite() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let pki = dir.path().join("pki");
    let make = || {
        bin()
            .args(["certs", "--nodes", "leader,follower", "--out"])
            .arg(&pki)
            .output()
            .unwrap()
    };
    let out = make();
    assert_success(&out);
    for f in [
        "ca.pem",
        "ca.key",
        "leader.pem",
        "leader.key",
        "follower.pem",
        "follower.key",
    ] {
        assert!(pki.join(f).is_file(), "missing {f}");
    }
    let mode = std::fs::metadata(pki.join("follower.key"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o600);
    let again = make();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("refusing to overwrite"));
}

#[test]
fn acl_prints_the_access_control_section_of_the_fleet() {
    let out = bin().args(["acl", "--fleet", "lab"]).output().unwrap();
    let v = ok_json(&out);
    let acl = &v["access_control"];
    assert_eq!(acl["default_permission"], "deny");
    let rules = acl["rules"].as_array().unwrap();
    let leader = rules.iter().find(|r| r["id"] == "leader-puts").unwrap();
    assert_eq!(
        leader["key_exprs"],
        serde_json::json!([
            "robosync/lab/leader/hs/follower",
            "robosync/lab/leader/state/follower"
        ])
    );
    let bad = bin().args(["acl", "--fleet", "a b"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn a_tcp_endpoint_with_tls_flags_is_refused_with_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let pki = dir.path().join("pki");
    assert!(bin()
        .args(["certs", "--nodes", "leader", "--out"])
        .arg(&pki)
        .output()
        .unwrap()
        .status
        .success());
    let out = run_bounded(
        bin()
            .args(["leader", "--listen", "tcp/127.0.0.1:1", "--tls-ca"])
            .arg(pki.join("ca.pem"))
            .arg("--tls-cert")
            .arg(pki.join("leader.pem"))
            .arg("--tls-key")
            .arg(pki.join("leader.key")),
        Duration::from_secs(30),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("tls/127.0.0.1:1"), "{err}");
}

#[test]
fn a_fleet_runs_over_mutual_tls_with_access_control() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_bounded(
        bin().current_dir(dir.path()).args([
            "fleet",
            "--tls",
            "--set",
            "duration_s=4",
            "--set",
            "metrics.settle_s=2",
            "--time-scale",
            "10",
            // The nodes' TLS handshakes take a debug build well over a second on a loaded
            // machine; frames sent before a link is up are lost, so give them time.
            "--startup-s",
            "5",
            "--out",
            "tls-run",
            "--json",
        ]),
        Duration::from_secs(120),
    );
    let summary = ok_json(&out);
    let accepted = summary["link"]["frames_accepted"].as_u64().unwrap();
    println!("fleet --tls (access control on by default): {accepted} frames accepted");
    let link = &summary["link"];
    let sent = link["frames_sent"].as_u64().unwrap();
    // Every frame accounted for, none twice, and most of them accepted: what does not depend
    // on how fast the machine brings the links up (a link up late loses its first frames).
    assert_eq!(sent, 200, "{link}");
    assert_eq!(
        accepted + link["frames_lost"].as_u64().unwrap(),
        sent,
        "{link}"
    );
    assert!(accepted >= sent / 2, "{link}");
    assert!(
        link["frames_refused"].as_object().unwrap().is_empty(),
        "{link}"
    );
    assert_eq!(link["frames_accepted_twice"], 0);
}

#[test]
fn bench_link_runs_over_mutual_tls() {
    let out = run_bounded(
        bin().args([
            "bench",
            "link",
            "--tls",
            "--followers",
            "2",
            "--rate",
            "50",
            "--duration",
            "1",
            "--json",
        ]),
        Duration::from_secs(60),
    );
    let r = ok_json(&out);
    println!(
        "bench link --tls: {} of {} frames, p50 {} µs",
        r["frames_accepted"], r["frames_sent"], r["latency_p50_us"]
    );
    assert!(r["frames_accepted"].as_u64().unwrap() > 0, "{r}");
}

/// A development PKI for `nodes` in `dir/pki` (loopback names), its path.
fn pki(dir: &std::path::Path, nodes: &str) -> std::path::PathBuf {
    let pki = dir.join("pki");
    let out = bin()
        .args(["certs", "--loopback", "--nodes", nodes, "--out"])
        .arg(&pki)
        .output()
        .unwrap();
    assert_success(&out);
    pki
}

#[test]
fn a_node_over_tls_enforces_the_access_control_unless_told_not_to() {
    let dir = tempfile::tempdir().unwrap();
    let pki = pki(dir.path(), "leader");
    let leader = |extra: &[&str]| {
        let port = common::free_port();
        let out = run_bounded(
            bin()
                .args(["leader", "--duration-s", "0.05"])
                .args(["--listen", &format!("tls/127.0.0.1:{port}")])
                .arg("--tls-ca")
                .arg(pki.join("ca.pem"))
                .arg("--tls-cert")
                .arg(pki.join("leader.pem"))
                .arg("--tls-key")
                .arg(pki.join("leader.key"))
                .args(extra),
            Duration::from_secs(60),
        );
        assert_success(&out);
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let default = leader(&[]);
    assert!(default.contains("access control enforced"), "{default}");
    let off = leader(&["--no-acl"]);
    assert!(off.contains("access control OFF (--no-acl)"), "{off}");
}

#[test]
fn a_fake_robot_over_tls_needs_the_fleet_s_access_control_or_an_explicit_no() {
    let dir = tempfile::tempdir().unwrap();
    let pki = pki(dir.path(), "follower-bridge");
    let robot = |extra: &[&std::ffi::OsStr]| {
        let port = common::free_port();
        run_bounded(
            bin()
                .args(["ros2", "fake-robot", "--namespace", "/follower"])
                .args(["--duration-s", "0.2"])
                .args(["--listen", &format!("tls/127.0.0.1:{port}")])
                .arg("--tls-ca")
                .arg(pki.join("ca.pem"))
                .arg("--tls-cert")
                .arg(pki.join("follower-bridge.pem"))
                .arg("--tls-key")
                .arg(pki.join("follower-bridge.key"))
                .args(extra),
            Duration::from_secs(60),
        )
    };
    let refused = robot(&[]);
    assert_eq!(refused.status.code(), Some(2));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("--acl FILE") && err.contains("--no-acl"),
        "{err}"
    );
    // The file `robosync acl` prints is what it takes.
    let acl = dir.path().join("acl.json5");
    let printed = bin()
        .args(["acl", "--set", "ros2.enabled=true", "--fleet", "lab"])
        .output()
        .unwrap();
    assert_success(&printed);
    std::fs::write(&acl, &printed.stdout).unwrap();
    assert_success(&robot(&["--acl".as_ref(), acl.as_os_str()]));
    assert_success(&robot(&["--no-acl".as_ref()]));
    let junk = dir.path().join("junk.json5");
    std::fs::write(&junk, "{ rules: [] }").unwrap();
    let bad = robot(&["--acl".as_ref(), junk.as_os_str()]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("robosync acl SCENARIO"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}

/// A leader, a follower in ROS 2 mode and a stand-in robot over mutual TLS with the fleet's
/// access control, the robot presenting `robot_cert` (a name of the PKI); returns the
/// follower's stderr and the robot's report.
fn ros2_fleet_with_robot_cert(
    dir: &std::path::Path,
    robot_cert: &str,
) -> (String, serde_json::Value) {
    let pki = dir.join("pki");
    if !pki.exists() {
        pki_nodes(dir, "leader,follower,follower-bridge");
    }
    let sets = [
        "--set",
        "link.cipher=\"none\"",
        "--set",
        "ros2.enabled=true",
        "--set",
        "ros2.namespace=\"\"",
    ];
    let acl = dir.join("acl.json5");
    let printed = bin()
        .args(["acl", "--fleet", "lab"])
        .args(sets)
        .output()
        .unwrap();
    assert_success(&printed);
    std::fs::write(&acl, &printed.stdout).unwrap();
    let tls = |cmd: &mut std::process::Command, name: &str| {
        cmd.arg("--tls-ca")
            .arg(pki.join("ca.pem"))
            .arg("--tls-cert")
            .arg(pki.join(format!("{name}.pem")))
            .arg("--tls-key")
            .arg(pki.join(format!("{name}.key")));
    };
    let [node_port, robot_port]: [u16; 2] = common::free_ports();
    let (ep, robot_ep) = (
        format!("tls/127.0.0.1:{node_port}"),
        format!("tls/127.0.0.1:{robot_port}"),
    );
    let origin = common::unix_ns() + 3_000_000_000;
    let node = |cmd: &mut std::process::Command| {
        cmd.args(sets)
            .args(["--fleet", "lab", "--time-scale", "5", "--duration-s", "10"])
            .args(["--origin-unix-ns", &origin.to_string()]);
    };
    let mut leader = bin();
    leader.args(["leader", "--listen", &ep]);
    node(&mut leader);
    tls(&mut leader, "leader");
    let leader = common::spawn_piped(&mut leader);
    let mut robot = bin();
    robot
        .args(["ros2", "fake-robot", "--listen", &robot_ep])
        .args(["--time-scale", "5", "--duration-s", "6", "--acl"])
        .arg(&acl);
    tls(&mut robot, robot_cert);
    let robot = common::spawn_piped(&mut robot);
    let mut follower = bin();
    follower.args([
        "follower",
        "--id",
        "follower",
        "--connect",
        &ep,
        "--connect",
        &robot_ep,
    ]);
    node(&mut follower);
    tls(&mut follower, "follower");
    let follower = run_bounded(&mut follower, Duration::from_secs(60));
    assert_success(&follower);
    assert_success(&common::wait_bounded(leader, Duration::from_secs(30)));
    let robot = common::wait_bounded(robot, Duration::from_secs(30));
    assert_success(&robot);
    (
        String::from_utf8_lossy(&follower.stderr).into_owned(),
        serde_json::from_slice(&robot.stdout).unwrap(),
    )
}

fn pki_nodes(dir: &std::path::Path, nodes: &str) {
    let out = bin()
        .args(["certs", "--loopback", "--nodes", nodes, "--out"])
        .arg(dir.join("pki"))
        .output()
        .unwrap();
    assert_success(&out);
}

#[test]
fn another_nodes_certificate_cannot_pose_as_the_robot_bridge() {
    let dir = tempfile::tempdir().unwrap();
    // The bridge's own certificate: odometry arrives and the follower drives the robot.
    let (stderr, robot) = ros2_fleet_with_robot_cert(dir.path(), "follower-bridge");
    assert!(
        stderr.contains("odometry arrives, driving the robot"),
        "{stderr}"
    );
    assert!(robot["commands"].as_u64().unwrap() > 10, "{robot}");
    // The leader's certificate (of the same CA, naming 127.0.0.1 too) on the robot's
    // endpoint: the follower's access control takes no odometry from it and sends it no
    // command, so the follower never drives and the impostor hears nothing.
    let (stderr, robot) = ros2_fleet_with_robot_cert(dir.path(), "leader");
    assert!(
        !stderr.contains("odometry arrives, driving the robot"),
        "{stderr}"
    );
    assert_eq!(robot["commands"], 0, "{robot}");
}
