//! Every channel mode end to end: round trips, refusals, bit flips, epochs and limits.
// Helpers outside #[test] functions build fixtures; a failed setup must panic the test.
#![allow(clippy::unwrap_used)]

use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::{
    ChaosMask, KeyEpoch, LeaderState, LinkConfig, LinkSecret, Mode, NodeId, PresharedKey, Receiver,
    Refusal, RefusalReason, SealError, Sender,
};

const LEADER: NodeId = NodeId(0);
const FOLLOWER: NodeId = NodeId(1);

fn psk() -> PresharedKey {
    PresharedKey::from_bytes(core::array::from_fn(|i| (i as u8).wrapping_mul(37)))
}

fn mask(variant: MaskVariant) -> ChaosMask {
    ChaosMask {
        key: ChaosKey::paper(),
        variant,
    }
}

fn secrets() -> Vec<LinkSecret> {
    vec![
        LinkSecret::Plain,
        LinkSecret::Chaos(mask(MaskVariant::PerSample)),
        LinkSecret::Chaos(mask(MaskVariant::PerValue)),
        LinkSecret::Aead(psk()),
        LinkSecret::ChaosAead {
            mask: mask(MaskVariant::PerSample),
            psk: psk(),
        },
        LinkSecret::ChaosAead {
            mask: mask(MaskVariant::PerValue),
            psk: psk(),
        },
    ]
}

fn pair(secret: &LinkSecret) -> (Sender, Receiver) {
    let c = LinkConfig::new(LEADER, FOLLOWER);
    (
        Sender::new(c, secret).unwrap(),
        Receiver::new(c, secret).unwrap(),
    )
}

fn state(k: u64) -> LeaderState {
    let t = k as f64 * 0.01;
    LeaderState {
        position: [0.8 * (t * 0.125).sin(), 0.8 * (t * 0.25).sin()],
        velocity: [0.1 * (t * 0.125).cos(), 0.2 * (t * 0.25).cos()],
        acceleration: (k % 2 == 0).then_some([-0.01 * t.sin(), 0.02]),
    }
}

/// The chaotic mask round trip is exact up to rounding of `x + A·s` (|A·s| ≤ ~6000 for the
/// paper key): 1e-11 absolute is ~20 ulp of 6000.
fn assert_close(a: &LeaderState, b: &LeaderState, exact: bool) {
    let (va, na) = a.to_values();
    let (vb, nb) = b.to_values();
    assert_eq!(na, nb);
    for (x, y) in va.iter().zip(vb) {
        if exact {
            assert_eq!(x.to_bits(), y.to_bits());
        } else {
            assert!((x - y).abs() < 1e-11, "{x} vs {y}");
        }
    }
}

#[test]
fn every_mode_round_trips_and_refuses_replays() {
    for secret in secrets() {
        let (mut tx, mut rx) = pair(&secret);
        let exact = !secret.mode().is_masked();
        let mut frames = Vec::new();
        for k in 0..300 {
            let f = tx.seal(&state(k), k * 10_000_000).unwrap();
            let len = if k % 2 == 0 { 88 } else { 72 } + secret.mode().tag_len();
            assert_eq!(f.len(), len);
            let a = rx.open(&f).unwrap();
            assert_eq!(a.header.sequence, k);
            assert_eq!(a.header.timestamp_ns, k * 10_000_000);
            assert_eq!(a.header.mode, secret.mode());
            assert_close(&a.state, &state(k), exact);
            frames.push(f);
        }
        for f in &frames[250..] {
            assert_eq!(rx.open(f).unwrap_err().reason(), RefusalReason::Replay);
        }
        assert_eq!(
            rx.open(&frames[3]).unwrap_err().reason(),
            RefusalReason::Replay
        );
    }
}

#[test]
fn masked_and_encrypted_payloads_hide_the_values() {
    let s = state(4);
    for secret in secrets().into_iter().skip(1) {
        let (mut tx, _) = pair(&secret);
        let f = tx.seal(&s, 0).unwrap();
        let clear = robosync_link::frame::encode_plain(
            LEADER,
            KeyEpoch(0),
            robosync_link::StreamId(0),
            0,
            0,
            &s,
        );
        assert_ne!(&f[40..88], &clear[40..88], "{}", secret.mode());
    }
}

