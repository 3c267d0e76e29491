//! The MCAP recording of one node (`robosync leader|follower --mcap FILE`).
//!
//! A running node streams it ([`FlightLog`], a [`NodeObserver`]): the flight recorder of
//! `robosync_records::flight`, fed by the node loop as it goes, one chunk at least every
//! [`FLUSH_PERIOD_S`] of wall-clock time, so a node killed at any instant leaves its
//! recording up to its last half second. Its channels: the four robot channels of its own
//! robot (every recorded row, as in a run recording), `/link/frames`
//! (`robosync.NodeLinkFrame`: every frame it sealed or opened, as its live feed shows it),
//! `/robots/<id>/link` (`robosync.LinkCounters`: every counter of its record, every 0.1 s of
//! wall time — the streamed form of its record's counters) and, in ROS 2 mode, the Twist
//! commands and Odometry in CDR (below). At a clean end the node writes its final summary
//! and rebuilds the file's index in place ([`FlightLog::finish`]); a killed node's file is
//! made whole by `robosync replay --recover` (`robosync_records::flight::recover`).
//!
//! [`write_node_mcap`] writes the recording of a finished node's record instead (the newest
//! rows only, with the frames below):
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

use crate::node::observe::{
    link_counters_message, link_counters_schema, node_link_frame_schema, COUNTERS_PERIOD_S,
};
use crate::node::{FrameEvent, NodeObserver, NodeRecord, NodeStats};
use robosync_records::flight::{recover_file, FlightRecorder, Recovered};
use robosync_records::mcap::{
    frame_transform_message, frame_transform_schema, log_time_ns, pose_in_frame_schema,
    pose_message, robot_state_schema, state_message, write_atomically, RecordingError,
};
use robosync_records::topics;
use robosync_records::RobotSeries;
use robosync_ros::msg::{definitions, type_names};
use robosync_ros::{Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist};
use robosync_scenario::Scenario;
use serde_json::json;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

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

/// Wall-clock seconds between two chunks of a node's flight recording at most (every fifth
/// counter report; a chunk that reaches `robosync_records::flight::FLUSH_BYTES` goes sooner).
pub const FLUSH_PERIOD_S: f64 = 0.5;

/// Counter reports between two flushes.
const FLUSH_EVERY: u64 = (FLUSH_PERIOD_S / COUNTERS_PERIOD_S + 0.5) as u64;

struct Channels {
    pose: u16,
    reference: u16,
    state: u16,
    tf: u16,
    frames: u16,
    counters: u16,
    /// ROS 2 mode: the Twist commands and the Odometry.
    ros2: Option<(u16, u16)>,
}

struct FlightState {
    rec: FlightRecorder<File>,
    id: String,
    ch: Channels,
    reports: u64,
    /// The first error: the recording stops there (the node runs on).
    failed: Option<RecordingError>,
}

/// A node's flight recording, streamed while it runs (see the [module docs](self)). Give it
/// to [`run_node_observed`](crate::run_node_observed) (with another observer through
/// [`Both`](crate::node::observe::Both)); [`FlightLog::finish`] after the run.
pub struct FlightLog {
    state: Mutex<FlightState>,
    path: std::path::PathBuf,
}

impl std::fmt::Debug for FlightLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlightLog")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl FlightLog {
    /// Starts the recording of robot `robot` of `scenario` at `path` (created or truncated):
    /// the `robosync` metadata (version, scenario, `{"node": id, "running": true}`) and the
    /// channels are on disk before the node's first step.
    pub fn create(path: &Path, scenario: &Scenario, robot: usize) -> Result<Self, RecordingError> {
        let id = scenario.robots[robot].id.clone();
        let mut rec = FlightRecorder::create(path)?;
        rec.run_metadata(scenario, &json!({"node": id, "running": true}))?;
        let pose_schema = pose_in_frame_schema();
        let pose = rec.json_channel(
            &topics::robot_pose(&id),
            "foxglove.PoseInFrame",
            &pose_schema,
        )?;
        let reference = rec.json_channel(
            &topics::robot_reference(&id),
            "foxglove.PoseInFrame",
            &pose_schema,
        )?;
        let state = rec.json_channel(
            &topics::robot_state(&id),
            "robosync.RobotState",
            &robot_state_schema(),
        )?;
        let tf = rec.json_channel(
            topics::TF,
            "foxglove.FrameTransform",
            &frame_transform_schema(),
        )?;
        let frames = rec.json_channel(
            topics::LINK_FRAMES,
            "robosync.NodeLinkFrame",
            &node_link_frame_schema(),
        )?;
        let counters = rec.json_channel(
            &topics::robot_link(&id),
            "robosync.LinkCounters",
            &link_counters_schema(),
        )?;
        let ros2 = if scenario.ros2.enabled && robot != scenario.leader_index() {
            let (cmd_key, odom_key) = crate::ros2::robot_keys(&scenario.ros2.namespace_of(&id))
                .map_err(|e| RecordingError::NotARecording(format!("ros2.namespace: {e}")))?;
            let cmd = rec.ros2_channel(
                &format!("/{cmd_key}"),
                type_names::TWIST,
                &definitions::twist(),
            )?;
            let odom = rec.ros2_channel(
                &format!("/{odom_key}"),
                type_names::ODOMETRY,
                &definitions::odometry(),
            )?;
            Some((cmd, odom))
        } else {
            None
        };
        Ok(Self {
            state: Mutex::new(FlightState {
                rec,
                id,
                ch: Channels {
                    pose,
                    reference,
                    state,
                    tf,
                    frames,
                    counters,
                    ros2,
                },
                reports: 0,
                failed: None,
            }),
            path: path.to_path_buf(),
        })
    }

    fn with(
        &self,
        f: impl FnOnce(&mut FlightRecorder<File>, &Channels, &str) -> Result<(), RecordingError>,
    ) {
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        if st.failed.is_some() {
            return;
        }
        let FlightState { rec, ch, id, .. } = &mut *st;
        if let Err(e) = f(rec, ch, id) {
            st.failed = Some(e);
        }
    }

    /// Ends the recording of a node that ran to its end (or stopped on a signal): the final
    /// `robosync` metadata (`{"node", "stats", "stop_reason"}`, as [`write_node_mcap`]
    /// writes), the footer, then the file rebuilt in place with its summary and index. The
    /// first error the recording met while the node ran, if any.
    pub fn finish(
        self,
        record: &NodeRecord,
        scenario: &Scenario,
    ) -> Result<Recovered, RecordingError> {
        let st = self
            .state
            .into_inner()
            .map_err(|_| RecordingError::NotARecording("the flight recorder panicked".into()))?;
        if let Some(e) = st.failed {
            return Err(e);
        }
        let mut rec = st.rec;
        let summary = json!({
            "node": record.id,
            "stats": record.stats,
            "stop_reason": record.stop_reason,
        });
        rec.run_metadata(scenario, &summary)?;
        let f = rec.finish()?;
        f.sync_all().map_err(|source| RecordingError::Io {
            action: "syncing",
            path: self.path.clone(),
            source,
        })?;
        drop(f);
        recover_file(&self.path, &self.path)
    }
}

