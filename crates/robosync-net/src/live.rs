//! Live streaming of real nodes to Foxglove (feature `live`): a node's channels beyond its
//! rows and the one server of a whole fleet.
//!
//! **A node.** Beyond the rows of its robot (pose, reference, state, `/tf`), a node streams
//! `/link/frames` (every frame it seals or opens, `robosync.NodeLinkFrame`),
//! `/robots/<id>/link` (its link counters, `robosync.LinkCounters`) and, in ROS 2 mode,
//! `/robots/<id>/cmd_vel` and `/robots/<id>/odom` (`geometry_msgs/msg/Twist` and
//! `nav_msgs/msg/Odometry` in CDR, the bytes the node sent and used). [`LiveTap`] is the
//! node's observer: it publishes on the node's own server (`robosync leader --live`) and
//! hands the same messages to the feed (`--live-feed`) that the fleet's server reads.
//!
//! **A fleet.** [`FleetLive`] is one Foxglove WebSocket server for every node of
//! `robosync fleet --live`: each node is a child process started with `--live-feed` that
//! writes its rows and messages to its standard output (`robosync_live::feed`, bounded queues
//! it never waits on); one thread per child reads its pipe and publishes on that robot's
//! channels, so one connection shows every robot and every link. With a physics plant the
//! server also carries the bodies and wheels as `foxglove.SceneUpdate` on `/physics/scene`
//! ([`FleetLive::serve_physics`]: the ground-truth rows the physics process writes on its
//! standard output, drawn as `physics.mcap` draws them).

use crate::node::observe::{link_counters_message, link_counters_schema, node_link_frame_schema};
use crate::physics::parse_truth_line;
use crate::{FrameEvent, NodeObserver, NodeRecord, NodeStats};
use robosync_live::feed::FeedWriter;
use robosync_live::feed::{serve, FeedError, ServeStats};
use robosync_live::{LiveError, LiveRobot, LiveServer, LiveTopic};
use robosync_records::scene::{scene_update_message, scene_update_schema, BodyPose, BodyShape};
use robosync_records::{topics, RobotSeries};
use robosync_ros::msg::{definitions, type_names};
use robosync_scenario::Scenario;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::net::SocketAddr;
use std::process::ChildStdout;
use std::sync::Arc;
use std::thread::JoinHandle;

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

/// The fleet's live server and the threads that read the nodes' feeds.
pub struct FleetLive {
    server: LiveServer,
    robots: BTreeMap<String, (Arc<LiveRobot>, Arc<Topics>)>,
    readers: Vec<(String, JoinHandle<Result<ServeStats, FeedError>>)>,
    scene: Option<Arc<LiveTopic>>,
    physics: Option<JoinHandle<Result<u64, String>>>,
}

type Topics = BTreeMap<String, Arc<LiveTopic>>;

/// What the live server of a fleet carried.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FleetLiveReport {
    /// `ws://HOST:PORT`.
    pub url: String,
    /// Rows the nodes recorded.
    pub rows_recorded: u64,
    /// Rows that reached the server through the feeds (the rest were dropped by a node whose
    /// feed queue was full).
    pub rows_served: u64,
    /// Other messages (link frames and counters, ROS 2 Twist and Odometry) that reached the
    /// server through the feeds.
    pub messages_served: u64,
    /// Instants of the physics ground truth drawn on `/physics/scene` (a physics plant only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scenes_served: Option<u64>,
    /// Messages handed to the clients' send queues (see
    /// `robosync_live::LiveServer::messages_logged`).
    pub messages_logged: u64,
    /// What went wrong with a node's feed, one line per node (empty when nothing did).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<String>,
}

