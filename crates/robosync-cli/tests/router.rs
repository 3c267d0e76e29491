//! Hosts joined through a router: a leader host, a followers host and a router host as three
//! network namespaces (the router's namespace is the hub of both veth pairs, so the leader
//! and the followers can reach each other only through it). The router is `robosync router`
//! (the zenoh crate in router mode) with mutual TLS and the fleet's access control; the
//! nodes run in client mode over TLS, in the aead mode. A certificate of the fleet's CA that
//! names no robot ("stranger", on the followers' host) gets nothing through the router; the
//! router is killed (SIGKILL) and restarted 1 s later, which the followers survive like a link
//! cut: zero velocity within the link timeout, tracking again after the restart, no frame
//! accepted twice. The measured times are printed.
//!
//! Needs root and `ip netns`; elsewhere the test says why and returns. Bounded: 12 s of run
//! time, every process stops by itself or is killed on drop.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::netns::{star_fleet, stderr_of, TIMEOUT_S};
use common::{assert_success, bin, read_json, record_series};
use std::time::Duration;

/// Slack for scheduling on a loaded machine and the 10 ms recording period.
const SLACK_S: f64 = 0.25;

#[test]
fn nodes_on_two_hosts_meet_through_a_router_that_keeps_strangers_out_and_survives_a_restart() {
    // Router namespace with v1 10.98.1.1 (leader host) and v2 10.98.2.1 (followers host).
    let (kill_at_s, restart_at_s, duration_s) = (5.0, 6.0, 10.0);
    let hosts = ["router", "leader", "followers"];
    let Some(mut fleet) = star_fleet(98, hosts, "lab", duration_s) else {
        return;
    };
    let pki = fleet.dir.path().join("pki");
    assert_success(
        &bin()
            .args([
                "certs",
                "--nodes",
                "leader,follower,follower2,router,stranger",
            ])
            .args([
                "--node-san",
                "router=10.98.1.1",
                "--node-san",
                "router=10.98.2.1",
            ])
            .arg("--out")
            .arg(&pki)
            .output()
            .unwrap(),
    );
    // t = 0 three seconds after the certificates.
    fleet.start_clock();
    let tls = |id: &str| -> Vec<String> {
        let f = |name: String| pki.join(name).display().to_string();
        vec![
            "--tls-ca".into(),
            f("ca.pem".into()),
            "--tls-cert".into(),
            f(format!("{id}.pem")),
            "--tls-key".into(),
            f(format!("{id}.key")),
        ]
    };
    let s = |x: &str| x.to_string();
    let router_args = |duration_s: f64| {
        let mut v = vec![s("router")];
        v.extend(fleet.scenario_args());
        v.extend([
            s("--listen"),
            s("tls/10.98.1.1:7447"),
            s("--listen"),
            s("tls/10.98.2.1:7447"),
            s("--duration-s"),
            duration_s.to_string(),
        ]);
        v.extend(tls("router"));
        v
    };
    let node = |role: &str, id: Option<&str>, host: u8| {
        let mut v = vec![s(role)];
        if let Some(id) = id {
            v.extend([
                s("--id"),
                s(id),
                s("--record"),
                fleet.record(id).display().to_string(),
            ]);
        }
        let mut v = fleet.node_args(v);
        v.extend([
            s("--mode"),
            s("client"),
            s("--connect"),
            format!("tls/10.98.{host}.1:7447"),
        ]);
        v.extend(tls(id.unwrap_or("leader")));
        v
    };
    let router_again = router_args(duration_s - restart_at_s + 3.0);
    let router = router_args(60.0);
    let leader = node("leader", None, 1);
    let followers = ["follower", "follower2"].map(|id| (id, node("follower", Some(id), 2)));
    // The stranger: a certificate of the fleet's CA naming no robot, on the followers' host,
    // listening to everything of the fleet and forging frames into it from t = 1 s to 4 s.
    let mut stranger = vec![
        s("attacker"),
        fleet.scenario.display().to_string(),
        s("--fleet"),
        s("lab"),
    ];
    stranger.extend([
        s("--connect"),
        s("tls/10.98.2.1:7447"),
        s("--duration-s"),
        s("3"),
        s("--inject"),
        s("--json"),
    ]);
    stranger.extend(tls("stranger"));
    fleet.lab.spawn("router", 0, &router);
    fleet.lab.spawn("leader", 1, &leader);
    for (id, args) in &followers {
        fleet.lab.spawn(id, 2, args);
    }
    fleet.at(1.0);
    fleet.lab.spawn("stranger", 2, &stranger);
    fleet.at(kill_at_s);
    let first_router = fleet.lab.kill("router");
    let t_kill = fleet.sim_now();
    fleet.at(restart_at_s);
    fleet.lab.spawn("router2", 0, &router_again);
    let t_restart = fleet.sim_now();
    let outputs = fleet.lab.wait_all_succeeded(Duration::from_secs(60));
    let text = |name: &str| stderr_of(&outputs, name);
    let router_log = String::from_utf8_lossy(&first_router.stderr).to_string();
    assert!(
        router_log.contains("router mode") && router_log.contains("access control enforced"),
        "{router_log}"
    );

    // The stranger saw nothing of the fleet.
    let (_, so) = outputs.iter().find(|(n, _)| n == "stranger").unwrap();
    let report: serde_json::Value = serde_json::from_slice(&so.stdout).unwrap();
    assert_eq!(
        report["frames_seen"], 0,
        "the stranger saw frames: {report}"
    );
    assert_eq!(report["injected"], 0, "{report}");

    for id in ["follower", "follower2"] {
        let rec = read_json(&fleet.record(id));
        let stats = &rec["stats"];
        assert_eq!(stats["frames_accepted_twice"], 0, "{id}: {stats}");
        assert_eq!(
            stats["frames_refused"],
            serde_json::json!({}),
            "{id}: nothing forged reached it: {stats}"
        );
        assert_eq!(
            stats["frames_received"], stats["frames_accepted"],
            "{id}: {stats}"
        );
        let (t, stopped) = record_series(&rec);
        let tracking_before = t
            .iter()
            .zip(&stopped)
            .any(|(t, s)| !*s && *t > 1.0 && *t < kill_at_s);
        assert!(
            tracking_before,
            "{id} never tracked through the router: {}",
            text(id)
        );
        let first_stop = t
            .iter()
            .zip(&stopped)
            .find(|(t, s)| **s && **t > t_kill)
            .map(|(t, _)| *t)
            .unwrap_or_else(|| panic!("{id} never stopped: {}", text(id)));
        let resumed = t
            .iter()
            .zip(&stopped)
            .find(|(t, s)| !**s && **t > first_stop)
            .map(|(t, _)| *t)
            .unwrap_or_else(|| panic!("{id} never tracked again: {}", text(id)));
        println!(
            "router: {id}: router killed at t = {t_kill:.3} s, restarted at t = {t_restart:.3} s; \
             zero velocity {:.3} s after the kill (timeout {TIMEOUT_S} s), tracking again {:.3} s \
             after the restart; {} frames accepted",
            first_stop - t_kill,
            resumed - t_restart,
            stats["frames_accepted"]
        );
        assert!(
            first_stop - t_kill <= TIMEOUT_S + SLACK_S,
            "{id} stopped {:.3} s after the kill",
            first_stop - t_kill
        );
        assert!(
            resumed > t_restart,
            "{id} tracked before the router was back"
        );
        // Bounded, not timed: the client's retry (100–200 ms), TLS and the declarations.
        assert!(
            resumed - t_restart <= 3.0,
            "{id} tracked again {:.3} s after the restart: {}",
            resumed - t_restart,
            text(id)
        );
    }
    drop(fleet);
}
