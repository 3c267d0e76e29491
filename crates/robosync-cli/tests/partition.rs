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

use common::netns::{star_fleet, stderr_of, TIMEOUT_S};
use common::{read_json, record_series};
use std::time::Duration;

/// Slack for scheduling on a loaded machine and the 10 ms recording period.
const SLACK_S: f64 = 0.15;

#[test]
fn a_follower_cut_off_for_two_seconds_stops_in_time_and_resumes_while_the_other_is_unaffected() {
    // Leader namespace with v1 10.99.1.1 and v2 10.99.2.1; followers with eth0 10.99.k.2.
    let (cut_at_s, restore_at_s, duration_s) = (5.0, 7.0, 11.0);
    let Some(mut fleet) = star_fleet(99, ["l", "f1", "f2"], "partition", duration_s) else {
        return;
    };
    fleet.spawn_nodes(&[]);
    let (t_cut, t_restore) = fleet.cut_link(1, cut_at_s, restore_at_s);
    let outputs = fleet.lab.wait_all_succeeded(Duration::from_secs(60));
    let stderr_of = |name: &str| stderr_of(&outputs, name);
    let read = |id: &str| read_json(&fleet.record(id));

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
    drop(fleet);
}
