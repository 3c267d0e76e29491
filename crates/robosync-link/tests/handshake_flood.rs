//! Handshakes under a flood: forged hellos, forged message 1s and forged challenges cost one
//! MAC each and change nothing; recorded and expired message 1s are refused before any
//! Diffie–Hellman; an authentic flood from the peer itself stays within the link's budget.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robosync_link::handshake::{
    HandshakeError, HandshakeMac, Initiator, InitiatorStep, Kind, LinkIdentity, Message, Responder,
    ResponderStep, CHALLENGE_BUCKET_NS, CHALLENGE_LEN, MAX_HELLOS_PER_S,
};
use robosync_link::identity::StaticKeypair;
use robosync_link::{FleetTag, NodeId};

const LEADER: NodeId = NodeId(0);
const F1: NodeId = NodeId(1);

struct Link {
    leader: StaticKeypair,
    follower: StaticKeypair,
}

impl Link {
    fn new() -> Self {
        Self {
            leader: StaticKeypair::generate().unwrap(),
            follower: StaticKeypair::generate().unwrap(),
        }
    }

    fn id(local: &StaticKeypair, remote: &StaticKeypair) -> LinkIdentity {
        LinkIdentity {
            fleet: FleetTag::from_name("paper"),
            local: local.clone(),
            remote: remote.public(),
            psk: None,
        }
    }

    fn ends(&self) -> (Responder, Initiator) {
        (
            Responder::new(Self::id(&self.leader, &self.follower), LEADER, F1),
            Initiator::new(Self::id(&self.follower, &self.leader), F1, LEADER),
        )
    }
}

/// An attacker that sees every message on the wire but holds neither robot's key: it copies
/// headers and attempt ids, fills bodies at random and signs with keys of its own (or with
/// random bytes).
struct Forger {
    rng: ChaCha8Rng,
    /// Link MAC keys from a key pair of the attacker's own and the real peer's public key.
    own: HandshakeMac,
}

impl Forger {
    fn new(link: &Link) -> Self {
        let mine = StaticKeypair::generate().unwrap();
        Self {
            rng: ChaCha8Rng::seed_from_u64(7),
            own: HandshakeMac::new(&Link::id(&mine, &link.leader), F1, LEADER, true),
        }
    }

    fn message(&mut self, kind: Kind, from: NodeId, to: NodeId, attempt: u64) -> Message {
        let len = match kind {
            Kind::Hello => 0,
            Kind::Challenge => CHALLENGE_LEN,
            Kind::Init => 80,
            Kind::Response => 48,
            Kind::Confirm => 16,
            Kind::Announce => 0,
        };
        let body: Vec<u8> = (0..len).map(|_| self.rng.random()).collect();
        let msg = Message::unsigned(kind, from, to, attempt, body);
        if self.rng.random::<bool>() {
            self.own.sign(msg)
        } else {
            Message {
                mac: self.rng.random(),
                ..msg
            }
        }
    }

    /// A forged hello or message 1 for the leader, with a random or a copied attempt id;
    /// through the wire encoding, as a node would receive it.
    fn forged_for_leader(&mut self, copied_attempt: u64) -> Message {
        let attempt = if self.rng.random::<bool>() {
            copied_attempt
        } else {
            self.rng.random()
        };
        let kind = if self.rng.random::<bool>() {
            Kind::Hello
        } else {
            Kind::Init
        };
        let m = self.message(kind, F1, LEADER, attempt);
        Message::decode(&m.encode()).unwrap()
    }
}

fn send(step: ResponderStep) -> Message {
    match step {
        ResponderStep::Send(m) => m,
        other => panic!("expected a message to send, got {other:?}"),
    }
}

fn init_send(step: InitiatorStep) -> Message {
    match step {
        InitiatorStep::Send(m) => m,
        other => panic!("expected a message to send, got {other:?}"),
    }
}

