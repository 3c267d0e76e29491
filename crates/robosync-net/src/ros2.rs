//! ROS 2 mode of a follower node: the robot is a real ROS 2 robot reached through
//! `zenoh-bridge-ros2dds`, instead of the node's built-in plant.
//!
//! The node publishes `geometry_msgs/msg/Twist` (CDR) on `<namespace>/cmd_vel` every
//! `ros2.command_period_s` and takes its pose from the newest `nav_msgs/msg/Odometry` on
//! `<namespace>/odometry/filtered` (position x, y and the yaw of the quaternion). Between two
//! odometry messages it predicts the pose from its own command, as its plant would; every
//! arriving message replaces the prediction. It commands zero velocity when the leader's
//! frames stop for `link.timeout_s`, when odometry stops for as long, and when it exits.
//!
//! The zero command of the exit is sent [`STOP_REPEATS`] times on a publisher that must not
//! drop ([`Urgency::Critical`]: over Zenoh, congestion control `Block` and priority
//! `RealTime`, the priority of every command, so that it never overtakes one), and also when
//! the node ends by an error or a panic: dropping a [`RosLink`] that has not stopped its
//! robot stops it.

use crate::history::{push_bounded, TRACE_LEN};
use crate::transport::{Inbox, InboxLimits, Publish, Transport, TransportError, Urgency};
use robosync_ros::{Header, Odometry, Pose, PoseWithCovariance, Quaternion, Time, Twist};
use robosync_ros::{Point, TwistWithCovariance};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The command topic, relative to the namespace.
pub const CMD_VEL: &str = "cmd_vel";
/// The odometry topic, relative to the namespace.
pub const ODOMETRY: &str = "odometry/filtered";
/// The largest odometry message a follower takes, bytes (a `nav_msgs/msg/Odometry` with
/// the usual frame ids is about 724 bytes in CDR; longer frame ids need more).
pub const ODOMETRY_MAX_LEN: usize = 2048;
/// How many times the zero command of a stop is sent.
pub const STOP_REPEATS: usize = 3;
/// Odometry messages opened per control step at most (the rest wait; a full inbox drops its
/// oldest).
pub const ODOMETRY_PER_STEP: usize = 8;
/// Time without a command after which the ROSbot (and [`FakeRobot`]) stops, s.
pub const ROBOT_COMMAND_TIMEOUT_S: f64 = 0.5;

/// The key expressions of a robot's topics: `(cmd_vel, odometry/filtered)`.
pub fn robot_keys(namespace: &str) -> Result<(String, String), robosync_ros::NameError> {
    Ok((
        robosync_ros::topic_key(namespace, CMD_VEL)?,
        robosync_ros::topic_key(namespace, ODOMETRY)?,
    ))
}

/// One command a node published.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandSample {
    /// Simulated time, s.
    pub t_s: f64,
    /// `linear.x`, m/s.
    pub nu_mps: f64,
    /// `angular.z`, rad/s.
    pub omega_radps: f64,
}

/// One odometry pose a node used.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OdometrySample {
    /// Simulated time at which it arrived, s.
    pub t_s: f64,
    /// The message's stamp, ns.
    pub stamp_ns: u64,
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Yaw, rad.
    pub yaw_rad: f64,
}

/// What the ROS side of a node did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Ros2Trace {
    /// Key expression of the commands.
    pub cmd_key: String,
    /// Key expression of the odometry.
    pub odom_key: String,
    /// The published commands (the newest [`TRACE_LEN`]).
    pub commands: Vec<CommandSample>,
    /// The odometry poses used (the newest [`TRACE_LEN`]).
    pub odometry: Vec<OdometrySample>,
    /// Odometry messages that did not decode or had no usable pose, by reason.
    pub odometry_refused: u64,
    /// The last refusal's message.
    pub last_refusal: Option<String>,
}

/// The ROS side of one follower node. Dropped before [`RosLink::stop_robot`], it stops the
/// robot (on an error or a panic of the node).
pub struct RosLink {
    cmd: Box<dyn Publish>,
    /// For the zero commands of a stop: must not be dropped.
    stop_cmd: Box<dyn Publish>,
    stopped: bool,
    odom: Inbox,
    last_pose_t: Option<f64>,
    /// What was sent and received.
    pub trace: Ros2Trace,
}

