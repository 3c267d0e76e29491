//! # robosync-records
//!
//! What a run records, whoever ran it: the simulator (`robosync-sim`) and real nodes
//! (`robosync-net`) both produce these types, and both write MCAP through this crate. It
//! knows no engine, no network and no figures, so a Zenoh node compiles neither the
//! simulator's thread pool nor the plotting stack.
//!
//! * [`series`]: recorded signals, one [`RobotSeries`] per robot ([`Timeseries`]).
//! * [`metrics`]: error statistics ([`ErrorAccumulator`]), [`RobotMetrics`], [`Events`] and
//!   the drive-energy proxy ([`wheel_energy`]).
//! * [`output`]: [`RunOutput`], with the network's [`LinkStats`], the chaos [`CipherTrace`]
//!   and the realism model's [`RealismReport`].
//! * [`mcap`]: MCAP recordings that Foxglove opens, reading them back, and the atomic write
//!   every output file goes through.
#![deny(missing_docs)]

pub mod flight;
pub mod mcap;
pub mod metrics;
pub mod output;
pub mod scene;
pub mod series;
pub mod topics;

pub use metrics::{
    recorded_energy, wheel_energy, wheel_energy_scale, ErrorAccumulator, ErrorMetrics, Events,
    RobotMetrics,
};
pub use output::{CipherTrace, LinkStats, MemoryUse, RealismReport, RunOutput, SafetyReport};
pub use series::{RobotSeries, Timeseries};
