//! A sender that restarts: every start is a new stream with a random id, receivers follow
//! it, nonces never repeat across the starts, and (authenticated modes) nothing of the old
//! start is accepted again.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::frame::decode;
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Refusal, Sender,
};

fn config() -> LinkConfig {
    LinkConfig::new(NodeId(0), NodeId(1)).in_fleet("paper")
}

fn state(x: f64) -> LeaderState {
    LeaderState {
        position: [x, -x],
        velocity: [0.1, 0.2],
        acceleration: None,
    }
}

/// `n` frames of one start of the sender, time-stamped from `t0`.
fn frames(secret: &LinkSecret, t0: u64, n: u64) -> Vec<Vec<u8>> {
    let mut tx = Sender::new(config(), secret).unwrap();
    (0..n)
        .map(|k| tx.seal(&state(k as f64 * 0.01), t0 + k).unwrap())
        .collect()
}

fn secrets() -> Vec<LinkSecret> {
    let psk = PresharedKey::from_bytes([3; 32]);
    let mask = ChaosMask {
        key: ChaosKey::paper(),
        variant: MaskVariant::PerSample,
    };
    vec![
        LinkSecret::Plain,
        LinkSecret::Chaos(mask),
        LinkSecret::Aead(psk.clone()),
        LinkSecret::ChaosAead { mask, psk },
    ]
}

#[test]
fn a_receiver_follows_a_restarted_sender() {
    for secret in secrets() {
        let first = frames(&secret, 1_000, 20);
        let second = frames(&secret, 2_000, 20);
        let mut rx = Receiver::new(config(), &secret).unwrap();
        for (k, f) in first.iter().enumerate() {
            let a = rx.open(f).unwrap();
            assert!((a.state.position[0] - k as f64 * 0.01).abs() < 1e-9);
        }
        // The restarted sender counts from 0 again, in a new stream.
        for (k, f) in second.iter().enumerate() {
            let a = rx.open(f).unwrap();
            assert!(
                (a.state.position[0] - k as f64 * 0.01).abs() < 1e-9,
                "{secret:?}"
            );
        }
        if secret.mode().is_authenticated() {
            for f in &first {
                assert!(matches!(rx.open(f), Err(Refusal::StaleStream { .. })));
            }
        }
        for f in &second {
            assert!(rx.open(f).is_err(), "a replay of the new start is refused");
        }
        // Two starts never share a (stream, sequence) pair, hence never a key and nonce.
        let ids = |fs: &[Vec<u8>]| -> Vec<(u64, u64)> {
            fs.iter()
                .map(|f| {
                    let h = decode(f).unwrap().header;
                    (h.stream.0, h.sequence)
                })
                .collect()
        };
        let (a, b) = (ids(&first), ids(&second));
        assert!(a.iter().all(|x| !b.contains(x)));
    }
}

#[test]
fn a_forged_restart_is_refused_and_changes_nothing() {
    let psk = PresharedKey::from_bytes([3; 32]);
    let secret = LinkSecret::Aead(psk);
    let good = frames(&secret, 500, 10);
    let forged = frames(&LinkSecret::Aead(PresharedKey::from_bytes([4; 32])), 900, 3);
    let mut rx = Receiver::new(config(), &secret).unwrap();
    for f in &good[..5] {
        rx.open(f).unwrap();
    }
    let before = rx.streams();
    for f in &forged {
        assert!(matches!(rx.open(f), Err(Refusal::Authentication)));
    }
    assert_eq!(rx.streams(), before);
    for f in &good[5..] {
        rx.open(f).unwrap();
    }
}
