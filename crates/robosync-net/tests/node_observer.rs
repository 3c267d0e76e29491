//! What a node shows an observer while it runs (the live stream's source): every frame it
//! seals or opens, its counters and, in ROS 2 mode, the Twist and Odometry it exchanges,
//! each checked against the node's own record of the same run.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use robosync_net::ros2::{FakeRobot, FakeRobotConfig};
use robosync_net::{
    run_node_observed_with, FrameEvent, LockstepClock, MemoryBus, NodeConfig, NodeObserver,
    NodeRecord, NodeStats,
};
use robosync_ros::{Odometry, Twist};
use robosync_scenario::{Mode, Scenario};
use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

const SCALE: f64 = 10.0;

#[derive(Debug, Clone)]
struct Frame {
    outcome: &'static str,
    from: String,
    to: String,
    sequence: Option<u64>,
    length_bytes: usize,
    plain_x_m: Option<f64>,
    wire_x_m: Option<f64>,
    decrypted_x_m: Option<f64>,
    wrong_key_x_m: Option<f64>,
}

#[derive(Default)]
struct Seen {
    frames: Mutex<Vec<Frame>>,
    counters: Mutex<Vec<NodeStats>>,
    commands: Mutex<Vec<Vec<u8>>>,
    odometry: Mutex<Vec<Vec<u8>>>,
    rows: Mutex<u64>,
}

impl NodeObserver for Seen {
    fn row(&self, _t_s: f64, _s: &robosync_records::RobotSeries, _k: usize) {
        *self.rows.lock().unwrap() += 1;
    }
    fn frame(&self, f: &FrameEvent<'_>) {
        let m = f.to_json();
        assert_eq!(m["node"], f.node);
        self.frames.lock().unwrap().push(Frame {
            outcome: f.outcome.as_str(),
            from: f.from.into(),
            to: f.to.into(),
            sequence: f.sequence,
            length_bytes: f.length_bytes,
            plain_x_m: f.plain_x_m,
            wire_x_m: f.wire_x_m,
            decrypted_x_m: f.decrypted_x_m,
            wrong_key_x_m: f.wrong_key_x_m,
        });
    }
    fn counters(&self, _t_s: f64, stats: &NodeStats) {
        self.counters.lock().unwrap().push(stats.clone());
    }
    fn ros2_command(&self, _t_s: f64, cdr: &[u8]) {
        self.commands.lock().unwrap().push(cdr.to_vec());
    }
    fn ros2_odometry(&self, _t_s: f64, cdr: &[u8]) {
        self.odometry.lock().unwrap().push(cdr.to_vec());
    }
}

fn config(robot: usize, origin: u64, duration_s: f64, s: &Scenario) -> NodeConfig {
    let mut c = common::psk_config(robot, SCALE, origin, duration_s);
    if !robosync_net::node::needs_psk(s).unwrap() {
        c.psk = None;
    }
    c
}

/// Leader and follower of `s` on one bus, each with an observer; their records and what
/// their observers saw.
fn run(s: &Scenario, duration_s: f64, robot: Option<FakeRobot>) -> Vec<(NodeRecord, Seen)> {
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let origin = common::T0_NS + 100_000_000;
    let (bus, stop) = (&bus, &stop);
    let jobs: Vec<common::Job<'_, (NodeRecord, Seen)>> = (0..2)
        .map(|i| {
            Box::new(move |clock: &LockstepClock| {
                let seen = Seen::default();
                let c = config(i, origin, duration_s, s);
                let r = run_node_observed_with(s, &c, bus, clock, stop, |_| {}, &seen).unwrap();
                (r, seen)
            }) as common::Job<'_, (NodeRecord, Seen)>
        })
        .collect();
    let out = common::on_lockstep(&common::lockstep(), jobs);
    if let Some(r) = robot {
        r.stop();
    }
    out
}

fn count(frames: &[Frame], outcome: &str) -> u64 {
    frames.iter().filter(|f| f.outcome == outcome).count() as u64
}

