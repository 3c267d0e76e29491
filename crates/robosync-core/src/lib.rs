//! # robosync-core
//!
//! The deterministic mathematics of robosync, free of I/O, clocks and randomness, and usable
//! without the standard library (`default-features = false`; it needs only `alloc` and `libm`).
//!
//! * [`geometry`]: 2-vectors, the rotation `S`, and [`geometry::Heading`], a point of S¹ stored
//!   as a unit vector that is renormalised whenever it is built, so it stays unit length.
//! * [`kinematics`]: the unicycle `ṗ = ν r`, `ṙ = ω S r` and the differential-drive wheel
//!   conversion (docs/design.md, erratum E1) with wheel-speed limits.
//! * [`trajectory`]: smooth reference paths with analytic velocity and acceleration, and the
//!   check of the controller's assumption `‖ṗ_d(t)‖ > α`.
//! * [`controller`]: the almost-global tracking controller with its dynamic extension ξ,
//!   exactly as docs/design.md §1 with errata E2–E7.
//! * [`graph`]: directed coupling graphs (adjacency, degrees, Laplacian, coupling matrix),
//!   builders, reachability from the leader, spectra of symmetric Laplacians.
//! * [`formation`]: neighbour-averaged references with formation offsets.
//! * [`safety`]: the decentralised barrier-certificate filter (point ahead, pairwise and arena
//!   barriers, speed limit) with an exact solver of its two-variable QP.
//!
//! The design choice throughout is *explicit data in, explicit data out*: every function
//! takes the time, the state and the parameters it needs, so the same code runs in the
//! simulator, in a real-time node and in a test, and gives the same bits.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]

extern crate alloc;

pub mod controller;
pub mod formation;
pub mod geometry;
pub mod graph;
pub mod kinematics;
pub mod safety;
pub mod trajectory;

pub use controller::{
    closed_loop_derivative, ClosedLoop, Command, ControlMode, Gains, GainsError, Mat2, Reference,
    TrackingState,
};
pub use geometry::{Heading, Vec2};
pub use graph::{Digraph, GraphError, RobotIndex};
pub use kinematics::{DiffDrive, Twist, WheelSpeeds};
pub use trajectory::{Trajectory, TrajectoryKind, TrajectorySample};
