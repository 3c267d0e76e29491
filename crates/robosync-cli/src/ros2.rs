//! `robosync ros2 encode|decode|fake-robot`: the ROS 2 messages of a follower node in CDR,
//! for checks against other ROS tools and for trials without a robot.

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use robosync_net::ros2::{FakeRobot, FakeRobotConfig};
use robosync_net::setup::{endpoint_for, DEFAULT_ENDPOINT};
use robosync_net::{Transport, ZenohOptions, ZenohTransport};
use robosync_ros::{
    Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist, Vector3,
};
use serde_json::json;
use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

/// `robosync ros2 ...`.
#[derive(Subcommand, Debug)]
pub enum Ros2Command {
    /// Write a message as CDR bytes (the encapsulation header 00 01 00 00, then the fields).
    Encode(EncodeArgs),
    /// Read CDR bytes and print the message as JSON.
    Decode(DecodeArgs),
    /// A stand-in robot over Zenoh: takes Twist on <ns>/cmd_vel, publishes Odometry on
    /// <ns>/odometry/filtered, stops after 0.5 s without a command.
    FakeRobot(FakeRobotArgs),
}

/// Which message.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MessageType {
    /// geometry_msgs/msg/Twist.
    Twist,
    /// nav_msgs/msg/Odometry.
    Odometry,
}

/// Arguments of `robosync ros2 encode`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync ros2 encode twist --linear-x 0.2 --angular-z 0.5 --out cmd.cdr\n  \
robosync ros2 encode odometry --x 1 --y 2 --yaw 0.3 --stamp-ns 1500000000 --out odom.cdr"
)]
pub struct EncodeArgs {
    /// The message type.
    pub message: MessageType,
    /// Twist linear.x (forward speed), m/s; Odometry: the twist's linear.x.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub linear_x: f64,
    /// Twist angular.z (turn rate), rad/s; Odometry: the twist's angular.z.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub angular_z: f64,
    /// Odometry position x, m.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub x: f64,
    /// Odometry position y, m.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub y: f64,
    /// Odometry heading (yaw about +z), rad.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw: f64,
    /// Odometry header stamp, ns.
    #[arg(long, default_value_t = 0)]
    pub stamp_ns: u64,
    /// Odometry header frame_id.
    #[arg(long, default_value = "odom")]
    pub frame_id: String,
    /// Odometry child_frame_id.
    #[arg(long, default_value = "base_link")]
    pub child_frame_id: String,
    /// Write the bytes to this file (default: hexadecimal on stdout).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Arguments of `robosync ros2 decode`.
#[derive(Args, Debug)]
#[command(
    after_help = "Prints the message as JSON with the field names of the .msg definition. \
Exits with status 2 and names the field when the bytes are not a valid message."
)]
pub struct DecodeArgs {
    /// The message type.
    pub message: MessageType,
    /// File with the CDR bytes ("-" for stdin).
    pub file: PathBuf,
}

/// Arguments of `robosync ros2 fake-robot`.
#[derive(Args, Debug)]
#[command(
    after_help = "Example, beside `robosync leader` and a follower in ROS 2 mode:\n  \
robosync leader --listen tcp/127.0.0.1:7447\n  \
robosync follower --id follower --connect tcp/127.0.0.1:7447 --set ros2.enabled=true\n  \
robosync ros2 fake-robot --connect tcp/127.0.0.1:7447 --duration-s 60"
)]
pub struct FakeRobotArgs {
    /// ROS namespace of the robot (as ros2.namespace with {id} replaced).
    #[arg(long, default_value = "")]
    pub namespace: String,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7447).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Start pose x, m.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub x: f64,
    /// Start pose y, m.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub y: f64,
    /// Start heading, rad.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw: f64,
    /// Odometry messages per second.
    #[arg(long, default_value_t = 50.0)]
    pub rate_hz: f64,
    /// Simulated seconds per wall-clock second (as the nodes' --time-scale).
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Run for this many wall-clock seconds.
    #[arg(long, default_value_t = 60.0)]
    pub duration_s: f64,
    /// TLS: the robot side (bridge) with its certificate (CN ID-bridge under `robosync acl`).
    #[command(flatten)]
    pub tls: crate::certs::TlsArgs,
    /// With TLS: the fleet's access control to enforce, the file `robosync acl SCENARIO
    /// --fleet FLEET` prints (only the follower that drives this robot may then command it).
    /// Required with TLS unless --no-acl.
    #[arg(long, value_name = "FILE", requires = "tls_ca")]
    pub acl: Option<PathBuf>,
    /// With TLS: enforce no access control (any certificate of the CA may command the robot).
    /// Only for debugging a deployment.
    #[arg(long, requires = "tls_ca", conflicts_with = "acl")]
    pub no_acl: bool,
}

/// The `access_control` section of an ACL file as `robosync acl` prints it.
fn read_acl(path: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    let fix = "make it with `robosync acl SCENARIO --fleet FLEET > FILE`";
    let text = std::fs::read_to_string(path)
        .map_err(|e| crate::ui::usage(format!("--acl {}: {e}; {fix}", path.display())))?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        crate::ui::usage(format!(
            "--acl {}: not the JSON `robosync acl` prints ({e}); {fix}",
            path.display()
        ))
    })?;
    match doc.get("access_control") {
        Some(acl) if acl.is_object() => Ok(acl.clone()),
        _ => Err(crate::ui::usage(format!(
            "--acl {}: no `access_control` object; {fix}",
            path.display()
        ))),
    }
}

