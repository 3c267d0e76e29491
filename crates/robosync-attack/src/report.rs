//! `robosync attack report`: every attack, one row each, one column per mode.

use serde::Serialize;

use crate::attacks::{
    differential, dos_row, filtering, forge_row, key_space, kpa_row, kpa_unknown_row,
    malleability_row, reorder_row, replay_row, Bench, ReplayKind, Row,
};
use crate::lab::{LabConfig, MODES};
use crate::lifecycle::{
    compromised_follower_row, handshake_replay_row, nonce_reuse_row, other_fleet_row,
    replay_restarted_follower_row,
};
use crate::LabError;

/// The whole lab's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Frames of the recorded run.
    pub frames: usize,
    /// Frame period, s.
    pub period_s: f64,
    /// Frames each active attack sends.
    pub active_frames: usize,
    /// Mask amplitude of the key.
    pub amplitude: f64,
    /// `per_sample` or `per_value`.
    pub masking: String,
    /// The column order.
    pub modes: Vec<String>,
    /// One row per attack.
    pub rows: Vec<Row>,
}

impl Report {
    /// The row `id`.
    pub fn row(&self, id: &str) -> Option<&Row> {
        self.rows.iter().find(|r| r.id == id)
    }

    /// The Markdown table: one row per attack, one column per mode, each cell "✗/✓ outcome".
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "Paper preset: {} frames ({} s between frames), A = {}, {} masking, {} frames per active attack. \
             **broken** = the attacker achieved the goal, **holds** = the attack was run and the mode stopped it, n/a = the attack does not apply to the mode.\n\n",
            self.frames, self.period_s, self.amplitude, self.masking, self.active_frames
        ));
        s.push_str("| attack |");
        for m in &self.modes {
            s.push_str(&format!(" `{m}` |"));
        }
        s.push_str("\n|---|");
        for _ in &self.modes {
            s.push_str("---|");
        }
        s.push('\n');
        for r in &self.rows {
            s.push_str(&format!("| {} |", r.attack));
            for c in &r.cells {
                let verdict = if !c.applicable {
                    "n/a"
                } else if c.attacker_succeeds {
                    "broken"
                } else {
                    "holds"
                };
                // The verdict already says it: drop a leading "fails: " / "recovered: ".
                let text = ["fails: ", "path recovered: ", "recovered: ", "n/a: "]
                    .iter()
                    .find_map(|p| c.summary.strip_prefix(p))
                    .unwrap_or(&c.summary);
                let verdict = if c.applicable {
                    format!("**{verdict}**")
                } else {
                    verdict.to_string()
                };
                s.push_str(&format!(" {verdict}: {} |", text.replace('|', "\\|")));
            }
            s.push('\n');
        }
        s.push_str("\nHow each attack works:\n\n");
        for r in &self.rows {
            s.push_str(&format!("- **{}** (`{}`): {}\n", r.attack, r.id, r.how));
        }
        s
    }
}

/// Which attacks to run (all by default).
#[derive(Clone, Debug)]
pub struct Selection {
    /// Skip the b, c, η search (the slowest passive attack).
    pub skip_unknown_params: bool,
}

/// Runs every attack on `cfg`.
pub fn run_report(cfg: LabConfig, sel: &Selection) -> Result<Report, LabError> {
    let bench = Bench::new(cfg)?;
    let mut rows = Vec::new();
    rows.push(filtering(&bench, bench.cfg.key.amplitude)?);
    rows.push(filtering(&bench, 1.0)?);
    rows.push(differential(&bench)?);
    let (kpa, chaos_kpa) = kpa_row(&bench);
    rows.push(kpa);
    if !sel.skip_unknown_params {
        rows.push(kpa_unknown_row(&bench, chaos_kpa.frames_known));
    }
    rows.push(key_space(&bench, &chaos_kpa));
    rows.push(malleability_row(&bench)?);
    rows.push(forge_row(&bench, &chaos_kpa, false)?);
    rows.push(forge_row(&bench, &chaos_kpa, true)?);
    rows.push(replay_row(&bench, ReplayKind::Restamped)?);
    rows.push(replay_row(&bench, ReplayKind::Verbatim)?);
    rows.push(replay_restarted_follower_row(&bench)?);
    rows.push(reorder_row(&bench)?);
    rows.push(dos_row(&bench)?);
    rows.push(nonce_reuse_row(&bench)?);
    rows.push(other_fleet_row(&bench)?);
    rows.push(compromised_follower_row(&bench)?);
    rows.push(handshake_replay_row(&bench)?);
    #[cfg(feature = "network")]
    {
        rows.push(crate::node_lab::far_ahead_node_row()?);
        rows.push(crate::node_lab::relay_previous_stream_node_row()?);
        for flood in [
            crate::node_lab::Flood::Hello,
            crate::node_lab::Flood::Init,
            crate::node_lab::Flood::Challenge,
        ] {
            rows.push(crate::node_lab::handshake_flood_node_row(flood)?);
        }
        rows.push(crate::node_lab::announcement_replay_node_row()?);
    }
    let cfg = &bench.cfg;
    Ok(Report {
        frames: bench.truth.len(),
        period_s: cfg.period_s,
        active_frames: cfg.active_frames,
        amplitude: cfg.key.amplitude,
        masking: match cfg.masking {
            robosync_chaos::MaskVariant::PerSample => "per_sample".into(),
            _ => "per_value".into(),
        },
        modes: MODES.iter().map(|m| m.as_str().to_string()).collect(),
        rows,
    })
}
