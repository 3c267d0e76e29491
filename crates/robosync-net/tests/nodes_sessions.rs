//! Nodes in the session modes on the in-memory bus: handshakes over the transport, zero
//! commands until a session is up, a restarted leader, a replayed handshake; every node a
//! thread on one lockstep clock (simulated time: the same records on any machine).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::{on_lockstep, Job, T0_NS};
use robosync_link::identity::{Roster, StaticKeypair};
use robosync_link::PresharedKey;
use robosync_net::{
    hs_key, merge_records, run_node, run_node_with, run_nodes_in_turn, unix_ns, Clock, InboxLimits,
    LockstepClock, MemoryBus, NodeConfig, NodeRecord, Transport,
};
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const SCALE: f64 = 10.0;

fn scenario(cipher: Mode, followers: usize) -> Scenario {
    let mut s = Scenario::paper();
    for n in 2..=followers {
        let mut f = s.robots[1].clone();
        f.id = format!("follower{n}");
        f.x_m = 0.1 * n as f64;
        f.y_m = -0.1;
        s.robots.push(f);
    }
    s.link.cipher = cipher;
    s
}

/// A key pair per robot and the roster of fleet "test".
fn keys(s: &Scenario) -> (Vec<StaticKeypair>, Roster) {
    common::keys(s, "test")
}

fn config(
    robot: usize,
    origin: u64,
    duration_s: f64,
    kps: &[StaticKeypair],
    roster: &Roster,
) -> NodeConfig {
    common::session_config(robot, "test", SCALE, origin, duration_s, kps, roster)
}

fn run_all(s: &Scenario, configs: &[NodeConfig], bus: &MemoryBus) -> Vec<NodeRecord> {
    common::run_configs(s, configs, bus)
}

/// Rows of a follower before its first accepted frame: all stopped, zero commands.
fn assert_zero_until_first_frame(f: &NodeRecord) {
    let first = f.latency.recent.first().map(|l| l.t_s).unwrap();
    for (i, t) in f.series.t_s.iter().enumerate() {
        if *t < first {
            assert!(f.series.stopped[i], "row at {t} s moved before the session");
            assert_eq!(f.series.robot.nu_mps[i], 0.0);
            assert_eq!(f.series.robot.omega_radps[i], 0.0);
        }
    }
}

#[test]
fn leader_and_two_followers_track_in_session_modes_after_their_handshakes() {
    for (cipher, psk) in [
        (Mode::Session, None),
        (Mode::ChaosSession, None),
        (Mode::Session, Some(PresharedKey::from_bytes([5; 32]))),
    ] {
        let s = scenario(cipher, 2);
        let (kps, roster) = keys(&s);
        let origin = T0_NS + 100_000_000;
        let configs: Vec<NodeConfig> = (0..3)
            .map(|i| NodeConfig {
                psk: psk.clone(),
                ..config(i, origin, 4.0, &kps, &roster)
            })
            .collect();
        let recs = run_all(&s, &configs, &MemoryBus::new());
        assert_eq!(recs[0].stats.handshakes_completed, 2, "{:?}", recs[0].stats);
        for r in &recs[1..] {
            assert_eq!(r.stats.handshakes_completed, 1, "{cipher:?} {:?}", r.stats);
            assert_eq!(r.stats.handshakes_refused, 0);
            assert!(r.stats.frames_accepted > 150, "{cipher:?} {:?}", r.stats);
            assert_eq!(r.stats.frames_accepted_twice, 0);
            assert!(
                r.stats.frames_refused.is_empty(),
                "{:?}",
                r.stats.frames_refused
            );
            assert_zero_until_first_frame(r);
            let first = r.latency.recent.first().unwrap();
            println!(
                "{cipher:?} psk {}: {} first frame at t = {:.3} s, sequence {}",
                psk.is_some(),
                r.id,
                first.t_s,
                first.sequence
            );
        }
        let out = merge_records(&s, &recs).unwrap();
        for m in &out.metrics[1..] {
            assert!(m.errors.error_final_m < 0.05, "{cipher:?} {m:?}");
        }
    }
}

#[test]
fn a_follower_whose_roster_names_another_leader_key_never_moves() {
    let s = scenario(Mode::Session, 1);
    let (kps, roster) = keys(&s);
    let mut wrong = roster.clone();
    wrong
        .robots
        .insert("leader".into(), StaticKeypair::generate().unwrap().public());
    let origin = T0_NS + 100_000_000;
    let mut follower = config(1, origin, 2.0, &kps, &roster);
    follower.identity.as_mut().unwrap().roster = wrong;
    let recs = run_all(
        &s,
        &[config(0, origin, 2.0, &kps, &roster), follower],
        &MemoryBus::new(),
    );
    let (l, f) = (&recs[0], &recs[1]);
    assert_eq!(l.stats.handshakes_completed, 0);
    assert!(l.stats.handshakes_refused > 0, "{:?}", l.stats);
    assert_eq!(l.stats.frames_sent, 0);
    assert_eq!(f.stats.frames_accepted, 0);
    assert_eq!(f.stats.stopped_steps, f.stats.steps);
    assert!(f.series.robot.nu_mps.iter().all(|v| *v == 0.0));
    assert!(f.series.robot.omega_radps.iter().all(|v| *v == 0.0));
}