#[test]
fn wrong_mode_sender_and_key_refused() {
    let (mut tx, _) = pair(&LinkSecret::Aead(psk()));
    let f = tx.seal(&state(0), 0).unwrap();
    let (_, mut rx) = pair(&LinkSecret::ChaosAead {
        mask: mask(MaskVariant::PerSample),
        psk: psk(),
    });
    assert!(matches!(
        rx.open(&f),
        Err(Refusal::WrongMode {
            expected: Mode::ChaosAead,
            found: Mode::Aead
        })
    ));

    let other = LinkConfig::new(NodeId(9), FOLLOWER);
    let mut tx9 = Sender::new(other, &LinkSecret::Aead(psk())).unwrap();
    let (_, mut rx) = pair(&LinkSecret::Aead(psk()));
    let f9 = tx9.seal(&state(0), 0).unwrap();
    assert_eq!(
        rx.open(&f9).unwrap_err().reason(),
        RefusalReason::UnknownSender
    );

    // Same ids, other pre-shared secret: the one opaque authentication error.
    let mut txw = Sender::new(
        LinkConfig::new(LEADER, FOLLOWER),
        &LinkSecret::Aead(PresharedKey::from_bytes([1; 32])),
    )
    .unwrap();
    let e = rx.open(&txw.seal(&state(0), 0).unwrap()).unwrap_err();
    assert_eq!(e, Refusal::Authentication);
    assert_eq!(e.to_string(), "authentication failed");

    // A frame for the reverse direction (follower → leader key) does not open either.
    let rev = LinkConfig::new(LEADER, NodeId(2));
    let mut txr = Sender::new(rev, &LinkSecret::Aead(psk())).unwrap();
    assert_eq!(
        rx.open(&txr.seal(&state(0), 0).unwrap()).unwrap_err(),
        Refusal::Authentication
    );
    // Nothing above touched the window: the genuine frame 0 is still accepted.
    assert!(rx.open(&f).is_ok());
}

/// Every single-bit flip of header, payload and tag is refused in the authenticated modes,
/// and a refused flip leaves the receiver able to accept the genuine frame afterwards.
#[test]
fn every_single_bit_flip_is_refused_in_aead_modes() {
    for secret in secrets() {
        if !secret.mode().is_authenticated() {
            continue;
        }
        for k in [0u64, 1] {
            let (mut tx, mut rx) = pair(&secret);
            tx.resume_at(k);
            let f = tx.seal(&state(k), 123).unwrap();
            let mut counts = std::collections::BTreeMap::new();
            for bit in 0..f.len() * 8 {
                let mut g = f.clone();
                g[bit / 8] ^= 1 << (bit % 8);
                let e = rx.open(&g).expect_err("flipped frame accepted");
                *counts.entry(e.reason()).or_insert(0) += 1;
            }
            // Header bytes 8.. and all payload and tag bits reach the tag check, except the
            // sender id (UnknownSender) and high epoch bits (WrongEpoch).
            let auth = counts[&RefusalReason::Authentication];
            assert!(auth >= (f.len() - 16) * 8, "{counts:?}");
            assert!(rx.open(&f).is_ok());
        }
    }
}

#[test]
fn bit_flips_in_unauthenticated_modes_never_panic() {
    for secret in [
        LinkSecret::Plain,
        LinkSecret::Chaos(mask(MaskVariant::PerValue)),
    ] {
        let (mut tx, mut rx) = pair(&secret);
        let f = tx.seal(&state(0), 0).unwrap();
        for bit in 0..f.len() * 8 {
            let mut g = f.clone();
            g[bit / 8] ^= 1 << (bit % 8);
            let _ = rx.open(&g);
        }
    }
}

#[test]
fn usage_limit_and_rotation() {
    for secret in secrets() {
        let mut c = LinkConfig::new(LEADER, FOLLOWER);
        c.frames_per_epoch = 3;
        let mut tx = Sender::new(c, &secret).unwrap();
        let mut rx = Receiver::new(c, &secret).unwrap();
        let mut late = Vec::new();
        for k in 0..3 {
            let f = tx.seal(&state(k), 0).unwrap();
            if k == 2 {
                late.push(f);
            } else {
                rx.open(&f).unwrap();
            }
        }
        assert_eq!(tx.frames_left_in_epoch(), 0);
        let e = tx.seal(&state(3), 0).unwrap_err();
        assert_eq!(
            e,
            SealError::UsageLimit {
                epoch: KeyEpoch(0),
                limit: 3
            }
        );
        assert!(e.to_string().contains("rotate_epoch"));
        assert_eq!(tx.rotate_epoch().unwrap(), KeyEpoch(1));
        // Sequence numbers run on across the rotation.
        let f = tx.seal(&state(3), 0).unwrap();
        let a = rx.open(&f).unwrap();
        assert_eq!((a.header.sequence, a.header.epoch), (3, KeyEpoch(1)));
        // Epochs name keys: only the authenticated modes follow them (an unauthenticated
        // receiver ignores the field, so a forged epoch cannot lock it out).
        let authenticated = secret.mode().is_authenticated();
        if authenticated {
            assert_eq!(rx.epoch(), KeyEpoch(1));
        }
        // A late frame of the previous epoch is still accepted, once.
        assert!(rx.open(&late[0]).is_ok());
        assert_eq!(
            rx.open(&late[0]).unwrap_err().reason(),
            RefusalReason::Replay
        );
        // Skipping an epoch is refused.
        for _ in 0..3 {
            tx.seal(&state(0), 0).ok();
        }
        tx.rotate_epoch().unwrap();
        tx.rotate_epoch().unwrap();
        let f = tx.seal(&state(9), 0).unwrap();
        if authenticated {
            assert!(matches!(
                rx.open(&f),
                Err(Refusal::WrongEpoch {
                    current: KeyEpoch(1),
                    found: KeyEpoch(3)
                })
            ));
        } else {
            assert!(rx.open(&f).is_ok());
        }
    }
}

