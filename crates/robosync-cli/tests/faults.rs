//! The fault schedule, on real processes.
//!
//! 1. `robosync fleet scenarios/faults.toml --faults scenarios/faults/schedule.toml`: ten
//!    nodes (the leader and nine followers, session links; no `[safety]`, the scenario file
//!    says why) in real time; the leader SIGKILLed at t = 4 s and restarted at 6 s, follower
//!    f3 killed at 9 s and restarted at 11 s, f5 frozen (SIGSTOP) from 13 s to 15 s, f7
//!    starved to a fifth of the CPU (SIGSTOP/SIGCONT every 50 ms) from 17 s to 20 s; 24 s of
//!    simulated time after 3 s of start-up (51–91 s of wall time measured in the debug build
//!    on a 2-core machine at load 10–12: late nodes finish their steps late; about 35 s when
//!    the nodes keep time).
//! 2. A link cut in network namespaces (leader and two followers, `ip link set eth0 down`
//!    for 2 s), its records checked by the same library; it needs root and `ip netns` and
//!    elsewhere says why and returns (about 15 s).
//!
//! Asserted (safety bounds, with the slack the schedule states): every follower commands
//! zero within `link.timeout_s` + 0.3 s of its last held frame and never moves on a state
//! older than that; every follower moves again after every recovery; no frame is accepted
//! twice; no state is held after a newer one (with `[safety]` in the scenario, no two robots
//! closer than the simulator's bound: the library's unit tests show that check). The times
//! to track again and the memory growth depend on the machine's load: printed (with their
//! pass/fail against 1 s and 8 MiB in faults.json), not asserted.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::netns::{star_fleet, TIMEOUT_S};
use common::{bin, read_json, run_bounded};
use robosync_net::faults::{check, Bounds, Process, Recovery};
use robosync_net::NodeRecord;
use std::time::{Duration, Instant};

const SCENARIO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/faults.toml");
const SCHEDULE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../scenarios/faults/schedule.toml"
);

fn verdict<'a>(report: &'a serde_json::Value, what: &str) -> &'a serde_json::Value {
    report["verdicts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["invariant"].as_str().unwrap().contains(what))
        .unwrap_or_else(|| panic!("no verdict {what}: {report}"))
}

#[test]
fn ten_nodes_keep_their_invariants_through_kills_restarts_a_freeze_and_starvation() {
    let dir = tempfile::tempdir().unwrap();
    let started = Instant::now();
    let out = run_bounded(
        bin().current_dir(dir.path()).args([
            "fleet",
            SCENARIO,
            "--faults",
            SCHEDULE,
            "--time-scale",
            "1",
            "--startup-s",
            "3",
            "--out",
            "run",
        ]),
        Duration::from_secs(120),
    );
    let wall = started.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    println!(
        "{}",
        stderr
            .lines()
            .filter(|l| l.starts_with("fleet:"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    println!("fault run: {wall:.1} s of wall time");
    assert!(!stderr.contains("node(s) failed"), "{stderr}");
    let report = read_json(&dir.path().join("run/faults.json"));
    // Exit 1 only when an invariant failed (the report says which).
    let passed = report["verdicts"]
        .as_array()
        .unwrap()
        .iter()
        .all(|v| v["pass"] != false);
    assert_eq!(out.status.success(), passed, "{stderr}");
    let executed = report["executed"].as_array().unwrap();
    assert_eq!(executed.len(), 7, "{report}");
    for e in executed {
        assert!(e["pid"].as_u64().unwrap() > 0, "{e}");
        let late = e["t_s"].as_f64().unwrap() - e["at_s"].as_f64().unwrap();
        // The harness's own bound: a fault within 1 s of its time, even on a loaded machine.
        assert!(
            (0.0..1.0).contains(&late),
            "fault carried out {late} s late: {e}"
        );
    }
    for what in ["zero within", "twice", "older"] {
        let v = verdict(&report, what);
        assert_eq!(v["pass"], true, "{v}");
    }
    let tracking = verdict(&report, "tracks again");
    assert!(
        !tracking["measured"]
            .as_str()
            .unwrap()
            .contains("never moved again"),
        "{tracking}"
    );
    // The restarted leader and follower, the frozen and the starved one.
    let recoveries = report["recoveries"].as_array().unwrap();
    assert_eq!(recoveries.len(), 4, "{report}");
    assert_eq!(recoveries[0]["followers"].as_array().unwrap().len(), 9);
    let memory = verdict(&report, "memory");
    assert_ne!(memory["pass"], serde_json::Value::Null, "{memory}");
    let md = std::fs::read_to_string(dir.path().join("run/faults.md")).unwrap();
    assert!(
        md.contains("| invariant | bound | measured | result |"),
        "{md}"
    );
    let nodes = read_json(&dir.path().join("run/nodes.json"));
    assert_eq!(nodes["by_node"].as_object().unwrap().len(), 10);
}

#[test]
fn a_link_cut_in_network_namespaces_keeps_the_invariants() {
    // Leader namespace with v1 10.98.1.1 and v2 10.98.2.1; followers with eth0 10.98.k.2.
    let (cut_at_s, restore_at_s, duration_s) = (4.0, 6.0, 9.0);
    let Some(mut fleet) = star_fleet(98, ["fl", "ff1", "ff2"], "cut", duration_s) else {
        return;
    };
    fleet.spawn_nodes(&["--set", "metrics.settle_s=4"]);
    let (t_cut, t_restore) = fleet.cut_link(1, cut_at_s, restore_at_s);
    fleet.lab.wait_all_succeeded(Duration::from_secs(60));
    let processes: Vec<Process> = ["follower", "follower2"]
        .iter()
        .map(|id| Process {
            record: serde_json::from_slice::<NodeRecord>(&std::fs::read(fleet.record(id)).unwrap())
                .unwrap(),
            follower: true,
            from_flight: false,
            memory: Vec::new(),
        })
        .collect();
    let recoveries = [Recovery {
        label: "link of follower restored".into(),
        at_s: t_restore,
        followers: vec!["follower".into()],
    }];
    let bounds = Bounds {
        timeout_s: TIMEOUT_S,
        slack_s: 0.3,
        recovery_s: 1.0,
        memory_growth_kib: 8192,
        origin_unix_ns: fleet.origin,
        time_scale: 1.0,
        memory_warmup_s: 2.0,
    };
    let verdicts = check(&processes, &recoveries, &bounds, None);
    println!("link cut at t = {t_cut:.3} s, restored at t = {t_restore:.3} s");
    for v in &verdicts {
        println!(
            "{}: {} (bound {}) {:?}",
            v.invariant, v.measured, v.bound, v.pass
        );
        for d in &v.details {
            println!("  {d}");
        }
    }
    let by = |what: &str| {
        verdicts
            .iter()
            .find(|v| v.invariant.contains(what))
            .unwrap()
    };
    for what in ["zero within", "twice", "older"] {
        assert_eq!(by(what).pass, Some(true), "{:?}", by(what));
    }
    assert!(
        !by("tracks again").measured.contains("never"),
        "{:?}",
        by("tracks again")
    );
    // The cut-off follower did stop: the cut was seen.
    let cut = &processes[0].record;
    assert!(cut.stats.timeouts >= 1, "{:?}", cut.stats);
    assert!(
        cut.series
            .t_s
            .iter()
            .zip(&cut.series.stopped)
            .any(|(t, s)| *s && *t > t_cut && *t < t_restore),
        "the follower never stopped during the cut"
    );
    drop(fleet);
}
