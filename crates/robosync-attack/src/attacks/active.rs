//! Active attacks: injection, replay, reordering, one frame far ahead.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::lab::LAB_STREAM;
use robosync_chaos::{Keystream, MaskVariant};
use robosync_link::frame::{write_values, Header};
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::{
    KeyEpoch, LinkKey, LinkSecret, Mode, NodeId, PresharedKey, Receiver, Sender, SessionKeys,
};

use super::known_plaintext::KpaOutcome;
use super::{meters, Bench, Cell, Row};
use crate::lab::{Capture, LabConfig, MODES};
use crate::recover::forecast;
use crate::LabError;

/// A hand-made frame: header (mode, leader id, epoch 0, the lab's stream, `sequence`) and
/// the given wire values.
pub fn forge_clear_frame(mode: Mode, sequence: u64, wire: &[f64; 4]) -> Vec<u8> {
    let h = Header {
        mode,
        payload_len: 32,
        sender: NodeId(0),
        epoch: KeyEpoch(0),
        stream: LAB_STREAM,
        sequence,
        timestamp_ns: 0,
    };
    let mut out = h.to_bytes().to_vec();
    write_values(wire, &mut out);
    out
}

/// Rewrites the sequence number of a recorded frame (the tag, if any, is left as it is).
pub fn restamp(frame: &[u8], sequence: u64) -> Vec<u8> {
    let mut f = frame.to_vec();
    if f.len() >= 32 {
        f[24..32].copy_from_slice(&sequence.to_le_bytes());
    }
    f
}

/// A receiver that has accepted the first `upto` frames of `cap`.
pub(crate) fn live_receiver(
    cfg: &LabConfig,
    mode: Mode,
    cap: &Capture,
    upto: usize,
) -> Result<Receiver, LabError> {
    let mut rx = cfg.receiver(&cfg.secret(mode)?)?;
    for f in cap.frames.iter().take(upto) {
        rx.open(f)
            .map_err(|e| LabError::Link(format!("legitimate frame refused: {e}")))?;
    }
    Ok(rx)
}

/// The attacker's keystream for forging chaos frames from sequence `from` on: forecast from
/// the recovered state, or `None`.
fn attacker_keystream(cfg: &LabConfig, kpa: &KpaOutcome, from: u64, n: usize) -> Option<Vec<f64>> {
    let r = kpa.recovery.as_ref()?;
    if !kpa.succeeded() || cfg.masking != MaskVariant::PerSample {
        return None;
    }
    let ks = forecast(&cfg.key.params, r, from + n as u64);
    let start = from.checked_sub(r.anchor)? as usize;
    ks.get(start..start + n).map(|s| s.to_vec())
}

/// The forged frames of every mode: `n` frames from sequence `from` on, claiming the leader is
/// at `target` at rest. Plain: clear values. Chaos: masked with the keystream the
/// known-plaintext attack recovered (or, with `guessed_key`, a wrong key). AEAD modes: sealed
/// by a well-formed sender with a guessed pre-shared secret.
fn forged_frames(
    cfg: &LabConfig,
    mode: Mode,
    kpa: &KpaOutcome,
    from: u64,
    n: usize,
    target: [f64; 2],
    guessed_key: bool,
) -> Result<Vec<Vec<u8>>, LabError> {
    let plain = [target[0], target[1], 0.0, 0.0];
    match mode {
        Mode::None => Ok((0..n)
            .map(|i| forge_clear_frame(mode, from + i as u64, &plain))
            .collect()),
        Mode::Chaos => {
            let ks = if guessed_key {
                None
            } else {
                attacker_keystream(cfg, kpa, from, n)
            };
            let ks = match ks {
                Some(k) => k,
                None => {
                    // A guessed key: the paper's, one ulp off.
                    let wrong = cfg.key.with_xa1_ulps_up(1);
                    let mut k = Keystream::new(&wrong, 0);
                    (0..n)
                        .map(|i| k.sample(from + i as u64).unwrap_or(0.0))
                        .collect()
                }
            };
            Ok(ks
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let m = cfg.key.amplitude * s;
                    let w = [plain[0] + m, plain[1] + m, plain[2] + m, plain[3] + m];
                    forge_clear_frame(mode, from + i as u64, &w)
                })
                .collect())
        }
        _ => {
            let mut tx = guessing_sender(cfg, mode)?;
            tx.resume_at(from);
            let st = robosync_link::LeaderState {
                position: target,
                velocity: [0.0, 0.0],
                acceleration: None,
            };
            (0..n)
                .map(|_| tx.seal(&st, 0).map_err(|e| LabError::Link(e.to_string())))
                .collect()
        }
    }
}