#[test]
fn a_chaos_link_shows_every_frame_and_the_counters_end_as_the_record() {
    let s = Scenario::paper(); // link.cipher = chaos
    assert_eq!(s.link.cipher, Mode::Chaos);
    let runs = run(&s, 3.0, None);
    let (leader, lseen) = &runs[0];
    let (follower, fseen) = &runs[1];
    let lf = lseen.frames.lock().unwrap().clone();
    let ff = fseen.frames.lock().unwrap().clone();
    // Every frame sealed, accepted or refused is shown once.
    assert_eq!(count(&lf, "sealed"), leader.stats.frames_sent);
    assert!(
        leader.stats.frames_sent > 100,
        "{}",
        leader.stats.frames_sent
    );
    assert_eq!(count(&ff, "accepted"), follower.stats.frames_accepted);
    let refused: u64 = follower.stats.frames_refused.values().sum();
    assert_eq!(count(&ff, "refused"), refused);
    assert_eq!(count(&ff, "sealed") + count(&lf, "accepted"), 0);
    // The follower decodes the x the leader sealed, frame by frame.
    let sealed: BTreeMap<u64, &Frame> = lf.iter().map(|f| (f.sequence.unwrap(), f)).collect();
    let (mut matched, mut masked) = (0u64, 0u64);
    for f in ff.iter().filter(|f| f.outcome == "accepted") {
        assert_eq!((f.from.as_str(), f.to.as_str()), ("leader", "follower"));
        let l = sealed[&f.sequence.unwrap()];
        assert_eq!(f.wire_x_m, l.wire_x_m);
        assert_eq!(f.length_bytes, l.length_bytes);
        let (plain, dec) = (l.plain_x_m.unwrap(), f.decrypted_x_m.unwrap());
        assert!((plain - dec).abs() < 1e-9, "{plain} vs {dec}");
        // Masked: the wire is (nearly always) far from the plain x.
        masked += u64::from((l.wire_x_m.unwrap() - plain).abs() > 1e-3);
        matched += 1;
    }
    assert!(matched > 100, "{matched}");
    assert!(
        masked * 10 >= matched * 9,
        "{masked} of {matched} frames masked"
    );
    // The leader's trace of its first chaos link is the live one.
    for t in &leader.sent_trace {
        let l = sealed[&t.sequence];
        assert_eq!(
            l.wrong_key_x_m.map(f64::to_bits),
            Some(t.wrong_key_x_m.to_bits())
        );
        assert_eq!(l.plain_x_m, Some(t.plain_x_m));
    }
    for (rec, seen) in &runs {
        let c = seen.counters.lock().unwrap();
        // Every 0.1 s of wall time (3 s at 10×: 0.3 s, so about 3), and the final one.
        assert!(c.len() >= 3, "{} counter reports", c.len());
        assert_eq!(
            c.last().unwrap(),
            &rec.stats,
            "the last report is the final count"
        );
        assert!(c
            .windows(2)
            .all(|w| w[0].steps < w[1].steps || w[1] == rec.stats));
        assert_eq!(
            *seen.rows.lock().unwrap(),
            rec.series.t_s.len() as u64 + rec.stats.rows_dropped
        );
    }
}

#[test]
fn an_aead_link_shows_only_the_header_fields() {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::Aead;
    let runs = run(&s, 2.0, None);
    let (leader, lseen) = &runs[0];
    let (follower, fseen) = &runs[1];
    let lf = lseen.frames.lock().unwrap().clone();
    let ff = fseen.frames.lock().unwrap().clone();
    assert_eq!(count(&lf, "sealed"), leader.stats.frames_sent);
    assert_eq!(count(&ff, "accepted"), follower.stats.frames_accepted);
    assert!(follower.stats.frames_accepted > 50);
    for f in lf.iter().chain(&ff) {
        assert!(f.sequence.is_some() && f.length_bytes > 32, "{f:?}");
        assert_eq!(
            (f.plain_x_m, f.wire_x_m, f.decrypted_x_m, f.wrong_key_x_m),
            (None, None, None, None),
            "{f:?}"
        );
    }
    let seqs: Vec<u64> = lf.iter().map(|f| f.sequence.unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn a_ros2_follower_shows_the_twist_it_sent_and_the_odometry_it_used() {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::None;
    s.ros2.enabled = true;
    s.ros2.namespace = "/{id}".into();
    s.validate().unwrap();
    // The robot is on the same bus as the nodes: `run` makes its own, so share one here.
    let bus = MemoryBus::new();
    let ls = common::lockstep();
    let (lc, fc, rc) = (ls.participant(), ls.participant(), ls.participant());
    let robot = FakeRobot::start_on(
        Arc::new(bus.clone()),
        FakeRobotConfig {
            namespace: "/follower".into(),
            start: (0.0, 0.0, 0.0),
            odometry_rate_hz: 50.0,
            time_scale: SCALE,
            command_timeout_s: 0.5,
        },
        Box::new(rc),
    )
    .unwrap();
    let stop = AtomicBool::new(false);
    let origin = common::T0_NS + 100_000_000;
    let seen = Seen::default();
    let (_, follower) = std::thread::scope(|scope| {
        let (s, bus, stop, seen) = (&s, &bus, &stop, &seen);
        let l = scope.spawn(move || {
            let c = config(0, origin, 4.0, s);
            run_node_observed_with(s, &c, bus, &lc, stop, |_| {}, &Seen::default())
        });
        let f = scope.spawn(move || {
            let c = config(1, origin, 4.0, s);
            run_node_observed_with(s, &c, bus, &fc, stop, |_| {}, seen)
        });
        (l.join().unwrap().unwrap(), f.join().unwrap().unwrap())
    });
    robot.stop();
    let tr = follower.ros2.as_ref().unwrap();
    let cmds = seen.commands.lock().unwrap();
    // The trace also holds the zero commands of the stop, which come after the run.
    assert_eq!(
        cmds.len(),
        tr.commands.len() - robosync_net::ros2::STOP_REPEATS
    );
    assert!(cmds.len() > 20, "{}", cmds.len());
    for (cdr, c) in cmds.iter().zip(&tr.commands) {
        let t = Twist::from_cdr(cdr).unwrap();
        assert_eq!((t.linear.x, t.angular.z), (c.nu_mps, c.omega_radps));
    }
    let odom = seen.odometry.lock().unwrap();
    assert_eq!(odom.len(), tr.odometry.len());
    assert!(odom.len() > 50, "{}", odom.len());
    for (cdr, o) in odom.iter().zip(&tr.odometry) {
        let (x, y, yaw) = Odometry::from_cdr(cdr).unwrap().planar_pose().unwrap();
        assert_eq!((x, y, yaw), (o.x_m, o.y_m, o.yaw_rad));
    }
}
