//! The attacker on a real network: it eavesdrops on every link of a fleet and, if told to,
//! injects forged frames that race the leader's own.
//!
//! For every link `sender → receiver` of the scenario's graph it subscribes to
//! `robosync/<fleet>/<sender>/state/<receiver>` and publishes on the same key. Each frame it
//! sees with sequence number `q` is answered at once with a forged frame numbered `q + 1`
//! claiming the sender is at `target`: in `none` the values in the clear, in `chaos` masked
//! with the attacker's key (by default the paper's published key, which is also the preset's),
//! in the AEAD modes sealed with a guessed pre-shared secret, in the session modes with a
//! guessed session key (always in the stream or session it observes). A follower that accepts the
//! forgery then refuses the leader's real frame `q + 1` as a duplicate.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use robosync_chaos::{ChaosKey, MaskVariant, Masker};
use robosync_link::frame::{decode, MAX_VALUES};
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkKey, LinkSecret, Mode, NodeId, PresharedKey, Sender,
    SessionKeys,
};
use robosync_net::{state_key, Publish, Transport, TransportError};
use robosync_scenario::Scenario;
use serde::Serialize;

use crate::attacks::forge_clear_frame;

/// What to inject.
#[derive(Clone, Debug)]
pub struct Forgery {
    /// The position the forged frames claim, m.
    pub target: [f64; 2],
    /// The attacker's chaotic key for `chaos` links.
    pub chaos_key: ChaosKey,
    /// Its masking variant.
    pub masking: MaskVariant,
    /// The attacker's guess of the pre-shared secret for the AEAD modes.
    pub psk_guess: PresharedKey,
}

/// How the attacker runs.
#[derive(Clone, Debug)]
pub struct NetAttackConfig {
    /// Fleet name (second chunk of the key expressions).
    pub fleet: String,
    /// How long to listen (wall clock).
    pub duration: Duration,
    /// Inject forged frames (eavesdrop only when `None`).
    pub forgery: Option<Forgery>,
}

/// What the attacker saw and did on one link.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LinkObservation {
    /// The key expression.
    pub key: String,
    /// The mode byte of the frames seen (`none`, `chaos`, …).
    pub mode: Option<String>,
    /// The leader's frames seen.
    pub frames_seen: u64,
    /// Lowest and highest sequence number seen.
    pub sequences: Option<[u64; 2]>,
    /// Forged frames published.
    pub injected: u64,
    /// `none`: the last position read off the wire, m.
    pub last_plain_position_m: Option<[f64; 2]>,
    /// `chaos` (per_sample): the last `p_x − v_x` read off the wire without the key (the
    /// differential leak), m.
    pub last_px_minus_vx: Option<f64>,
}

/// The attacker's report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct NetAttackReport {
    /// Fleet name.
    pub fleet: String,
    /// One entry per link.
    pub links: Vec<LinkObservation>,
    /// Frames seen over all links.
    pub frames_seen: u64,
    /// Forged frames published over all links.
    pub injected: u64,
}

/// Why the network attacker stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NetAttackError {
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The scenario's graph is unusable.
    #[error("scenario: {0}")]
    Scenario(String),
    /// A forged frame could not be built.
    #[error("forging: {0}")]
    Forge(String),
}

struct Tap {
    obs: LinkObservation,
    from: usize,
    to: usize,
    inbox: robosync_net::Inbox,
    publisher: Box<dyn Publish>,
    masker: Option<Masker>,
    own: HashSet<Vec<u8>>,
}