impl std::fmt::Debug for RosLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RosLink")
            .field("trace", &self.trace)
            .finish_non_exhaustive()
    }
}

impl RosLink {
    /// Subscribes to the robot's odometry and opens its command publisher.
    pub fn open(
        transport: &dyn Transport,
        cmd_key: &str,
        odom_key: &str,
    ) -> Result<Self, TransportError> {
        let odom = transport
            .subscribe_with(odom_key, InboxLimits::with_max_sample_len(ODOMETRY_MAX_LEN))?;
        // Commands and stops share a priority, so a stop never overtakes a command.
        let cmd = transport.publisher_with(cmd_key, Urgency::Control)?;
        let stop_cmd = transport.publisher_with(cmd_key, Urgency::Critical)?;
        Ok(Self {
            cmd,
            stop_cmd,
            stopped: false,
            odom,
            last_pose_t: None,
            trace: Ros2Trace {
                cmd_key: cmd_key.into(),
                odom_key: odom_key.into(),
                ..Default::default()
            },
        })
    }

    /// Takes the odometry messages that arrived (at most [`ODOMETRY_PER_STEP`]); returns the
    /// newest usable pose `(x_m, y_m, yaw_rad)`.
    pub fn poll_pose(&mut self, t_s: f64) -> Option<(f64, f64, f64)> {
        self.poll_pose_tapped(t_s, &mut |_| {})
    }

    /// [`RosLink::poll_pose`], handing `tap` the CDR bytes of every message whose pose it
    /// used.
    pub fn poll_pose_tapped(
        &mut self,
        t_s: f64,
        tap: &mut dyn FnMut(&[u8]),
    ) -> Option<(f64, f64, f64)> {
        let mut newest = None;
        for _ in 0..ODOMETRY_PER_STEP {
            let Some(bytes) = self.odom.try_recv() else {
                break;
            };
            match Odometry::from_cdr(&bytes) {
                Ok(o) => match o.planar_pose() {
                    Some(p) => {
                        let st = o.header.stamp;
                        let sample = OdometrySample {
                            t_s,
                            stamp_ns: u64::try_from(st.sec).unwrap_or(0) * 1_000_000_000
                                + u64::from(st.nanosec),
                            x_m: p.0,
                            y_m: p.1,
                            yaw_rad: p.2,
                        };
                        push_bounded(&mut self.trace.odometry, sample, TRACE_LEN);
                        tap(&bytes);
                        newest = Some(p);
                    }
                    None => {
                        self.trace.odometry_refused += 1;
                        self.trace.last_refusal =
                            Some("pose with a zero or non-finite quaternion or position".into());
                    }
                },
                Err(e) => {
                    self.trace.odometry_refused += 1;
                    self.trace.last_refusal = Some(e.to_string());
                }
            }
        }
        if newest.is_some() {
            self.last_pose_t = Some(t_s);
        }
        newest
    }

    /// True when a usable pose arrived within `timeout_s` of `t_s`.
    pub fn pose_fresh(&self, t_s: f64, timeout_s: f64) -> bool {
        self.last_pose_t.is_some_and(|t0| t_s - t0 <= timeout_s)
    }

    /// Simulated time of the last usable pose.
    pub fn last_pose_t(&self) -> Option<f64> {
        self.last_pose_t
    }

    /// Publishes `Twist(linear.x = nu, angular.z = omega)`.
    pub fn command(
        &mut self,
        t_s: f64,
        nu_mps: f64,
        omega_radps: f64,
    ) -> Result<(), TransportError> {
        self.command_tapped(t_s, nu_mps, omega_radps, &mut |_| {})
    }

