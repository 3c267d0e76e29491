//! Sessions and starts, as a user's robots live them: leaders that start twice in one
//! second, followers that restart, compromised siblings, late joiners and forged frames.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use std::collections::HashSet;

use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::frame::{decode, Header, HEADER_LEN};
use robosync_link::handshake::{
    run_in_memory, HandshakeError, Initiator, InitiatorStep, Kind, LinkIdentity, Message,
    Responder, ResponderStep, REJECT_AFTER_FRAMES,
};
use robosync_link::identity::StaticKeypair;
use robosync_link::{
    ChaosMask, FleetTag, KeyEpoch, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey,
    Receiver, Refusal, Sender, SessionKeys, StreamId,
};

const LEADER: NodeId = NodeId(0);
const F1: NodeId = NodeId(1);
const F2: NodeId = NodeId(2);

fn state(i: u64) -> LeaderState {
    LeaderState {
        position: [0.3 * (i % 7) as f64, 0.0],
        velocity: [0.1, 0.2],
        acceleration: None,
    }
}

struct Fleet {
    fleet: FleetTag,
    leader: StaticKeypair,
    f1: StaticKeypair,
    f2: StaticKeypair,
}

impl Fleet {
    fn new() -> Self {
        Self {
            fleet: FleetTag::from_name("paper"),
            leader: StaticKeypair::generate().unwrap(),
            f1: StaticKeypair::generate().unwrap(),
            f2: StaticKeypair::generate().unwrap(),
        }
    }

    fn id(&self, local: &StaticKeypair, remote: &StaticKeypair) -> LinkIdentity {
        LinkIdentity {
            fleet: self.fleet,
            local: local.clone(),
            remote: remote.public(),
            psk: None,
        }
    }

    /// The leader's responder and a follower's initiator for the link leader → `f`.
    fn ends(&self, f: NodeId, fk: &StaticKeypair) -> (Responder, Initiator) {
        (
            Responder::new(self.id(&self.leader, fk), LEADER, f),
            Initiator::new(self.id(fk, &self.leader), f, LEADER),
        )
    }
}

fn session_pair(keys: &SessionKeys, to: NodeId) -> (Sender, Receiver) {
    let c = LinkConfig::new(LEADER, to).in_fleet("paper");
    let mut tx = Sender::new(c, &LinkSecret::Session).unwrap();
    let mut rx = Receiver::new(c, &LinkSecret::Session).unwrap();
    tx.install_session(keys, REJECT_AFTER_FRAMES);
    rx.install_session(keys);
    (tx, rx)
}

/// The (key, nonce) of a sealed frame, as the bytes that determine the ChaCha20 keystream.
fn key_nonce(key: &[u8; 32], frame: &[u8]) -> ([u8; 32], Header) {
    let h = decode(frame).unwrap().header;
    (*key, h)
}

#[test]
fn two_leader_starts_in_one_second_never_repeat_a_key_and_nonce() {
    let fleet = Fleet::new();
    // Same clock reading for both starts: the time stamp is the same in every frame.
    let clock_ns = 1_700_000_000_000_000_000u64;
    let mut seen: HashSet<([u8; 32], [u8; 12])> = HashSet::new();
    let mut first_start_frames: Vec<Vec<u8>> = Vec::new();
    for start in 0..2 {
        // A fresh leader process: new responder (no memory), same static key, same clock.
        let (mut resp, mut init) = fleet.ends(F1, &fleet.f1);
        let keys = run_in_memory(&mut init, &mut resp, 0).unwrap();
        let (mut tx, mut rx) = session_pair(&keys, F1);
        for i in 0..200 {
            let frame = tx.seal(&state(i), clock_ns).unwrap();
            let (k, h) = key_nonce(keys.key().as_bytes(), &frame);
            let mut nonce = [0u8; 12];
            nonce[4..].copy_from_slice(&h.sequence.to_le_bytes());
            assert!(
                seen.insert((k, nonce)),
                "start {start} frame {i} repeats a (key, nonce)"
            );
            assert_eq!(rx.open(&frame).unwrap().state, state(i));
            if start == 0 {
                first_start_frames.push(frame);
            } else {
                // Same plaintext, same sequence, same time stamp: the ciphertexts differ
                // in every payload byte position's keystream (no XOR of plaintexts leaks).
                let a = &first_start_frames[i as usize][HEADER_LEN..HEADER_LEN + 32];
                let b = &frame[HEADER_LEN..HEADER_LEN + 32];
                assert_ne!(a, b);
            }
        }
    }
    assert_eq!(seen.len(), 400);

    // The pre-shared-key mode: two starts draw different stream ids, hence different keys.
    let psk = PresharedKey::from_bytes([9; 32]);
    let c = LinkConfig::new(LEADER, F1).in_fleet("paper");
    let mut a = Sender::new(c, &LinkSecret::Aead(psk.clone())).unwrap();
    let mut b = Sender::new(c, &LinkSecret::Aead(psk)).unwrap();
    assert_ne!(a.stream(), b.stream());
    let fa = a.seal(&state(0), clock_ns).unwrap();
    let fb = b.seal(&state(0), clock_ns).unwrap();
    assert_eq!(
        decode(&fa).unwrap().header.sequence,
        decode(&fb).unwrap().header.sequence
    );
    assert_ne!(fa[HEADER_LEN..], fb[HEADER_LEN..]);
}

