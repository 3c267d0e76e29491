//! The node logic on the in-memory bus: a leader and two followers as threads on one
//! lockstep clock (simulated time: the same records on any machine, as fast as it goes).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{on_lockstep, Job, T0_NS};
use robosync_net::{
    merge_records, run_node, run_node_with, unix_ns, Clock, LockstepClock, MemoryBus, NodeConfig,
    NodeEvent, NodeRecord,
};
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;
use std::time::Duration;

const SCALE: f64 = 10.0;

fn three_robots(cipher: Mode) -> Scenario {
    let mut s = Scenario::paper();
    let mut f2 = s.robots[1].clone();
    f2.id = "follower2".into();
    f2.x_m = 0.2;
    f2.y_m = -0.1;
    s.robots.push(f2);
    s.link.cipher = cipher;
    s
}

fn config(robot: usize, origin: u64, duration_s: f64) -> NodeConfig {
    common::psk_config(robot, SCALE, origin, duration_s)
}

fn run_all(s: &Scenario, duration_s: f64) -> Vec<NodeRecord> {
    let all: Vec<usize> = (0..s.robots.len()).collect();
    common::run_on_bus(s, &all, 100_000_000, |i, origin| {
        config(i, origin, duration_s)
    })
}

#[test]
fn leader_and_two_followers_converge_in_every_mode_without_double_acceptance() {
    for cipher in [Mode::None, Mode::Chaos, Mode::Aead, Mode::ChaosAead] {
        let s = three_robots(cipher);
        let recs = run_all(&s, 4.0);
        for r in &recs[1..] {
            assert!(r.stats.frames_accepted > 150, "{cipher:?} {:?}", r.stats);
            assert_eq!(r.stats.frames_accepted_twice, 0);
            assert!(
                r.stats.frames_refused.is_empty(),
                "{:?}",
                r.stats.frames_refused
            );
            assert_eq!(r.latency.histogram.count(), r.stats.frames_accepted);
        }
        let out = merge_records(&s, &recs).unwrap();
        assert!(
            out.metrics[0].errors.error_final_m < 0.1,
            "{:?}",
            out.metrics[0]
        );
        for m in &out.metrics[1..] {
            // Started 0.22 m away (follower2) or together; after 4 s it has synchronised.
            assert!(m.errors.error_final_m < 0.05, "{cipher:?} {m:?}");
        }
        assert_eq!(out.link.frames_accepted_twice, 0);
        if cipher == Mode::Chaos {
            assert!(!out.cipher_trace.t_s.is_empty());
            assert!(out.link.max_decryption_error < 1e-9);
        }
    }
}

#[test]
fn a_lockstep_run_of_three_nodes_gives_the_same_records_every_time() {
    for cipher in [Mode::Chaos, Mode::Aead] {
        let s = three_robots(cipher);
        let first = run_all(&s, 1.0);
        let second = run_all(&s, 1.0);
        common::assert_same_records(&first, &second);
        // On the simulated clock no deadline is ever missed and every frame arrives within
        // the step it was sent in or the next one.
        for r in &first {
            assert_eq!(r.stats.missed_deadlines, 0, "{}: {:?}", r.id, r.stats);
            assert_eq!(r.stats.max_lateness_s, 0.0, "{}", r.id);
        }
        for r in &first[1..] {
            // 1 s at 50 Hz from t = 0: frames 0..=49, all of them accepted.
            assert_eq!(
                r.stats.frames_accepted, 50,
                "{cipher:?} {}: {:?}",
                r.id, r.stats
            );
        }
    }
}

