//! What a node shows while it runs (live streaming, see `robosync-live`): every recorded
//! row, every frame it seals or opens on its state links, its link counters, and in ROS 2
//! mode the Twist commands it publishes and the Odometry it uses. A [`NodeObserver`] is told
//! of each inside the control step, so it must not block.
//!
//! The messages of the live channels that are not the recording's own are defined here:
//! `robosync.NodeLinkFrame` ([`node_link_frame_schema`], one frame as one node saw it) and
//! `robosync.LinkCounters` ([`link_counters_schema`], the counters of
//! [`NodeStats`](super::NodeStats), as `nodes.json` reports them).

use super::NodeStats;
use robosync_records::RobotSeries;
use robosync_scenario::Mode;
use serde_json::{json, Map, Value};

/// Wall-clock seconds between two link-counter reports of a running node (and one more
/// when it stops, with the final counts).
pub const COUNTERS_PERIOD_S: f64 = 0.1;

/// What became of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameOutcome {
    /// Sealed and published by this node.
    Sealed,
    /// Opened and accepted by this node.
    Accepted,
    /// Refused by this node, for this reason (`robosync_link::RefusalReason::as_str`).
    Refused(&'static str),
}

impl FrameOutcome {
    /// `sealed`, `accepted` or `refused`.
    pub fn as_str(self) -> &'static str {
        match self {
            FrameOutcome::Sealed => "sealed",
            FrameOutcome::Accepted => "accepted",
            FrameOutcome::Refused(_) => "refused",
        }
    }
}

/// One frame a node sealed or opened on one of its state links.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameEvent<'a> {
    /// Simulated time of the control step, s.
    pub t_s: f64,
    /// The robot whose node saw the frame.
    pub node: &'a str,
    /// The link's sender.
    pub from: &'a str,
    /// The link's receiver.
    pub to: &'a str,
    /// The link's mode.
    pub cipher: Mode,
    /// Sealed, accepted or refused.
    pub outcome: FrameOutcome,
    /// The header's stream id (`None`: a refused frame without a readable header).
    pub stream: Option<u64>,
    /// The header's sequence number (the frame counter of its stream).
    pub sequence: Option<u64>,
    /// The frame's length on the wire, bytes.
    pub length_bytes: usize,
    /// `none` and `chaos` links, sealed: the x the sender measured, m.
    pub plain_x_m: Option<f64>,
    /// `none` and `chaos` links: the x on the wire (masked on `chaos`).
    pub wire_x_m: Option<f64>,
    /// `none` and `chaos` links, accepted: the x the receiver decoded, m.
    pub decrypted_x_m: Option<f64>,
    /// The leader's first `chaos` link, sealed: the x a slightly wrong key decodes.
    pub wrong_key_x_m: Option<f64>,
}

/// True when frames of links in mode `c` show their x in the live stream: `none` (the x is
/// on the wire in clear) and `chaos` (what the recording's `robosync.LinkFrame` shows). A
/// mode with an AEAD shows only the header fields that travel in clear.
pub fn shows_values(c: Mode) -> bool {
    matches!(c, Mode::None | Mode::Chaos)
}

fn opt_num(v: Option<f64>) -> Value {
    match v {
        Some(x) if x.is_finite() => json!(x),
        _ => Value::Null,
    }
}

impl FrameEvent<'_> {
    /// The `robosync.NodeLinkFrame` message.
    pub fn to_json(&self) -> Value {
        let reason = match self.outcome {
            FrameOutcome::Refused(r) => json!(r),
            _ => Value::Null,
        };
        json!({
            "t_s": opt_num(Some(self.t_s)),
            "node": self.node,
            "from": self.from,
            "to": self.to,
            "cipher": self.cipher.as_str(),
            "outcome": self.outcome.as_str(),
            "refusal": reason,
            "stream": self.stream,
            "sequence": self.sequence,
            "length_bytes": self.length_bytes,
            "plain_x_m": opt_num(self.plain_x_m),
            "wire_x_m": opt_num(self.wire_x_m),
            "decrypted_x_m": opt_num(self.decrypted_x_m),
            "wrong_key_x_m": opt_num(self.wrong_key_x_m),
        })
    }
}

