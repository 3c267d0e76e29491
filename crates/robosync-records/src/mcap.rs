//! MCAP recordings: a run as a file that Foxglove (and any MCAP reader) opens as it is.
//!
//! A recording holds, per recorded robot `<id>` and per recorded instant (every
//! `output.record_period_s`):
//!
//! | topic                      | schema (encoding)                   | what                          |
//! |----------------------------|-------------------------------------|-------------------------------|
//! | `/robots/<id>/pose`        | `foxglove.PoseInFrame` (jsonschema) | pose in frame `world`         |
//! | `/robots/<id>/reference`   | `foxglove.PoseInFrame` (jsonschema) | the reference it tracks       |
//! | `/robots/<id>/state`       | `robosync.RobotState` (jsonschema)  | pose, commands ν ω, ξ, error  |
//! | `/tf`                      | `foxglove.FrameTransform` (jsonschema) | `world` → `<id>`           |
//!
//! and, when the leader sent on a `chaos` link, `/link/frames` (`robosync.LinkFrame`): per
//! frame, the leader's x as measured, as sent (masked), as decoded by the first follower and
//! as decoded with a slightly wrong key. Log times are simulated time (ns). The metadata
//! record `robosync` carries the version, the resolved scenario (TOML) and the summary
//! (JSON), so `robosync replay` can re-draw the figures from the file alone. Robots whose
//! series is empty (not recorded in a large fleet) get no channels.
//!
//! Files are written to a temporary sibling and renamed into place, so an interrupted run
//! leaves a complete recording or none. The writer does not compress: the files open in
//! every MCAP reader without codec support.

use crate::output::{CipherTrace, RunOutput};
use crate::series::{RobotSeries, Timeseries};
use crate::topics;
use robosync_scenario::{Scenario, Source};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs;
use std::io::{self, BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

/// The file name of the recording inside a run folder.
pub const RUN_MCAP: &str = "run.mcap";

/// The frame every pose is expressed in.
pub const WORLD_FRAME: &str = "world";

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// A file system operation failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// The MCAP library refused a record.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// JSON encoding or decoding failed.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The file is MCAP but not a robosync recording (or not one this version reads).
    #[error("{0}")]
    NotARecording(String),
}

/// The fields of a `robosync.RobotState` message: the time, then the recorded signals.
fn state_fields() -> impl Iterator<Item = &'static str> {
    std::iter::once("t_s").chain(RobotSeries::COLUMNS)
}

fn time_schema() -> Value {
    json!({
        "type": "object",
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}
    })
}

fn vector3_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quaternion_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}})
}

/// JSON schema of Foxglove's `foxglove.PoseInFrame`.
pub fn pose_in_frame_schema() -> Value {
    json!({
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "properties": {
                "position": vector3_schema(), "orientation": quaternion_schema()}}
        }
    })
}

/// JSON schema of Foxglove's `foxglove.FrameTransform`.
pub fn frame_transform_schema() -> Value {
    json!({
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3_schema(),
            "rotation": quaternion_schema()
        }
    })
}

fn numbers_schema(title: &str, description: &str, fields: &[&str]) -> Value {
    let props: serde_json::Map<String, Value> = fields
        .iter()
        .map(|f| ((*f).to_string(), json!({"type": "number"})))
        .collect();
    json!({"title": title, "description": description, "type": "object", "properties": props})
}

/// JSON schema of `robosync.RobotState`: one robot's recorded signals at one instant.
pub fn robot_state_schema() -> Value {
    numbers_schema(
        "robosync.RobotState",
        "Pose (x_m, y_m, theta_rad), commands (nu_mps, omega_radps), controller state ξ, \
         tracking error and reference position of one robot at simulated time t_s",
        &state_fields().collect::<Vec<_>>(),
    )
}