#[test]
fn followers_stop_within_the_timeout_when_the_leader_dies_and_resume_when_it_returns() {
    let s = three_robots(Mode::Aead);
    let bus = MemoryBus::new();
    let never = AtomicBool::new(false);
    let origin = T0_NS + 100_000_000;
    let events: Mutex<Vec<(usize, NodeEvent)>> = Mutex::new(Vec::new());
    let (bus, never, events, s_ref) = (&bus, &never, &events, &s);
    let mut jobs: Vec<Job<'_, Vec<NodeRecord>>> = (1..3)
        .map(|i| {
            Box::new(move |clock: &LockstepClock| {
                vec![
                    run_node_with(s_ref, &config(i, origin, 6.0), bus, clock, never, |e| {
                        events.lock().unwrap().push((i, e.clone()))
                    })
                    .unwrap(),
                ]
            }) as Job<'_, Vec<NodeRecord>>
        })
        .collect();
    jobs.push(Box::new(move |clock: &LockstepClock| {
        // The first leader runs until t = 2 s and then dies.
        let first = run_node_with(s_ref, &config(0, origin, 2.0), bus, clock, never, |_| {});
        // Away for 1.5 s of simulated time, then a new leader process with the same origin.
        clock.sleep(Duration::from_secs_f64(1.5 / SCALE));
        let second = run_node_with(s_ref, &config(0, origin, 6.0), bus, clock, never, |_| {});
        vec![first.unwrap(), second.unwrap()]
    }));
    let mut out = on_lockstep(&common::lockstep(), jobs);
    let leaders = out.pop().unwrap();
    let (first, second) = (leaders[0].clone(), leaders[1].clone());
    let followers: Vec<NodeRecord> = out.into_iter().flatten().collect();
    assert!(second.first_row > first.first_row + first.series.t_s.len() as u64);
    let timeout = s.link.timeout_s;
    for f in &followers {
        assert_eq!(f.stats.frames_accepted_twice, 0);
        assert!(
            f.stats.frames_refused.is_empty(),
            "{:?}",
            f.stats.frames_refused
        );
        assert_eq!(f.stats.timeouts, 1, "{:?}", f.stats);
        // The last frame of the first leader, and the first of the second.
        let before: Vec<_> = f.latency.recent.iter().filter(|l| l.t_s < 2.5).collect();
        let last_before = before.last().unwrap();
        let first_after = f
            .latency
            .recent
            .iter()
            .find(|l| l.t_s > last_before.t_s + timeout)
            .unwrap();
        assert!(first_after.sequence > last_before.sequence);
        // Stopped rows: exactly the silent stretch beyond the timeout (at row resolution).
        let stopped_t: Vec<f64> = f
            .series
            .t_s
            .iter()
            .zip(&f.series.stopped)
            .filter(|(t, st)| **st && **t > 1.0)
            .map(|(t, _)| *t)
            .collect();
        let (t0, t1) = (stopped_t[0], *stopped_t.last().unwrap());
        let row = s.output.record_period_s;
        assert!(
            t0 > last_before.t_s + timeout - 1e-9,
            "{t0} vs {}",
            last_before.t_s
        );
        assert!(
            t0 <= last_before.t_s + timeout + row + s.step_s + 1e-9,
            "{t0}"
        );
        assert!(t1 < first_after.t_s + 1e-9);
        // While stopped the robot does not move.
        let i0 = f.series.t_s.iter().position(|t| *t == t0).unwrap();
        let i1 = f.series.t_s.iter().position(|t| *t == t1).unwrap();
        assert_eq!(f.series.robot.x_m[i0], f.series.robot.x_m[i1]);
        assert!(f.series.robot.nu_mps[i0..=i1].iter().all(|v| *v == 0.0));
        // After the restart it tracks again.
        assert!(!f.series.stopped.last().unwrap());
    }
    let ev = events.lock().unwrap();
    for i in 1..3 {
        let kinds: Vec<&str> = ev
            .iter()
            .filter(|(j, _)| *j == i)
            .map(|(_, e)| match e {
                NodeEvent::Started { .. } => "started",
                NodeEvent::Receiving { .. } => "receiving",
                NodeEvent::TimedOut { .. } => "timed_out",
                NodeEvent::Stopped { .. } => "stopped",
                _ => "other",
            })
            .collect();
        assert_eq!(
            kinds,
            ["started", "receiving", "timed_out", "receiving", "stopped"]
        );
    }
}