impl FleetLive {
    /// Starts the server on `addr` and advertises the channels of every robot of `ids`
    /// (robots of `scenario`), so a client can subscribe before the nodes start; with a
    /// physics plant `/physics/scene` too.
    pub fn start(addr: SocketAddr, ids: &[String], scenario: &Scenario) -> Result<Self, LiveError> {
        let server = LiveServer::start(addr)?;
        let scene = match scenario.plant.is_physics() {
            true => Some(server.json_topic(
                topics::PHYSICS_SCENE,
                "foxglove.SceneUpdate",
                &scene_update_schema(),
            )?),
            false => None,
        };
        let leader = &scenario.robots[scenario.leader_index()].id;
        let robots = ids
            .iter()
            .map(|id| {
                // A physics plant drives every robot, the leader's too, over ROS 2.
                let ros2 = (scenario.ros2.enabled && id != leader) || scenario.plant.is_physics();
                let topics = advertise(&server, id, ros2)?;
                Ok((id.clone(), (server.robot(id)?, Arc::new(topics))))
            })
            .collect::<Result<_, LiveError>>()?;
        Ok(Self {
            server,
            robots,
            readers: Vec::new(),
            scene,
            physics: None,
        })
    }

    /// The server's address.
    pub fn local_addr(&self) -> SocketAddr {
        self.server.local_addr()
    }

    /// Reads each node's feed on a thread of its own until the node closes it.
    pub fn serve(&mut self, feeds: Vec<(String, ChildStdout)>) -> std::io::Result<()> {
        for (id, out) in feeds {
            let Some((robot, topics)) = self.robots.get(&id).cloned() else {
                continue;
            };
            let reader = std::thread::Builder::new()
                .name(format!("live-{id}"))
                .stack_size(256 * 1024)
                .spawn(move || serve(out, &robot, &topics))?;
            self.readers.push((id, reader));
        }
        Ok(())
    }

    /// Reads the physics process's ground-truth rows (`robosync-physics --rows-stdout`, the
    /// lines of `truth.csv`) on a thread of its own until it closes them, and sends every
    /// instant's bodies and wheels as one `foxglove.SceneUpdate` on `/physics/scene`, stamped
    /// `origin_unix_ns` + its simulated time like the nodes' rows. Nothing without a physics
    /// plant.
    pub fn serve_physics(&mut self, out: ChildStdout, origin_unix_ns: u64) -> std::io::Result<()> {
        let Some(scene) = self.scene.clone() else {
            return Ok(());
        };
        let robots = self.robots.len();
        let reader = std::thread::Builder::new()
            .name("live-physics".into())
            .stack_size(256 * 1024)
            .spawn(move || serve_scene(out, &scene, robots, origin_unix_ns))?;
        self.physics = Some(reader);
        Ok(())
    }

    /// Waits for the feeds to end (the nodes have exited), stops the server and reports.
    pub fn finish(self, records: &[NodeRecord]) -> FleetLiveReport {
        let (mut rows_served, mut messages_served) = (0, 0);
        let mut problems = Vec::new();
        for (id, r) in self.readers {
            match r.join() {
                Ok(Ok(n)) => {
                    rows_served += n.rows;
                    messages_served += n.messages;
                    if n.unknown_topic > 0 {
                        problems.push(format!(
                            "{id}: {} messages on topics not advertised",
                            n.unknown_topic
                        ));
                    }
                }
                Ok(Err(e)) => problems.push(format!("{id}: {e}")),
                Err(_) => problems.push(format!("{id}: the feed reader panicked")),
            }
        }
        let scenes_served = self.physics.map(|r| match r.join() {
            Ok(Ok(n)) => n,
            Ok(Err(e)) => {
                problems.push(format!("physics: {e}"));
                0
            }
            Err(_) => {
                problems.push("physics: the scene reader panicked".into());
                0
            }
        });
        let report = FleetLiveReport {
            url: format!("ws://{}", self.server.local_addr()),
            rows_recorded: records
                .iter()
                .map(|r| r.series.t_s.len() as u64 + r.stats.rows_dropped)
                .sum(),
            rows_served,
            messages_served,
            scenes_served,
            messages_logged: self.server.messages_logged(),
            problems,
        };
        self.server.stop();
        report
    }
}