/// JSON schema of `robosync.LinkFrame`: the leader's x through one `chaos` frame.
pub fn link_frame_schema() -> Value {
    numbers_schema(
        "robosync.LinkFrame",
        "The leader's x as measured (plain_x_m), on the wire (encrypted_x_m), as decoded by the \
         first follower (decrypted_x_m, null if it was not accepted) and as decoded with a \
         slightly wrong key (wrong_key_x_m)",
        &[
            "t_s",
            "plain_x_m",
            "encrypted_x_m",
            "decrypted_x_m",
            "wrong_key_x_m",
        ],
    )
}

/// Simulated time `t_s` as MCAP log time, ns (negative and non-finite times clamp to 0).
pub fn log_time_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

fn stamp_of_ns(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn yaw_quaternion(theta: f64) -> Value {
    let (s, c) = (theta / 2.0).sin_cos();
    json!({"x": 0.0, "y": 0.0, "z": s, "w": c})
}

/// A JSON number, or `null` for NaN and infinities (JSON has no such numbers).
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// A `foxglove.PoseInFrame` message: position (x, y, 0) and yaw `theta` in frame `world`,
/// stamped `stamp_ns`.
pub fn pose_message(stamp_ns: u64, x_m: f64, y_m: f64, theta_rad: f64) -> Value {
    json!({"timestamp": stamp_of_ns(stamp_ns), "frame_id": WORLD_FRAME, "pose": {
        "position": {"x": num(x_m), "y": num(y_m), "z": 0.0},
        "orientation": yaw_quaternion(theta_rad)}})
}

/// A `foxglove.FrameTransform` message `world` → `child`, stamped `stamp_ns`.
pub fn frame_transform_message(
    stamp_ns: u64,
    child: &str,
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
) -> Value {
    json!({"timestamp": stamp_of_ns(stamp_ns), "parent_frame_id": WORLD_FRAME,
        "child_frame_id": child,
        "translation": {"x": num(x_m), "y": num(y_m), "z": 0.0},
        "rotation": yaw_quaternion(theta_rad)})
}

/// A `robosync.RobotState` message: row `k` of `s`, at simulated time `t_s`.
pub fn state_message(t_s: f64, s: &RobotSeries, k: usize) -> Value {
    let values =
        std::iter::once(t_s).chain(s.columns().map(|c| c.get(k).copied().unwrap_or(f64::NAN)));
    let obj: serde_json::Map<String, Value> = state_fields()
        .zip(values)
        .map(|(f, v)| (f.to_string(), num(v)))
        .collect();
    Value::Object(obj)
}

/// A `robosync.LinkFrame` message: frame `k` of the cipher trace.
pub fn link_frame_message(c: &CipherTrace, k: usize) -> Value {
    let get = |v: &[f64]| v.get(k).copied().unwrap_or(f64::NAN);
    json!({"t_s": num(get(&c.t_s)), "plain_x_m": num(get(&c.plain_x_m)),
        "encrypted_x_m": num(get(&c.encrypted_x_m)),
        "decrypted_x_m": num(get(&c.decrypted_x_m)),
        "wrong_key_x_m": num(get(&c.wrong_key_x_m))})
}

/// An open MCAP writer with robosync's channel conventions. Used by [`write_run_mcap`] and by
/// the nodes, which add their own channels (for example ROS 2 messages in CDR).
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: BTreeMap<String, u16>,
    sequence: u32,
}