/// Eavesdrops (and injects) on every link of `scenario` until `config.duration` has passed or
/// `stop` is set.
pub fn run_attacker(
    scenario: &Scenario,
    config: &NetAttackConfig,
    transport: &dyn Transport,
    stop: &AtomicBool,
) -> Result<NetAttackReport, NetAttackError> {
    let graph = scenario
        .graph()
        .map_err(|e| NetAttackError::Scenario(e.to_string()))?;
    let ids: Vec<&str> = scenario.robots.iter().map(|r| r.id.as_str()).collect();
    let mut taps = Vec::new();
    for (to, from) in graph.edges() {
        let key = state_key(&config.fleet, ids[from], ids[to]);
        taps.push(Tap {
            inbox: transport.subscribe(&key)?,
            publisher: transport.publisher(&key)?,
            obs: LinkObservation {
                key,
                ..LinkObservation::default()
            },
            from,
            to,
            masker: config.forgery.as_ref().map(|f| {
                Masker::new(
                    &f.chaos_key,
                    f.masking,
                    MAX_VALUES,
                    robosync_chaos::DEFAULT_CACHE_FRAMES,
                )
            }),
            own: HashSet::new(),
        });
    }
    let until = Instant::now() + config.duration;
    while Instant::now() < until && !stop.load(Ordering::Relaxed) {
        let mut idle = true;
        for tap in &mut taps {
            while let Some(bytes) = tap.inbox.try_recv() {
                idle = false;
                if tap.own.remove(&bytes) {
                    continue;
                }
                observe(tap, &bytes, config.forgery.as_ref())?;
            }
        }
        if idle {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let frames_seen = taps.iter().map(|t| t.obs.frames_seen).sum();
    let injected = taps.iter().map(|t| t.obs.injected).sum();
    Ok(NetAttackReport {
        fleet: config.fleet.clone(),
        links: taps.into_iter().map(|t| t.obs).collect(),
        frames_seen,
        injected,
    })
}

fn observe(tap: &mut Tap, bytes: &[u8], forgery: Option<&Forgery>) -> Result<(), NetAttackError> {
    let Ok(frame) = decode(bytes) else {
        return Ok(());
    };
    let h = frame.header;
    let o = &mut tap.obs;
    o.frames_seen += 1;
    o.mode = Some(h.mode.as_str().into());
    o.sequences = Some(match o.sequences {
        Some([lo, hi]) => [lo.min(h.sequence), hi.max(h.sequence)],
        None => [h.sequence, h.sequence],
    });
    let vals: Vec<f64> = frame
        .payload
        .chunks_exact(8)
        .map(|c| {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            f64::from_le_bytes(b)
        })
        .collect();
    match h.mode {
        Mode::None if vals.len() >= 2 => o.last_plain_position_m = Some([vals[0], vals[1]]),
        Mode::Chaos if vals.len() >= 3 => o.last_px_minus_vx = Some(vals[0] - vals[2]),
        _ => {}
    }
    let Some(f) = forgery else {
        return Ok(());
    };
    let Some(seq) = h.sequence.checked_add(1) else {
        return Ok(());
    };
    let plain = [f.target[0], f.target[1], 0.0, 0.0];
    let forged = match h.mode {
        Mode::None => with_link(forge_clear_frame(Mode::None, seq, &plain), &h),
        Mode::Chaos => {
            let mut w = plain;
            let Some(m) = tap.masker.as_mut() else {
                return Ok(());
            };
            if m.mask(seq, &mut w).is_err() {
                return Ok(());
            }
            with_link(forge_clear_frame(Mode::Chaos, seq, &w), &h)
        }
        mode => {
            let mut lc = LinkConfig::new(NodeId(tap.from as u32), NodeId(tap.to as u32));
            // The stream and epoch the leader uses now (a new stream on every start).
            lc.initial_epoch = h.epoch;
            let mask = ChaosMask {
                key: f.chaos_key,
                variant: f.masking,
            };
            let secret = LinkSecret::of_mode(mode, mask, Some(&f.psk_guess))
                .map_err(|e| NetAttackError::Forge(e.to_string()))?;
            let mut tx = Sender::with_stream(lc, &secret, h.stream)
                .map_err(|e| NetAttackError::Forge(e.to_string()))?;
            if mode.is_session() {
                // The session it observes, under a guessed session key.
                let guess = LinkKey::from_bytes(*f.psk_guess.as_bytes());
                tx.install_session(&SessionKeys::new(h.stream, guess), u64::MAX);
            }
            tx.resume_at(seq);
            let st = LeaderState {
                position: f.target,
                velocity: [0.0, 0.0],
                acceleration: None,
            };
            tx.seal(&st, h.timestamp_ns)
                .map_err(|e| NetAttackError::Forge(e.to_string()))?
        }
    };
    tap.own.insert(forged.clone());
    tap.publisher.put(&forged)?;
    tap.obs.injected += 1;
    Ok(())
}

/// Sets the sender id, key epoch and stream id of a hand-made frame (header bytes 8..12,
/// 12..16 and 16..24, docs/frame-format.md) to those of the link it imitates.
fn with_link(mut frame: Vec<u8>, h: &robosync_link::Header) -> Vec<u8> {
    if frame.len() >= 24 {
        frame[8..12].copy_from_slice(&h.sender.0.to_le_bytes());
        frame[12..16].copy_from_slice(&h.epoch.0.to_le_bytes());
        frame[16..24].copy_from_slice(&h.stream.0.to_le_bytes());
    }
    frame
}
