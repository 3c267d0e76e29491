//! The MCAP recording of one node (`robosync leader|follower --mcap FILE`).
//!
//! The channels of a run recording for this node's robot (`/robots/<id>/pose`, `reference`,
//! `state`, `/tf`; see `robosync_records::mcap`), and the frames as this node saw them:
//!
//! * leader on a `chaos` link: `/link/sent` (`robosync.SentFrame`): sequence number, the x
//!   it measured, the x on the wire and the x a receiver with a slightly wrong key recovers;
//! * follower: `/link/received` (`robosync.ReceivedFrame`): sequence number and the x it
//!   decoded from the leader, at the control update that used it;
//! * follower in ROS 2 mode: the commands it published as `geometry_msgs/msg/Twist` and the
//!   odometry it used as `nav_msgs/msg/Odometry`, both in CDR (`ros2msg` schemas), on the
//!   ROS topic names (`/<namespace>/cmd_vel`, `/<namespace>/odometry/filtered`). The Twist
//!   bytes are exactly those sent; the Odometry is rebuilt from the pose the node used
//!   (position, yaw and stamp; covariances and twist are not kept).

use crate::node::NodeRecord;
use robosync_records::mcap::{log_time_ns, write_atomically, RecordingError};
use robosync_records::topics;
use robosync_ros::msg::{definitions, type_names};
use robosync_ros::{Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist};
use robosync_scenario::Scenario;
use serde_json::json;
use std::path::{Path, PathBuf};

fn num(v: f64) -> serde_json::Value {
    if v.is_finite() {
        json!(v)
    } else {
        serde_json::Value::Null
    }
}

fn numbers_schema(title: &str, fields: &[&str]) -> serde_json::Value {
    let props: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|f| ((*f).to_string(), json!({"type": "number"})))
        .collect();
    json!({"title": title, "type": "object", "properties": props})
}

/// Writes the recording of node record `rec` to `path`, atomically.
pub fn write_node_mcap(
    path: &Path,
    scenario: &Scenario,
    rec: &NodeRecord,
) -> Result<PathBuf, RecordingError> {
    write_atomically(path, |r| {
        let summary = json!({
            "node": rec.id,
            "stats": rec.stats,
            "stop_reason": rec.stop_reason,
        });
        r.run_metadata(scenario, &summary)?;
        r.robot_series(&rec.id, &rec.series.t_s, &rec.series.robot)?;
        if !rec.sent_trace.is_empty() {
            let ch = r.json_channel(
                topics::LINK_SENT,
                "robosync.SentFrame",
                &numbers_schema(
                    "robosync.SentFrame",
                    &["sequence", "t_s", "plain_x_m", "wire_x_m", "wrong_key_x_m"],
                ),
            )?;
            for s in &rec.sent_trace {
                r.write_json(
                    ch,
                    log_time_ns(s.t_s),
                    &json!({"sequence": s.sequence, "t_s": num(s.t_s),
                        "plain_x_m": num(s.plain_x_m), "wire_x_m": num(s.wire_x_m),
                        "wrong_key_x_m": num(s.wrong_key_x_m)}),
                )?;
            }
        }
        if !rec.received_x.is_empty() {
            let ch = r.json_channel(
                topics::LINK_RECEIVED,
                "robosync.ReceivedFrame",
                &numbers_schema("robosync.ReceivedFrame", &["sequence", "t_s", "x_m"]),
            )?;
            for x in &rec.received_x {
                r.write_json(
                    ch,
                    log_time_ns(x.t_s),
                    &json!({"sequence": x.sequence, "t_s": num(x.t_s), "x_m": num(x.x_m)}),
                )?;
            }
        }
        if let Some(tr) = &rec.ros2 {
            let cmd = r.ros2_channel(
                &format!("/{}", tr.cmd_key),
                type_names::TWIST,
                &definitions::twist(),
            )?;
            for c in &tr.commands {
                r.write(
                    cmd,
                    log_time_ns(c.t_s),
                    &Twist::planar(c.nu_mps, c.omega_radps).to_cdr(),
                )?;
            }
            let odom = r.ros2_channel(
                &format!("/{}", tr.odom_key),
                type_names::ODOMETRY,
                &definitions::odometry(),
            )?;
            for o in &tr.odometry {
                let msg = Odometry {
                    header: Header {
                        stamp: Time::from_ns(o.stamp_ns),
                        frame_id: "odom".into(),
                    },
                    child_frame_id: "base_link".into(),
                    pose: PoseWithCovariance {
                        pose: Pose {
                            position: Point {
                                x: o.x_m,
                                y: o.y_m,
                                z: 0.0,
                            },
                            orientation: Quaternion::from_yaw(o.yaw_rad),
                        },
                        ..Default::default()
                    },
                    ..Default::default()
                };
                r.write(odom, log_time_ns(o.t_s), &msg.to_cdr())?;
            }
        }
        Ok(())
    })
}