    /// [`RosLink::command`], handing `tap` the CDR bytes once they are published.
    pub fn command_tapped(
        &mut self,
        t_s: f64,
        nu_mps: f64,
        omega_radps: f64,
        tap: &mut dyn FnMut(&[u8]),
    ) -> Result<(), TransportError> {
        let (nu, om) = if nu_mps.is_finite() && omega_radps.is_finite() {
            (nu_mps, omega_radps)
        } else {
            (0.0, 0.0)
        };
        let cdr = Twist::planar(nu, om).to_cdr();
        self.cmd.put(&cdr)?;
        self.record_command(t_s, nu, om);
        tap(&cdr);
        Ok(())
    }

    fn record_command(&mut self, t_s: f64, nu_mps: f64, omega_radps: f64) {
        let c = CommandSample {
            t_s,
            nu_mps,
            omega_radps,
        };
        push_bounded(&mut self.trace.commands, c, TRACE_LEN);
    }

    /// Stops the robot: the zero Twist [`STOP_REPEATS`] times on the publisher that must not
    /// drop. Every attempt is made; the first error is returned.
    pub fn stop_robot(&mut self, t_s: f64) -> Result<(), TransportError> {
        self.stopped = true;
        let zero = Twist::planar(0.0, 0.0).to_cdr();
        let mut result = Ok(());
        for _ in 0..STOP_REPEATS {
            match self.stop_cmd.put(&zero) {
                Ok(()) => self.record_command(t_s, 0.0, 0.0),
                Err(e) => {
                    if result.is_ok() {
                        result = Err(e);
                    }
                }
            }
        }
        result
    }
}

impl Drop for RosLink {
    fn drop(&mut self) {
        if !self.stopped {
            let t = self.trace.commands.last().map_or(0.0, |c| c.t_s);
            let _ = self.stop_robot(t);
        }
    }
}

/// How a [`FakeRobot`] behaves.
#[derive(Clone, Debug)]
pub struct FakeRobotConfig {
    /// ROS namespace (as in `ros2.namespace`).
    pub namespace: String,
    /// Start pose `(x_m, y_m, yaw_rad)`.
    pub start: (f64, f64, f64),
    /// Odometry messages per simulated second.
    pub odometry_rate_hz: f64,
    /// Simulated seconds per wall-clock second (as the nodes' `time_scale`).
    pub time_scale: f64,
    /// Time without a command after which it stops, s (simulated).
    pub command_timeout_s: f64,
}

/// What a [`FakeRobot`] saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FakeRobotReport {
    /// Commands that decoded.
    pub commands: u64,
    /// Messages on `cmd_vel` that did not decode.
    pub refused: u64,
    /// The last command received.
    pub last_command: Option<Twist>,
    /// Times it stopped because commands stopped arriving.
    pub timeouts: u64,
    /// Odometry messages published.
    pub odometry_sent: u64,
    /// Final pose `(x_m, y_m, yaw_rad)`.
    pub pose: (f64, f64, f64),
}

/// A unicycle robot behind `cmd_vel` / `odometry/filtered`, on its own thread.
pub struct FakeRobot {
    stop: Arc<AtomicBool>,
    report: Arc<Mutex<FakeRobotReport>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for FakeRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FakeRobot").finish_non_exhaustive()
    }
}

/// Why a fake robot could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FakeRobotError {
    /// The namespace is not a ROS name.
    #[error(transparent)]
    Name(#[from] robosync_ros::NameError),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A rate or time scale is not a positive number.
    #[error("{what} is {value}; use a positive number")]
    NotPositive {
        /// Which setting.
        what: &'static str,
        /// Its value.
        value: f64,
    },
}

impl FakeRobot {
    /// Starts the robot on `transport` (which it keeps for as long as it runs), in real time.
    pub fn start(
        transport: Arc<dyn Transport>,
        config: FakeRobotConfig,
    ) -> Result<Self, FakeRobotError> {
        Self::start_on(
            transport,
            config,
            Box::new(crate::clock::SystemClock::new()),
        )
    }