impl<W: Write + Seek> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").finish_non_exhaustive()
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// A recording on `w` (profile empty: the channels say their encodings).
    pub fn new(w: W) -> Result<Self, RecordingError> {
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .library(format!("robosync {}", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        Ok(Self {
            writer,
            schemas: BTreeMap::new(),
            sequence: 0,
        })
    }

    fn schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16, RecordingError> {
        if let Some(&id) = self.schemas.get(name) {
            return Ok(id);
        }
        let id = self.writer.add_schema(name, encoding, data)?;
        self.schemas.insert(name.to_string(), id);
        Ok(id)
    }

    /// A channel of JSON messages described by a JSON schema named `schema_name`.
    pub fn json_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &Value,
    ) -> Result<u16, RecordingError> {
        let data = serde_json::to_vec(schema)?;
        let sid = self.schema(schema_name, "jsonschema", &data)?;
        Ok(self
            .writer
            .add_channel(sid, topic, "json", &BTreeMap::new())?)
    }

    /// A channel of ROS 2 messages in CDR, `ros_type` like `geometry_msgs/msg/Twist`, with
    /// its `.msg` definition in the `ros2msg` format.
    pub fn ros2_channel(
        &mut self,
        topic: &str,
        ros_type: &str,
        definition: &str,
    ) -> Result<u16, RecordingError> {
        let sid = self.schema(ros_type, "ros2msg", definition.as_bytes())?;
        Ok(self
            .writer
            .add_channel(sid, topic, "cdr", &BTreeMap::new())?)
    }

    /// Writes one message on `channel` at log time `log_time_ns`.
    pub fn write(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            },
            data,
        )?;
        Ok(())
    }

    /// Writes a JSON message.
    pub fn write_json(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        value: &Value,
    ) -> Result<(), RecordingError> {
        let data = serde_json::to_vec(value)?;
        self.write(channel, log_time_ns, &data)
    }

    /// Writes a metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordingError> {
        self.writer.write_metadata(&mcap::records::Metadata {
            name: name.into(),
            metadata: entries,
        })?;
        Ok(())
    }

    /// Writes the `robosync` metadata record: version, scenario TOML and summary JSON.
    pub fn run_metadata(
        &mut self,
        scenario: &Scenario,
        summary: &Value,
    ) -> Result<(), RecordingError> {
        let toml = scenario
            .to_toml()
            .map_err(|e| RecordingError::NotARecording(format!("encoding the scenario: {e}")))?;
        let mut m = BTreeMap::new();
        m.insert("version".into(), env!("CARGO_PKG_VERSION").into());
        m.insert("scenario_toml".into(), toml);
        m.insert("summary_json".into(), serde_json::to_string(summary)?);
        self.metadata("robosync", m)
    }

    /// The channels and messages of one robot's series (nothing when it is empty).
    pub fn robot_series(
        &mut self,
        id: &str,
        t_s: &[f64],
        s: &RobotSeries,
    ) -> Result<(), RecordingError> {
        let n = t_s
            .len()
            .min(s.x_m.len())
            .min(s.y_m.len())
            .min(s.theta_rad.len())
            .min(s.nu_mps.len())
            .min(s.omega_radps.len())
            .min(s.xi_x_mps.len())
            .min(s.xi_y_mps.len())
            .min(s.error_m.len())
            .min(s.ref_x_m.len())
            .min(s.ref_y_m.len());
        if n == 0 {
            return Ok(());
        }
        let pose = self.json_channel(
            &topics::robot_pose(id),
            "foxglove.PoseInFrame",
            &pose_in_frame_schema(),
        )?;
        let reference = self.json_channel(
            &topics::robot_reference(id),
            "foxglove.PoseInFrame",
            &pose_in_frame_schema(),
        )?;
        let state = self.json_channel(
            &topics::robot_state(id),
            "robosync.RobotState",
            &robot_state_schema(),
        )?;
        let tf = self.json_channel(
            topics::TF,
            "foxglove.FrameTransform",
            &frame_transform_schema(),
        )?;
        for (k, &t) in t_s.iter().enumerate().take(n) {
            let lt = log_time_ns(t);
            self.write_json(
                pose,
                lt,
                &pose_message(lt, s.x_m[k], s.y_m[k], s.theta_rad[k]),
            )?;
            self.write_json(
                reference,
                lt,
                &pose_message(lt, s.ref_x_m[k], s.ref_y_m[k], 0.0),
            )?;
            self.write_json(state, lt, &state_message(t, s, k))?;
            self.write_json(
                tf,
                lt,
                &frame_transform_message(lt, id, s.x_m[k], s.y_m[k], s.theta_rad[k]),
            )?;
        }
        Ok(())
    }

    /// `/link/frames`: the leader's x through each `chaos` frame (nothing when the trace is
    /// empty).
    pub fn cipher_trace(&mut self, c: &CipherTrace) -> Result<(), RecordingError> {
        if c.t_s.is_empty() {
            return Ok(());
        }
        let ch = self.json_channel(
            topics::LINK_FRAMES,
            "robosync.LinkFrame",
            &link_frame_schema(),
        )?;
        for k in 0..c.t_s.len() {
            self.write_json(ch, log_time_ns(c.t_s[k]), &link_frame_message(c, k))?;
        }
        Ok(())
    }

    /// Every recorded robot's channels (in scenario order) and the link trace of a run.
    pub fn run_output(
        &mut self,
        scenario: &Scenario,
        out: &RunOutput,
    ) -> Result<(), RecordingError> {
        for (cfg, s) in scenario.robots.iter().zip(&out.timeseries.robots) {
            self.robot_series(&cfg.id, &out.timeseries.t_s, s)?;
        }
        self.cipher_trace(&out.cipher_trace)
    }

    /// Writes the summary section and the footer; the recording is complete.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

