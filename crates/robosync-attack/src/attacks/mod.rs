//! Every attack of the lab, each returning one [`Row`] with a [`Cell`] per channel mode.

use std::collections::BTreeMap;

use robosync_link::Mode;
use serde::Serialize;

use crate::lab::{capture, leader_run, Capture, LabConfig, Truth, MODES};
use crate::LabError;

mod active;
mod differential;
mod filtering;
mod key_space;
mod known_plaintext;
mod malleability;

pub(crate) use active::{deliver, live_receiver, reasons_text};
pub use active::{
    dos_row, forge_clear_frame, forge_row, reorder_row, replay_row, restamp, ReplayKind,
};
pub use differential::differential;
pub use filtering::filtering;
pub use key_space::key_space;
pub use known_plaintext::{
    decrypt_later, known_samples, kpa_known_params, kpa_row, kpa_unknown_row, Decryption,
    KpaOutcome, MAX_KNOWN_FRAMES,
};
pub use malleability::{malleability_row, steer, SteerResult};

/// The outcome of one attack against one mode.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    /// The channel mode (serialised as its name).
    pub mode: Mode,
    /// True when the attacker achieved the attack's goal, false when the mode stopped it (or,
    /// with `applicable` false, when the attack does not apply to the mode).
    pub attacker_succeeds: bool,
    /// False when the attack has nothing to work on in this mode (then it was not run).
    pub applicable: bool,
    /// Outcome and measured figure in words ("recovered after 6 frames, error 3e-13 m").
    pub summary: String,
    /// The measured numbers behind the summary.
    pub figures: BTreeMap<String, f64>,
}

impl Cell {
    pub(crate) fn new(mode: Mode, attacker_succeeds: bool, summary: String) -> Self {
        Self {
            mode,
            attacker_succeeds,
            applicable: true,
            summary,
            figures: BTreeMap::new(),
        }
    }

    /// A cell for an attack that does not apply to `mode`, saying why.
    pub(crate) fn not_applicable(mode: Mode, why: String) -> Self {
        Self {
            applicable: false,
            ..Self::new(mode, false, why)
        }
    }

    pub(crate) fn fig(mut self, name: &str, v: f64) -> Self {
        self.figures.insert(name.into(), v);
        self
    }
}

/// One attack, one cell per mode (none, chaos, aead, chaos+aead, session, chaos+session).
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Stable identifier (`kpa_known_params`, `forge`, …).
    pub id: String,
    /// The attack in a few words.
    pub attack: String,
    /// What the attacker does and what counts as success.
    pub how: String,
    /// One cell per mode, in the order of [`MODES`].
    pub cells: Vec<Cell>,
}

impl Row {
    /// The cell of `mode`.
    pub fn cell(&self, mode: Mode) -> Option<&Cell> {
        self.cells.iter().find(|c| c.mode == mode)
    }
}

/// Formats a length for a table cell.
pub fn meters(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a == 0.0 {
        "0 m".into()
    } else if !(1e-3..1e4).contains(&a) {
        format!("{v:.1e} m")
    } else if a < 0.1 {
        format!("{:.1} mm", v * 1e3)
    } else {
        format!("{v:.2} m")
    }
}

/// The captures of one run in every mode, with the truth they carry.
pub struct Bench {
    /// The lab configuration.
    pub cfg: LabConfig,
    /// The leader's state per frame.
    pub truth: Vec<Truth>,
    /// One capture per mode, in [`MODES`] order.
    pub captures: Vec<Capture>,
}

impl Bench {
    /// Runs the leader once and seals its frames in every mode.
    pub fn new(cfg: LabConfig) -> Result<Self, LabError> {
        cfg.validate()?;
        let cfg = if cfg.session.is_some() {
            cfg
        } else {
            cfg.with_session()?
        };
        let truth = leader_run(&cfg);
        let captures = MODES
            .iter()
            .map(|&m| capture(&cfg, &cfg.secret(m)?, &truth))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            cfg,
            truth,
            captures,
        })
    }

    /// The capture of `mode`.
    pub fn capture(&self, mode: Mode) -> &Capture {
        let i = MODES.iter().position(|&m| m == mode).unwrap_or(0);
        &self.captures[i]
    }
}

fn positions(truth: &[Truth]) -> Vec<[f64; 2]> {
    truth.iter().map(|t| [t.values[0], t.values[1]]).collect()
}

/// Usable wire values of a capture: `None` when fewer than half the frames hold finite
/// numbers of a plausible size (AEAD ciphertext read as f64).
fn usable_values(c: &Capture) -> Option<Vec<[f64; 4]>> {
    let v: Vec<[f64; 4]> = (0..c.frames.len())
        .map(|k| c.wire_values(k).unwrap_or([f64::NAN; 4]))
        .collect();
    let ok = v
        .iter()
        .filter(|x| x.iter().all(|y| y.is_finite() && y.abs() < 1e9))
        .count();
    (ok * 2 >= v.len()).then_some(v)
}
