//! Hardened nodes on the in-memory bus: a flood on a follower's key, a wall clock stepped by
//! NTP, late frames, and the zero command of a panicking ROS 2 follower. Runs of several
//! nodes are on one lockstep clock (simulated time: the same records on any machine).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_link::{LeaderState, LinkConfig, LinkSecret, NodeId, Sender};
use robosync_net::clock::FakeAction;
use robosync_net::{
    merge_records, run_node, run_node_with, state_key, unix_ns, Clock, FakeClock, Lockstep,
    MemoryBus, NodeConfig, NodeEvent, Transport,
};
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// The wall reading at the start of a lockstep run, ns (2026-01-01T00:00:00Z).
const T0_NS: u64 = 1_767_225_600_000_000_000;

fn config(robot: usize, origin: u64, duration_s: f64, time_scale: f64) -> NodeConfig {
    NodeConfig {
        robot,
        fleet: "hard".into(),
        time_scale,
        origin_unix_ns: origin,
        duration_s,
        psk: None,
        identity: None,
    }
}

fn plain() -> Scenario {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::None;
    s
}

#[test]
fn a_flood_of_junk_and_one_huge_sample_leave_the_follower_s_loop_and_frames_intact() {
    let s = plain();
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let scale = 10.0;
    let duration_s = 6.0;
    let origin = T0_NS + 100_000_000;
    let junk = bus
        .publisher(&state_key("hard", "leader", "follower"))
        .unwrap();
    const JUNK: u64 = 100_000;
    let ls = Lockstep::new(T0_NS);
    let (lc, fc, flooder) = (ls.participant(), ls.participant(), ls.participant());
    let (leader, follower, flood_wall) = std::thread::scope(|scope| {
        let (s, bus, stop) = (&s, &bus, &stop);
        let l = scope.spawn(move || {
            run_node_with(
                s,
                &config(0, origin, duration_s, scale),
                bus,
                &lc,
                stop,
                |_| {},
            )
        });
        let f = scope.spawn(move || {
            run_node_with(
                s,
                &config(1, origin, duration_s, scale),
                bus,
                &fc,
                stop,
                |_| {},
            )
        });
        // At t = 1 s of simulated time: 10⁵ junk samples of 64 bytes and one of 64 MiB, all
        // within one step.
        flooder.sleep(Duration::from_millis(200));
        let t0 = std::time::Instant::now();
        let mut sample = [0u8; 64];
        for i in 0..JUNK {
            sample[..8].copy_from_slice(&i.to_le_bytes());
            junk.put(&sample).unwrap();
        }
        junk.put(&vec![0xA5; 64 << 20]).unwrap();
        let flood_wall = t0.elapsed();
        flooder.leave();
        (
            l.join().unwrap().unwrap(),
            f.join().unwrap().unwrap(),
            flood_wall,
        )
    });
    let st = &follower.stats;
    let n_steps = (duration_s / s.step_s).round() as u64;
    eprintln!(
        "flood of {JUNK} samples + 64 MiB in {:.0} ms wall: follower ran {} of {n_steps} steps, \
         {} missed deadlines (leader {}), largest lateness {:.2} ms; {} samples opened, {} dropped \
         unopened (full inbox), {} too large; accepted {} of {} frames sent, refused {:?}",
        flood_wall.as_secs_f64() * 1e3,
        st.steps,
        st.missed_deadlines,
        leader.stats.missed_deadlines,
        st.max_lateness_s * 1e3,
        st.frames_received,
        st.samples_overflowed,
        st.samples_too_large,
        st.frames_accepted,
        leader.stats.frames_sent,
        st.frames_refused,
    );
    // Every step ran.
    assert_eq!(st.steps, n_steps);
    // The huge sample was dropped on arrival; every junk sample was either refused when
    // opened or dropped unopened; none was accepted.
    assert_eq!(st.samples_too_large, 1);
    let refused: u64 = st.frames_refused.values().sum();
    assert_eq!(st.frames_received, st.frames_accepted + refused);
    assert_eq!(
        st.frames_received + st.samples_overflowed,
        JUNK + leader.stats.frames_sent
    );
    assert!(st.frames_accepted <= leader.stats.frames_sent);
    assert_eq!(st.frames_accepted_twice, 0);
    assert_eq!(follower.latency.histogram.count(), st.frames_accepted);
    // The follower kept tracking: frames lost in the flood were only old states.
    assert!(st.frames_accepted > 200, "{st:?}");
    let out = merge_records(&s, &[leader, follower]).unwrap();
    assert!(
        out.metrics[1].errors.error_final_m < 0.05,
        "{:?}",
        out.metrics[1]
    );
}

