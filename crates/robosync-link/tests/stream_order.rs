//! Stream order under attack: what a receiver tells the holder of the newest state about a
//! frame's stream (`Accepted::order`), against forged far-ahead frames, forged stream ids,
//! and frames of an older session or start interleaved with the newer one's.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::{
    Accepted, ChaosMask, LeaderState, LinkConfig, LinkKey, LinkSecret, NodeId, PresharedKey,
    Receiver, Refusal, Sender, SessionKeys, StreamId, StreamOrder, FOLLOW_OLDER_STREAM_AFTER,
    REJOIN_AFTER_REFUSALS,
};

fn config() -> LinkConfig {
    LinkConfig::new(NodeId(0), NodeId(1)).in_fleet("paper")
}

fn state(x: f64) -> LeaderState {
    LeaderState {
        position: [x, 0.0],
        velocity: [0.1, 0.2],
        acceleration: None,
    }
}

fn chaos() -> ChaosMask {
    ChaosMask {
        key: ChaosKey::paper(),
        variant: MaskVariant::PerSample,
    }
}

/// What a follower node holds: the newest frame by (order, sequence), as its rule says.
#[derive(Default)]
struct Holder {
    held: Option<(StreamOrder, u64)>,
    x: Option<f64>,
}

impl Holder {
    /// Offers an accepted frame; true when it replaced the held one.
    fn offer(&mut self, a: &Accepted) -> bool {
        let newer = match self.held {
            None => true,
            Some((o, q)) => a.order > o || (a.order == o && a.header.sequence > q),
        };
        if newer {
            self.held = Some((a.order, a.header.sequence));
            self.x = Some(a.state.position[0]);
        }
        newer
    }
}

/// Genuine frames `0..n` of one start (x = the sequence number), with `forged` inserted after
/// frame `at`; returns how many genuine frames after the forgery the holder did not use, and
/// the x it holds at the end.
fn genuine_frames_lost(secret: &LinkSecret, at: usize, forged: &[u8], n: u64) -> (u64, f64) {
    let mut tx = Sender::with_stream(config(), secret, StreamId(7)).unwrap();
    let genuine: Vec<Vec<u8>> = (0..n)
        .map(|k| tx.seal(&state(k as f64), 1_000 + k).unwrap())
        .collect();
    let mut rx = Receiver::new(config(), secret).unwrap();
    let mut holder = Holder::default();
    let mut lost = 0;
    for (k, f) in genuine.iter().enumerate() {
        let used = rx.open(f).is_ok_and(|a| holder.offer(&a));
        if k > at && !used {
            lost += 1;
        }
        if k == at {
            if let Ok(a) = rx.open(forged) {
                holder.offer(&a);
            }
        }
    }
    (lost, holder.x.unwrap())
}

/// A frame of stream `stream` at `sequence` sealed under `secret` (a forger's guess of it).
fn forged(secret: &LinkSecret, stream: u64, sequence: u64) -> Vec<u8> {
    let mut tx = Sender::with_stream(config(), secret, StreamId(stream)).unwrap();
    tx.resume_at(sequence);
    tx.seal(&state(-1e3), 5_000).unwrap()
}

#[test]
fn one_forged_far_ahead_frame_costs_at_most_the_restart_count_then_never_again() {
    let wrong_key = ChaosMask {
        key: ChaosKey::paper().with_perturbed_xa1(1e-3),
        ..chaos()
    };
    let n = 400;
    let cases = [
        // The real stream's id, far ahead: the stream starts over after the refusals.
        (
            "plain +2^63",
            LinkSecret::Plain,
            forged(&LinkSecret::Plain, 7, 100 + (1 << 63)),
        ),
        (
            "chaos +60000",
            LinkSecret::Chaos(chaos()),
            forged(&LinkSecret::Chaos(wrong_key), 7, 100 + 60_000),
        ),
        // A stream id of its own: the real stream takes over again.
        (
            "plain, new stream id",
            LinkSecret::Plain,
            forged(&LinkSecret::Plain, 99, 1 << 63),
        ),
        (
            "chaos, new stream id",
            LinkSecret::Chaos(chaos()),
            forged(&LinkSecret::Chaos(wrong_key), 99, 60_000),
        ),
    ];
    for (name, secret, forgery) in cases {
        let (lost, x) = genuine_frames_lost(&secret, 100, &forgery, n);
        eprintln!("{name}: {lost} genuine frames lost after one forged frame");
        let bound = u64::from(REJOIN_AFTER_REFUSALS.max(FOLLOW_OLDER_STREAM_AFTER));
        assert!(lost <= bound, "{name}: {lost} frames lost");
        assert!(lost > 0, "{name}: the forgery was accepted once");
        // The holder ends on the real sender's newest frame.
        assert_eq!(x, (n - 1) as f64, "{name}");
    }
}

