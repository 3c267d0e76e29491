//! What is wrong with a scenario: a field, its value and the fix.

use crate::presets::PRESETS;
use std::fmt;

pub(crate) fn fmt_f(v: f64) -> String {
    format!("{v}")
}

/// `Some(n)` when `x = n·step` for a whole n ≥ 1 (to 1e-9 relative).
pub(crate) fn whole_multiple(x: f64, step: f64) -> Option<usize> {
    if !(x.is_finite() && step.is_finite() && step > 0.0 && x > 0.0) {
        return None;
    }
    let q = x / step;
    let n = q.round();
    (n >= 1.0 && (q - n).abs() <= 1e-9 * n.max(1.0)).then_some(n as usize)
}

/// One invalid field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    /// Dotted path, e.g. `robots[1].xi0_mps`.
    pub field: String,
    /// The value found.
    pub value: String,
    /// What is allowed instead, and how to fix it.
    pub allowed: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}` = {}: allowed is {}",
            self.field, self.value, self.allowed
        )
    }
}

/// Why a scenario cannot run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The TOML text does not parse.
    #[error("the scenario is not valid TOML: {0}")]
    Toml(String),
    /// A field is unknown, missing or of the wrong type.
    #[error("scenario field `{path}`: {message}")]
    Field {
        /// Dotted path of the field (`.` for the top level).
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Values out of range or inconsistent.
    #[error("the scenario is invalid:\n{}", .0.iter().map(|e| format!("  - {e}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<FieldError>),
    /// No preset of this name.
    #[error("unknown preset {0:?}; the presets are: {list}", list = PRESETS.join(", "))]
    UnknownPreset(String),
    /// A `--set` argument that cannot be applied.
    #[error("--set {arg}: {reason}")]
    BadSet {
        /// The argument as given.
        arg: String,
        /// Why it cannot be applied.
        reason: String,
    },
    /// The scenario could not be written as TOML.
    #[error("cannot write the scenario as TOML: {0}")]
    Serialize(String),
}