/// `robosync ros2`.
pub fn ros2(c: Ros2Command) -> anyhow::Result<ExitCode> {
    match c {
        Ros2Command::Encode(a) => encode(a),
        Ros2Command::Decode(a) => decode(a),
        Ros2Command::FakeRobot(a) => fake_robot(a),
    }
}

fn encode(a: EncodeArgs) -> anyhow::Result<ExitCode> {
    let twist = Twist::planar(a.linear_x, a.angular_z);
    let bytes = match a.message {
        MessageType::Twist => twist.to_cdr(),
        MessageType::Odometry => Odometry {
            header: Header {
                stamp: Time::from_ns(a.stamp_ns),
                frame_id: a.frame_id.clone(),
            },
            child_frame_id: a.child_frame_id.clone(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: a.x,
                        y: a.y,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(a.yaw),
                },
                ..Default::default()
            },
            twist: robosync_ros::TwistWithCovariance {
                twist,
                ..Default::default()
            },
        }
        .to_cdr(),
    };
    match &a.out {
        Some(p) => std::fs::write(p, &bytes).with_context(|| format!("writing {}", p.display()))?,
        None => {
            let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
            outln!("{hex}")?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn vec3(v: &Vector3) -> serde_json::Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

fn twist_json(t: &Twist) -> serde_json::Value {
    json!({"linear": vec3(&t.linear), "angular": vec3(&t.angular)})
}

fn decode(a: DecodeArgs) -> anyhow::Result<ExitCode> {
    let mut bytes = Vec::new();
    if a.file.as_os_str() == "-" {
        std::io::stdin()
            .read_to_end(&mut bytes)
            .context("reading stdin")?;
    } else {
        bytes = std::fs::read(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    }
    let v = match a.message {
        MessageType::Twist => Twist::from_cdr(&bytes).map(|t| twist_json(&t)),
        MessageType::Odometry => Odometry::from_cdr(&bytes).map(|o| {
            let p = &o.pose.pose;
            json!({
                "header": {"stamp": {"sec": o.header.stamp.sec, "nanosec": o.header.stamp.nanosec},
                           "frame_id": o.header.frame_id},
                "child_frame_id": o.child_frame_id,
                "pose": {"pose": {
                    "position": {"x": p.position.x, "y": p.position.y, "z": p.position.z},
                    "orientation": {"x": p.orientation.x, "y": p.orientation.y,
                                    "z": p.orientation.z, "w": p.orientation.w}},
                    "covariance": o.pose.covariance.to_vec()},
                "twist": {"twist": twist_json(&o.twist.twist),
                          "covariance": o.twist.covariance.to_vec()},
                "yaw_rad": p.orientation.yaw_rad(),
            })
        }),
    };
    match v {
        Ok(v) => {
            outln!("{}", serde_json::to_string_pretty(&v)?)?;
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(crate::ui::usage(format!("{}: {e}", a.file.display()))),
    }
}

fn fake_robot(a: FakeRobotArgs) -> anyhow::Result<ExitCode> {
    if !(a.duration_s.is_finite() && a.duration_s > 0.0) {
        return Err(crate::ui::usage(format!(
            "--duration-s is {}; use a positive number of seconds",
            a.duration_s
        )));
    }
    let mut connect = a.connect.clone();
    if connect.is_empty() && a.listen.is_empty() {
        connect.push(endpoint_for(a.tls.files().is_some(), DEFAULT_ENDPOINT));
    }
    // Secure by default: with TLS the fleet's access control is enforced unless --no-acl.
    let mut security = a.tls.security();
    if let Some(sec) = &mut security {
        match (&a.acl, a.no_acl) {
            (Some(file), _) => sec.access_control = Some(read_acl(file)?),
            (None, true) => {}
            (None, false) => {
                return Err(crate::ui::usage(
                    "with TLS the robot enforces the fleet's access control: pass --acl FILE \
                     (from `robosync acl SCENARIO --fleet FLEET > FILE`), or --no-acl to run \
                     without it (any certificate of the CA could then command the robot)",
                ))
            }
        }
    }
    let transport: Arc<dyn Transport> = Arc::new(ZenohTransport::open(&ZenohOptions {
        listen: a.listen.clone(),
        connect,
        config_file: None,
        security,
        ..Default::default()
    })?);
    let robot = match FakeRobot::start(
        transport,
        FakeRobotConfig {
            namespace: a.namespace.clone(),
            start: (a.x, a.y, a.yaw),
            odometry_rate_hz: a.rate_hz,
            time_scale: a.time_scale,
            command_timeout_s: robosync_net::ros2::ROBOT_COMMAND_TIMEOUT_S,
        },
    ) {
        Ok(r) => r,
        Err(e) => {
            return Err(crate::ui::usage(format!("{e}")));
        }
    };
    let (cmd, odom) = robosync_net::ros2::robot_keys(&a.namespace)?;
    eprintln!(
        "fake robot: commands on {cmd}, odometry on {odom}, for {} s",
        a.duration_s
    );
    std::thread::sleep(Duration::from_secs_f64(a.duration_s));
    let r = robot.stop();
    let (x, y, th) = r.pose;
    outln!(
        "{}",
        json!({"commands": r.commands, "refused": r.refused, "timeouts": r.timeouts,
               "odometry_sent": r.odometry_sent, "pose": {"x_m": x, "y_m": y, "yaw_rad": th}})
    )?;
    Ok(ExitCode::SUCCESS)
}