#[test]
fn a_restarted_leader_gets_a_new_session_and_no_frame_is_accepted_twice() {
    let s = scenario(Mode::Session, 1);
    let (kps, roster) = keys(&s);
    let bus = MemoryBus::new();
    let never = AtomicBool::new(false);
    let origin = T0_NS + 100_000_000;
    let (s_ref, bus_ref, never_ref, kps_ref, roster_ref) = (&s, &bus, &never, &kps, &roster);
    let jobs: Vec<Job<'_, Vec<NodeRecord>>> = vec![
        Box::new(move |clock: &LockstepClock| {
            let c = config(1, origin, 6.0, kps_ref, roster_ref);
            vec![run_node_with(s_ref, &c, bus_ref, clock, never_ref, |_| {}).unwrap()]
        }),
        Box::new(move |clock: &LockstepClock| {
            let c = config(0, origin, 2.0, kps_ref, roster_ref);
            let first = run_node_with(s_ref, &c, bus_ref, clock, never_ref, |_| {}).unwrap();
            clock.sleep(Duration::from_secs_f64(1.0 / SCALE));
            // A new leader process: same key pair, new responder, no session.
            let c = config(0, origin, 6.0, kps_ref, roster_ref);
            let second = run_node_with(s_ref, &c, bus_ref, clock, never_ref, |_| {}).unwrap();
            vec![first, second]
        }),
    ];
    let mut out = on_lockstep(&common::lockstep(), jobs);
    let (second, first, follower) = (
        out[1].pop().unwrap(),
        out[1].pop().unwrap(),
        out[0].pop().unwrap(),
    );
    assert_eq!(first.stats.handshakes_completed, 1);
    assert_eq!(second.stats.handshakes_completed, 1, "{:?}", second.stats);
    assert_eq!(
        follower.stats.handshakes_completed, 2,
        "{:?}",
        follower.stats
    );
    assert_eq!(follower.stats.frames_accepted_twice, 0);
    assert_eq!(follower.stats.timeouts, 1, "{:?}", follower.stats);
    assert!(
        follower.stats.frames_refused.is_empty(),
        "{:?}",
        follower.stats.frames_refused
    );
    // Both sessions count from 0: the second one's frames are accepted too.
    let after: Vec<_> = follower
        .latency
        .recent
        .iter()
        .filter(|l| l.t_s > 3.0)
        .collect();
    assert!(after.len() > 50, "{}", after.len());
    assert!(!follower.series.stopped.last().unwrap());
    let gap = after.first().unwrap().t_s - 2.0;
    println!(
        "leader away 1.0 s (simulated); follower tracked again {gap:.2} s after it stopped, \
         {} frames of the second session",
        after.len()
    );
}

#[test]
fn a_replayed_recorded_handshake_gets_no_session_from_a_new_leader() {
    let s = scenario(Mode::Session, 1);
    let (kps, roster) = keys(&s);
    let bus = MemoryBus::new();
    let all = InboxLimits {
        capacity: 10_000,
        ..InboxLimits::default()
    };
    let tape = bus
        .subscribe_with(&hs_key("test", "follower", "leader"), all)
        .unwrap();
    let origin = T0_NS + 100_000_000;
    let recs = run_all(
        &s,
        &[
            config(0, origin, 1.0, &kps, &roster),
            config(1, origin, 1.0, &kps, &roster),
        ],
        &bus,
    );
    assert_eq!(recs[1].stats.handshakes_completed, 1);
    let mut recorded = Vec::new();
    while let Some(b) = tape.try_recv() {
        recorded.push(b);
    }
    assert!(recorded.len() >= 3, "{}", recorded.len());

    // A new leader, and an attacker that replays the recorded follower messages over and over.
    let bus = MemoryBus::new();
    let done = AtomicBool::new(false);
    let never = AtomicBool::new(false);
    let (s_ref, bus_ref, done_ref, never_ref) = (&s, &bus, &done, &never);
    let (kps_ref, roster_ref, recorded_ref) = (&kps, &roster, &recorded);
    let jobs: Vec<Job<'_, (Option<NodeRecord>, u64)>> = vec![
        Box::new(move |clock: &LockstepClock| {
            let c = config(0, clock.unix_ns(), 1.5, kps_ref, roster_ref);
            let r = run_node_with(s_ref, &c, bus_ref, clock, never_ref, |_| {}).unwrap();
            done_ref.store(true, Ordering::Relaxed);
            (Some(r), 0)
        }),
        Box::new(move |clock: &LockstepClock| {
            let p = bus_ref
                .publisher(&hs_key("test", "follower", "leader"))
                .unwrap();
            let mut sent = 0u64;
            while !done_ref.load(Ordering::Relaxed) {
                for m in recorded_ref {
                    p.put(m).unwrap();
                    sent += 1;
                }
                clock.sleep(Duration::from_millis(5));
            }
            (None, sent)
        }),
    ];
    let mut out = on_lockstep(&common::lockstep(), jobs);
    println!("replayed {} messages", out[1].1);
    let leader = out[0].0.take().unwrap();
    assert_eq!(leader.stats.handshakes_completed, 0);
    assert!(leader.stats.handshakes_refused > 0, "{:?}", leader.stats);
    assert_eq!(leader.stats.frames_sent, 0);
}

