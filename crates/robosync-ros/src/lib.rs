//! # robosync-ros: the ROS 2 messages a follower node speaks
//!
//! A robot such as the ROSbot takes its velocity command as `geometry_msgs/msg/Twist` on
//! `cmd_vel` and reports its pose as `nav_msgs/msg/Odometry` on `odometry/filtered`. ROS 2
//! puts these on the wire in CDR, and `zenoh-bridge-ros2dds` forwards those bytes unchanged
//! between DDS and Zenoh, on the key expression made from the ROS topic name. This crate
//! holds exactly that:
//!
//! * [`cdr`]: a small CDR reader and writer (XCDR1, the encoding of ROS 2 messages): the
//!   4-byte encapsulation header, then the fields, each aligned to its own size counted from
//!   the byte after that header.
//! * [`msg`]: the message types ([`Twist`], [`Odometry`], [`Clock`] and what they are made of) as plain
//!   data, with [`Twist::to_cdr`] / [`Twist::from_cdr`] and the same for [`Odometry`].
//! * [`names`]: ROS names to the bridge's key expressions (`/bot1/cmd_vel` → `bot1/cmd_vel`).
//!
//! Design choice: data types apart from their encoding, and decoding that checks before it
//! reads. Any byte string gives a message or a [`CdrError`] naming what is wrong and where —
//! never a panic (property-tested).
//!
//! ```
//! use robosync_ros::{Twist, Vector3};
//! let cmd = Twist { linear: Vector3 { x: 0.2, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: 0.5 } };
//! let bytes = cmd.to_cdr();
//! assert_eq!(&bytes[..4], &[0x00, 0x01, 0x00, 0x00]); // CDR, little-endian
//! assert_eq!(bytes.len(), 4 + 6 * 8);
//! assert_eq!(Twist::from_cdr(&bytes)?, cmd);
//! # Ok::<(), robosync_ros::CdrError>(())
//! ```
#![deny(missing_docs)]

pub mod cdr;
pub mod msg;
pub mod names;

pub use cdr::CdrError;
pub use msg::{
    Clock, Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist,
    TwistWithCovariance, Vector3,
};
pub use names::{topic_key, NameError};
