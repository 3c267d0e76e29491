//! ROS 2 mode of a follower node, end to end: a leader node, a follower node in ROS 2 mode
//! and a stand-in robot that takes Twist on `<ns>/cmd_vel` and publishes Odometry on
//! `<ns>/odometry/filtered`: over the in-memory bus on a lockstep clock (simulated time, the
//! same records on any machine), and over Zenoh on loopback in real time.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::{free_port, T0_NS};
use robosync_net::ros2::{FakeRobot, FakeRobotConfig, FakeRobotReport, Ros2Trace};
use robosync_net::{
    run_node, run_node_with, unix_ns, Clock, LockstepClock, MemoryBus, NodeConfig, NodeEvent,
    NodeRecord, Transport, ZenohOptions, ZenohTransport,
};
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

const SCALE: f64 = 10.0;

fn ros_scenario() -> Scenario {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::None;
    s.ros2.enabled = true;
    s.ros2.namespace = "/{id}".into();
    s.validate().unwrap();
    s
}

fn config(robot: usize, origin: u64, duration_s: f64) -> NodeConfig {
    NodeConfig {
        robot,
        fleet: "ros".into(),
        time_scale: SCALE,
        origin_unix_ns: origin,
        duration_s,
        psk: None,
        identity: None,
    }
}

fn robot_config() -> FakeRobotConfig {
    FakeRobotConfig {
        namespace: "/follower".into(),
        start: (0.0, 0.0, 0.0),
        odometry_rate_hz: 50.0,
        time_scale: SCALE,
        command_timeout_s: 0.5,
    }
}

struct Outcome {
    leader: NodeRecord,
    follower: NodeRecord,
    robot: FakeRobotReport,
    events: Vec<NodeEvent>,
}

/// Where a run's time comes from.
#[derive(Clone, Copy, PartialEq)]
enum Time {
    /// One lockstep clock for the leader, the follower and the robot (origin `lead_ns` after
    /// its start).
    Lockstep,
    /// The machine's clock (origin `lead_ns` from now).
    Real,
}