#[test]
fn frames_recorded_before_a_follower_restart_are_refused_after_it() {
    let fleet = Fleet::new();
    let (mut resp, mut init) = fleet.ends(F1, &fleet.f1);
    let keys = run_in_memory(&mut init, &mut resp, 0).unwrap();
    let (mut tx, mut rx) = session_pair(&keys, F1);
    let recorded: Vec<Vec<u8>> = (0..300).map(|i| tx.seal(&state(i), i).unwrap()).collect();
    for f in &recorded {
        rx.open(f).unwrap();
    }
    // The follower restarts: a new process with an empty receiver and a new handshake.
    let mut init2 = Initiator::new(fleet.id(&fleet.f1, &fleet.leader), F1, LEADER);
    let keys2 = run_in_memory(&mut init2, &mut resp, 0).unwrap();
    assert_ne!(keys2.id, keys.id);
    let c = LinkConfig::new(LEADER, F1).in_fleet("paper");
    let mut rx2 = Receiver::new(c, &LinkSecret::Session).unwrap();
    rx2.install_session(&keys2);
    let mut refused = 0;
    for f in &recorded {
        match rx2.open(f) {
            Err(Refusal::UnknownSession { .. }) => refused += 1,
            other => panic!("a recorded frame got {other:?}"),
        }
    }
    assert_eq!(refused, recorded.len());
    // Re-stamped with the new session id, they fail authentication.
    for f in recorded.iter().take(50) {
        let mut g = f.clone();
        g[16..24].copy_from_slice(&keys2.id.0.to_le_bytes());
        assert_eq!(rx2.open(&g), Err(Refusal::Authentication));
    }
    // The live leader's new session works.
    tx.install_session(&keys2, REJECT_AFTER_FRAMES);
    let live = tx.seal(&state(1), 1).unwrap();
    assert_eq!(rx2.open(&live).unwrap().state, state(1));
}

#[test]
fn a_recorded_handshake_cannot_be_replayed() {
    let fleet = Fleet::new();
    let (mut resp, mut init) = fleet.ends(F1, &fleet.f1);
    // Run the handshake by hand, recording every initiator message.
    let hello = init.poll(0).unwrap().unwrap();
    let ResponderStep::Send(challenge) = resp.on_message(&hello, 0).unwrap() else {
        panic!()
    };
    let InitiatorStep::Send(msg1) = init.on_message(&challenge, 0).unwrap() else {
        panic!()
    };
    let ResponderStep::Send(msg2) = resp.on_message(&msg1, 0).unwrap() else {
        panic!()
    };
    let InitiatorStep::Established { confirm, .. } = init.on_message(&msg2, 0).unwrap() else {
        panic!()
    };
    assert!(matches!(
        resp.on_message(&confirm, 0).unwrap(),
        ResponderStep::Established(_)
    ));
    // Replayed to the same leader: the hello's attempt was answered in this bucket already,
    // and message 1 carries a used challenge.
    assert_eq!(
        resp.on_message(&hello, 0).unwrap_err(),
        HandshakeError::Throttled
    );
    assert_eq!(
        resp.on_message(&msg1, 0).unwrap_err(),
        HandshakeError::StaleChallenge
    );
    assert!(resp.on_message(&confirm, 0).is_err());
    // Replayed later to the same leader and to a restarted leader (new responder, new
    // challenge secret).
    for (r, now_ns) in [
        (&mut resp, 2_000_000_000),
        (
            &mut Responder::new(fleet.id(&fleet.leader, &fleet.f1), LEADER, F1),
            0,
        ),
    ] {
        // A replayed hello only earns a fresh challenge (harmless) …
        assert!(matches!(
            r.on_message(&hello, now_ns).unwrap(),
            ResponderStep::Send(_)
        ));
        // … message 1 carries a used or foreign challenge …
        assert_eq!(
            r.on_message(&msg1, now_ns).unwrap_err(),
            HandshakeError::StaleChallenge
        );
        // … and a confirmation without its handshake is nothing.
        assert!(r.on_message(&confirm, now_ns).is_err());
    }
    // Bytes survive the wire format.
    for m in [&hello, &challenge, &msg1, &msg2, &confirm] {
        assert_eq!(&Message::decode(&m.encode()).unwrap(), m);
    }
    assert_eq!(msg1.kind, Kind::Init);
}