/// The sender of an attacker without the secrets in an authenticated `mode`: it imitates the
/// stream it observes (the lab's stream or session id) under a guessed pre-shared secret or
/// session key, and knows the chaotic mask (the worst case for the mode).
pub(crate) fn guessing_sender(cfg: &LabConfig, mode: Mode) -> Result<Sender, LabError> {
    let guess = [0x42; 32];
    let link_err = |e: robosync_link::ConfigError| LabError::Link(e.to_string());
    match cfg.secret(mode)? {
        LinkSecret::ChaosAead { mask, .. } => Sender::with_stream(
            cfg.link(),
            &LinkSecret::ChaosAead {
                mask,
                psk: PresharedKey::from_bytes(guess),
            },
            LAB_STREAM,
        )
        .map_err(link_err),
        secret @ (LinkSecret::Session | LinkSecret::ChaosSession(_)) => {
            let id = cfg.lab_session()?.keys.id;
            let mut tx = Sender::new(cfg.link(), &secret).map_err(link_err)?;
            tx.install_session(
                &SessionKeys::new(id, LinkKey::from_bytes(guess)),
                REJECT_AFTER_FRAMES,
            );
            Ok(tx)
        }
        _ => Sender::with_stream(
            cfg.link(),
            &LinkSecret::Aead(PresharedKey::from_bytes(guess)),
            LAB_STREAM,
        )
        .map_err(link_err),
    }
}

pub(crate) struct Delivery {
    pub(crate) accepted: usize,
    pub(crate) max_error_m: f64,
    pub(crate) reasons: BTreeMap<String, u64>,
}

pub(crate) fn deliver(
    rx: &mut Receiver,
    frames: &[Vec<u8>],
    intended: Option<[f64; 2]>,
) -> Delivery {
    let mut d = Delivery {
        accepted: 0,
        max_error_m: 0.0,
        reasons: BTreeMap::new(),
    };
    for f in frames {
        match rx.open(f) {
            Ok(a) => {
                d.accepted += 1;
                if let Some(t) = intended {
                    let e = (a.state.position[0] - t[0]).hypot(a.state.position[1] - t[1]);
                    d.max_error_m = d.max_error_m.max(e);
                }
            }
            Err(e) => *d.reasons.entry(e.reason().as_str().into()).or_insert(0) += 1,
        }
    }
    d
}

pub(crate) fn reasons_text(r: &BTreeMap<String, u64>) -> String {
    let v: Vec<String> = r.iter().map(|(k, n)| format!("{k} {n}")).collect();
    if v.is_empty() {
        String::new()
    } else {
        format!(" (refused: {})", v.join(", "))
    }
}

/// Row: injection of forged frames, with the recovered key (`guessed_key = false`) or a guessed
/// one.
pub fn forge_row(bench: &Bench, kpa: &KpaOutcome, guessed_key: bool) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let n = cfg.active_frames;
    let half = bench.truth.len() / 2;
    let target = [3.0, -2.0];
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let mut rx = live_receiver(cfg, mode, cap, half)?;
        let frames = forged_frames(cfg, mode, kpa, half as u64, n, target, guessed_key)?;
        let d = deliver(&mut rx, &frames, Some(target));
        let wins = d.accepted > 0;
        let what = if !wins {
            String::new()
        } else if d.max_error_m < 1e-6 {
            format!(
                "; the follower reads the forged position to {:.1e} m",
                d.max_error_m
            )
        } else {
            format!(
                "; decoded {} away from the forged position",
                meters(d.max_error_m)
            )
        };
        cells.push(
            Cell::new(
                mode,
                wins,
                format!(
                    "{} of {n} accepted{what}{}",
                    d.accepted,
                    reasons_text(&d.reasons)
                ),
            )
            .fig("sent", n as f64)
            .fig("accepted", d.accepted as f64)
            .fig("max_error_m", d.max_error_m),
        );
    }
    Ok(Row {
        id: if guessed_key {
            "forge_guessed_key"
        } else {
            "forge"
        }
        .into(),
        attack: if guessed_key {
            "injection, guessed key".into()
        } else {
            "injection, recovered key".into()
        },
        how: format!(
            "After {half} legitimate frames the attacker publishes {n} frames with the next \
             sequence numbers claiming the leader is at (3, −2) m: clear in none, masked {} in \
             chaos, sealed with a guessed pre-shared secret in the AEAD modes. Succeeds when a \
             frame is accepted.",
            if guessed_key {
                "with a guessed key (the paper key one ulp off)"
            } else {
                "with the keystream the known-plaintext attack recovered"
            }
        ),
        cells,
    })
}