#[test]
fn a_receiver_started_over_gives_a_higher_order() {
    let mut tx = Sender::with_stream(config(), &LinkSecret::Plain, StreamId(7)).unwrap();
    let mut rx = Receiver::new(config(), &LinkSecret::Plain).unwrap();
    let first = rx.open(&tx.seal(&state(0.0), 1).unwrap()).unwrap();
    assert_eq!(first.order, StreamOrder(1));
    rx.open(&forged(&LinkSecret::Plain, 7, u64::MAX - 1))
        .unwrap();
    for _ in 0..REJOIN_AFTER_REFUSALS {
        assert!(rx.open(&tx.seal(&state(0.0), 1).unwrap()).is_err());
    }
    let again = rx.open(&tx.seal(&state(0.0), 1).unwrap()).unwrap();
    assert!(again.order > first.order, "{again:?}");
    assert_eq!(rx.newest_order(), again.order);
}

/// Two session keys with distinct ids.
fn session(id: u64) -> SessionKeys {
    SessionKeys::new(StreamId(id), LinkKey::from_bytes([id as u8; 32]))
}

fn session_sender(keys: &SessionKeys) -> Sender {
    let mut tx = Sender::new(config(), &LinkSecret::Session).unwrap();
    tx.install_session(keys, REJECT_AFTER_FRAMES);
    tx
}

#[test]
fn the_previous_session_ends_at_the_first_frame_of_the_new_one() {
    for secret in [LinkSecret::Session, LinkSecret::ChaosSession(chaos())] {
        let (a, b) = (session(11), session(22));
        let mk = |keys: &SessionKeys| {
            let mut tx = Sender::new(config(), &secret).unwrap();
            tx.install_session(keys, REJECT_AFTER_FRAMES);
            tx
        };
        let (mut tx_a, mut tx_b) = (mk(&a), mk(&b));
        let mut rx = Receiver::new(config(), &secret).unwrap();
        rx.install_session(&a);
        let mut holder = Holder::default();
        // Frames of A, some held back by an on-path relay.
        let held_back: Vec<Vec<u8>> = (0..40)
            .map(|k| tx_a.seal(&state(k as f64), k).unwrap())
            .collect();
        for f in &held_back[..10] {
            assert!(holder.offer(&rx.open(f).unwrap()));
        }
        // A rekey: B is installed; until B's first frame A's frames are still the newest.
        rx.install_session(&b);
        let order_a = holder.held.unwrap().0;
        assert!(holder.offer(&rx.open(&held_back[10]).unwrap()));
        // B's first frame: a newer order, and A is over.
        let first_b = rx.open(&tx_b.seal(&state(100.0), 100).unwrap()).unwrap();
        assert!(first_b.order > order_a);
        assert!(holder.offer(&first_b));
        assert_eq!(rx.current_session(), Some(b.id));
        assert_eq!(rx.streams(), vec![b.id]);
        // The relay interleaves A's held frames after each of B's: all refused.
        for (k, f) in held_back[11..].iter().enumerate() {
            assert!(
                matches!(rx.open(f), Err(Refusal::UnknownSession { .. })),
                "{secret:?}"
            );
            let fb = tx_b.seal(&state(101.0 + k as f64), 101).unwrap();
            assert!(holder.offer(&rx.open(&fb).unwrap()));
            assert!(holder.x.unwrap() >= 100.0, "the reference went back");
        }
    }
}