#[test]
fn a_compromised_follower_cannot_forge_the_leaders_frames_to_a_sibling() {
    let fleet = Fleet::new();
    // f2's real session with the leader.
    let (mut resp2, mut init2) = fleet.ends(F2, &fleet.f2);
    let keys2 = run_in_memory(&mut init2, &mut resp2, 0).unwrap();
    let (mut leader_tx, mut rx2) = session_pair(&keys2, F2);
    rx2.open(&leader_tx.seal(&state(0), 0).unwrap()).unwrap();

    // f1 is stolen: the attacker holds f1's private key, f1's own session with the leader,
    // the roster (every public key) and everything on the wire.
    let (mut resp1, mut init1) = fleet.ends(F1, &fleet.f1);
    let keys1 = run_in_memory(&mut init1, &mut resp1, 0).unwrap();

    // (a) Pose as the leader in a handshake with f2: f2 expects the leader's static key.
    let fake_leader = LinkIdentity {
        fleet: fleet.fleet,
        local: fleet.f1.clone(),
        remote: fleet.f2.public(),
        psk: None,
    };
    let mut fake = Responder::new(fake_leader, LEADER, F2);
    let mut victim = Initiator::new(fleet.id(&fleet.f2, &fleet.leader), F2, LEADER);
    let err = run_in_memory(&mut victim, &mut fake, 0).unwrap_err();
    assert!(
        matches!(err, HandshakeError::Authentication),
        "the fake leader's handshake got {err:?}"
    );

    // (b) Seal frames as the leader with f1's own session keys, with f1's session id and
    // with f2's session id copied from the wire: f2 refuses every one.
    let c = LinkConfig::new(LEADER, F2).in_fleet("paper");
    let mut forger = Sender::new(c, &LinkSecret::Session).unwrap();
    forger.install_session(&keys1, REJECT_AFTER_FRAMES);
    let mut refusals = Vec::new();
    for i in 0..200u64 {
        let mut f = forger.seal(&state(i), i).unwrap();
        refusals.push(rx2.open(&f).unwrap_err());
        f[16..24].copy_from_slice(&keys2.id.0.to_le_bytes());
        refusals.push(rx2.open(&f).unwrap_err());
    }
    assert!(refusals
        .iter()
        .all(|r| matches!(r, Refusal::UnknownSession { .. } | Refusal::Authentication)));
    assert_eq!(
        refusals
            .iter()
            .filter(|r| matches!(r, Refusal::Authentication))
            .count(),
        200
    );
    // The leader's own frames still arrive.
    assert!(rx2.open(&leader_tx.seal(&state(5), 5).unwrap()).is_ok());
}

#[test]
fn a_frame_of_another_fleet_is_refused_under_the_same_secret() {
    let psk = PresharedKey::from_bytes([3; 32]);
    let a = LinkConfig::new(LEADER, F1).in_fleet("fleet-a");
    let b = LinkConfig::new(LEADER, F1).in_fleet("fleet-b");
    let mut tx_a = Sender::new(a, &LinkSecret::Aead(psk.clone())).unwrap();
    let mut tx_b = Sender::new(b, &LinkSecret::Aead(psk.clone())).unwrap();
    let mut rx_b = Receiver::new(b, &LinkSecret::Aead(psk)).unwrap();
    rx_b.open(&tx_b.seal(&state(0), 10).unwrap()).unwrap();
    for i in 0..100 {
        assert_eq!(
            rx_b.open(&tx_a.seal(&state(i), 1_000 + i).unwrap()),
            Err(Refusal::Authentication)
        );
    }
    // B's own leader is not locked out.
    assert!(rx_b.open(&tx_b.seal(&state(1), 20).unwrap()).is_ok());
}