#[test]
fn a_session_node_without_an_identity_or_with_a_roster_of_another_fleet_is_refused() {
    let s = scenario(Mode::Session, 1);
    let (kps, roster) = keys(&s);
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let mut c = config(1, unix_ns(), 1.0, &kps, &roster);
    c.identity = None;
    let e = run_node(&s, &c, &bus, &stop, |_| {}).unwrap_err();
    assert!(e.to_string().contains("--roster"), "{e}");
    assert!(e.to_string().contains("robosync keygen --fleet"), "{e}");
    let mut c = config(1, unix_ns(), 1.0, &kps, &roster);
    c.fleet = "other".into();
    let e = run_node(&s, &c, &bus, &stop, |_| {}).unwrap_err();
    assert!(e.to_string().contains("fleet \"test\""), "{e}");
    let mut small = roster.clone();
    small.robots.remove("leader");
    let mut c = config(1, unix_ns(), 1.0, &kps, &roster);
    c.identity.as_mut().unwrap().roster = small;
    let e = run_node(&s, &c, &bus, &stop, |_| {}).unwrap_err();
    assert!(
        e.to_string().contains("\"leader\" is not in the roster"),
        "{e}"
    );
    let mut c = config(1, unix_ns(), 1.0, &kps, &roster);
    c.identity.as_mut().unwrap().keypair = kps[0].clone();
    let e = run_node(&s, &c, &bus, &stop, |_| {}).unwrap_err();
    assert!(e.to_string().contains("follower.key"), "{e}");
}

#[test]
fn a_node_rekeys_at_link_rekey_s_without_losing_a_frame() {
    let mut s = scenario(Mode::Session, 1);
    let (kps, roster) = keys(&s);
    let origin = T0_NS + 100_000_000;
    let run = |s: &Scenario| {
        let configs: Vec<NodeConfig> = (0..2)
            .map(|i| config(i, origin, 4.2, &kps, &roster))
            .collect();
        run_all(s, &configs, &MemoryBus::new())
    };
    // The default (120 s): one session for the whole run.
    let recs = run(&s);
    assert_eq!(recs[1].stats.handshakes_completed, 1, "{:?}", recs[1].stats);
    // Every simulated second: a session at the start and one rekey a second after each.
    s.link.rekey_s = 1.0;
    let recs = run(&s);
    let (l, f) = (&recs[0].stats, &recs[1].stats);
    println!(
        "rekey_s = 1: {} handshakes, {} frames accepted",
        f.handshakes_completed, f.frames_accepted
    );
    assert_eq!(f.handshakes_completed, 5, "{f:?}");
    assert_eq!(l.handshakes_completed, 5, "{l:?}");
    assert!(f.frames_refused.is_empty(), "{f:?}");
    assert_eq!(f.frames_accepted_twice, 0);
    assert_eq!(f.timeouts, 0, "{f:?}");
    // 4.2 s at 50 Hz from the first session on: no frame lost to a rekey.
    assert!(f.frames_accepted >= 205, "{f:?}");
}

#[test]
fn nodes_run_in_turn_on_one_thread_give_the_records_of_the_lockstep_clock() {
    for cipher in [Mode::Session, Mode::ChaosSession] {
        let mut s = scenario(cipher, 2);
        s.link.rekey_s = 1.0;
        let (kps, roster) = keys(&s);
        let origin = T0_NS + 100_000_000;
        let configs: Vec<NodeConfig> = (0..3)
            .map(|i| config(i, origin, 3.5, &kps, &roster))
            .collect();
        let lockstep = run_all(&s, &configs, &MemoryBus::new());
        let mut instants = 0u64;
        let in_turn = run_nodes_in_turn(&s, &configs, &MemoryBus::new(), T0_NS, &[], |_| {
            instants += 1
        })
        .unwrap();
        assert_eq!(
            in_turn[1].stats.handshakes_completed, 4,
            "{:?}",
            in_turn[1].stats
        );
        assert!(in_turn[1].stats.frames_accepted > 100);
        common::assert_same_records(&lockstep, &in_turn);
        // Time moved once per step (every node steps at the same instants).
        assert_eq!(instants, in_turn[0].stats.steps, "{cipher:?}");
    }
}
