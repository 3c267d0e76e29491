//! A real network partition: the leader and two followers run as `robosync` processes in
//! three network namespaces of their own, joined by veth pairs (addresses 10.99.x.x exist
//! only inside those namespaces). One follower's link is cut for 2 s (`ip link set eth0
//! down`) and restored. The cut-off follower must command zero velocity within its link
//! timeout of the cut and track again soon after the link returns; the other follower must
//! not notice; no frame may be accepted twice. The measured times are printed.
//!
//! Needs root and `ip netns`; elsewhere the test says why and returns. The namespaces carry
//! this process's id and are deleted (after the nodes are killed) even when the test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::netns::{ip, Lab, RECOVERY_JSON5};
use common::{
    keygen_psk, read_json, record_series, sleep_until_unix_ns, three_robot_scenario, unix_ns,
};
use std::time::Duration;

/// Seconds of silence after which a follower stops (`link.timeout_s` of the paper preset).
const TIMEOUT_S: f64 = 0.5;
/// Slack for scheduling on a loaded machine and the 10 ms recording period.
const SLACK_S: f64 = 0.15;

#[test]
fn a_follower_cut_off_for_two_seconds_stops_in_time_and_resumes_while_the_other_is_unaffected() {
    // Leader namespace with v1 10.99.1.1 and v2 10.99.2.1; followers with eth0 10.99.k.2.
    let mut lab = match Lab::star(99, &["l", "f1", "f2"]) {
        Ok(lab) => lab,
        Err(why) => {
            println!("skipped: network namespaces are not available here ({why})");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let scenario = three_robot_scenario(dir.path());
    let key = dir.path().join("fleet.key");
    let zenoh = dir.path().join("recovery.json5");
    std::fs::write(&zenoh, RECOVERY_JSON5).unwrap();
    keygen_psk(&key);
    let origin = unix_ns() + 3_000_000_000;
    let (cut_at_s, restore_at_s, duration_s) = (5.0, 7.0, 11.0);
    let record = |id: &str| dir.path().join(format!("{id}.json"));
    let common = |mut v: Vec<String>| {
        v.extend([
            scenario.display().to_string(),
            "--set".into(),
            "link.cipher=\"aead\"".into(),
            "--set".into(),
            format!("duration_s={duration_s}"),
            "--fleet".into(),
            "partition".into(),
            "--origin-unix-ns".into(),
            origin.to_string(),
            "--psk".into(),
            key.display().to_string(),
            "--zenoh-config".into(),
            zenoh.display().to_string(),
        ]);
        v
    };
    let s = |x: &str| x.to_string();
    lab.spawn(
        "leader",
        0,
        &common(vec![
            s("leader"),
            s("--listen"),
            s("tcp/10.99.1.1:7447"),
            s("--listen"),
            s("tcp/10.99.2.1:7447"),
        ]),
    );
    for (k, id) in [(1, "follower"), (2, "follower2")] {
        lab.spawn(
            id,
            k,
            &common(vec![
                s("follower"),
                s("--id"),
                s(id),
                s("--connect"),
                format!("tcp/10.99.{k}.1:7447"),
                s("--record"),
                record(id).display().to_string(),
            ]),
        );
    }
    let at = |t_s: f64| sleep_until_unix_ns(origin + (t_s * 1e9) as u64);
    let sim_now = || (unix_ns() as f64 - origin as f64) / 1e9;
    at(cut_at_s);
    let f1 = lab.namespaces[1].clone();
    ip(&["-n", &f1, "link", "set", "eth0", "down"]).unwrap();
    let t_cut = sim_now();
    at(restore_at_s);
    ip(&["-n", &f1, "link", "set", "eth0", "up"]).unwrap();
    let t_restore = sim_now();
    let outputs = lab.wait_all(Duration::from_secs(60));
    for (name, out) in &outputs {
        assert!(
            out.status.success(),
            "{name} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let stderr_of = |name: &str| {
        outputs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, o)| String::from_utf8_lossy(&o.stderr).to_string())
            .unwrap()
    };
    let read = |id: &str| read_json(&record(id));

    // The cut-off follower.
    let rec = read("follower");
    let stats = &rec["stats"];
    assert_eq!(stats["frames_accepted_twice"], 0, "{stats}");
    let (sr_t, sr_stopped) = record_series(&rec);
    let first_stop = sr_t
        .iter()
        .zip(&sr_stopped)
        .find(|(t, s)| **s && **t > t_cut)
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("follower never stopped: {}", stderr_of("follower")));
    let resumed = sr_t
        .iter()
        .zip(&sr_stopped)
        .find(|(t, s)| !**s && **t > first_stop)
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("follower never resumed: {}", stderr_of("follower")));
    let time_to_stop = first_stop - t_cut;
    let time_to_resume = resumed - t_restore;
    println!(
        "partition: link cut at t = {t_cut:.3} s, restored at t = {t_restore:.3} s; \
         follower stopped {time_to_stop:.3} s after the cut (timeout {TIMEOUT_S} s) and \
         resumed {time_to_resume:.3} s after the link returned; {} timeouts, {} frames accepted",
        stats["timeouts"], stats["frames_accepted"]
    );
    println!("follower events:\n{}", stderr_of("follower"));
    assert!(
        time_to_stop <= TIMEOUT_S + SLACK_S,
        "stopped {time_to_stop:.3} s after the cut"
    );
    assert!(resumed > t_restore, "resumed before the link returned");
    assert!(
        time_to_resume <= 1.0,
        "resumed {time_to_resume:.3} s after the link returned"
    );
    assert!(stats["timeouts"].as_u64().unwrap() >= 1, "{stats}");

    // The other follower tracked throughout.
    let rec2 = read("follower2");
    let stats2 = &rec2["stats"];
    assert_eq!(stats2["frames_accepted_twice"], 0, "{stats2}");
    assert_eq!(
        stats2["timeouts"],
        0,
        "{stats2}: {}",
        stderr_of("follower2")
    );
    let (s2_t, s2_stopped) = record_series(&rec2);
    let stopped_during = s2_t
        .iter()
        .zip(&s2_stopped)
        .filter(|(t, s)| **s && **t > 1.0)
        .count();
    assert_eq!(
        stopped_during,
        0,
        "follower2 stopped: {}",
        stderr_of("follower2")
    );
    drop(lab);
}