#[test]
fn aead_follows_a_newer_start_and_refuses_recordings_of_older_ones() {
    let psk = PresharedKey::from_bytes([4; 32]);
    let c = LinkConfig::new(LEADER, F1).in_fleet("paper");
    let secret = LinkSecret::Aead(psk);
    let mut old = Sender::new(c, &secret).unwrap();
    let recorded: Vec<Vec<u8>> = (0..50)
        .map(|i| old.seal(&state(i), 100 + i).unwrap())
        .collect();
    let mut rx = Receiver::new(c, &secret).unwrap();
    rx.open(&recorded[0]).unwrap();
    let mut new = Sender::new(c, &secret).unwrap();
    rx.open(&new.seal(&state(0), 1_000).unwrap()).unwrap();
    for f in &recorded[1..] {
        assert!(matches!(rx.open(f), Err(Refusal::StaleStream { .. })));
    }
    assert!(rx.open(&new.seal(&state(1), 1_001).unwrap()).is_ok());
}

fn chaos_mask() -> ChaosMask {
    ChaosMask {
        key: ChaosKey::paper(),
        variant: MaskVariant::PerSample,
    }
}

#[test]
fn a_late_chaos_aead_follower_syncs_at_any_sequence_with_bounded_work() {
    let psk = PresharedKey::from_bytes([5; 32]);
    let mut c = LinkConfig::new(LEADER, F1).in_fleet("paper");
    c.max_sequence_jump = 1 << 10;
    let secret = LinkSecret::ChaosAead {
        mask: chaos_mask(),
        psk,
    };
    let mut tx = Sender::with_stream(c, &secret, StreamId(77)).unwrap();
    // The leader has run for 3·2¹⁰ + 500 frames before the follower starts.
    tx.resume_at(3 * 1024 + 500);
    let mut rx = Receiver::new(c, &secret).unwrap();
    let mut syncing = 0;
    let mut accepted = 0;
    for i in 0..20u64 {
        match rx.open(&tx.seal(&state(i), i).unwrap()) {
            Ok(a) => {
                assert!((a.state.position[0] - state(i).position[0]).abs() < 1e-9);
                accepted += 1;
            }
            Err(Refusal::Syncing { .. }) => {
                assert_eq!(accepted, 0, "no refusal after the first decoded frame");
                syncing += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(syncing, 3);
    assert_eq!(accepted, 17);
}

#[test]
fn no_forged_frame_locks_an_unauthenticated_follower_out() {
    for secret in [LinkSecret::Plain, LinkSecret::Chaos(chaos_mask())] {
        let c = LinkConfig::new(LEADER, F1).in_fleet("paper");
        let mut tx = Sender::with_stream(c, &secret, StreamId(1)).unwrap();
        let mut rx = Receiver::new(c, &secret).unwrap();
        for i in 0..10 {
            rx.open(&tx.seal(&state(i), i).unwrap()).unwrap();
        }
        // Forgeries: epoch u32::MAX, a far-ahead sequence in the real stream, new streams.
        // (Hand-made: a sender would iterate its own keystream that far.)
        let mut forger = Sender::with_stream(c, &secret, StreamId(1)).unwrap();
        let genuine_looking = forger.seal(&state(0), u64::MAX).unwrap();
        let mut forged = genuine_looking.clone();
        forged[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        forged[24..32].copy_from_slice(&(u64::MAX - 10).to_le_bytes());
        for _ in 0..3 {
            let _ = rx.open(&forged);
        }
        for s in 100..110u64 {
            let mut f = genuine_looking.clone();
            f[16..24].copy_from_slice(&s.to_le_bytes());
            f[24..32].copy_from_slice(&(1u64 << 40).to_le_bytes());
            let _ = rx.open(&f);
        }
        // Within REJOIN_AFTER_REFUSALS frames the real leader is heard again.
        let mut heard = None;
        for i in 10..(10 + robosync_link::REJOIN_AFTER_REFUSALS as u64 + 5) {
            if rx.open(&tx.seal(&state(i), i).unwrap()).is_ok() {
                heard = Some(i);
                break;
            }
        }
        assert!(heard.is_some(), "{:?}: locked out", secret.mode());
    }
}

#[test]
fn epochs_rotate_within_an_aead_stream() {
    let psk = PresharedKey::from_bytes([6; 32]);
    let mut c = LinkConfig::new(LEADER, F1);
    c.frames_per_epoch = 3;
    let secret = LinkSecret::Aead(psk);
    let mut tx = Sender::new(c, &secret).unwrap();
    let mut rx = Receiver::new(c, &secret).unwrap();
    for i in 0..12u64 {
        if tx.frames_left_in_epoch() == 0 {
            tx.rotate_epoch().unwrap();
        }
        let a = rx.open(&tx.seal(&state(i), i).unwrap()).unwrap();
        assert_eq!(a.header.epoch, KeyEpoch((i / 3) as u32));
    }
}