/// Writes `path` atomically: `fill` writes into a recorder on a temporary sibling file that
/// is renamed to `path` only when the recording is complete (and synced).
pub fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&mut Recorder<BufWriter<fs::File>>) -> Result<(), RecordingError>,
) -> Result<PathBuf, RecordingError> {
    let io_err = |action: &'static str, p: &Path| {
        let path = p.to_path_buf();
        move |source| RecordingError::Io {
            action,
            path,
            source,
        }
    };
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(parent).map_err(io_err("creating", parent))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| RUN_MCAP.into());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let f = fs::File::create(&tmp).map_err(io_err("creating", &tmp))?;
        let mut rec = Recorder::new(BufWriter::new(f))?;
        fill(&mut rec)?;
        let w = rec.finish()?;
        let f = w
            .into_inner()
            .map_err(|e| io_err("writing", &tmp)(e.into_error()))?;
        f.sync_all().map_err(io_err("syncing", &tmp))?;
        fs::rename(&tmp, path).map_err(io_err("moving the recording to", path))
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(path.to_path_buf())
}

/// Writes the recording of a run (every channel above, and the `robosync` metadata with
/// `summary`) to `path`, atomically.
pub fn write_run_mcap(
    path: &Path,
    scenario: &Scenario,
    out: &RunOutput,
    summary: &Value,
) -> Result<PathBuf, RecordingError> {
    write_atomically(path, |rec| {
        rec.run_metadata(scenario, summary)?;
        rec.run_output(scenario, out)
    })
}

/// One channel of a recording, as [`read_recording`] found it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ChannelSummary {
    /// Topic.
    pub topic: String,
    /// Schema name (empty when the channel has none).
    pub schema: String,
    /// Message encoding (`json`, `cdr`).
    pub encoding: String,
    /// Messages.
    pub messages: u64,
    /// First log time, s.
    pub first_s: f64,
    /// Last log time, s.
    pub last_s: f64,
}

/// What a recording holds.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Channels in order of first appearance.
    pub channels: Vec<ChannelSummary>,
    /// The `robosync` metadata's scenario, if present and valid.
    pub scenario: Option<Scenario>,
    /// The `robosync` metadata's summary, if present.
    pub summary: Option<Value>,
    /// The robosync version that wrote it.
    pub version: Option<String>,
    /// The signals rebuilt from the `state` and `/link/frames` channels (the figures of
    /// `robosync run` can be drawn from it; metrics and counters are not rebuilt).
    pub output: Option<RunOutput>,
}

