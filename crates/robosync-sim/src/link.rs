//! The simulated link: what each sender puts on the wire and what each receiver recovers.
//!
//! With `link.cipher = "chaos"` every sender masks each frame with its own keystream
//! (index = the sender's frame number) and every listening edge unmasks it with its own copy
//! of the key — the receiver's copy, which is wrong when a follower is given a wrong key.

use crate::scenario::{Cipher, Scenario};
use robosync_chaos::{ChaosKey, KeystreamError, Masker};
use robosync_core::graph::Digraph;
use serde::Serialize;

/// The leader's x as plain, encrypted, decrypted and decrypted with a wrong key, per frame
/// (the seed's Fig. 7).
#[derive(Clone, Debug, Default, Serialize)]
pub struct CipherTrace {
    /// Frame times, s.
    pub t_s: Vec<f64>,
    /// x as the leader measured it, m.
    pub plain_x_m: Vec<f64>,
    /// x as sent on the wire.
    pub encrypted_x_m: Vec<f64>,
    /// x as the first listener with the right key recovered it, m.
    pub decrypted_x_m: Vec<f64>,
    /// x as a receiver whose x_a1(0) is off by `link.wrong_key_relative` recovers it.
    pub wrong_key_x_m: Vec<f64>,
}

/// Counters of the link, reported in `summary.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LinkStats {
    /// `none` or `chaos`.
    pub cipher: Cipher,
    /// Frames broadcast (one per sending robot per period).
    pub frames_sent: u64,
    /// Frames received (one per listening edge per frame).
    pub frames_received: u64,
    /// Frames a receiver could not decode (kept its previous copy).
    pub frames_refused: u64,
    /// Largest |x̂ − x| over every value received with the right key.
    pub max_decryption_error: f64,
    /// Largest |x̂ − x| over every value received with a wrong key (0 when no robot has one).
    pub max_wrong_key_error: f64,
}

/// Per-sender encoders and per-edge decoders.
pub struct SimLink {
    tx: Vec<Option<Masker>>,
    rx: Vec<Option<Masker>>,
    rx_wrong: Vec<bool>,
    eavesdropper: Option<Masker>,
    /// Counters.
    pub stats: LinkStats,
}

impl SimLink {
    /// Builds the encoders of every sender and the decoders of every edge of `graph`
    /// (edges in `in_neighbors` order, receiver by receiver), for frames of `values` values.
    pub fn new(scenario: &Scenario, graph: &Digraph, values: usize) -> Self {
        let n = graph.len();
        let cipher = scenario.link.cipher;
        let key = scenario.link.chaos_key();
        let cfg = &scenario.link;
        let masker = |k: &ChaosKey| Masker::new(k, cfg.masking, values, cfg.cache_frames);
        let chaos = cipher == Cipher::Chaos;
        let tx = (0..n)
            .map(|j| (chaos && graph.out_degree(j) > 0).then(|| masker(&key)))
            .collect();
        let mut rx = Vec::with_capacity(graph.edge_count());
        let mut rx_wrong = Vec::with_capacity(graph.edge_count());
        for i in 0..n {
            let wrong = scenario.robots[i].wrong_key_relative;
            let k = wrong.map(|w| key.with_perturbed_xa1(w)).unwrap_or(key);
            for _ in graph.in_neighbors(i) {
                rx.push(chaos.then(|| masker(&k)));
                rx_wrong.push(wrong.is_some());
            }
        }
        let eavesdropper = chaos.then(|| masker(&key.with_perturbed_xa1(cfg.wrong_key_relative)));
        SimLink {
            tx,
            rx,
            rx_wrong,
            eavesdropper,
            stats: LinkStats {
                cipher,
                ..Default::default()
            },
        }
    }

    /// Puts frame `frame` of `sender` on the wire: masks `values` in place.
    pub fn encode(
        &mut self,
        sender: usize,
        frame: u64,
        values: &mut [f64],
    ) -> Result<(), KeystreamError> {
        self.stats.frames_sent += 1;
        match &mut self.tx[sender] {
            Some(m) => m.mask(frame, values),
            None => Ok(()),
        }
    }

    /// Recovers frame `frame` on edge `edge` into `out` from `wire`; `plain` is what the
    /// sender measured (for the decryption-error statistics). `false` when it is refused.
    pub fn decode(
        &mut self,
        edge: usize,
        frame: u64,
        wire: &[f64],
        plain: &[f64],
        out: &mut [f64],
    ) -> bool {
        self.stats.frames_received += 1;
        out.copy_from_slice(wire);
        let ok = match &mut self.rx[edge] {
            Some(m) => m.unmask(frame, out).is_ok(),
            None => true,
        };
        if !ok || out.iter().any(|v| !v.is_finite()) {
            self.stats.frames_refused += 1;
            return false;
        }
        let err = out
            .iter()
            .zip(plain)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let slot = if self.rx_wrong[edge] {
            &mut self.stats.max_wrong_key_error
        } else {
            &mut self.stats.max_decryption_error
        };
        *slot = slot.max(err);
        true
    }

    /// What the wrong-key eavesdropper recovers from `wire` (for the cipher figure).
    pub fn eavesdrop_wrong_key(&mut self, frame: u64, wire: &[f64]) -> Option<Vec<f64>> {
        let m = self.eavesdropper.as_mut()?;
        let mut v = wire.to_vec();
        m.unmask(frame, &mut v).ok()?;
        Some(v)
    }
}
