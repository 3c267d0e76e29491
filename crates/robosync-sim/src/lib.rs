//! # robosync-sim
//!
//! The simulator of robosync: it takes a validated `robosync_scenario::Scenario` and
//! integrates the leader and followers
//! together with classical RK4, samples what the robots broadcast every link period and holds
//! it at the receivers, and measures tracking and synchronisation errors.
//!
//! * [`engine`]: the closed-loop simulation.
//! * [`link`]: what senders put on the wire (plain or the paper's chaotic mask) and what
//!   receivers recover.
//! * [`metrics`]: per-robot error statistics.
//! * [`realism`]: real-robot effects (limits, odometry with slip and noise, pose noise,
//!   actuator delay), seeded and off by default.
//! * [`record`]: `summary.json`, `timeseries.csv` and the figures of a run folder.
//! * [`recording`]: MCAP recordings (`run.mcap`) that Foxglove opens, and reading them back.
#![deny(missing_docs)]

pub mod engine;
pub mod graph_report;
pub mod kernel;
pub mod link;
pub mod metrics;
pub mod preflight;
pub mod realism;
pub mod record;
pub mod recording;
pub mod sweep;

pub use engine::{run, RunOutput, Timeseries};