/// A leader and a ROS 2 follower node, and a stand-in robot on `robot_t` if given.
#[allow(clippy::too_many_arguments)] // a test helper: each run names its own
fn run(
    s: &Scenario,
    leader_t: &dyn Transport,
    follower_t: &dyn Transport,
    robot_t: Option<Arc<dyn Transport>>,
    time: Time,
    lead_ns: u64,
    leader_s: f64,
    follower_s: f64,
) -> Outcome {
    let stop = AtomicBool::new(false);
    let events = Mutex::new(Vec::new());
    let ls = common::lockstep();
    let (origin, mut clocks) = match time {
        Time::Lockstep => (
            T0_NS + lead_ns,
            (0..3).map(|_| Some(ls.participant())).collect(),
        ),
        Time::Real => (unix_ns() + lead_ns, vec![None, None, None]),
    };
    let robot_clock = clocks.pop().unwrap();
    let robot = robot_t.map(|t| match robot_clock {
        Some(c) => FakeRobot::start_on(t, robot_config(), Box::new(c)).unwrap(),
        None => FakeRobot::start(t, robot_config()).unwrap(),
    });
    let node = |robot: usize, duration_s: f64, t: &dyn Transport, clock: Option<LockstepClock>| {
        let c = config(robot, origin, duration_s);
        let on_event = |e: &NodeEvent| {
            if robot == 1 {
                events.lock().unwrap().push(e.clone())
            }
        };
        match clock {
            Some(clock) => run_node_with(s, &c, t, &clock, &stop, on_event).unwrap(),
            None => run_node(s, &c, t, &stop, on_event).unwrap(),
        }
    };
    let (fc, lc) = (clocks.pop().unwrap(), clocks.pop().unwrap());
    let (leader, follower) = std::thread::scope(|scope| {
        let l = scope.spawn(|| node(0, leader_s, leader_t, lc));
        let f = scope.spawn(|| node(1, follower_s, follower_t, fc));
        (l.join().unwrap(), f.join().unwrap())
    });
    if time == Time::Real {
        // Let the robot take the last (zero) command.
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let robot = robot.map(FakeRobot::stop).unwrap_or_default();
    Outcome {
        leader,
        follower,
        robot,
        events: events.into_inner().unwrap(),
    }
}

fn trace(r: &NodeRecord) -> &Ros2Trace {
    r.ros2.as_ref().expect("a ROS 2 follower records its trace")
}

fn check_synchronised(o: &Outcome) {
    let tr = trace(&o.follower);
    assert_eq!(tr.cmd_key, "follower/cmd_vel");
    assert_eq!(tr.odom_key, "follower/odometry/filtered");
    assert_eq!(tr.odometry_refused, 0, "{:?}", tr.last_refusal);
    assert!(tr.odometry.len() > 100, "{}", tr.odometry.len());
    assert!(tr.commands.len() > 50, "{}", tr.commands.len());
    assert_eq!(o.robot.refused, 0);
    assert!(o.robot.commands as usize >= tr.commands.len() - 1);
    // The last command is the zero Twist of the exit.
    let last = o.robot.last_command.unwrap();
    assert_eq!((last.linear.x, last.angular.z), (0.0, 0.0));
    let c = tr.commands.last().unwrap();
    assert_eq!((c.nu_mps, c.omega_radps), (0.0, 0.0));
    // The robot itself (not the node's model) ended where the leader is.
    let l = &o.leader.series;
    let n = l.robot.x_m.len() - 1;
    let (x, y, _) = o.robot.pose;
    let d = ((x - l.robot.x_m[n]).powi(2) + (y - l.robot.y_m[n]).powi(2)).sqrt();
    assert!(
        d < 0.1,
        "robot at ({x}, {y}), leader at ({}, {}): {d} m",
        l.robot.x_m[n],
        l.robot.y_m[n]
    );
    assert!(o.follower.stats.frames_accepted > 100);
    // The node's recorded pose follows the odometry.
    assert!(o.events.iter().any(|e| matches!(
        e,
        NodeEvent::Odometry {
            receiving: true,
            ..
        }
    )));
}

#[test]
fn a_ros2_follower_drives_a_robot_through_cmd_vel_and_odometry_on_the_memory_bus() {
    let s = ros_scenario();
    let bus = MemoryBus::new();
    let o = run(
        &s,
        &bus,
        &bus,
        Some(Arc::new(bus.clone())),
        Time::Lockstep,
        100_000_000,
        6.0,
        6.0,
    );
    check_synchronised(&o);
}

#[test]
fn the_robot_is_stopped_when_the_leader_goes_silent() {
    let s = ros_scenario();
    let bus = MemoryBus::new();
    // The leader stops at 2 s; the follower runs on to 4 s.
    let o = run(
        &s,
        &bus,
        &bus,
        Some(Arc::new(bus.clone())),
        Time::Lockstep,
        100_000_000,
        2.0,
        4.0,
    );
    let tr = trace(&o.follower);
    let timed_out = o
        .events
        .iter()
        .find_map(|e| match e {
            NodeEvent::TimedOut { t_s, .. } => Some(*t_s),
            _ => None,
        })
        .expect("the follower times out");
    assert!((2.4..3.0).contains(&timed_out), "{timed_out}");
    let after: Vec<_> = tr.commands.iter().filter(|c| c.t_s >= timed_out).collect();
    assert!(after.len() > 10);
    assert!(after
        .iter()
        .all(|c| c.nu_mps == 0.0 && c.omega_radps == 0.0));
    assert!(tr
        .commands
        .iter()
        .any(|c| c.t_s < timed_out && c.nu_mps != 0.0));
    assert_eq!(o.follower.stats.timeouts, 1);
}

#[test]
fn without_odometry_the_follower_only_ever_commands_zero() {
    let s = ros_scenario();
    let bus = MemoryBus::new();
    let cmd = bus.subscribe("follower/cmd_vel").unwrap();
    let o = run(&s, &bus, &bus, None, Time::Lockstep, 100_000_000, 2.0, 2.0);
    let tr = trace(&o.follower);
    assert!(tr.odometry.is_empty());
    assert!(tr.commands.len() > 10);
    assert!(tr
        .commands
        .iter()
        .all(|c| c.nu_mps == 0.0 && c.omega_radps == 0.0));
    let mut n = 0;
    while let Some(b) = cmd.try_recv() {
        let t = robosync_ros::Twist::from_cdr(&b).unwrap();
        assert_eq!(t, robosync_ros::Twist::default());
        n += 1;
    }
    assert_eq!(n, tr.commands.len());
    assert!(o.follower.series.stopped.iter().all(|&s| s));
}

#[test]
fn bad_odometry_is_counted_and_ignored() {
    let s = ros_scenario();
    let bus = MemoryBus::new();
    let junk = bus.publisher("follower/odometry/filtered").unwrap();
    let stop = AtomicBool::new(false);
    let origin = T0_NS + 100_000_000;
    let ls = common::lockstep();
    let (fc, jc) = (ls.participant(), ls.participant());
    let rec = std::thread::scope(|scope| {
        let f = scope.spawn(move || {
            run_node_with(&s, &config(1, origin, 1.0), &bus, &fc, &stop, |_| {}).unwrap()
        });
        // At t = 0.5 s: a short sample and a Twist on the odometry key.
        jc.sleep(std::time::Duration::from_millis(150));
        junk.put(b"\x00\x01\x00\x00short").unwrap();
        junk.put(&robosync_ros::Twist::default().to_cdr()).unwrap();
        jc.leave();
        f.join().unwrap()
    });
    let tr = trace(&rec);
    assert_eq!(tr.odometry_refused, 2);
    assert!(tr.odometry.is_empty());
    assert!(tr
        .last_refusal
        .as_deref()
        .unwrap()
        .contains("nav_msgs/msg/Odometry"));
}

#[test]
fn a_ros2_follower_drives_a_robot_over_zenoh_on_loopback() {
    let s = ros_scenario();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let robot_ep = format!("tcp/127.0.0.1:{}", free_port());
    let leader = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        ..Default::default()
    })
    .unwrap();
    // The robot listens, as zenoh-bridge-ros2dds does on a real robot; the follower connects
    // to it and to the leader.
    let robot_side: Arc<dyn Transport> = Arc::new(
        ZenohTransport::open(&ZenohOptions {
            listen: vec![robot_ep.clone()],
            ..Default::default()
        })
        .unwrap(),
    );
    let follower = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep, robot_ep],
        ..Default::default()
    })
    .unwrap();
    let o = run(
        &s,
        &leader,
        &follower,
        Some(robot_side),
        Time::Real,
        1_500_000_000,
        6.0,
        6.0,
    );
    check_synchronised(&o);
    let _ = follower.close();
    let _ = leader.close();
}