fn field(v: &Value, name: &str) -> f64 {
    v.get(name).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

/// Reads a recording from its bytes: channel counts for any MCAP file, and the run itself
/// when it is a robosync run recording.
pub fn read_recording(bytes: &[u8]) -> Result<Recording, RecordingError> {
    let mut channels: Vec<ChannelSummary> = Vec::new();
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    let mut states: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    let mut frames: Vec<Value> = Vec::new();
    for m in mcap::MessageStream::new(bytes)? {
        let m = m?;
        let topic = &m.channel.topic;
        let t = m.log_time as f64 * 1e-9;
        let i = *index.entry(topic.clone()).or_insert_with(|| {
            channels.push(ChannelSummary {
                topic: topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                encoding: m.channel.message_encoding.clone(),
                messages: 0,
                first_s: t,
                last_s: t,
            });
            channels.len() - 1
        });
        let c = &mut channels[i];
        c.messages += 1;
        c.first_s = c.first_s.min(t);
        c.last_s = c.last_s.max(t);
        if c.encoding == "json" {
            if c.schema == "robosync.RobotState" {
                if let Some(id) = topics::state_robot(topic) {
                    states
                        .entry(id.to_string())
                        .or_default()
                        .push(serde_json::from_slice(&m.data)?);
                }
            } else if c.schema == "robosync.LinkFrame" {
                frames.push(serde_json::from_slice(&m.data)?);
            }
        }
    }
    let mut meta: BTreeMap<String, String> = BTreeMap::new();
    for rec in mcap::read::LinearReader::new(bytes)? {
        if let mcap::records::Record::Metadata(md) = rec? {
            if md.name == "robosync" {
                meta = md.metadata;
            }
        }
    }
    let scenario = match meta.get("scenario_toml") {
        Some(text) => Some(
            robosync_scenario::resolve(&Source::Toml { text: text.clone() }, &[]).map_err(|e| {
                RecordingError::NotARecording(format!(
                    "the recording's scenario does not load in this robosync version: {e}"
                ))
            })?,
        ),
        None => None,
    };
    let summary = match meta.get("summary_json") {
        Some(s) => Some(serde_json::from_str(s)?),
        None => None,
    };
    let output = scenario
        .as_ref()
        .map(|sc| rebuild_output(sc, &states, &frames));
    Ok(Recording {
        channels,
        scenario,
        summary,
        version: meta.get("version").cloned(),
        output,
    })
}

fn rebuild_output(
    scenario: &Scenario,
    states: &BTreeMap<String, Vec<Value>>,
    frames: &[Value],
) -> RunOutput {
    let mut ts = Timeseries {
        t_s: Vec::new(),
        robots: vec![RobotSeries::default(); scenario.robots.len()],
    };
    let leader = &scenario.robots[scenario.leader_index()].id;
    if let Some(rows) = states.get(leader).or_else(|| states.values().next()) {
        ts.t_s = rows.iter().map(|r| field(r, "t_s")).collect();
    }
    for (cfg, s) in scenario.robots.iter().zip(ts.robots.iter_mut()) {
        let Some(rows) = states.get(&cfg.id) else {
            continue;
        };
        if rows.len() != ts.t_s.len() {
            continue;
        }
        for r in rows {
            for (name, col) in RobotSeries::COLUMNS.iter().zip(s.columns_mut()) {
                col.push(field(r, name));
            }
        }
    }
    let mut c = CipherTrace::default();
    for f in frames {
        c.t_s.push(field(f, "t_s"));
        c.plain_x_m.push(field(f, "plain_x_m"));
        c.encrypted_x_m.push(field(f, "encrypted_x_m"));
        c.decrypted_x_m.push(field(f, "decrypted_x_m"));
        c.wrong_key_x_m.push(field(f, "wrong_key_x_m"));
    }
    RunOutput {
        metrics: Vec::new(),
        timeseries: ts,
        events: Default::default(),
        link: Default::default(),
        cipher_trace: c,
        realism: Vec::new(),
        steps: 0,
        memory: Default::default(),
        safety: None,
    }
}
