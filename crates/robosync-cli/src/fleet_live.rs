//! `robosync fleet --live`: one Foxglove WebSocket server for the whole fleet.
//!
//! Every node is a child process started with `--live-feed`: it writes each row it records,
//! and the messages of its other live channels (its link frames and counters, in ROS 2 mode
//! its Twist and Odometry; see [`crate::live_node`]), to its standard output
//! (`robosync_live::feed`, bounded queues it never waits on). This process reads every
//! child's pipe on a thread of its own and publishes them on that robot's channels of one
//! [`LiveServer`], so one connection shows every robot and every link.

use robosync_live::feed::{serve, FeedError, ServeStats};
use robosync_live::{LiveRobot, LiveServer, LiveTopic};
use robosync_net::NodeRecord;
use robosync_scenario::Scenario;
use std::collections::BTreeMap;
use std::process::ChildStdout;
use std::sync::Arc;
use std::thread::JoinHandle;

/// The fleet's live server and the threads that read the nodes' feeds.
pub struct FleetLive {
    server: LiveServer,
    robots: BTreeMap<String, (Arc<LiveRobot>, Arc<Topics>)>,
    readers: Vec<(String, JoinHandle<Result<ServeStats, FeedError>>)>,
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
    /// Messages handed to the clients' send queues (see
    /// `robosync_live::LiveServer::messages_logged`).
    pub messages_logged: u64,
}

impl FleetLive {
    /// Starts the server on `addr` and advertises the channels of every robot of `ids`
    /// (robots of `scenario`), so a client can subscribe before the nodes start.
    pub fn start(addr: &str, ids: &[String], scenario: &Scenario) -> anyhow::Result<Self> {
        let addr = robosync_live::parse_addr(addr).map_err(crate::ui::usage)?;
        let server = LiveServer::start(addr)?;
        let leader = &scenario.robots[scenario.leader_index()].id;
        let robots = ids
            .iter()
            .map(|id| {
                let ros2 = scenario.ros2.enabled && id != leader;
                let topics = crate::live_node::advertise(&server, id, ros2)?;
                Ok((id.clone(), (server.robot(id)?, Arc::new(topics))))
            })
            .collect::<Result<_, robosync_live::LiveError>>()?;
        eprintln!(
            "fleet: live: Foxglove WebSocket server on ws://{} ({} robots)",
            server.local_addr(),
            ids.len()
        );
        Ok(Self {
            server,
            robots,
            readers: Vec::new(),
        })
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

    /// Waits for the feeds to end (the nodes have exited), stops the server and reports.
    pub fn finish(self, records: &[NodeRecord]) -> FleetLiveReport {
        let (mut rows_served, mut messages_served) = (0, 0);
        for (id, r) in self.readers {
            match r.join() {
                Ok(Ok(n)) => {
                    rows_served += n.rows;
                    messages_served += n.messages;
                    if n.unknown_topic > 0 {
                        eprintln!(
                            "fleet: live: {id}: {} messages on topics not advertised",
                            n.unknown_topic
                        );
                    }
                }
                Ok(Err(e)) => eprintln!("fleet: live: {id}: {e}"),
                Err(_) => eprintln!("fleet: live: {id}: the feed reader panicked"),
            }
        }
        let report = FleetLiveReport {
            url: format!("ws://{}", self.server.local_addr()),
            rows_recorded: records
                .iter()
                .map(|r| r.series.t_s.len() as u64 + r.stats.rows_dropped)
                .sum(),
            rows_served,
            messages_served,
            messages_logged: self.server.messages_logged(),
        };
        self.server.stop();
        report
    }
}

impl FleetLiveReport {
    /// One line for the human summary.
    pub fn line(&self) -> String {
        format!(
            "live: {}: {} of {} recorded rows served ({} dropped by full feed queues), {} link and ROS 2 messages served, {} messages to clients",
            self.url,
            self.rows_served,
            self.rows_recorded,
            self.rows_recorded.saturating_sub(self.rows_served),
            self.messages_served,
            self.messages_logged
        )
    }
}