    /// [`FakeRobot::start`] on `clock` (e.g. a [`crate::clock::LockstepClock`], so that the
    /// robot steps in turn with the nodes of a lockstep run). Before its first odometry it
    /// reads the clock, so on a lockstep clock it publishes only once every node is set up.
    pub fn start_on(
        transport: Arc<dyn Transport>,
        config: FakeRobotConfig,
        clock: Box<dyn crate::clock::Clock>,
    ) -> Result<Self, FakeRobotError> {
        for (what, value) in [
            ("odometry rate", config.odometry_rate_hz),
            ("time scale", config.time_scale),
            ("command timeout", config.command_timeout_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(FakeRobotError::NotPositive { what, value });
            }
        }
        let (cmd_key, odom_key) = robot_keys(&config.namespace)?;
        let inbox = transport.subscribe(&cmd_key)?;
        let odom = transport.publisher(&odom_key)?;
        let stop = Arc::new(AtomicBool::new(false));
        let report = Arc::new(Mutex::new(FakeRobotReport::default()));
        let (s2, r2) = (stop.clone(), report.clone());
        let thread = std::thread::spawn(move || {
            let _keep = transport;
            fake_robot_loop(&config, &inbox, odom.as_ref(), &s2, &r2, clock.as_ref());
        });
        Ok(Self {
            stop,
            report,
            thread: Some(thread),
        })
    }

    /// What it has seen so far.
    pub fn report(&self) -> FakeRobotReport {
        self.report.lock().map(|r| r.clone()).unwrap_or_default()
    }

    /// Stops the robot's thread and returns its report.
    pub fn stop(mut self) -> FakeRobotReport {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.report()
    }
}

impl Drop for FakeRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn fake_robot_loop(
    c: &FakeRobotConfig,
    inbox: &Inbox,
    odom: &dyn Publish,
    stop: &AtomicBool,
    report: &Mutex<FakeRobotReport>,
    clock: &dyn crate::clock::Clock,
) {
    let dt = 1.0 / c.odometry_rate_hz;
    let _ = clock.monotonic();
    let wall = Duration::from_secs_f64(dt / c.time_scale);
    let (mut x, mut y, mut th) = c.start;
    let (mut nu, mut om) = (0.0, 0.0);
    let mut t = 0.0;
    let mut last_cmd_t: Option<f64> = None;
    let mut moving = false;
    // The stop request is checked after the commands that arrived are taken, so a robot
    // stopped after its node's last (zero) command has taken it.
    loop {
        let mut rep = FakeRobotReport::default();
        if let Ok(r) = report.lock() {
            rep = r.clone();
        }
        for _ in 0..ODOMETRY_PER_STEP {
            let Some(b) = inbox.try_recv() else {
                break;
            };
            match Twist::from_cdr(&b) {
                Ok(tw) => {
                    rep.commands += 1;
                    rep.last_command = Some(tw);
                    nu = tw.linear.x;
                    om = tw.angular.z;
                    last_cmd_t = Some(t);
                    moving = true;
                }
                Err(_) => rep.refused += 1,
            }
        }
        if moving && last_cmd_t.is_some_and(|t0| t - t0 > c.command_timeout_s) {
            moving = false;
            rep.timeouts += 1;
        }
        let (v, w) = if moving { (nu, om) } else { (0.0, 0.0) };
        // Exact unicycle motion over dt at constant (v, w).
        if w.abs() > 1e-9 {
            let th1 = th + w * dt;
            x += v / w * (th1.sin() - th.sin());
            y -= v / w * (th1.cos() - th.cos());
            th = (th1.sin()).atan2(th1.cos());
        } else {
            x += v * dt * th.cos();
            y += v * dt * th.sin();
        }
        t += dt;
        let msg = Odometry {
            header: Header {
                stamp: Time::from_ns((t * 1e9) as u64),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point { x, y, z: 0.0 },
                    orientation: Quaternion::from_yaw(th),
                },
                ..Default::default()
            },
            twist: TwistWithCovariance {
                twist: Twist::planar(v, w),
                ..Default::default()
            },
        };
        if odom.put(&msg.to_cdr()).is_ok() {
            rep.odometry_sent += 1;
        }
        rep.pose = (x, y, th);
        if let Ok(mut r) = report.lock() {
            *r = rep;
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        clock.sleep(wall);
    }
}
