//! # robosync-live
//!
//! A run or a node, live in Foxglove: a WebSocket server speaking the Foxglove WebSocket
//! protocol under the subprotocol name `foxglove.sdk.v1` (the Foxglove SDK's own server,
//! crate `foxglove`; the SDK refuses clients that offer only the older name
//! `foxglove.websocket.v1` with HTTP 400) that advertises the channels and
//! schemas of robosync's MCAP recordings ([`robosync_records::mcap`]) and streams their
//! messages as they happen:
//!
//! | topic                    | schema (JSON schema, JSON messages)  |
//! |--------------------------|--------------------------------------|
//! | `/robots/<id>/pose`      | `foxglove.PoseInFrame`               |
//! | `/robots/<id>/reference` | `foxglove.PoseInFrame`               |
//! | `/robots/<id>/state`     | `robosync.RobotState`                |
//! | `/tf`                    | `foxglove.FrameTransform`            |
//! | `/link/frames`           | `robosync.LinkFrame` (`chaos` links) |
//!
//! and a node's server (and `robosync fleet --live`'s) adds, through
//! [`LiveServer::json_topic`] and [`LiveServer::ros2_topic`], the node's own traffic:
//! `/link/frames` as `robosync.NodeLinkFrame` (every frame it seals or opens),
//! `/robots/<id>/link` (`robosync.LinkCounters`) and, in ROS 2 mode, `/robots/<id>/cmd_vel`
//! and `/robots/<id>/odom` (`geometry_msgs/msg/Twist`, `nav_msgs/msg/Odometry`: `ros2msg`
//! schemas, CDR messages).
//!
//! The message bodies are the recording's, byte for byte, except for the stamps: a live
//! message is stamped (and logged) at the wall-clock instant its simulated time `t_s`
//! falls on, so Foxglove's live view follows it; `t_s` itself is in every
//! `robosync.RobotState`.
//!
//! Publishing never waits for a client: every connected client has a bounded send queue of
//! [`SEND_QUEUE`] messages, and when a slow client's queue is full its oldest message is
//! dropped (the SDK's message backlog). A robot's control loop that publishes loses no
//! deadline to a client.
//!
//! [`play`] streams a finished simulation at real time (or scaled), which is what
//! `robosync run --live` does; [`feed`] carries a node's rows from its process to the one
//! server of `robosync fleet --live`.
#![deny(missing_docs)]

pub mod feed;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use robosync_records::mcap::{
    frame_transform_message, frame_transform_schema, link_frame_message, link_frame_schema,
    pose_in_frame_schema, pose_message, robot_state_schema, state_message,
};
use robosync_records::{topics, CipherTrace, RobotSeries, RunOutput};
use serde_json::Value;
use std::collections::BTreeMap;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Where `--live` listens when no address is given: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages queued per client at most; a slow client loses the oldest.
pub const SEND_QUEUE: usize = 1024;

/// Why the live server could not start or advertise a channel.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LiveError {
    /// The address is not `HOST:PORT`.
    #[error("live address {addr:?}: {reason} (expected HOST:PORT, e.g. {DEFAULT_ADDR})")]
    Address {
        /// The address given.
        addr: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The Foxglove SDK refused (for example, the port is taken).
    #[error("Foxglove WebSocket server: {0}")]
    Foxglove(#[from] foxglove::FoxgloveError),
}

/// Parses `HOST:PORT` (the first address it resolves to).
pub fn parse_addr(addr: &str) -> Result<SocketAddr, LiveError> {
    let bad = |reason: String| LiveError::Address {
        addr: addr.to_string(),
        reason,
    };
    addr.to_socket_addrs()
        .map_err(|e| bad(e.to_string()))?
        .next()
        .ok_or_else(|| bad("it resolves to no address".into()))
}

/// Nanoseconds since the Unix epoch (0 before 1970).
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A running Foxglove WebSocket server with robosync's channels.
pub struct LiveServer {
    ctx: Arc<Context>,
    handle: Option<foxglove::WebSocketServerHandle>,
    addr: SocketAddr,
    tf: Arc<RawChannel>,
    robots: Mutex<BTreeMap<String, Arc<LiveRobot>>>,
    topics: Mutex<BTreeMap<String, Arc<LiveTopic>>>,
    logged: Arc<AtomicU64>,
    subscriptions: Arc<AtomicU64>,
}

/// Counts the subscriptions clients make (what [`LiveServer::wait_for_client`] waits for).
struct Subscriptions(Arc<AtomicU64>);

impl foxglove::websocket::ServerListener for Subscriptions {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        _channel: foxglove::websocket::ChannelView,
    ) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

/// How long [`LiveServer::wait_for_client`] lets a client go on subscribing after its first
/// subscription (a viewer subscribes to the channels of its panels one after another).
pub const SUBSCRIBE_GRACE: Duration = Duration::from_millis(300);

/// How long [`LiveServer::stop`] waits for the server to send every client its close frame.
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema_name: &str,
    schema: &Value,
) -> Result<Arc<RawChannel>, LiveError> {
    let data = serde_json::to_vec(schema).unwrap_or_default();
    Ok(ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding("json")
        .schema(Schema::new(schema_name, "jsonschema", data))
        .build_raw()?)
}