/// JSON schema of `robosync.NodeLinkFrame`.
pub fn node_link_frame_schema() -> Value {
    let num = |d: &str| json!({"type": ["number", "null"], "description": d});
    let int = |d: &str| json!({"type": ["integer", "null"], "minimum": 0, "description": d});
    let text = |d: &str| json!({"type": "string", "description": d});
    json!({
        "title": "robosync.NodeLinkFrame",
        "description": "One frame of a state link as one node saw it: sealed and published by \
            the sender's node, or accepted or refused by the receiver's. Every frame carries its \
            outcome and the header fields that travel in clear (stream, sequence, length). The \
            x fields are given only on `none` and `chaos` links (as the recording's \
            robosync.LinkFrame); on links with an AEAD (aead, chaos+aead, session, \
            chaos+session) they are null: the live stream shows nothing the AEAD protects.",
        "type": "object",
        "properties": {
            "t_s": num("simulated time of the control step, s"),
            "node": text("the robot whose node saw the frame"),
            "from": text("the link's sender"),
            "to": text("the link's receiver"),
            "cipher": {"type": "string", "enum": ["none", "chaos", "aead", "chaos+aead", "session", "chaos+session"]},
            "outcome": {"type": "string", "enum": ["sealed", "accepted", "refused"]},
            "refusal": {"type": ["string", "null"], "description": "why a refused frame was refused (the keys of frames_refused)"},
            "stream": int("header: the sender's stream id (null: no readable header)"),
            "sequence": int("header: sequence number, the frame counter of the stream"),
            "length_bytes": {"type": "integer", "minimum": 0, "description": "frame length on the wire"},
            "plain_x_m": num("sealed, none/chaos: the x the sender measured, m"),
            "wire_x_m": num("none/chaos: the x on the wire (masked on chaos)"),
            "decrypted_x_m": num("accepted, none/chaos: the x the receiver decoded, m"),
            "wrong_key_x_m": num("sealed on the leader's first chaos link: the x a slightly wrong key decodes"),
        }
    })
}

/// JSON schema of `robosync.LinkCounters`: `t_s` and every counter of
/// [`NodeStats`](super::NodeStats) (the fields of a node's `stats` in `nodes.json`).
pub fn link_counters_schema() -> Value {
    let mut props = Map::new();
    props.insert(
        "t_s".into(),
        json!({"type": "number", "description": "simulated time, s"}),
    );
    if let Ok(Value::Object(fields)) = serde_json::to_value(NodeStats::default()) {
        for (name, v) in fields {
            let s = match v {
                Value::Object(_) => json!({"type": "object",
                    "additionalProperties": {"type": "integer", "minimum": 0},
                    "description": "frames refused, by reason"}),
                Value::Number(n) if n.is_f64() => json!({"type": "number"}),
                _ => json!({"type": "integer", "minimum": 0}),
            };
            props.insert(name, s);
        }
    }
    json!({
        "title": "robosync.LinkCounters",
        "description": "A node's counters at simulated time t_s (frames sent, received, accepted, \
            refused by reason, late, replays, overflowed samples, handshakes, timeouts, missed \
            deadlines, …): the fields of the node's stats in nodes.json, reported every 0.1 s \
            of wall time and once more, final, when the node stops",
        "type": "object",
        "properties": props,
    })
}

/// A `robosync.LinkCounters` message.
pub fn link_counters_message(t_s: f64, stats: &NodeStats) -> Value {
    let mut m = match serde_json::to_value(stats) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    };
    m.insert("t_s".into(), opt_num(Some(t_s)));
    Value::Object(m)
}

