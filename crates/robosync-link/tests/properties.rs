//! Property tests: decoders survive any input; round trips; the replay window's contract.
// Helpers outside #[test] functions build fixtures; a failed setup must panic the test.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::frame::{self, MAX_FRAME_LEN};
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, RefusalReason,
    ReplayWindow, Sender,
};

fn secret(mode: u8) -> LinkSecret {
    let mask = ChaosMask {
        key: ChaosKey::paper(),
        variant: MaskVariant::PerSample,
    };
    let psk = PresharedKey::from_bytes([0x5a; 32]);
    match mode % 4 {
        0 => LinkSecret::Plain,
        1 => LinkSecret::Chaos(mask),
        2 => LinkSecret::Aead(psk),
        _ => LinkSecret::ChaosAead { mask, psk },
    }
}

fn pair(mode: u8) -> (Sender, Receiver) {
    let c = LinkConfig::new(NodeId(3), NodeId(4));
    let s = secret(mode);
    (Sender::new(c, &s).unwrap(), Receiver::new(c, &s).unwrap())
}

fn value() -> impl Strategy<Value = f64> {
    -1.0e3..1.0e3f64
}

fn leader_state() -> impl Strategy<Value = LeaderState> {
    (
        [value(), value()],
        [value(), value()],
        proptest::option::of([value(), value()]),
    )
        .prop_map(|(position, velocity, acceleration)| LeaderState {
            position,
            velocity,
            acceleration,
        })
}

proptest! {
    // Each case runs four receivers, one per mode.
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Any byte string: `decode` and every mode's `open` return, never panic, and accept
    /// nothing in the authenticated modes.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2 * MAX_FRAME_LEN)) {
        let _ = frame::decode(&bytes);
        for mode in 0..4u8 {
            let (_, mut rx) = pair(mode);
            let r = rx.open(&bytes);
            if mode >= 2 {
                prop_assert!(r.is_err());
            }
        }
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Random bytes behind a valid header prefix reach the deeper checks.
    #[test]
    fn random_payloads_behind_valid_headers(mode in 0..4u8, with_acc in any::<bool>(), tail in proptest::collection::vec(any::<u8>(), 0..80)) {
        let (mut tx, mut rx) = pair(mode);
        let s = LeaderState { position: [0.0; 2], velocity: [0.0; 2], acceleration: with_acc.then_some([0.0; 2]) };
        let good = tx.seal(&s, 0).unwrap();
        let mut bytes = good[..32].to_vec();
        bytes.extend_from_slice(&tail);
        let r = rx.open(&bytes);
        if mode >= 2 && bytes != good {
            prop_assert!(r.is_err());
        }
    }

    /// Truncations and arbitrary multi-bit corruption of valid frames.
    #[test]
    fn truncated_and_mutated_frames(mode in 0..4u8, st in leader_state(), cut in 0..MAX_FRAME_LEN, flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
        let (mut tx, mut rx) = pair(mode);
        let good = tx.seal(&st, 1).unwrap();
        let cut = cut.min(good.len() - 1);
        prop_assert_eq!(rx.open(&good[..cut]).unwrap_err().reason(), RefusalReason::Malformed);
        let mut bad = good.clone();
        for (at, x) in flips {
            bad[at % good.len()] ^= x;
        }
        let r = rx.open(&bad);
        if mode >= 2 && bad != good {
            prop_assert!(r.is_err());
        }
    }

    /// Seal then open gives the state back: bit-exact unmasked, within 1e-11 masked.
    #[test]
    fn round_trip(mode in 0..4u8, states in proptest::collection::vec(leader_state(), 1..20), ts in any::<u64>()) {
        let (mut tx, mut rx) = pair(mode);
        for (k, st) in states.iter().enumerate() {
            let f = tx.seal(st, ts).unwrap();
            let a = rx.open(&f).unwrap();
            prop_assert_eq!(a.header.sequence, k as u64);
            prop_assert_eq!(a.header.timestamp_ns, ts);
            let (x, n) = st.to_values();
            let (y, m) = a.state.to_values();
            prop_assert_eq!(n, m);
            for (p, q) in x.iter().zip(y) {
                if mode % 2 == 0 {
                    prop_assert_eq!(p.to_bits(), q.to_bits());
                } else {
                    prop_assert!((p - q).abs() < 1e-11);
                }
            }
        }
    }

}

proptest! {
    // Each case seals and opens 200 frames in one of the four modes.
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Any delivery order whose displacement stays inside the window is accepted in full;
    /// a second copy of any frame is refused.
    #[test]
    fn reordering_inside_window_accepted_duplicates_refused(
        mode in 0..4u8,
        keys in proptest::collection::vec(0u32..1000, 200),
        dups in proptest::collection::vec(0usize..200, 1..20),
    ) {
        let (mut tx, mut rx) = pair(mode);
        let st = LeaderState { position: [1.0, 2.0], velocity: [0.5, 0.25], acceleration: None };
        let frames: Vec<_> = (0..200).map(|_| tx.seal(&st, 0).unwrap()).collect();
        // Sort by (index + random offset < 1000): displacement below the 1024 window.
        let mut order: Vec<usize> = (0..200).collect();
        order.sort_by_key(|&i| i as u32 * 4 + keys[i]);
        for &i in &order {
            prop_assert!(rx.open(&frames[i]).is_ok(), "frame {} refused", i);
        }
        for &i in &dups {
            prop_assert_eq!(rx.open(&frames[i]).unwrap_err().reason(), RefusalReason::Replay);
        }
    }

    /// The window against a set-based model, for any sequence of numbers near a random base
    /// (including the top of the u64 range).
    #[test]
    fn window_matches_model(base in prop_oneof![Just(0u64), Just(u64::MAX - 5000), any::<u64>()], steps in proptest::collection::vec(0u64..3000, 1..400)) {
        let mut w = ReplayWindow::new(256).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        let mut top: Option<u64> = None;
        for s in steps {
            let seq = base.saturating_add(s);
            let r = w.accept(seq);
            let fresh = match top {
                None => true,
                Some(t) => seq > t || (t - seq < 256 && !seen.contains(&seq)),
            };
            prop_assert_eq!(r.is_ok(), fresh, "seq {} top {:?}", seq, top);
            if fresh {
                seen.insert(seq);
                top = Some(top.map_or(seq, |t| t.max(seq)));
            }
        }
    }
}