impl NodeObserver for FlightLog {
    fn row(&self, t_s: f64, s: &RobotSeries, k: usize) {
        self.with(|rec, ch, id| {
            let lt = log_time_ns(t_s);
            let get = |c: &[f64]| c.get(k).copied().unwrap_or(f64::NAN);
            let (x, y, th) = (get(&s.x_m), get(&s.y_m), get(&s.theta_rad));
            rec.write_json(ch.pose, lt, &pose_message(lt, x, y, th))?;
            rec.write_json(
                ch.reference,
                lt,
                &pose_message(lt, get(&s.ref_x_m), get(&s.ref_y_m), 0.0),
            )?;
            rec.write_json(ch.state, lt, &state_message(t_s, s, k))?;
            rec.write_json(ch.tf, lt, &frame_transform_message(lt, id, x, y, th))
        });
    }

    fn frame(&self, frame: &FrameEvent<'_>) {
        self.with(|rec, ch, _| rec.write_json(ch.frames, log_time_ns(frame.t_s), &frame.to_json()));
    }

    fn counters(&self, t_s: f64, stats: &NodeStats) {
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        st.reports += 1;
        let flush = st.reports % FLUSH_EVERY.max(1) == 0;
        drop(st);
        self.with(|rec, ch, _| {
            rec.write_json(
                ch.counters,
                log_time_ns(t_s),
                &link_counters_message(t_s, stats),
            )?;
            if flush {
                rec.flush()?;
            }
            Ok(())
        });
    }

    fn ros2_command(&self, t_s: f64, cdr: &[u8]) {
        self.with(|rec, ch, _| match ch.ros2 {
            Some((cmd, _)) => rec.write(cmd, log_time_ns(t_s), cdr),
            None => Ok(()),
        });
    }

    fn ros2_odometry(&self, t_s: f64, cdr: &[u8]) {
        self.with(|rec, ch, _| match ch.ros2 {
            Some((_, odom)) => rec.write(odom, log_time_ns(t_s), cdr),
            None => Ok(()),
        });
    }
}

/// A node's record rebuilt from its flight recording at `path` (a node that died: killed, out
/// of memory, powered off, and so wrote no `--record`): its rows from `/robots/<id>/state`
/// (`stopped` where a follower commanded zero), its counters from the last
/// `/robots/<id>/link` message, stop reason `died`. Latency and the per-frame traces are not
/// in the recording and stay empty.
pub fn record_from_flight(scenario: &Scenario, path: &Path) -> Result<NodeRecord, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        action: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let mut rec = NodeRecord {
        stop_reason: "died".into(),
        ..Default::default()
    };
    let mut index: Option<usize> = None;
    robosync_records::flight::for_each_message(&bytes, |topic, _, data| {
        if let Some(id) = topics::state_robot(topic) {
            let i = match index {
                Some(i) => i,
                None => {
                    let i = scenario
                        .robots
                        .iter()
                        .position(|r| r.id == id)
                        .ok_or_else(|| {
                            RecordingError::NotARecording(format!(
                                "robot {id:?} is not in the scenario"
                            ))
                        })?;
                    rec.id = id.to_string();
                    rec.index = i;
                    index = Some(i);
                    i
                }
            };
            let v: serde_json::Value = serde_json::from_slice(data)?;
            let get = |name: &str| {
                v.get(name)
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(f64::NAN)
            };
            let t = get("t_s");
            if rec.series.t_s.is_empty() {
                rec.first_row = (t / scenario.output.record_period_s).round().max(0.0) as u64;
            }
            rec.series.t_s.push(t);
            for (name, col) in RobotSeries::COLUMNS
                .iter()
                .zip(rec.series.robot.columns_mut())
            {
                col.push(get(name));
            }
            let zero = get("nu_mps") == 0.0 && get("omega_radps") == 0.0;
            rec.series
                .stopped
                .push(zero && i != scenario.leader_index());
        } else if topic.ends_with("/link") && topic.starts_with("/robots/") {
            if let Ok(stats) = serde_json::from_slice::<NodeStats>(data) {
                rec.stats = stats;
            }
        }
        Ok(())
    })?;
    if index.is_none() {
        return Err(RecordingError::NotARecording(format!(
            "{} holds no recorded row of a robot",
            path.display()
        )));
    }
    Ok(rec)
}