#[test]
fn a_stop_request_ends_a_node_with_its_record() {
    let s = three_robots(Mode::None);
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(true);
    let r = run_node(&s, &config(0, unix_ns(), 50.0), &bus, &stop, |_| {}).unwrap();
    assert_eq!(r.stop_reason, "signal");
    assert_eq!(r.stats.steps, 0);
}

#[test]
fn an_aead_follower_without_a_secret_is_refused_with_the_fix() {
    let s = three_robots(Mode::Aead);
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let mut c = config(1, unix_ns(), 1.0);
    c.psk = None;
    let e = run_node(&s, &c, &bus, &stop, |_| {}).unwrap_err();
    assert!(e.to_string().contains("--psk"), "{e}");
}

#[test]
fn a_leader_restarted_with_a_new_origin_never_reuses_a_nonce_and_the_follower_follows() {
    use robosync_link::frame::decode;
    use robosync_net::Transport;
    let mut s = Scenario::paper();
    s.link.cipher = Mode::Aead;
    let bus = MemoryBus::new();
    // An observer that keeps every frame (an inbox holds the newest 64 by default).
    let wire = bus
        .subscribe_with(
            &robosync_net::state_key("test", "leader", "follower"),
            robosync_net::InboxLimits {
                capacity: 100_000,
                ..Default::default()
            },
        )
        .unwrap();
    let never = AtomicBool::new(false);
    let origin = T0_NS + 100_000_000;
    let (bus_ref, never_ref, s_ref) = (&bus, &never, &s);
    let jobs: Vec<Job<'_, Option<NodeRecord>>> = vec![
        Box::new(move |clock: &LockstepClock| {
            Some(
                run_node_with(
                    s_ref,
                    &config(1, origin, 30.0),
                    bus_ref,
                    clock,
                    never_ref,
                    |_| {},
                )
                .unwrap(),
            )
        }),
        Box::new(move |clock: &LockstepClock| {
            // The first start runs 1 s of simulated time from the shared origin.
            run_node_with(
                s_ref,
                &config(0, origin, 1.0),
                bus_ref,
                clock,
                never_ref,
                |_| {},
            )
            .unwrap();
            // A new start in a later second with its own origin: its sequence numbers begin
            // at 0.
            let next_second = (clock.unix_ns() / 1_000_000_000 + 1) * 1_000_000_000;
            clock.sleep(Duration::from_nanos(next_second - clock.unix_ns()));
            let c = config(0, clock.unix_ns(), 1.0);
            run_node_with(s_ref, &c, bus_ref, clock, never_ref, |_| {}).unwrap();
            None
        }),
    ];
    let follower = on_lockstep(&common::lockstep(), jobs)
        .swap_remove(0)
        .unwrap();
    let mut pairs = Vec::new();
    while let Some(b) = wire.try_recv() {
        let h = decode(&b).unwrap().header;
        pairs.push((h.stream.0, h.sequence));
    }
    let streams: std::collections::BTreeSet<u64> = pairs.iter().map(|p| p.0).collect();
    assert_eq!(streams.len(), 2, "{streams:?}");
    let unique: std::collections::BTreeSet<(u64, u64)> = pairs.iter().copied().collect();
    assert_eq!(
        unique.len(),
        pairs.len(),
        "a (stream, sequence) pair repeated"
    );
    assert!(pairs.iter().filter(|p| p.1 == 0).count() >= 1);
    // The follower accepted the frames of both starts and refused none.
    assert!(
        follower.stats.frames_refused.is_empty(),
        "{:?}",
        follower.stats.frames_refused
    );
    assert!(
        follower.stats.frames_accepted as usize >= pairs.len() - 2,
        "{:?}",
        follower.stats
    );
    assert_eq!(follower.stats.frames_accepted_twice, 0);
}
