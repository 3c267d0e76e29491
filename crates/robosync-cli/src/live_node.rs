//! A node's live channels beyond its rows: `/link/frames` (every frame it seals or opens,
//! `robosync.NodeLinkFrame`), `/robots/<id>/link` (its link counters,
//! `robosync.LinkCounters`) and, in ROS 2 mode, `/robots/<id>/cmd_vel` and
//! `/robots/<id>/odom` (`geometry_msgs/msg/Twist` and `nav_msgs/msg/Odometry` in CDR, the
//! bytes the node sent and used). [`LiveTap`] is the node's observer: it publishes on the
//! node's own server (`--live`) and hands the same messages to the feed (`--live-feed`) that
//! `robosync fleet --live` serves.

use robosync_live::feed::FeedWriter;
use robosync_live::{LiveError, LiveRobot, LiveServer, LiveTopic};
use robosync_net::node::observe::{
    link_counters_message, link_counters_schema, node_link_frame_schema,
};
use robosync_net::{FrameEvent, NodeObserver, NodeStats};
use robosync_records::{topics, RobotSeries};
use robosync_ros::msg::{definitions, type_names};
use std::collections::BTreeMap;
use std::sync::Arc;

/// The topic of every node's link frames.
pub const FRAMES_TOPIC: &str = topics::LINK_FRAMES;

/// The topics of robot `id`'s link counters, Twist commands and Odometry.
pub fn robot_topics(id: &str) -> [String; 3] {
    [
        topics::robot_link(id),
        topics::robot_cmd_vel(id),
        topics::robot_odom(id),
    ]
}

/// Advertises robot `id`'s channels beyond its rows on `server` (the ROS 2 ones when `ros2`):
/// topic → channel, for [`robosync_live::feed::serve`] and [`LiveTap`].
pub fn advertise(
    server: &LiveServer,
    id: &str,
    ros2: bool,
) -> Result<BTreeMap<String, Arc<LiveTopic>>, LiveError> {
    let [link, cmd, odom] = robot_topics(id);
    let mut m = BTreeMap::new();
    let frames = server.json_topic(
        FRAMES_TOPIC,
        "robosync.NodeLinkFrame",
        &node_link_frame_schema(),
    )?;
    m.insert(FRAMES_TOPIC.to_string(), frames);
    let counters = server.json_topic(&link, "robosync.LinkCounters", &link_counters_schema())?;
    m.insert(link, counters);
    if ros2 {
        let c = server.ros2_topic(&cmd, type_names::TWIST, &definitions::twist())?;
        m.insert(cmd, c);
        let o = server.ros2_topic(&odom, type_names::ODOMETRY, &definitions::odometry())?;
        m.insert(odom, o);
    }
    Ok(m)
}

/// A node's observer for live streaming: its own server's channels and/or the feed.
pub struct LiveTap<'a> {
    /// `t = 0` on the wall clock, ns, and simulated seconds per wall second: the stamps.
    pub origin_unix_ns: u64,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
    /// The node's own server: its robot's channels and [`advertise`]'s.
    pub own: Option<(&'a LiveRobot, &'a BTreeMap<String, Arc<LiveTopic>>)>,
    /// The feed to `robosync fleet --live`.
    pub feed: Option<&'a FeedWriter>,
    /// [`robot_topics`] of the node's robot.
    pub topics: [String; 3],
}

impl LiveTap<'_> {
    /// Wall-clock stamp of simulated time `t`, ns.
    fn stamp(&self, t: f64) -> u64 {
        self.origin_unix_ns
            .saturating_add((t.max(0.0) / self.time_scale * 1e9) as u64)
    }

    /// Publishes a message built by `encode` (only when someone takes it).
    fn publish(&self, t: f64, topic: &str, encode: impl FnOnce() -> Vec<u8>) {
        let own = self
            .own
            .and_then(|(_, m)| m.get(topic))
            .filter(|c| c.has_sinks());
        if own.is_none() && self.feed.is_none() {
            return;
        }
        let (stamp, bytes) = (self.stamp(t), encode());
        if let Some(c) = own {
            c.log_bytes(stamp, &bytes);
        }
        if let Some(f) = self.feed {
            f.push_message(stamp, topic, &bytes);
        }
    }
}

impl NodeObserver for LiveTap<'_> {
    fn row(&self, t_s: f64, s: &RobotSeries, k: usize) {
        let stamp = self.stamp(t_s);
        if let Some((r, _)) = self.own {
            r.publish(stamp, t_s, s, k);
        }
        if let Some(f) = self.feed {
            f.push(stamp, t_s, s, k);
        }
    }

    fn frame(&self, frame: &FrameEvent<'_>) {
        self.publish(frame.t_s, FRAMES_TOPIC, || {
            frame.to_json().to_string().into_bytes()
        });
    }

    fn counters(&self, t_s: f64, stats: &NodeStats) {
        self.publish(t_s, &self.topics[0], || {
            link_counters_message(t_s, stats).to_string().into_bytes()
        });
    }

    fn ros2_command(&self, t_s: f64, cdr: &[u8]) {
        self.publish(t_s, &self.topics[1], || cdr.to_vec());
    }

    fn ros2_odometry(&self, t_s: f64, cdr: &[u8]) {
        self.publish(t_s, &self.topics[2], || cdr.to_vec());
    }
}
