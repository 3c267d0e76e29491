//! # robosync-sim
//!
//! The simulator of robosync: it takes a validated scenario (`robosync-scenario`),
//! integrates the leader and followers together with classical RK4, samples what the robots
//! broadcast every link period through the simulated network, holds it at the receivers,
//! and measures tracking and synchronisation errors into the types of `robosync-records`.
//!
//! * [`engine`]: the closed-loop simulation; [`kernel`]: the follower packs' vectorised RK4;
//!   [`staged`]: the same RK4 for lanes that track the desired trajectory (leaders).
//! * [`batch`]: many scenarios (a sweep's points) stepped together as lanes of one run, each
//!   with its own run's metrics, bit for bit.
//! * [`network`]: the simulated network: every listening edge a real robosync link behind a
//!   seeded channel model.
//! * [`realism`]: real-robot effects (limits, odometry with slip and noise, pose noise,
//!   actuator delay), seeded and off by default.
//! * [`realism_pack`]: the realism model for a pack of followers at once, the scalar
//!   model's bits; [`lanemath`]: the straight-line sin, cos and ln both use.
//! * [`safety`]: the barrier-certificate filter in the engine: the neighbour grid, the
//!   filtered step, the collision meter; [`safety_pack`]: the filtered step of a pack of
//!   followers, the scalar step's bits.
//!
//! What a person reads of a run (run folders, figures, sweeps, the pre-flight check, the
//! graph report) is built above this crate, in `robosync-report`.
#![deny(missing_docs)]

pub mod batch;
pub mod engine;
pub mod kernel;
pub mod lanemath;
pub mod network;
pub mod realism;
pub mod realism_pack;
pub mod safety;
pub mod safety_pack;
pub mod staged;

pub use engine::run;
