//! # robosync-scenario
//!
//! Scenarios: every parameter of an experiment, as TOML.
//!
//! A scenario is parsed into a [`toml::Value`], command-line overrides (`--set a.b=v`,
//! [`apply_set`]) are applied to that tree, and only then is it deserialised (unknown and
//! mistyped fields are reported with their dotted path) and [validated](Scenario::validate)
//! (every problem is reported with the field, the value and what is allowed). The built-in
//! `paper` preset ([`Scenario::paper`]) is identical to `scenarios/paper.toml`.
//!
//! * [`schema`]: the sections of a scenario as types, with their defaults.
//! * [`presets`]: the presets and the followers a `[fleet]` section generates.
//! * [`overrides`]: sources (preset or TOML text), `--set` overrides, [`resolve`].
//! * `validate` and `graph`: [`Scenario::validate`], one section at a time, and the
//!   coupling graph [`Scenario::graph`].
//! * [`error`]: [`FieldError`] (field, value, fix) and [`ScenarioError`].
//!
//! The simulator (`robosync-sim`), the real nodes (`robosync-net`), the attack lab and the
//! CLI all read scenarios from here; this crate depends only on the maths (core, chaos,
//! link, ROS names) and serde/toml.
#![deny(missing_docs)]

pub mod base;
pub mod error;
mod graph;
pub mod overrides;
pub mod presets;
pub mod schema;
mod show;
mod validate;

pub use error::{FieldError, ScenarioError};
pub use graph::graph_of;
pub use overrides::{apply_set, load, resolve, resolve_like, Source};
pub use presets::PRESETS;
pub use schema::*;
pub use show::PAPER_TOML;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_rules;
