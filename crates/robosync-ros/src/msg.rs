//! The ROS 2 message types a follower node exchanges with its robot, field for field as in
//! their `.msg` definitions, with their CDR encoding.
//!
//! ```text
//! geometry_msgs/msg/Twist        Vector3 linear, Vector3 angular         (6 × float64)
//! nav_msgs/msg/Odometry          std_msgs/Header header
//!                                  builtin_interfaces/Time stamp (int32 sec, uint32 nanosec)
//!                                  string frame_id
//!                                string child_frame_id
//!                                geometry_msgs/PoseWithCovariance pose
//!                                  Pose pose (Point position, Quaternion orientation)
//!                                  float64[36] covariance
//!                                geometry_msgs/TwistWithCovariance twist
//!                                  Twist twist, float64[36] covariance
//! rosgraph_msgs/msg/Clock        builtin_interfaces/Time clock           (int32 sec, uint32 nanosec)
//! ```
//!
//! A `Clock` in CDR is 12 bytes:
//!
//! ```text
//! byte 0    1    2    3    4 .. 8          8 .. 12
//!      ┌────┬────┬────┬────┬───────────────┬──────────────────┐
//!      │ 00 │ 01 │ 00 │ 00 │ sec (i32 LE)  │ nanosec (u32 LE) │
//!      └────┴────┴────┴────┴───────────────┴──────────────────┘
//! ```

use crate::cdr::{CdrError, Reader, Writer};

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`: velocity in the robot's body frame (ROS REP 103: x forward,
/// z up), m/s and rad/s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Linear velocity, m/s (a differential-drive robot uses `x` only).
    pub linear: Vector3,
    /// Angular velocity, rad/s (a differential-drive robot uses `z` only).
    pub angular: Vector3,
}

/// `geometry_msgs/msg/Point`, m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Point {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// z, m.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation (ROS's default is also w = 1).
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// The rotation by `yaw_rad` about +z.
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let (s, c) = (yaw_rad / 2.0).sin_cos();
        Self {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The heading of the robot's +x axis in the plane, rad in (−π, π]: the yaw of the
    /// ZYX Euler angles, `atan2(2(wz + xy), 1 − 2(y² + z²))`. Works for quaternions that
    /// are not normalised; `None` for a zero or non-finite quaternion.
    pub fn yaw_rad(&self) -> Option<f64> {
        let Quaternion { x, y, z, w } = *self;
        let n2 = x * x + y * y + z * z + w * w;
        if !(n2.is_finite() && n2 > 1e-12) {
            return None;
        }
        Some((2.0 * (w * z + x * y)).atan2(n2 - 2.0 * (y * y + z * z)))
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Position, m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance of (x, y, z, rot x, rot y, rot z).
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6×6 covariance.
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, 0 ≤ nanosec < 10⁹.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (seconds saturate at `i32::MAX`).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Seconds as a float.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Header {
    /// Time stamp.
    pub stamp: Time,
    /// Frame of the data (for Odometry, the pose's frame, usually `odom`).
    pub frame_id: String,
}

/// `nav_msgs/msg/Odometry`: a pose in `header.frame_id` and a twist in `child_frame_id`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Odometry {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// Frame of the twist (usually `base_link`).
    pub child_frame_id: String,
    /// The robot's pose.
    pub pose: PoseWithCovariance,
    /// The robot's velocity.
    pub twist: TwistWithCovariance,
}

/// `rosgraph_msgs/msg/Clock`: the simulated time a simulator publishes on `/clock` for the
/// nodes that run with `use_sim_time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Clock {
    /// The time.
    pub clock: Time,
}

impl Time {
    /// The largest time there is (`sec = i32::MAX`, `nanosec = 999 999 999`).
    pub const MAX: Time = Time {
        sec: i32::MAX,
        nanosec: 999_999_999,
    };

    /// Nanoseconds since the epoch (a negative time counts as 0).
    pub fn as_ns(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

impl Clock {
    /// The CDR bytes (little-endian, with the encapsulation header): 12 bytes.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        w.i32(self.clock.sec);
        w.u32(self.clock.nanosec);
        w.finish()
    }

    /// Decodes CDR bytes (either byte order). A `nanosec` of 10⁹ or more is refused: it is
    /// not a time.
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes, type_names::CLOCK)?;
        let sec = r.i32("clock.sec")?;
        let at = r.offset();
        let nanosec = r.u32("clock.nanosec")?;
        if nanosec >= 1_000_000_000 {
            return Err(CdrError::OutOfRange {
                type_name: type_names::CLOCK,
                field: "clock.nanosec",
                offset: at,
            });
        }
        r.finish()?;
        Ok(Clock {
            clock: Time { sec, nanosec },
        })
    }
}

