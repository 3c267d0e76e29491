//! # robosync-net: real robosync nodes over Zenoh
//!
//! The simulator runs every robot in one loop; here each robot is a *node* — a separate
//! program (or thread) that runs its controller in real time against its own simulated
//! plant and exchanges `robosync-link` frames with the other nodes over a network.
//!
//! * [`transport`]: the [`Transport`] trait (publish bytes on a key, subscribe to a key
//!   expression) and [`MemoryBus`], an in-process implementation for tests of the node logic.
//! * [`zenoh_transport`]: [`ZenohTransport`], a Zenoh peer session with explicit endpoints
//!   (`tcp/127.0.0.1:7447`), multicast and gossip scouting off unless a user's configuration
//!   file turns them on.
//! * [`node`]: [`run_node`], the real-time loop of one robot (deadlines, timeouts, latency).
//! * [`clock`]: the monotonic clock of its deadlines and the wall clock of its time stamps,
//!   a fake clock for tests, and a lockstep clock on which the nodes of one process take
//!   turns (simulated time, so a multi-node test is the same on any machine).
//! * [`history`]: what a node keeps of its past (latency histogram, bounded traces and
//!   series), so its memory does not grow with run time.
//! * [`node_recording`]: one node's MCAP recording (its signals, frames, ROS 2 messages).
//! * [`ros2`]: ROS 2 mode of a follower (Twist on `cmd_vel`, pose from Odometry on
//!   `odometry/filtered`, CDR on the keys of zenoh-bridge-ros2dds) and a stand-in robot.
//! * [`setup`]: a node's setup from its user's request (robot, keys, identity, default
//!   endpoints, TLS and access control), and [`pki`]: a development CA and node
//!   certificates for mutual TLS.
//! * [`security`]: TLS / mutual TLS for a session and Zenoh access control generated from a
//!   fleet (each robot may put only on its own keys, identified by its certificate's name).
//! * [`session`]: the session modes' handshakes between nodes (follower initiates, on
//!   `robosync/F/<from>/hs/<to>`), and a node's identity (key pair and roster).
//! * [`merge`]: the records of a run's nodes as the simulator's `RunOutput`, so `robosync
//!   fleet` writes the same run folder as `robosync run`.
//! * [`fleet`]: a whole fleet on one machine, every node a child process (`robosync
//!   fleet`): plan, spawn, wait, stop, gather.
//! * [`proc`]: a process's resident memory, read from `/proc/PID/status` (Linux).
//! * `live` (feature `live`): a node's live channels to Foxglove and a fleet's one server.
//! * [`bench`]: the link latency benchmark behind `robosync bench link`.
//!
//! Key expressions: the frames of the link `sender → receiver` of fleet `F` travel on
//! `robosync/F/<sender id>/state/<receiver id>`; `robosync/F/leader/state/*` is everything
//! the leader sends. One key per link, because in the authenticated modes every link has its
//! own key and its own sequence numbers (exactly as in the simulator's network).
//!
//! Design choice: the transport only moves bytes. Authentication, replay refusal and
//! unmasking are `robosync-link`'s, so a node is tested on the in-memory bus with the same
//! code that runs over Zenoh, and a client in another language needs only the documented
//! frame layout (see `docs/net.md`).
#![deny(missing_docs)]

pub mod bench;
pub mod clock;
pub mod faults;
pub mod fleet;
pub mod history;
pub mod keyexpr;
#[cfg(feature = "live")]
pub mod live;
pub mod merge;
pub mod node;
pub mod node_recording;
pub mod physics;
pub mod pki;
pub mod proc;
pub mod ros2;
pub mod security;
pub mod session;
pub mod setup;
pub mod transport;
mod zenoh_config;
pub mod zenoh_transport;

pub use bench::{bench_link, BenchConfig, BenchReport};
pub use clock::{Clock, FakeClock, Lockstep, LockstepClock, SystemClock};
pub use fleet::{Fleet, FleetError, FleetOptions, FleetPlan, FleetResults, WaitEnd};
pub use history::{LatencyHistogram, LatencyRecord};
pub use merge::{merge_records, MergeError};
pub use node::{
    cell_pose_key, hs_key, pose_domain, run_node, run_node_observed, run_node_observed_with,
    run_node_with, run_nodes_in_turn, state_key, unix_ns, FrameEvent, FrameOutcome, NodeConfig,
    NodeError, NodeEvent, NodeObserver, NodeRecord, NodeStats,
};
pub use session::{HandshakeCounts, SessionIdentity};
pub use transport::{
    key_matches, Inbox, InboxCounters, InboxFeed, InboxLimits, MemoryBus, Publish, SampleCheck,
    Transport, TransportError, Urgency, INBOX_CAPACITY, MAX_SAMPLE_LEN,
};
pub use zenoh_transport::{SessionPlan, ZenohMode, ZenohOptions, ZenohTransport};