#[test]
fn sequence_numbers_end_at_u64_max() {
    let secret = LinkSecret::Aead(psk());
    let (mut tx, mut rx) = pair(&secret);
    tx.resume_at(u64::MAX - 1);
    let a = tx.seal(&state(0), 0).unwrap();
    let b = tx.seal(&state(1), 0).unwrap();
    assert_eq!(tx.next_sequence(), None);
    assert_eq!(
        tx.seal(&state(2), 0).unwrap_err(),
        SealError::SequenceExhausted
    );
    rx.open(&b).unwrap();
    rx.open(&a).unwrap();
    assert_eq!(rx.open(&b).unwrap_err().reason(), RefusalReason::Replay);
}

#[test]
fn non_finite_state_is_not_sent() {
    let (mut tx, _) = pair(&LinkSecret::Plain);
    let mut s = state(0);
    s.position[0] = f64::INFINITY;
    let e = tx.seal(&s, 0).unwrap_err();
    assert!(matches!(
        e,
        SealError::NonFinite {
            field: "position.x",
            ..
        }
    ));
    assert_eq!(tx.next_sequence(), Some(0));
}

#[test]
fn chaos_receiver_bounds_the_forward_seek() {
    let secret = LinkSecret::Chaos(mask(MaskVariant::PerSample));
    let mut c = LinkConfig::new(LEADER, FOLLOWER);
    c.max_sequence_jump = 1000;
    let mut tx = Sender::new(c, &secret).unwrap();
    let mut rx = Receiver::new(c, &secret).unwrap();
    rx.open(&tx.seal(&state(0), 0).unwrap()).unwrap();
    // A forged frame far ahead (plain chaos has no integrity): refused, cheaply.
    let mut forged = tx.seal(&state(1), 0).unwrap();
    forged[24..32].copy_from_slice(&(1u64 << 40).to_le_bytes());
    assert!(matches!(
        rx.open(&forged),
        Err(Refusal::TooFarAhead { max_jump: 1000, .. })
    ));
    tx.resume_at(1000);
    assert!(rx.open(&tx.seal(&state(2), 0).unwrap()).is_ok());
}

#[test]
fn reordered_frames_inside_the_window_are_all_accepted_in_every_mode() {
    for secret in secrets() {
        let (mut tx, mut rx) = pair(&secret);
        let frames: Vec<_> = (0..2048).map(|k| tx.seal(&state(k), k).unwrap()).collect();
        // Deliver in blocks of 512, each block reversed: displacement < 1024.
        let mut seen = 0;
        for block in frames.chunks(512) {
            for f in block.iter().rev() {
                let a = rx.open(f).unwrap();
                assert_close(
                    &a.state,
                    &state(a.header.sequence),
                    !secret.mode().is_masked(),
                );
                seen += 1;
            }
        }
        assert_eq!(seen, 2048);
        assert_eq!(
            rx.open(&frames[0]).unwrap_err().reason(),
            RefusalReason::TooOld
        );
    }
}

#[test]
fn bad_configs_name_the_field() {
    let mut c = LinkConfig::new(LEADER, FOLLOWER);
    c.replay_window = 1000;
    let e = Sender::new(c, &LinkSecret::Plain).unwrap_err().to_string();
    assert!(e.contains("replay_window is 1000"), "{e}");
    let mut c = LinkConfig::new(LEADER, FOLLOWER);
    c.frames_per_epoch = 0;
    let e = Receiver::new(c, &LinkSecret::Plain)
        .unwrap_err()
        .to_string();
    assert!(e.contains("frames_per_epoch"), "{e}");
    let mut bad = mask(MaskVariant::PerSample);
    bad.key.amplitude = f64::NAN;
    assert!(Sender::new(LinkConfig::new(LEADER, FOLLOWER), &LinkSecret::Chaos(bad)).is_err());
}

#[test]
fn refusal_reasons_have_distinct_names() {
    let names: std::collections::BTreeSet<_> =
        RefusalReason::ALL.iter().map(|r| r.as_str()).collect();
    assert_eq!(names.len(), RefusalReason::ALL.len());
}
