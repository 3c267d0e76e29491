//! Key space: 1-ulp neighbours of the key and the effective key bits.

use crate::lab::LAB_STREAM;
use robosync_chaos::{ChaosKey, Keystream};
use robosync_link::frame::HEADER_LEN;
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::{LinkKey, LinkSecret, Mode, PresharedKey, Sender, SessionKeys};

use super::known_plaintext::KpaOutcome;
use super::{Bench, Cell, Row};
use crate::lab::{LabConfig, Truth, MODES};

/// Row: distinct keystreams of 1-ulp neighbours of the key, and the effective key bits.
pub fn key_space(bench: &Bench, kpa: &KpaOutcome) -> Row {
    let cfg = &bench.cfg;
    let frames = bench.truth.len() as u64;
    let key = cfg.key;
    let mut reference = Keystream::new(&key, 0);
    let base: Vec<f64> = (0..frames)
        .map(|k| reference.sample(k).unwrap_or(f64::NAN))
        .collect();
    let mut neighbours = 0usize;
    let mut distinct = 0usize;
    let mut horizons: Vec<u64> = Vec::new();
    let fields = 8usize;
    for field in 0..fields {
        for d in [-1i64, 1] {
            let mut k2: ChaosKey = key;
            let v = match field {
                0..=3 => &mut k2.initial.0[field],
                4 => &mut k2.params.b,
                5 => &mut k2.params.c,
                6 => &mut k2.params.eta,
                _ => &mut k2.amplitude,
            };
            *v = crate::recover::ulp_step(*v, d);
            if k2.validate().is_err() {
                continue;
            }
            neighbours += 1;
            let mut ks = Keystream::new(&k2, 0);
            let mut differs = false;
            let mut horizon = None;
            for (k, &b) in base.iter().enumerate() {
                let s = ks.sample(k as u64).unwrap_or(f64::NAN);
                let m2 = k2.amplitude * s;
                let m1 = key.amplitude * b;
                if m2.to_bits() != m1.to_bits() {
                    differs = true;
                }
                if horizon.is_none() && (m2 - m1).abs() > 1e-3 {
                    horizon = Some(k as u64);
                    break;
                }
            }
            if differs {
                distinct += 1;
            }
            if let Some(h) = horizon {
                horizons.push(h);
            }
        }
    }
    horizons.sort_unstable();
    let median = horizons.get(horizons.len() / 2).copied().unwrap_or(frames) as f64;
    let work = kpa
        .recovery
        .as_ref()
        .map_or(f64::NAN, |r| (r.candidates_tried.max(1) as f64).log2());
    // AEAD: one-bit neighbours of the pre-shared secret; sessions: of the session key.
    let aead_distinct = aead_neighbours(cfg, &bench.truth, false);
    let session_distinct = aead_neighbours(cfg, &bench.truth, true);
    let cells = MODES
        .iter()
        .map(|&mode| match mode {
            Mode::None => Cell::new(mode, true, "no key: 0 bits".into()).fig("effective_bits", 0.0),
            Mode::Chaos => Cell::new(
                mode,
                true,
                format!(
                    "{distinct} of {neighbours} 1-ulp neighbours give distinct keystreams (1 mm apart \
                     after median {median} frames), but known plaintext needs {work:.1} bits of work"
                ),
            )
            .fig("neighbours", neighbours as f64)
            .fig("distinct_keystreams", distinct as f64)
            .fig("median_frames_to_1mm", median)
            .fig("effective_bits", work),
            Mode::Aead | Mode::ChaosAead => Cell::new(
                mode,
                false,
                format!(
                    "{aead_distinct} of 256 one-bit neighbours of the secret give unrelated \
                     ciphertext; known plaintext reveals nothing: 256 bits"
                ),
            )
            .fig("neighbours", 256.0)
            .fig("distinct_ciphertexts", aead_distinct as f64)
            .fig("effective_bits", 256.0),
            _ => Cell::new(
                mode,
                false,
                format!(
                    "{session_distinct} of 256 one-bit neighbours of the session key give \
                     unrelated ciphertext; the key comes from an X25519 handshake: 128 bits"
                ),
            )
            .fig("neighbours", 256.0)
            .fig("distinct_ciphertexts", session_distinct as f64)
            .fig("effective_bits", 128.0),
        })
        .collect();
    Row {
        id: "key_space".into(),
        attack: "key space".into(),
        how: "Moves each key field by ±1 ulp and compares the keystream over the run; the \
              effective key bits are log2 of the work of the best attack (the known-plaintext \
              recovery's candidate states for chaos). Succeeds when the effective key is below \
              128 bits."
            .into(),
        cells,
    }
}

/// One-bit neighbours of the pre-shared secret (`session = false`) or of the lab's session
/// key that give unrelated ciphertext for the first frame.
fn aead_neighbours(cfg: &LabConfig, truth: &[Truth], session: bool) -> usize {
    let Some(t) = truth.first() else {
        return 0;
    };
    let session_id = cfg.session.as_ref().map_or(LAB_STREAM, |s| s.keys.id);
    let seal = |key: [u8; 32]| -> Option<Vec<u8>> {
        let mut tx = if session {
            let mut tx = Sender::new(cfg.link(), &LinkSecret::Session).ok()?;
            tx.install_session(
                &SessionKeys::new(session_id, LinkKey::from_bytes(key)),
                REJECT_AFTER_FRAMES,
            );
            tx
        } else {
            let psk = PresharedKey::from_bytes(key);
            Sender::with_stream(cfg.link(), &LinkSecret::Aead(psk), LAB_STREAM).ok()?
        };
        tx.seal(&t.state(), 0).ok()
    };
    let key = match &cfg.session {
        Some(s) if session => *s.keys.key().as_bytes(),
        _ => *cfg.psk.as_bytes(),
    };
    let Some(base) = seal(key) else {
        return 0;
    };
    let mut distinct = 0;
    for bit in 0..256 {
        let mut b = key;
        b[bit / 8] ^= 1 << (bit % 8);
        if let Some(f) = seal(b) {
            let differing: u32 = f[HEADER_LEN..]
                .iter()
                .zip(&base[HEADER_LEN..])
                .map(|(a, b)| (a ^ b).count_ones())
                .sum();
            // Unrelated: between a quarter and three quarters of the bits differ.
            let bits = (8 * (base.len() - HEADER_LEN)) as u32;
            if differing > bits / 4 && differing < 3 * bits / 4 {
                distinct += 1;
            }
        }
    }
    distinct
}