/// ROS type names, as DDS and the bridge spell them.
pub mod type_names {
    /// `rosgraph_msgs/msg/Clock`.
    pub const CLOCK: &str = "rosgraph_msgs/msg/Clock";
    /// `geometry_msgs/msg/Twist`.
    pub const TWIST: &str = "geometry_msgs/msg/Twist";
    /// `nav_msgs/msg/Odometry`.
    pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
}

fn put_vector3(w: &mut Writer, v: &Vector3) {
    w.f64(v.x);
    w.f64(v.y);
    w.f64(v.z);
}

fn put_twist(w: &mut Writer, t: &Twist) {
    put_vector3(w, &t.linear);
    put_vector3(w, &t.angular);
}

fn get_vector3(r: &mut Reader<'_>, field: [&'static str; 3]) -> Result<Vector3, CdrError> {
    Ok(Vector3 {
        x: r.f64(field[0])?,
        y: r.f64(field[1])?,
        z: r.f64(field[2])?,
    })
}

fn get_twist(
    r: &mut Reader<'_>,
    linear: [&'static str; 3],
    angular: [&'static str; 3],
) -> Result<Twist, CdrError> {
    Ok(Twist {
        linear: get_vector3(r, linear)?,
        angular: get_vector3(r, angular)?,
    })
}

fn get_covariance(r: &mut Reader<'_>, field: &'static str) -> Result<[f64; 36], CdrError> {
    let mut c = [0.0; 36];
    for v in c.iter_mut() {
        *v = r.f64(field)?;
    }
    Ok(c)
}

impl Twist {
    /// A planar command: forward speed `nu_mps`, turn rate `omega_radps`.
    pub fn planar(nu_mps: f64, omega_radps: f64) -> Self {
        Self {
            linear: Vector3 {
                x: nu_mps,
                ..Default::default()
            },
            angular: Vector3 {
                z: omega_radps,
                ..Default::default()
            },
        }
    }

    /// The CDR bytes (little-endian, with the encapsulation header): 52 bytes.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        put_twist(&mut w, self);
        w.finish()
    }

    /// Decodes CDR bytes (either byte order).
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes, type_names::TWIST)?;
        let t = get_twist(
            &mut r,
            ["linear.x", "linear.y", "linear.z"],
            ["angular.x", "angular.y", "angular.z"],
        )?;
        r.finish()?;
        Ok(t)
    }
}

impl Odometry {
    /// The CDR bytes (little-endian, with the encapsulation header).
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        w.i32(self.header.stamp.sec);
        w.u32(self.header.stamp.nanosec);
        w.string(&self.header.frame_id);
        w.string(&self.child_frame_id);
        let p = &self.pose.pose;
        w.f64(p.position.x);
        w.f64(p.position.y);
        w.f64(p.position.z);
        w.f64(p.orientation.x);
        w.f64(p.orientation.y);
        w.f64(p.orientation.z);
        w.f64(p.orientation.w);
        for &c in &self.pose.covariance {
            w.f64(c);
        }
        put_twist(&mut w, &self.twist.twist);
        for &c in &self.twist.covariance {
            w.f64(c);
        }
        w.finish()
    }

    /// Decodes CDR bytes (either byte order).
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes, type_names::ODOMETRY)?;
        let stamp = Time {
            sec: r.i32("header.stamp.sec")?,
            nanosec: r.u32("header.stamp.nanosec")?,
        };
        let frame_id = r.string("header.frame_id")?;
        let child_frame_id = r.string("child_frame_id")?;
        let position = Point {
            x: r.f64("pose.pose.position.x")?,
            y: r.f64("pose.pose.position.y")?,
            z: r.f64("pose.pose.position.z")?,
        };
        let orientation = Quaternion {
            x: r.f64("pose.pose.orientation.x")?,
            y: r.f64("pose.pose.orientation.y")?,
            z: r.f64("pose.pose.orientation.z")?,
            w: r.f64("pose.pose.orientation.w")?,
        };
        let pose_cov = get_covariance(&mut r, "pose.covariance")?;
        let twist = get_twist(
            &mut r,
            [
                "twist.twist.linear.x",
                "twist.twist.linear.y",
                "twist.twist.linear.z",
            ],
            [
                "twist.twist.angular.x",
                "twist.twist.angular.y",
                "twist.twist.angular.z",
            ],
        )?;
        let twist_cov = get_covariance(&mut r, "twist.covariance")?;
        r.finish()?;
        Ok(Odometry {
            header: Header { stamp, frame_id },
            child_frame_id,
            pose: PoseWithCovariance {
                pose: Pose {
                    position,
                    orientation,
                },
                covariance: pose_cov,
            },
            twist: TwistWithCovariance {
                twist,
                covariance: twist_cov,
            },
        })
    }

    /// The planar pose `(x_m, y_m, yaw_rad)`, if the orientation is a usable quaternion.
    pub fn planar_pose(&self) -> Option<(f64, f64, f64)> {
        let p = &self.pose.pose;
        let yaw = p.orientation.yaw_rad()?;
        (p.position.x.is_finite() && p.position.y.is_finite()).then_some((
            p.position.x,
            p.position.y,
            yaw,
        ))
    }
}