#[test]
fn frames_of_an_older_session_never_outrank_a_newer_one() {
    // The receiver kept A (B installed, A's grace not over) and both open: the order says
    // which is newer whatever the sequence numbers.
    let (a, b) = (session(1), session(2));
    let (mut tx_a, mut tx_b) = (session_sender(&a), session_sender(&b));
    let mut rx = Receiver::new(config(), &LinkSecret::Session).unwrap();
    rx.install_session(&a);
    let oa = rx.open(&tx_a.seal(&state(0.0), 0).unwrap()).unwrap().order;
    rx.install_session(&b);
    for _ in 0..500 {
        tx_a.seal(&state(0.0), 0).unwrap();
    }
    let late_a = rx.open(&tx_a.seal(&state(0.0), 0).unwrap()).unwrap();
    assert_eq!(late_a.order, oa);
    assert!(late_a.header.sequence > 500);
    let ob = rx.open(&tx_b.seal(&state(1.0), 0).unwrap()).unwrap().order;
    assert!(ob > oa);
    assert_eq!(rx.newest_order(), ob);
    // Dropping every session and installing again still counts on.
    rx.drop_sessions();
    let c = session(3);
    rx.install_session(&c);
    let oc = rx
        .open(&session_sender(&c).seal(&state(2.0), 0).unwrap())
        .unwrap()
        .order;
    assert!(oc > ob);
}

#[test]
fn a_newer_pre_shared_key_start_outranks_the_older_and_its_frames_are_refused() {
    for secret in [
        LinkSecret::Aead(PresharedKey::from_bytes([5; 32])),
        LinkSecret::ChaosAead {
            mask: chaos(),
            psk: PresharedKey::from_bytes([5; 32]),
        },
    ] {
        let mut old = Sender::new(config(), &secret).unwrap();
        let mut new = Sender::new(config(), &secret).unwrap();
        let old_frames: Vec<Vec<u8>> = (0..30)
            .map(|k| old.seal(&state(k as f64), 1_000 + k).unwrap())
            .collect();
        let mut rx = Receiver::new(config(), &secret).unwrap();
        let mut holder = Holder::default();
        for f in &old_frames[..10] {
            assert!(holder.offer(&rx.open(f).unwrap()));
        }
        let first_new = rx.open(&new.seal(&state(100.0), 2_000).unwrap()).unwrap();
        assert!(holder.offer(&first_new));
        for (k, f) in old_frames[10..].iter().enumerate() {
            assert!(
                matches!(rx.open(f), Err(Refusal::StaleStream { .. })),
                "{secret:?}"
            );
            let fresh = new
                .seal(&state(101.0 + k as f64), 2_001 + k as u64)
                .unwrap();
            let a = rx.open(&fresh).unwrap();
            assert_eq!(a.order, first_new.order);
            assert!(holder.offer(&a));
        }
        assert!(holder.x.unwrap() >= 100.0);
    }
}

#[test]
fn an_old_unauthenticated_stream_interleaved_with_a_newer_one_never_wins() {
    for secret in [LinkSecret::Plain, LinkSecret::Chaos(chaos())] {
        let mut old = Sender::with_stream(config(), &secret, StreamId(1)).unwrap();
        let mut new = Sender::with_stream(config(), &secret, StreamId(2)).unwrap();
        let mut rx = Receiver::new(config(), &secret).unwrap();
        let mut holder = Holder::default();
        for k in 0..20 {
            holder.offer(&rx.open(&old.seal(&state(k as f64), k).unwrap()).unwrap());
        }
        // The restarted sender's new stream, each frame followed by a frame of the old one
        // (an old recording, or a relay) with ever higher sequence numbers.
        for k in 0..1_000u64 {
            let a = rx
                .open(&new.seal(&state(100.0 + k as f64), k).unwrap())
                .unwrap();
            assert!(holder.offer(&a), "{secret:?}: frame {k} of the new stream");
            if let Ok(a) = rx.open(&old.seal(&state(-1.0), k).unwrap()) {
                assert!(!holder.offer(&a), "{secret:?}: the old stream won at {k}");
            }
        }
    }
}