#[test]
fn an_ntp_step_of_the_wall_clock_neither_stalls_nor_races_the_loop() {
    let s = plain();
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let wire = bus
        .subscribe_with(
            &state_key("hard", "leader", "follower"),
            robosync_net::InboxLimits {
                capacity: 1000,
                ..Default::default()
            },
        )
        .unwrap();
    let t0 = 1_800_000_000_000_000_000;
    let clock = FakeClock::new(t0);
    // An hour back at 0.5 s, two hours forward at 1 s.
    clock.at(
        Duration::from_millis(500),
        FakeAction::StepWall(-3_600_000_000_000),
    );
    clock.at(
        Duration::from_millis(1000),
        FakeAction::StepWall(7_200_000_000_000),
    );
    let rec = run_node_with(&s, &config(0, t0, 2.0, 1.0), &bus, &clock, &stop, |_| {}).unwrap();
    assert_eq!(rec.stop_reason, "completed");
    assert_eq!(rec.stats.steps, 2000);
    assert_eq!(rec.stats.missed_deadlines, 0);
    // Deadlines came from the monotonic clock: 2 s of it for 2 s of steps, no sleep longer
    // than one step.
    let mono = clock.monotonic();
    assert!(
        mono >= Duration::from_millis(1999) && mono <= Duration::from_millis(2001),
        "{mono:?}"
    );
    assert!(clock.longest_sleep() <= Duration::from_millis(1));
    // One frame every 20 ms, time-stamped by the wall clock as it was stepped.
    assert_eq!(rec.stats.frames_sent, 100);
    let mut stamps = Vec::new();
    while let Some(b) = wire.try_recv() {
        stamps.push(
            robosync_link::frame::decode(&b)
                .unwrap()
                .header
                .timestamp_ns as i128,
        );
    }
    assert_eq!(stamps.len(), 100);
    let (t0, hour) = (i128::from(t0), 3_600_000_000_000i128);
    for (q, ts) in stamps.iter().enumerate() {
        let t = q as i128 * 20_000_000;
        let expected = match t {
            t if t < 500_000_000 => t0 + t,
            t if t < 1_000_000_000 => t0 + t - hour,
            t => t0 + t + hour,
        };
        assert!(
            (ts - expected).abs() < 1_000_000,
            "frame {q}: {ts} vs {expected}"
        );
    }
}

#[test]
fn a_stop_request_ends_a_node_waiting_for_a_far_origin_within_one_sleep() {
    let s = plain();
    let bus = MemoryBus::new();
    let stop = Arc::new(AtomicBool::new(false));
    let t0 = 1_800_000_000_000_000_000;
    let clock = FakeClock::new(t0);
    clock.at(Duration::from_secs(1), FakeAction::Set(stop.clone()));
    // The origin is an hour away (or the wall clock was just stepped back by an hour).
    let rec = run_node_with(
        &s,
        &config(1, t0 + 3_600_000_000_000, 10.0, 1.0),
        &bus,
        &clock,
        &stop,
        |_| {},
    )
    .unwrap();
    assert_eq!(rec.stop_reason, "signal");
    assert_eq!(rec.stats.steps, 0);
    let mono = clock.monotonic();
    assert!(mono <= Duration::from_millis(1100), "waited {mono:?}");
}

/// A plain frame of sender start `start` (its stream id) with `sequence`.
fn frame(start: u64, sequence: u64, x: f64) -> Vec<u8> {
    let lc = LinkConfig::new(NodeId(0), NodeId(1)).in_fleet("hard");
    let mut tx =
        Sender::with_stream(lc, &LinkSecret::Plain, robosync_link::StreamId(start)).unwrap();
    tx.resume_at(sequence);
    let mut out = Vec::new();
    let state = LeaderState {
        position: [x, 0.0],
        velocity: [0.0, 0.0],
        acceleration: None,
    };
    tx.seal_into(&state, unix_ns(), &mut out).unwrap();
    out
}