fn log(ch: &RawChannel, logged: &AtomicU64, stamp_ns: u64, v: &Value) {
    if ch.has_sinks() {
        logged.fetch_add(1, Ordering::Relaxed);
        ch.log_with_meta(
            v.to_string().as_bytes(),
            PartialMetadata {
                log_time: Some(stamp_ns),
            },
        );
    }
}

impl LiveServer {
    /// Starts a server on `addr` (port 0: any free port; see [`LiveServer::local_addr`]).
    /// It runs on threads of its own until [`LiveServer::stop`] or drop.
    pub fn start(addr: SocketAddr) -> Result<Self, LiveError> {
        let ctx = Context::new();
        let tf = json_channel(
            &ctx,
            topics::TF,
            "foxglove.FrameTransform",
            &frame_transform_schema(),
        )?;
        let subscriptions = Arc::new(AtomicU64::new(0));
        let handle = WebSocketServer::new()
            .name(format!("robosync {}", env!("CARGO_PKG_VERSION")))
            .listener(Arc::new(Subscriptions(subscriptions.clone())))
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(SEND_QUEUE)
            .context(&ctx)
            .start_blocking()?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        Ok(Self {
            ctx,
            handle: Some(handle),
            addr,
            tf,
            robots: Mutex::new(BTreeMap::new()),
            topics: Mutex::new(BTreeMap::new()),
            logged: Arc::new(AtomicU64::new(0)),
            subscriptions,
        })
    }

    /// Subscriptions clients have made so far (to any channel; a client that unsubscribes
    /// and subscribes again counts twice).
    pub fn subscriptions(&self) -> u64 {
        self.subscriptions.load(Ordering::Relaxed)
    }

