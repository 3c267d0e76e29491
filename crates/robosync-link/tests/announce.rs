//! A restarted leader's announcement: followed at once by a follower that waits for it, and
//! worth nothing to anyone who forges or replays it.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_link::handshake::{
    run_in_memory, HandshakeError, HandshakeMac, Initiator, InitiatorStep, Kind, LinkIdentity,
    Message, Responder, ANNOUNCE_FOR_NS, ANNOUNCE_MEMORY, ANNOUNCE_MIN_GAP_NS, ANNOUNCE_PERIOD_NS,
};
use robosync_link::identity::StaticKeypair;
use robosync_link::{FleetTag, NodeId};

const LEADER: NodeId = NodeId(0);
const F1: NodeId = NodeId(1);
const MS: u64 = 1_000_000;

struct Keys {
    leader: StaticKeypair,
    follower: StaticKeypair,
}

impl Keys {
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

    /// A (re)started leader's responder.
    fn responder(&self) -> Responder {
        Responder::new(Self::id(&self.leader, &self.follower), LEADER, F1)
    }

    fn initiator(&self) -> Initiator {
        Initiator::new(Self::id(&self.follower, &self.leader), F1, LEADER)
    }
}

fn kind_of(step: &InitiatorStep) -> Option<Kind> {
    match step {
        InitiatorStep::Send(m) => Some(m.kind),
        _ => None,
    }
}

#[test]
fn a_restarted_leader_announces_every_period_until_a_session_then_stops() {
    let keys = Keys::new();
    let mut r = keys.responder();
    let first = r.announce(0).unwrap().expect("announces at its first poll");
    assert_eq!(first.kind, Kind::Announce);
    assert_eq!(first.encode().len(), 40);
    assert!(r.announce(ANNOUNCE_PERIOD_NS - 1).unwrap().is_none());
    let second = r.announce(ANNOUNCE_PERIOD_NS).unwrap().unwrap();
    assert_eq!(second.attempt, first.attempt, "one start id per start");
    let mut sent = 2;
    let mut t = ANNOUNCE_PERIOD_NS;
    while t <= ANNOUNCE_FOR_NS + 10 * ANNOUNCE_PERIOD_NS {
        t += MS;
        sent += usize::from(r.announce(t).unwrap().is_some());
    }
    let bound = (ANNOUNCE_FOR_NS / ANNOUNCE_PERIOD_NS) as usize + 1;
    assert!(sent <= bound, "{sent} announcements, at most {bound}");
    assert!(sent >= bound - 1, "{sent} announcements");
    // Another start draws another id; a completed handshake ends the announcements.
    let mut r2 = keys.responder();
    let other = r2.announce(0).unwrap().unwrap();
    assert_ne!(other.attempt, first.attempt);
    let mut i = keys.initiator();
    run_in_memory(&mut i, &mut r2, MS).unwrap();
    assert!(r2.announce(ANNOUNCE_PERIOD_NS * 2).unwrap().is_none());
}

#[test]
fn a_waiting_follower_follows_an_announcement_at_once_and_the_handshake_completes() {
    let keys = Keys::new();
    let mut i = keys.initiator();
    // The follower has been waiting: its retries backed off to 1.6 s.
    let mut now = 0;
    let mut hellos = 0;
    while now < 3_000 * MS {
        if i.poll(now).unwrap().is_some() {
            hellos += 1;
        }
        now += MS;
    }
    assert_eq!(hellos, 5, "retries at 0, 0.1, 0.3, 0.7, 1.5 s");
    let mut r = keys.responder();
    let ann = r.announce(now).unwrap().unwrap();
    let step = i.on_message(&ann, now).unwrap();
    let InitiatorStep::Send(hello) = step else {
        panic!("the announcement was not followed")
    };
    assert_eq!(hello.kind, Kind::Hello);
    assert_eq!(i.announcements_followed, 1);
    // The rest of the handshake, at the same instant.
    let robosync_link::handshake::ResponderStep::Send(challenge) =
        r.on_message(&hello, now).unwrap()
    else {
        panic!("no challenge")
    };
    let InitiatorStep::Send(init) = i.on_message(&challenge, now).unwrap() else {
        panic!("no message 1")
    };
    let robosync_link::handshake::ResponderStep::Send(response) = r.on_message(&init, now).unwrap()
    else {
        panic!("no message 2")
    };
    let InitiatorStep::Established { confirm, .. } = i.on_message(&response, now).unwrap() else {
        panic!("no session")
    };
    assert!(matches!(
        r.on_message(&confirm, now).unwrap(),
        robosync_link::handshake::ResponderStep::Established(_)
    ));
    // The same start's next announcements change nothing.
    let again = keys.responder().announce(now).unwrap().unwrap();
    assert!(matches!(
        i.on_message(&again, now + MS).unwrap(),
        InitiatorStep::Ignored
    ));
}