/// Told of what a node does while it runs; every method runs inside the control step and
/// must not block. Each has an empty default.
pub trait NodeObserver: Sync {
    /// A recorded row: its simulated time, the node's series and the row's index in it.
    fn row(&self, _t_s: f64, _series: &RobotSeries, _k: usize) {}
    /// A frame the node sealed or opened on a state link.
    fn frame(&self, _frame: &FrameEvent<'_>) {}
    /// The node's counters, every [`COUNTERS_PERIOD_S`] of wall time and once at its stop.
    fn counters(&self, _t_s: f64, _stats: &NodeStats) {}
    /// ROS 2 mode: a `geometry_msgs/msg/Twist` the node published, its CDR bytes as sent.
    fn ros2_command(&self, _t_s: f64, _cdr: &[u8]) {}
    /// ROS 2 mode: a `nav_msgs/msg/Odometry` the node used, its CDR bytes as received.
    fn ros2_odometry(&self, _t_s: f64, _cdr: &[u8]) {}
}

/// Two observers told of everything, the first first (a live tap and a flight recorder).
#[derive(Clone, Copy)]
pub struct Both<'a>(pub &'a dyn NodeObserver, pub &'a dyn NodeObserver);

impl NodeObserver for Both<'_> {
    fn row(&self, t_s: f64, series: &RobotSeries, k: usize) {
        self.0.row(t_s, series, k);
        self.1.row(t_s, series, k);
    }
    fn frame(&self, frame: &FrameEvent<'_>) {
        self.0.frame(frame);
        self.1.frame(frame);
    }
    fn counters(&self, t_s: f64, stats: &NodeStats) {
        self.0.counters(t_s, stats);
        self.1.counters(t_s, stats);
    }
    fn ros2_command(&self, t_s: f64, cdr: &[u8]) {
        self.0.ros2_command(t_s, cdr);
        self.1.ros2_command(t_s, cdr);
    }
    fn ros2_odometry(&self, t_s: f64, cdr: &[u8]) {
        self.0.ros2_odometry(t_s, cdr);
        self.1.ros2_odometry(t_s, cdr);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    #[test]
    fn the_counters_schema_has_every_field_of_the_stats_and_the_message_matches_it() {
        let schema = link_counters_schema();
        let props = schema["properties"].as_object().unwrap();
        let mut stats = NodeStats {
            frames_sent: 7,
            ..Default::default()
        };
        stats.frames_refused.insert("replay".into(), 2);
        let m = link_counters_message(1.5, &stats);
        let m = m.as_object().unwrap();
        assert_eq!(m.len(), props.len());
        for k in m.keys() {
            assert!(props.contains_key(k), "{k} not in the schema");
        }
        assert_eq!(m["frames_sent"], 7);
        assert_eq!(m["frames_refused"]["replay"], 2);
        assert_eq!(props["frames_refused"]["type"], "object");
        assert_eq!(props["max_lateness_s"]["type"], "number");
        assert_eq!(props["missed_deadlines"]["type"], "integer");
    }

    #[test]
    fn a_frame_of_an_aead_link_shows_no_values_and_a_refusal_names_its_reason() {
        let f = FrameEvent {
            t_s: 0.5,
            node: "follower",
            from: "leader",
            to: "follower",
            cipher: Mode::Aead,
            outcome: FrameOutcome::Refused("replay"),
            stream: Some(9),
            sequence: Some(25),
            length_bytes: 88,
            plain_x_m: None,
            wire_x_m: None,
            decrypted_x_m: None,
            wrong_key_x_m: None,
        };
        let m = f.to_json();
        assert_eq!(
            (&m["outcome"], &m["refusal"], &m["cipher"]),
            (&json!("refused"), &json!("replay"), &json!("aead"))
        );
        assert_eq!(
            (&m["sequence"], &m["length_bytes"]),
            (&json!(25), &json!(88))
        );
        assert!(m["decrypted_x_m"].is_null() && m["plain_x_m"].is_null());
        let props = node_link_frame_schema()["properties"].clone();
        for k in m.as_object().unwrap().keys() {
            assert!(props.get(k).is_some(), "{k} not in the schema");
        }
        assert!(shows_values(Mode::Chaos) && !shows_values(Mode::ChaosAead));
    }
}