    /// Waits until a client has connected and subscribed to a channel (then
    /// [`SUBSCRIBE_GRACE`] more, for its other subscriptions), for at most `timeout`
    /// (`None`: no limit), polling `stop` every 50 ms. Returns whether a client came; call it
    /// after the channels to watch are advertised (a client can only subscribe to those).
    pub fn wait_for_client(&self, timeout: Option<Duration>, stop: &AtomicBool) -> bool {
        let start = Instant::now();
        while self.subscriptions() == 0 {
            if stop.load(Ordering::Relaxed) || timeout.is_some_and(|t| start.elapsed() >= t) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(SUBSCRIBE_GRACE);
        true
    }

    /// Advertises the channels [`play`] publishes a run on (each recorded robot's, and
    /// `/link/frames` when the run has a link trace), so that a client can subscribe to
    /// them before the playback starts.
    pub fn advertise_run(&self, ids: &[String], out: &RunOutput) -> Result<(), LiveError> {
        for (id, s) in ids.iter().zip(&out.timeseries.robots) {
            if !s.is_empty() {
                self.robot(id)?;
            }
        }
        if !out.cipher_trace.t_s.is_empty() {
            self.json_topic(
                topics::LINK_FRAMES,
                "robosync.LinkFrame",
                &link_frame_schema(),
            )?;
        }
        Ok(())
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Messages handed to the clients' send queues so far: one per message on a channel
    /// that at least one client subscribed to. With one client, those it did not receive
    /// are the ones its full queue dropped.
    pub fn messages_logged(&self) -> u64 {
        self.logged.load(Ordering::Relaxed)
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// The channels of robot `id` (advertised on first use).
    pub fn robot(&self, id: &str) -> Result<Arc<LiveRobot>, LiveError> {
        let mut robots = self.robots.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(r) = robots.get(id) {
            return Ok(r.clone());
        }
        let pose_schema = pose_in_frame_schema();
        let r = Arc::new(LiveRobot {
            id: id.to_string(),
            pose: json_channel(
                &self.ctx,
                &topics::robot_pose(id),
                "foxglove.PoseInFrame",
                &pose_schema,
            )?,
            reference: json_channel(
                &self.ctx,
                &topics::robot_reference(id),
                "foxglove.PoseInFrame",
                &pose_schema,
            )?,
            state: json_channel(
                &self.ctx,
                &topics::robot_state(id),
                "robosync.RobotState",
                &robot_state_schema(),
            )?,
            tf: self.tf.clone(),
            logged: self.logged.clone(),
        });
        robots.insert(id.to_string(), r.clone());
        Ok(r)
    }

    /// Publishes frame `k` of a `chaos` link's trace on `/link/frames`.
    pub fn link_frame(&self, stamp_ns: u64, c: &CipherTrace, k: usize) -> Result<(), LiveError> {
        let ch = self.json_topic(
            topics::LINK_FRAMES,
            "robosync.LinkFrame",
            &link_frame_schema(),
        )?;
        if ch.has_sinks() {
            ch.log_json(stamp_ns, &link_frame_message(c, k));
        }
        Ok(())
    }

    /// The channel `topic` with JSON messages of JSON schema `schema` named `schema_name`,
    /// advertised on first use (a later call returns the first channel, whatever its
    /// schema).
    pub fn json_topic(
        &self,
        topic: &str,
        schema_name: &str,
        schema: &Value,
    ) -> Result<Arc<LiveTopic>, LiveError> {
        let data = serde_json::to_vec(schema).unwrap_or_default();
        self.topic(topic, "json", Schema::new(schema_name, "jsonschema", data))
    }

    /// The channel `topic` with ROS 2 messages in CDR of type `type_name` (schema encoding
    /// `ros2msg`, `definition` its message definition, as in the MCAP recording), advertised
    /// on first use.
    pub fn ros2_topic(
        &self,
        topic: &str,
        type_name: &str,
        definition: &str,
    ) -> Result<Arc<LiveTopic>, LiveError> {
        let schema = Schema::new(type_name, "ros2msg", definition.as_bytes().to_vec());
        self.topic(topic, "cdr", schema)
    }

    fn topic(
        &self,
        topic: &str,
        encoding: &str,
        schema: Schema,
    ) -> Result<Arc<LiveTopic>, LiveError> {
        let mut topics = self.topics.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(t) = topics.get(topic) {
            return Ok(t.clone());
        }
        let ch = ChannelBuilder::new(topic)
            .context(&self.ctx)
            .message_encoding(encoding)
            .schema(schema)
            .build_raw()?;
        let t = Arc::new(LiveTopic {
            ch,
            logged: self.logged.clone(),
        });
        topics.insert(topic.to_string(), t.clone());
        Ok(t)
    }

    /// Stops the server: every connected client gets a WebSocket close frame, sent before
    /// this returns (waiting at most [`CLOSE_TIMEOUT`]); dropping the server does the same.
    pub fn stop(mut self) {
        self.shut_down();
    }

    /// [`LiveServer::stop`] behind `&mut` (drop does the same).
    fn shut_down(&mut self) {
        if let Some(h) = self.handle.take() {
            let shutdown = h.stop();
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            // The SDK's wait has no timeout of its own; a client that never reads must not
            // hold the process.
            std::thread::spawn(move || {
                shutdown.wait_blocking();
                let _ = done_tx.send(());
            });
            let _ = done_rx.recv_timeout(CLOSE_TIMEOUT);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// One channel of a server, for messages that are already encoded (JSON or CDR, as the
/// channel was advertised).
#[derive(Debug)]
pub struct LiveTopic {
    ch: Arc<RawChannel>,
    logged: Arc<AtomicU64>,
}

impl LiveTopic {
    /// True when a client subscribes to it (otherwise there is no need to encode a message).
    pub fn has_sinks(&self) -> bool {
        self.ch.has_sinks()
    }

    /// The topic name.
    pub fn topic(&self) -> &str {
        self.ch.topic()
    }

    /// Publishes an encoded message stamped `stamp_ns` (nothing when no client subscribes).
    pub fn log_bytes(&self, stamp_ns: u64, message: &[u8]) {
        if self.ch.has_sinks() {
            self.logged.fetch_add(1, Ordering::Relaxed);
            self.ch.log_with_meta(
                message,
                PartialMetadata {
                    log_time: Some(stamp_ns),
                },
            );
        }
    }

    /// Publishes a JSON message (encoded only when a client subscribes).
    pub fn log_json(&self, stamp_ns: u64, message: &Value) {
        if self.ch.has_sinks() {
            self.log_bytes(stamp_ns, message.to_string().as_bytes());
        }
    }
}

/// One robot's live channels.
#[derive(Debug)]
pub struct LiveRobot {
    id: String,
    pose: Arc<RawChannel>,
    reference: Arc<RawChannel>,
    state: Arc<RawChannel>,
    tf: Arc<RawChannel>,
    logged: Arc<AtomicU64>,
}

impl LiveRobot {
    /// Publishes row `k` of `s` (simulated time `t_s`), stamped `stamp_ns`, on the robot's
    /// pose, reference, state and `/tf` channels. Messages on a channel no client subscribes
    /// to are not even encoded.
    pub fn publish(&self, stamp_ns: u64, t_s: f64, s: &RobotSeries, k: usize) {
        let at = |v: &[f64]| v.get(k).copied().unwrap_or(f64::NAN);
        let (x, y, th) = (at(&s.x_m), at(&s.y_m), at(&s.theta_rad));
        let l = &*self.logged;
        if self.pose.has_sinks() {
            log(&self.pose, l, stamp_ns, &pose_message(stamp_ns, x, y, th));
        }
        if self.reference.has_sinks() {
            let m = pose_message(stamp_ns, at(&s.ref_x_m), at(&s.ref_y_m), 0.0);
            log(&self.reference, l, stamp_ns, &m);
        }
        if self.state.has_sinks() {
            log(&self.state, l, stamp_ns, &state_message(t_s, s, k));
        }
        if self.tf.has_sinks() {
            let m = frame_transform_message(stamp_ns, &self.id, x, y, th);
            log(&self.tf, l, stamp_ns, &m);
        }
    }
}

/// What [`play`] streamed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlayStats {
    /// Recorded instants published.
    pub instants: u64,
    /// Instants published more than one record period after their wall-clock time (the
    /// player then publishes the next without sleeping, so time never drifts).
    pub late: u64,
}

/// Streams a finished run at `time_scale` simulated seconds per wall second: every recorded
/// instant of every recorded robot (ids in scenario order, `ids[i]` for series `i`), and the
/// link trace, each at the wall-clock time its simulated time falls on. Returns early when
/// `stop` is set.
pub fn play(
    server: &LiveServer,
    ids: &[String],
    out: &RunOutput,
    time_scale: f64,
    stop: &AtomicBool,
) -> Result<PlayStats, LiveError> {
    let ts = &out.timeseries;
    let robots: Vec<(Arc<LiveRobot>, &RobotSeries)> = ids
        .iter()
        .zip(&ts.robots)
        .filter(|(_, s)| !s.is_empty())
        .map(|(id, s)| Ok((server.robot(id)?, s)))
        .collect::<Result<_, LiveError>>()?;
    let scale = if time_scale.is_finite() && time_scale > 0.0 {
        time_scale
    } else {
        1.0
    };
    let t0 = ts.t_s.first().copied().unwrap_or(0.0);
    let period = ts.t_s.get(1).map_or(0.0, |t1| t1 - t0) / scale;
    let (start, start_ns) = (Instant::now(), unix_ns());
    let mut stats = PlayStats::default();
    let mut next_frame = 0usize;
    let c = &out.cipher_trace;
    for (k, &t) in ts.t_s.iter().enumerate() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let due = Duration::from_secs_f64(((t - t0) / scale).max(0.0));
        let now = start.elapsed();
        if now < due {
            std::thread::sleep(due - now);
        } else if (now - due).as_secs_f64() > period {
            stats.late += 1;
        }
        let stamp = start_ns + due.as_nanos() as u64;
        for (r, s) in &robots {
            r.publish(stamp, t, s, k);
        }
        while next_frame < c.t_s.len() && c.t_s[next_frame] <= t {
            let due = Duration::from_secs_f64(((c.t_s[next_frame] - t0) / scale).max(0.0));
            server.link_frame(start_ns + due.as_nanos() as u64, c, next_frame)?;
            next_frame += 1;
        }
        stats.instants += 1;
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waiting_for_a_client_ends_at_the_timeout_or_the_stop_flag() {
        let server = LiveServer::start(parse_addr("127.0.0.1:0").unwrap()).unwrap();
        let start = Instant::now();
        let stop = AtomicBool::new(false);
        assert!(!server.wait_for_client(Some(Duration::from_millis(200)), &stop));
        assert!(start.elapsed() >= Duration::from_millis(200));
        // A bare TCP connection subscribes to nothing: it is not a client to play for.
        let _tcp = std::net::TcpStream::connect(server.local_addr()).unwrap();
        stop.store(true, Ordering::Relaxed);
        assert!(!server.wait_for_client(None, &stop));
        assert_eq!(server.subscriptions(), 0);
        server.stop();
    }

    #[test]
    fn a_bad_address_names_the_value_and_the_form() {
        let e = parse_addr("nonsense").unwrap_err().to_string();
        assert!(e.contains("\"nonsense\"") && e.contains("HOST:PORT"), "{e}");
        assert_eq!(
            parse_addr("127.0.0.1:8765").unwrap(),
            SocketAddr::from(([127, 0, 0, 1], 8765))
        );
    }

    #[test]
    fn a_server_on_port_zero_listens_on_loopback_and_advertises_each_robot_once() {
        let server = LiveServer::start(parse_addr("127.0.0.1:0").unwrap()).unwrap();
        let addr = server.local_addr();
        assert!(addr.ip().is_loopback() && addr.port() != 0, "{addr}");
        std::net::TcpStream::connect(addr).unwrap();
        let a = server.robot("leader").unwrap();
        let b = server.robot("leader").unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(
            server
                .ctx
                .get_channel_by_topic("/robots/leader/pose")
                .map(|c| c.message_encoding().to_string()),
            Some("json".to_string())
        );
        // Publishing with no client encodes nothing and never blocks.
        let mut s = RobotSeries::default();
        s.x_m.push(1.0);
        a.publish(0, 0.0, &s, 0);
        // A topic is advertised once, with the encoding of its first advertisement.
        let schema = serde_json::json!({"type": "object"});
        let t = server
            .json_topic("/robots/leader/link", "x.Y", &schema)
            .unwrap();
        let u = server
            .json_topic("/robots/leader/link", "x.Z", &schema)
            .unwrap();
        assert!(Arc::ptr_eq(&t, &u) && t.topic() == "/robots/leader/link");
        let odom = server
            .ros2_topic("/robots/leader/odom", "nav_msgs/msg/Odometry", "float64 x")
            .unwrap();
        let ch = server
            .ctx
            .get_channel_by_topic("/robots/leader/odom")
            .unwrap();
        assert_eq!(ch.message_encoding(), "cdr");
        assert_eq!(
            ch.schema().map(|s| (s.name.clone(), s.encoding.clone())),
            Some(("nav_msgs/msg/Odometry".into(), "ros2msg".into()))
        );
        assert!(!odom.has_sinks());
        odom.log_bytes(0, &[0, 1]);
        assert_eq!(
            server.messages_logged(),
            0,
            "nothing is logged without a subscriber"
        );
        server.stop();
    }
}