#[test]
fn a_flood_of_forged_hellos_and_message_1s_stores_nothing_and_computes_no_noise() {
    let link = Link::new();
    let (mut resp, mut init) = link.ends();
    let mut forger = Forger::new(&link);
    let mut flood = |resp: &mut Responder, attempt: u64, n: usize| {
        for _ in 0..n {
            let m = forger.forged_for_leader(attempt);
            assert_eq!(
                resp.on_message(&m, 0).unwrap_err(),
                HandshakeError::Authentication
            );
        }
        assert_eq!(resp.held(), 0, "a forged message left state behind");
    };
    flood(&mut resp, 0, 25_000);
    let hello = init.poll(0).unwrap().unwrap();
    flood(&mut resp, hello.attempt, 25_000);
    let challenge = send(resp.on_message(&hello, 0).unwrap());
    let held_after_hello = resp.held();
    let msg1 = init_send(init.on_message(&challenge, 0).unwrap());
    for _ in 0..25_000 {
        let m = forger.forged_for_leader(hello.attempt);
        assert!(resp.on_message(&m, 0).is_err());
    }
    assert_eq!(resp.held(), held_after_hello);
    assert_eq!(
        resp.counters().noise_states,
        0,
        "a forgery built a Noise state"
    );
    let msg2 = send(resp.on_message(&msg1, 0).unwrap());
    for _ in 0..25_000 {
        let m = forger.forged_for_leader(hello.attempt);
        assert!(resp.on_message(&m, 0).is_err());
    }
    let InitiatorStep::Established { confirm, keys } = init.on_message(&msg2, 0).unwrap() else {
        panic!("the genuine handshake did not complete")
    };
    let ResponderStep::Established(k) = resp.on_message(&confirm, 0).unwrap() else {
        panic!("the leader did not take the confirmation")
    };
    assert_eq!(k.id, keys.id);
    let c = resp.counters();
    assert_eq!(c.forged, 100_000);
    assert_eq!(c.refused, 100_000);
    assert_eq!(c.completed, 1);
    assert_eq!(
        c.noise_states, 1,
        "Noise work for the genuine message 1 only"
    );
    assert_eq!(c.throttled, 0);
    // What it holds: the genuine attempt answered and its challenge used.
    assert_eq!(resp.held(), 2);
}

#[test]
fn forged_challenges_racing_the_real_one_are_ignored() {
    let link = Link::new();
    let (mut resp, mut init) = link.ends();
    let mut forger = Forger::new(&link);
    let hello = init.poll(0).unwrap().unwrap();
    // The attempt id is on the wire: the forger answers first, a thousand times.
    for _ in 0..1_000 {
        let m = forger.message(Kind::Challenge, LEADER, F1, hello.attempt);
        assert_eq!(
            init.on_message(&m, 0).unwrap_err(),
            HandshakeError::Authentication
        );
        let m = forger.message(Kind::Response, LEADER, F1, hello.attempt);
        assert!(init.on_message(&m, 0).is_err());
    }
    assert_eq!(init.forged, 2_000);
    let challenge = send(resp.on_message(&hello, 0).unwrap());
    let msg1 = init_send(init.on_message(&challenge, 0).unwrap());
    // Forged responses racing message 2 are ignored too.
    for _ in 0..1_000 {
        let m = forger.message(Kind::Response, LEADER, F1, hello.attempt);
        assert!(init.on_message(&m, 0).is_err());
    }
    let msg2 = send(resp.on_message(&msg1, 0).unwrap());
    assert!(matches!(
        init.on_message(&msg2, 0).unwrap(),
        InitiatorStep::Established { .. }
    ));
    assert_eq!(init.forged, 3_000);
}

/// Hello, challenge and message 1 of one genuine attempt at monotonic time `at_ns`.
fn message_1(resp: &mut Responder, init: &mut Initiator, at_ns: u64) -> Message {
    init.restart();
    let hello = init.poll(at_ns).unwrap().unwrap();
    let challenge = send(resp.on_message(&hello, at_ns).unwrap());
    init_send(init.on_message(&challenge, at_ns).unwrap())
}

