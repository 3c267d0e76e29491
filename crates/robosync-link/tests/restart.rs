//! A sender that restarts in a newer epoch: receivers with `accept_restarts` follow it,
//! nonces never repeat across the starts, and nothing of the old start is accepted again.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::frame::{decode, KeyEpoch};
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Refusal, Sender,
};

fn config(epoch: u32, accept_restarts: bool) -> LinkConfig {
    let mut c = LinkConfig::new(NodeId(0), NodeId(1));
    c.initial_epoch = KeyEpoch(epoch);
    c.accept_restarts = accept_restarts;
    c
}

fn state(x: f64) -> LeaderState {
    LeaderState {
        position: [x, -x],
        velocity: [0.1, 0.2],
        acceleration: None,
    }
}

fn frames(secret: &LinkSecret, epoch: u32, n: u64) -> Vec<Vec<u8>> {
    let mut tx = Sender::new(config(epoch, false), secret).unwrap();
    (0..n)
        .map(|k| tx.seal(&state(k as f64 * 0.01), k).unwrap())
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
fn a_receiver_follows_a_restarted_sender_and_refuses_the_old_start() {
    for secret in secrets() {
        let first = frames(&secret, 1_700_000_000, 20);
        let second = frames(&secret, 1_700_000_007, 20);
        let mut rx = Receiver::new(config(0, true), &secret).unwrap();
        for (k, f) in first.iter().enumerate() {
            let a = rx.open(f).unwrap();
            assert!((a.state.position[0] - k as f64 * 0.01).abs() < 1e-9);
        }
        // The restarted sender counts from 0 again, in its new epoch.
        for (k, f) in second.iter().enumerate() {
            let a = rx.open(f).unwrap();
            assert_eq!(a.header.epoch, KeyEpoch(1_700_000_007));
            assert!(
                (a.state.position[0] - k as f64 * 0.01).abs() < 1e-9,
                "{secret:?}"
            );
        }
        for f in &first {
            assert!(matches!(rx.open(f), Err(Refusal::WrongEpoch { .. })));
        }
        for f in &second {
            assert!(rx.open(f).is_err(), "a replay of the new start is refused");
        }
        // Two starts never share an (epoch, sequence) pair, hence never a nonce.
        let ids = |fs: &[Vec<u8>]| -> Vec<(u32, u64)> {
            fs.iter()
                .map(|f| {
                    let h = decode(f).unwrap().header;
                    (h.epoch.0, h.sequence)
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
    let mut rx = Receiver::new(config(0, true), &secret).unwrap();
    for f in &good[..5] {
        rx.open(f).unwrap();
    }
    for f in &forged {
        assert!(matches!(rx.open(f), Err(Refusal::Authentication)));
    }
    assert_eq!(rx.epoch(), KeyEpoch(500));
    for f in &good[5..] {
        rx.open(f).unwrap();
    }
}

#[test]
fn without_accept_restarts_a_far_epoch_is_refused_as_before() {
    for secret in secrets() {
        let f = frames(&secret, 1_000, 1);
        let mut rx = Receiver::new(config(0, false), &secret).unwrap();
        assert!(matches!(rx.open(&f[0]), Err(Refusal::WrongEpoch { .. })));
    }
}