/// The `.msg` definitions in the `ros2msg` schema format (the top-level type first, then
/// each dependency after a line of 80 `=` and `MSG: <type>`), as MCAP and Foxglove read them.
pub mod definitions {
    const SEP: &str =
        "================================================================================\n";

    /// `geometry_msgs/msg/Twist` with its dependency.
    pub fn twist() -> String {
        format!(
            "Vector3  linear\nVector3  angular\n{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
        )
    }

    /// `rosgraph_msgs/msg/Clock` with its dependency.
    pub fn clock() -> String {
        format!("builtin_interfaces/Time clock\n{SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
    }

    /// `nav_msgs/msg/Odometry` with its dependencies.
    pub fn odometry() -> String {
        [
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n",
            "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
            "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n",
            "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n",
            "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
            "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
            "MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance\n",
            "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n",
            "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
        ]
        .join(SEP)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_odometry() -> Odometry {
        let mut pose_cov = [0.0; 36];
        let mut twist_cov = [0.0; 36];
        for (i, c) in pose_cov.iter_mut().enumerate() {
            *c = i as f64 * 0.5;
        }
        for (i, c) in twist_cov.iter_mut().enumerate() {
            *c = -(i as f64);
        }
        Odometry {
            header: Header {
                stamp: Time {
                    sec: 12,
                    nanosec: 345_000_000,
                },
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: 1.5,
                        y: -0.25,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(0.7),
                },
                covariance: pose_cov,
            },
            twist: TwistWithCovariance {
                twist: Twist::planar(0.3, -0.2),
                covariance: twist_cov,
            },
        }
    }

    #[test]
    fn twist_bytes_are_the_header_then_six_doubles() {
        let b = Twist::planar(1.0, 2.0).to_cdr();
        assert_eq!(b.len(), 52);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..12], &1.0f64.to_le_bytes());
        assert_eq!(&b[44..52], &2.0f64.to_le_bytes());
    }

    #[test]
    fn odometry_layout_is_aligned_from_the_byte_after_the_header() {
        let o = sample_odometry();
        let b = o.to_cdr();
        // stamp 8 bytes; "odom\0" = 4 + 5 = 9 → offset 17; align 4 → 20;
        // "base_link\0" = 4 + 10 → offset 34; align 8 → 40; then 7 + 36 + 6 + 36 doubles.
        assert_eq!(b.len(), 4 + 40 + (7 + 36 + 6 + 36) * 8);
        assert_eq!(&b[4..8], &12i32.to_le_bytes());
        assert_eq!(&b[12..16], &5u32.to_le_bytes());
        assert_eq!(&b[16..21], b"odom\0");
        assert_eq!(&b[21..24], &[0, 0, 0]);
        assert_eq!(&b[24..28], &10u32.to_le_bytes());
        assert_eq!(&b[28..38], b"base_link\0");
        assert_eq!(&b[38..44], &[0; 6]);
        assert_eq!(&b[44..52], &1.5f64.to_le_bytes());
        assert_eq!(Odometry::from_cdr(&b).unwrap(), o);
    }

    #[test]
    fn big_endian_is_read_too() {
        let mut b = vec![0, 0, 0, 0];
        for v in [0.5f64, 0.0, 0.0, 0.0, 0.0, -1.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(Twist::from_cdr(&b).unwrap(), Twist::planar(0.5, -1.0));
    }

    #[test]
    fn yaw_round_trips_and_tolerates_scale() {
        for k in -31..=31 {
            let yaw = k as f64 * 0.1;
            let q = Quaternion::from_yaw(yaw);
            assert!((q.yaw_rad().unwrap() - yaw).abs() < 1e-12, "{yaw}");
            let scaled = Quaternion {
                x: q.x * 3.0,
                y: q.y * 3.0,
                z: q.z * 3.0,
                w: q.w * 3.0,
            };
            assert!((scaled.yaw_rad().unwrap() - yaw).abs() < 1e-12, "{yaw}");
        }
        let zero = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert_eq!(zero.yaw_rad(), None);
    }

    #[test]
    fn clock_bytes_are_the_header_sec_and_nanosec() {
        let c = Clock {
            clock: Time::from_ns(12_345_000_000),
        };
        let b = c.to_cdr();
        // The same 12 bytes as robosync.physics.cdr.encode_clock (python/tests/test_physics.py).
        let mut want = vec![0, 1, 0, 0, 12, 0, 0, 0];
        want.extend_from_slice(&345_000_000u32.to_le_bytes());
        assert_eq!(b, want);
        assert_eq!(Clock::from_cdr(&b).unwrap(), c);
        assert_eq!(c.clock.as_ns(), 12_345_000_000);
        let max = Clock { clock: Time::MAX }.to_cdr();
        assert_eq!(Clock::from_cdr(&max).unwrap().clock, Time::MAX);
        let mut be = vec![0, 0, 0, 0];
        be.extend_from_slice(&7i32.to_be_bytes());
        be.extend_from_slice(&5u32.to_be_bytes());
        assert_eq!(Clock::from_cdr(&be).unwrap().clock.as_ns(), 7_000_000_005);
    }

    #[test]
    fn malformed_clocks_are_refused() {
        let b = Clock::default().to_cdr();
        match Clock::from_cdr(&b[..10]) {
            Err(CdrError::Truncated { field, .. }) => assert_eq!(field, "clock.nanosec"),
            other => panic!("{other:?}"),
        }
        let mut bad = b.clone();
        bad[8..12].copy_from_slice(&1_000_000_000u32.to_le_bytes());
        let e = Clock::from_cdr(&bad).unwrap_err();
        assert!(e.to_string().contains("clock.nanosec"), "{e}");
        let mut long = b;
        long.extend_from_slice(&[0; 4]);
        assert!(matches!(
            Clock::from_cdr(&long),
            Err(CdrError::Trailing { extra: 4, .. })
        ));
    }

    #[test]
    fn malformed_messages_get_errors_that_say_where() {
        assert!(matches!(
            Twist::from_cdr(&[0, 1]),
            Err(CdrError::NoHeader { len: 2 })
        ));
        assert!(matches!(
            Twist::from_cdr(&[0, 7, 0, 0]),
            Err(CdrError::Encapsulation { id: 0, id2: 7 })
        ));
        let b = Twist::planar(1.0, 2.0).to_cdr();
        match Twist::from_cdr(&b[..50]) {
            Err(CdrError::Truncated { field, .. }) => assert_eq!(field, "angular.z"),
            other => panic!("{other:?}"),
        }
        let mut long = b.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(matches!(
            Twist::from_cdr(&long),
            Err(CdrError::Trailing { extra: 8, .. })
        ));
        let mut padded = b;
        padded.extend_from_slice(&[0; 3]);
        assert!(Twist::from_cdr(&padded).is_ok());

        let o = sample_odometry().to_cdr();
        let mut no_nul = o.clone();
        no_nul[20] = b'x';
        assert!(matches!(
            Odometry::from_cdr(&no_nul),
            Err(CdrError::BadString {
                field: "header.frame_id",
                ..
            })
        ));
        let mut huge = o;
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = Odometry::from_cdr(&huge).unwrap_err();
        assert!(e.to_string().contains("header.frame_id"), "{e}");
    }
}