#[test]
fn a_replayed_message_1_is_refused_before_any_diffie_hellman() {
    let link = Link::new();
    let (mut resp, mut init) = link.ends();
    let msg1 = message_1(&mut resp, &mut init, 0);
    send(resp.on_message(&msg1, 0).unwrap());
    assert_eq!(resp.counters().noise_states, 1);
    for at_ns in [0, 1, CHALLENGE_BUCKET_NS, 2 * CHALLENGE_BUCKET_NS - 1] {
        assert_eq!(
            resp.on_message(&msg1, at_ns).unwrap_err(),
            HandshakeError::StaleChallenge,
            "replayed at {at_ns} ns"
        );
    }
    // After its bucket expired it is refused as well, now because the challenge is stale.
    assert_eq!(
        resp.on_message(&msg1, 2 * CHALLENGE_BUCKET_NS).unwrap_err(),
        HandshakeError::StaleChallenge
    );
    assert_eq!(resp.counters().noise_states, 1, "a replay cost Noise work");
    assert_eq!(
        resp.held(),
        3,
        "its attempt, its used challenge, its pending session"
    );
}

#[test]
fn a_message_1_with_a_challenge_of_an_expired_bucket_is_refused() {
    let link = Link::new();
    // A challenge made at the end of bucket 0 is good until the end of bucket 1 …
    let (mut resp, mut init) = link.ends();
    let late = CHALLENGE_BUCKET_NS - 1;
    let msg1 = message_1(&mut resp, &mut init, late);
    assert!(matches!(
        resp.on_message(&msg1, 2 * CHALLENGE_BUCKET_NS - 1).unwrap(),
        ResponderStep::Send(_)
    ));
    // … and refused from bucket 2 on, without a Noise state.
    let (mut resp, mut init) = link.ends();
    let msg1 = message_1(&mut resp, &mut init, 0);
    for at_ns in [2 * CHALLENGE_BUCKET_NS, 10 * CHALLENGE_BUCKET_NS] {
        assert_eq!(
            resp.on_message(&msg1, at_ns).unwrap_err(),
            HandshakeError::StaleChallenge
        );
    }
    assert_eq!(resp.counters().noise_states, 0);
    // A challenge "from the future" (the responder's clock does not go back) is no better.
    let (mut resp, mut init) = link.ends();
    let msg1 = message_1(&mut resp, &mut init, 4 * CHALLENGE_BUCKET_NS);
    assert_eq!(
        resp.on_message(&msg1, 0).unwrap_err(),
        HandshakeError::StaleChallenge
    );
}

#[test]
fn the_peer_itself_floods_within_the_link_s_budget() {
    let link = Link::new();
    let (mut resp, mut init) = link.ends();
    // A compromised follower holds the link MAC keys: its messages are authentic.
    let peer = init.mac().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut answered = 0u32;
    for _ in 0..10_000 {
        let hello = peer.sign(Message::unsigned(
            Kind::Hello,
            F1,
            LEADER,
            rng.random(),
            Vec::new(),
        ));
        if resp.on_message(&hello, 0).is_ok() {
            answered += 1;
        }
        let junk: Vec<u8> = (0..80).map(|_| rng.random()).collect();
        let init1 = peer.sign(Message::unsigned(
            Kind::Init,
            F1,
            LEADER,
            rng.random(),
            junk,
        ));
        assert_eq!(
            resp.on_message(&init1, 0).unwrap_err(),
            HandshakeError::StaleChallenge
        );
    }
    assert_eq!(answered, MAX_HELLOS_PER_S, "hellos answered in one second");
    let c = resp.counters();
    assert_eq!(c.throttled, 10_000 - u64::from(MAX_HELLOS_PER_S));
    assert_eq!(c.noise_states, 0);
    assert!(resp.held() <= 2 * MAX_HELLOS_PER_S as usize);
    // The same attempt is answered once per bucket however often it comes.
    let hello = init.poll(1_000_000_000).unwrap().unwrap();
    assert!(resp.on_message(&hello, 1_000_000_000).is_ok());
    assert_eq!(
        resp.on_message(&hello, 1_000_000_001).unwrap_err(),
        HandshakeError::Throttled
    );
    // A second later the genuine follower is answered again.
    let msg1 = message_1(&mut resp, &mut init, CHALLENGE_BUCKET_NS);
    assert!(resp.on_message(&msg1, CHALLENGE_BUCKET_NS).is_ok());
}