#[test]
fn a_late_frame_never_replaces_the_newer_held_state_but_a_new_start_does() {
    let s = plain();
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let wire = bus
        .publisher(&state_key("hard", "leader", "follower"))
        .unwrap();
    let origin = unix_ns() + 50_000_000;
    let rec = run_node(
        &s,
        &config(1, origin, 0.05, 1.0),
        &bus,
        &stop,
        |e| match e {
            // Before step 0: sequence 10 (x = 5), then the late sequence 9 (x = −5).
            NodeEvent::Started { .. } => {
                wire.put(&frame(100, 10, 5.0)).unwrap();
                wire.put(&frame(100, 9, -5.0)).unwrap();
            }
            // After step 0 opened them: a restarted leader (a new stream) counts from 0 (x = 7).
            NodeEvent::Receiving { .. } => wire.put(&frame(101, 0, 7.0)).unwrap(),
            _ => {}
        },
    )
    .unwrap();
    let st = &rec.stats;
    assert_eq!(st.frames_accepted, 3, "{st:?}");
    assert_eq!(st.frames_late, 1, "{st:?}");
    let r = &rec.series.robot.ref_x_m;
    // The follower's reference is the held leader position plus its offset.
    let offset = r[0] - 5.0;
    assert!((r[1] - offset - 7.0).abs() < 1e-12, "{r:?}");
    assert!(r.iter().all(|x| (x - offset + 5.0).abs() > 1.0), "{r:?}");
}

#[test]
fn a_ros2_follower_that_panics_still_stops_its_robot() {
    use robosync_net::ros2::{FakeRobot, FakeRobotConfig, STOP_REPEATS};
    let mut s = Scenario::paper();
    s.link.cipher = Mode::None;
    s.ros2.enabled = true;
    s.ros2.namespace = "/{id}".into();
    let bus = MemoryBus::new();
    let cmd = bus
        .subscribe_with(
            "follower/cmd_vel",
            robosync_net::InboxLimits {
                capacity: 100_000,
                ..Default::default()
            },
        )
        .unwrap();
    let ls = Lockstep::new(T0_NS);
    let (lc, fc, rc) = (ls.participant(), ls.participant(), ls.participant());
    let robot = FakeRobot::start_on(
        Arc::new(bus.clone()),
        FakeRobotConfig {
            namespace: "/follower".into(),
            start: (0.0, 0.0, 0.0),
            odometry_rate_hz: 50.0,
            time_scale: 10.0,
            command_timeout_s: 0.5,
        },
        Box::new(rc),
    )
    .unwrap();
    let origin = T0_NS + 100_000_000;
    let stop = AtomicBool::new(false);
    let follower = std::thread::scope(|scope| {
        let (s, bus, stop) = (&s, &bus, &stop);
        let f = scope.spawn(move || {
            run_node_with(s, &config(1, origin, 5.0, 10.0), bus, &fc, stop, |e| {
                // A bug that strikes while the robot drives: when the leader goes silent.
                if let NodeEvent::TimedOut { .. } = e {
                    panic!("a bug in the node");
                }
            })
        });
        run_node_with(s, &config(0, origin, 1.5, 10.0), bus, &lc, stop, |_| {}).unwrap();
        lc.leave();
        f.join()
    });
    let _ = robot.stop();
    assert!(follower.is_err(), "the node panicked");
    let mut twists = Vec::new();
    while let Some(b) = cmd.try_recv() {
        twists.push(robosync_ros::Twist::from_cdr(&b).unwrap());
    }
    let zero = robosync_ros::Twist::default();
    let n = twists.len();
    assert!(n > STOP_REPEATS + 10, "{n}");
    // It was driving, then the panic sent the zero command, three times.
    assert_ne!(twists[n - STOP_REPEATS - 1], zero);
    assert!(twists[n - STOP_REPEATS..].iter().all(|t| *t == zero));
}