#[test]
fn a_replayed_announcement_costs_a_tracking_follower_nothing_and_a_forged_one_a_mac() {
    let keys = Keys::new();
    let mut i = keys.initiator();
    let mut r = keys.responder();
    // An announcement recorded from an earlier start of the leader.
    let recorded = keys.responder().announce(0).unwrap().unwrap().encode();
    run_in_memory(&mut i, &mut r, MS).unwrap();
    let (sent, attempt_before) = (i.sent, i.established_at_ns());
    for k in 0..1000u64 {
        let m = Message::decode(&recorded).unwrap();
        assert!(matches!(
            i.on_message(&m, 2 * MS + k * MS).unwrap(),
            InitiatorStep::Ignored
        ));
    }
    assert_eq!(i.sent, sent, "no message sent for a replay");
    assert_eq!(
        i.established_at_ns(),
        attempt_before,
        "the session is untouched"
    );
    assert!(i.established());
    assert_eq!(i.announcements_ignored, 1000);
    // Forged: signed by someone else, or with the follower's own sending key (a reflection).
    let stranger = StaticKeypair::generate().unwrap();
    let forger = HandshakeMac::new(&Keys::id(&stranger, &keys.follower), F1, LEADER, false);
    let own = HandshakeMac::new(&Keys::id(&keys.follower, &keys.leader), F1, LEADER, true);
    for mac in [forger, own] {
        let m = mac.sign(Message::unsigned(Kind::Announce, LEADER, F1, 7, Vec::new()));
        assert_eq!(
            i.on_message(&m, 3000 * MS).unwrap_err(),
            HandshakeError::Authentication
        );
    }
    assert_eq!(i.forged, 2);
    assert_eq!(i.sent, sent);
}

#[test]
fn a_waiting_follower_follows_each_start_once_and_at_most_one_per_gap() {
    let keys = Keys::new();
    let mut i = keys.initiator();
    i.poll(0).unwrap();
    let starts: Vec<Message> = (0..ANNOUNCE_MEMORY + 2)
        .map(|_| keys.responder().announce(0).unwrap().unwrap())
        .collect();
    let t0 = 10 * ANNOUNCE_MIN_GAP_NS;
    // Followed once; its repetitions and anything within the gap ignored.
    assert_eq!(
        kind_of(&i.on_message(&starts[0], t0).unwrap()),
        Some(Kind::Hello)
    );
    assert!(matches!(
        i.on_message(&starts[0], t0 + 5 * ANNOUNCE_MIN_GAP_NS)
            .unwrap(),
        InitiatorStep::Ignored
    ));
    assert!(matches!(
        i.on_message(&starts[1], t0 + ANNOUNCE_MIN_GAP_NS - 1)
            .unwrap(),
        InitiatorStep::Ignored
    ));
    // A flood of replays of many starts: at most one hello per gap.
    let sent_before = i.sent;
    let span = 100 * ANNOUNCE_MIN_GAP_NS;
    let mut t = t0 + ANNOUNCE_MIN_GAP_NS;
    let mut k = 0;
    while t < t0 + ANNOUNCE_MIN_GAP_NS + span {
        let _ = i.on_message(&starts[k % starts.len()], t);
        k += 1;
        t += MS;
    }
    let hellos = i.sent - sent_before;
    assert!(
        hellos <= span / ANNOUNCE_MIN_GAP_NS,
        "{hellos} hellos in {} gaps",
        span / ANNOUNCE_MIN_GAP_NS
    );
}