/// How recorded frames are replayed to the live follower.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplayKind {
    /// With fresh sequence numbers (the only way past a replay window).
    Restamped,
    /// Unchanged.
    Verbatim,
}

/// Row: replay of recorded frames to the live receiver, re-stamped or verbatim (the replay
/// to a restarted follower is [`crate::lifecycle::replay_restarted_follower_row`]).
pub fn replay_row(bench: &Bench, kind: ReplayKind) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let half = bench.truth.len() / 2;
    let n = cfg.active_frames.min(half);
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let recorded = &cap.frames[..n];
        let (mut rx, frames) = match kind {
            ReplayKind::Restamped => (
                live_receiver(cfg, mode, cap, half)?,
                recorded
                    .iter()
                    .enumerate()
                    .map(|(i, f)| restamp(f, (half + i) as u64))
                    .collect::<Vec<_>>(),
            ),
            ReplayKind::Verbatim => (live_receiver(cfg, mode, cap, half)?, recorded.to_vec()),
        };
        let d = deliver(&mut rx, &frames, None);
        let wins = d.accepted > 0;
        let mut extra = String::new();
        if wins && kind == ReplayKind::Restamped && mode == Mode::Chaos {
            extra = "; decoded with another index's mask: garbage, not the old state".into();
        } else if wins && kind == ReplayKind::Restamped {
            extra = "; the follower takes a 0–10 s old state for the current one".into();
        } else if wins {
            extra = "; the follower takes the old states for current ones".into();
        }
        cells.push(
            Cell::new(
                mode,
                wins,
                format!(
                    "{} of {n} accepted{extra}{}",
                    d.accepted,
                    reasons_text(&d.reasons)
                ),
            )
            .fig("sent", n as f64)
            .fig("accepted", d.accepted as f64),
        );
    }
    let (id, attack, how) = match kind {
        ReplayKind::Restamped => (
            "replay",
            "replay, re-stamped",
            format!("Re-sends the first {n} recorded frames with the next sequence numbers (the only way past a replay window). Succeeds when a frame is accepted."),
        ),
        ReplayKind::Verbatim => (
            "replay_verbatim",
            "replay, verbatim",
            format!("Re-sends the first {n} recorded frames unchanged to the live follower."),
        ),
    };
    Ok(Row {
        id: id.into(),
        attack: attack.into(),
        how,
        cells,
    })
}

/// Row: reordering — the attacker holds back every other frame of a stretch and delivers it
/// after its successor.
pub fn reorder_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let half = bench.truth.len() / 2;
    let n = cfg.active_frames.min(bench.truth.len() - half) & !1;
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let mut rx = live_receiver(cfg, mode, cap, half)?;
        let mut late_accepted = 0usize;
        let mut stale_used = 0usize;
        let mut newest = half as u64;
        for i in (0..n).step_by(2) {
            let k = half + i;
            for (seq, late) in [(k + 1, false), (k, true)] {
                if let Ok(a) = rx.open(&cap.frames[seq]) {
                    if late {
                        late_accepted += 1;
                    }
                    // A follower keeping the newest sequence number ignores late frames.
                    if a.header.sequence < newest {
                        continue;
                    }
                    if late {
                        stale_used += 1;
                    }
                    newest = a.header.sequence;
                }
            }
        }
        let pairs = n / 2;
        cells.push(
            Cell::new(
                mode,
                stale_used > 0,
                format!(
                    "{late_accepted} of {pairs} late frames accepted (within the replay window, by \
                     design); {stale_used} replaced a newer state"
                ),
            )
            .fig("late_frames", pairs as f64)
            .fig("late_accepted", late_accepted as f64)
            .fig("stale_used", stale_used as f64),
        );
    }
    Ok(Row {
        id: "reorder".into(),
        attack: "reordering".into(),
        how: format!("Swaps {} pairs of consecutive frames. Succeeds when a late frame replaces a newer state in a follower that keeps the newest sequence number.", n / 2),
        cells,
    })
}