/// [`FleetLive::serve_physics`]'s thread: reads `out` to its end (a malformed line is
/// reported at the end, never left unread: the physics process must not block on a full
/// pipe) and returns the scenes sent.
fn serve_scene(
    out: impl std::io::Read,
    scene: &LiveTopic,
    robots: usize,
    origin_unix_ns: u64,
) -> Result<u64, String> {
    let mut bodies: Vec<BodyPose> = Vec::with_capacity(robots);
    let (mut t_s, mut sent, mut problem) = (0.0, 0, None);
    let mut send = |t_s: f64, bodies: &mut Vec<BodyPose>| {
        if bodies.is_empty() {
            return;
        }
        bodies.sort_by(|a, b| a.id.cmp(&b.id));
        let stamp = origin_unix_ns.saturating_add((t_s.max(0.0) * 1e9).round() as u64);
        if scene.has_sinks() {
            let m = scene_update_message(stamp, &BodyShape::ROSBOT, bodies);
            scene.log_bytes(stamp, m.to_string().as_bytes());
        }
        sent += 1;
        bodies.clear();
    };
    for (i, line) in std::io::BufReader::new(out).lines().enumerate() {
        let line = line.map_err(|e| format!("reading its rows: {e}"))?;
        match parse_truth_line(&line) {
            Ok((id, row)) => {
                // The rows of an instant come together: a new instant sends the last one.
                if row.t_s != t_s {
                    send(t_s, &mut bodies);
                    t_s = row.t_s;
                }
                bodies.push(BodyPose {
                    id,
                    pose: row.pose,
                    wheels_rad: row.wheels_rad.unwrap_or([0.0; 4]),
                });
                if bodies.len() == robots {
                    send(t_s, &mut bodies);
                }
            }
            Err(e) => {
                problem.get_or_insert(format!("line {}: {e}", i + 1));
            }
        }
    }
    send(t_s, &mut bodies);
    match problem {
        Some(p) => Err(p),
        None => Ok(sent),
    }
}

impl FleetLiveReport {
    /// One line for the human summary.
    pub fn line(&self) -> String {
        format!(
            "live: {}: {} of {} recorded rows served ({} dropped by full feed queues), {} link and ROS 2 messages served, {}{} messages to clients",
            self.url,
            self.rows_served,
            self.rows_recorded,
            self.rows_recorded.saturating_sub(self.rows_served),
            self.messages_served,
            self.scenes_served
                .map(|n| format!("{n} physics scenes, "))
                .unwrap_or_default(),
            self.messages_logged
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_physics_rows_become_one_scene_per_instant_and_a_bad_line_is_reported() {
        let server = LiveServer::start("127.0.0.1:0".parse().unwrap()).unwrap();
        let scene = server
            .json_topic(
                topics::PHYSICS_SCENE,
                "foxglove.SceneUpdate",
                &scene_update_schema(),
            )
            .unwrap();
        let rows = "0.000000,leader,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0\n\
                    0.000000,follower,-1.0,0.0,0.0,-1.0,0.0,0.0,0.0,0.0,0.0,0.0\n\
                    0.010000,leader,0.01,0.0,0.0,0.01,0.0,0.0,0.2,0.2,0.2,0.2\n\
                    0.010000,follower,-0.99,0.0,0.0,-0.99,0.0,0.0,0.2,0.2,0.2,0.2\n\
                    0.020000,leader,0.02,0.0,0.0,0.02,0.0,0.0,0.4,0.4,0.4,0.4\n";
        // Three instants, the last one cut short by the end of the rows.
        assert_eq!(serve_scene(rows.as_bytes(), &scene, 2, 0), Ok(3));
        let bad = format!("{rows}0.03,leader,x\n");
        let e = serve_scene(bad.as_bytes(), &scene, 2, 0).unwrap_err();
        assert!(e.starts_with("line 6: 3 fields"), "{e}");
        server.stop();
    }
}
