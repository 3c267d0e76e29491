//! Decoder smoke run: many random and mutated inputs through `decode` and every mode's
//! receiver, none may panic and none may be accepted by an authenticated mode.
//!
//! Inputs per run: `ROBOSYNC_FUZZ_INPUTS` (default 50 000; CI sets 1 000 000, in the test build).
// Helpers outside #[test] functions build fixtures; a failed setup must panic the test.
#![allow(clippy::unwrap_used)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::frame::{self, MAX_FRAME_LEN};
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Sender,
};

fn secrets() -> [LinkSecret; 6] {
    let mask = ChaosMask {
        key: ChaosKey::paper(),
        variant: MaskVariant::PerValue,
    };
    let psk = PresharedKey::from_bytes([9; 32]);
    [
        LinkSecret::Plain,
        LinkSecret::Chaos(mask),
        LinkSecret::Aead(psk.clone()),
        LinkSecret::ChaosAead { mask, psk },
        LinkSecret::Session,
        LinkSecret::ChaosSession(mask),
    ]
}

#[test]
fn random_and_mutated_inputs_never_panic() {
    let n: u64 = std::env::var("ROBOSYNC_FUZZ_INPUTS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(50_000);
    let c = LinkConfig::new(NodeId(0), NodeId(1));
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let mut links: Vec<(Sender, Receiver, bool)> = secrets()
        .iter()
        .map(|s| {
            let mut tx = Sender::new(c, s).unwrap();
            let mut rx = Receiver::new(c, s).unwrap();
            // Session modes: a fixed session as a handshake would install it.
            let keys = robosync_link::SessionKeys::new(
                robosync_link::StreamId(0x5e55),
                robosync_link::LinkKey::from_bytes([7; 32]),
            );
            tx.install_session(&keys, u64::MAX);
            rx.install_session(&keys);
            (tx, rx, s.mode().is_authenticated())
        })
        .collect();
    let mut seeds: Vec<Vec<u8>> = Vec::new();
    for (tx, _, _) in &mut links {
        for acc in [None, Some([0.3, -0.4])] {
            let st = LeaderState {
                position: [0.8, 0.1],
                velocity: [0.1, -0.2],
                acceleration: acc,
            };
            seeds.push(tx.seal(&st, 42).unwrap());
        }
    }
    let mut accepted_forgeries = 0u64;
    let mut buf = Vec::with_capacity(2 * MAX_FRAME_LEN);
    for i in 0..n {
        buf.clear();
        match i % 4 {
            // Pure random bytes of random length.
            0 => {
                let len = rng.random_range(0..2 * MAX_FRAME_LEN);
                buf.extend((0..len).map(|_| rng.random::<u8>()));
            }
            // A valid frame with 1–4 random byte mutations.
            1 => {
                buf.extend_from_slice(&seeds[rng.random_range(0..seeds.len())]);
                for _ in 0..rng.random_range(1..=4) {
                    let at = rng.random_range(0..buf.len());
                    buf[at] ^= rng.random_range(1..=255u8);
                }
            }
            // A valid frame truncated or extended.
            2 => {
                let s = &seeds[rng.random_range(0..seeds.len())];
                let len = rng.random_range(0..s.len() + 8);
                buf.extend_from_slice(&s[..len.min(s.len())]);
                while buf.len() < len {
                    buf.push(rng.random());
                }
            }
            // A valid header with random tail.
            _ => {
                buf.extend_from_slice(&seeds[rng.random_range(0..seeds.len())][..32]);
                let len = rng.random_range(0..80);
                buf.extend((0..len).map(|_| rng.random::<u8>()));
            }
        }
        let _ = frame::decode(&buf);
        let (_, rx, authenticated) = &mut links[(i as usize / 4) % 4];
        if rx.open(&buf).is_ok() && *authenticated && !seeds.contains(&buf) {
            accepted_forgeries += 1;
        }
    }
    assert_eq!(accepted_forgeries, 0);
}