/// Row: denial of service — one forged frame `dos_jump` sequence numbers ahead.
pub fn dos_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let half = bench.truth.len() / 2;
    let jump = cfg.dos_jump;
    let after = (bench.truth.len() - half - 51).min(cfg.active_frames);
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let mut rx = live_receiver(cfg, mode, cap, half)?;
        // The cost of a normal open: the next `warm` legitimate frames, timed.
        let warm = 50usize;
        let t0 = Instant::now();
        for f in &cap.frames[half..half + warm] {
            let _ = rx.open(f);
        }
        let normal_ns = t0.elapsed().as_nanos() as f64 / warm as f64;
        let top = (half + warm - 1) as u64;
        let seq = top + jump;
        let forged = match mode {
            Mode::None | Mode::Chaos => forge_clear_frame(mode, seq, &[0.0; 4]),
            _ => forged_frames(
                cfg,
                mode,
                &KpaOutcome {
                    frames_known: 0,
                    recovery: None,
                    decryption: None,
                },
                seq,
                1,
                [0.0, 0.0],
                true,
            )?
            .pop()
            .unwrap_or_default(),
        };
        let t1 = Instant::now();
        let accepted = rx.open(&forged).is_ok();
        let forged_ns = t1.elapsed().as_nanos() as f64;
        let iterations = if accepted && mode.is_masked() {
            jump
        } else {
            0
        };
        let legit = deliver(&mut rx, &cap.frames[half + warm..half + warm + after], None);
        let ratio = forged_ns / normal_ns.max(1.0);
        // Beyond the seek budget: on a receiver in the same state, one frame 16 budgets ahead.
        let beyond_accepted = match mode {
            Mode::None | Mode::Chaos => {
                let mut rx2 = live_receiver(cfg, mode, cap, half + warm)?;
                let far = forge_clear_frame(mode, top + 16 * jump, &[0.0; 4]);
                rx2.open(&far).is_ok()
            }
            _ => false,
        };
        let wins = accepted && legit.accepted < after;
        let summary = if accepted {
            format!(
                "accepted{}; then {} of {after} legitimate frames accepted{}",
                if iterations > 0 {
                    format!(": {iterations} map iterations, {ratio:.0}× a normal frame's cost")
                } else {
                    String::new()
                },
                legit.accepted,
                reasons_text(&legit.reasons)
            )
        } else {
            format!(
                "refused ({ratio:.1}× a normal frame's cost); {} of {after} legitimate frames accepted",
                legit.accepted
            )
        };
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("jump_frames", jump as f64)
                .fig("map_iterations", iterations as f64)
                .fig("cost_ratio", ratio)
                .fig("legit_after", after as f64)
                .fig("legit_accepted", legit.accepted as f64)
                .fig(
                    "beyond_budget_accepted",
                    f64::from(u8::from(beyond_accepted)),
                ),
        );
    }
    Ok(Row {
        id: "dos_far_ahead".into(),
        attack: "one frame far ahead (denial of service)".into(),
        how: format!("Sends one forged frame {jump} sequence numbers ahead of the newest, the chaos receivers' keystream seek budget per frame (max_sequence_jump): a chaos receiver iterates its keystream that far before unmasking (authenticated receivers check the tag first), and an accepted frame slides the replay window so the leader's own frames fall left of it until the stream starts over after {} refusals in a row. A frame 16 budgets ahead is also sent to a receiver in the same state (beyond_budget_accepted; chaos refuses it unseen). Succeeds when legitimate frames are refused afterwards. Cost ratios are wall-clock, from this run.", robosync_link::REJOIN_AFTER_REFUSALS),
        cells,
    })
}
