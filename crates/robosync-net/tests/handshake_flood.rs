//! A leader and a follower in the session mode on the in-memory bus while an unauthenticated
//! participant floods the follower → leader handshake key with forged hellos and forged
//! message 1s; every node a thread on one lockstep clock (simulated time), so the run is the
//! same on any machine.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::{on_lockstep, Job, T0_NS};
use robosync_link::handshake::{HandshakeMac, Kind, LinkIdentity, Message};
use robosync_link::identity::{Roster, StaticKeypair};
use robosync_link::{FleetTag, NodeId};
use robosync_net::{hs_key, run_node_with, Clock, LockstepClock, MemoryBus, NodeRecord, Transport};
use robosync_scenario::{Mode, Scenario};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Forged hellos and forged message 1s, each, per flood period.
const PER_PERIOD: usize = 2_000;
/// The flooder publishes every 10 ms of simulated time.
const PERIOD: Duration = Duration::from_millis(10);
const DURATION_S: f64 = 1.0;

/// SplitMix64: the forger's bytes (any would do; these are the same in every run).
struct Draw(u64);

impl Draw {
    fn u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.u64() as u8).collect()
    }
}

/// What an attacker without either robot's key sends: hellos with random MACs and message 1s
/// signed under link MAC keys of its own key pair, every one with a fresh attempt id.
fn forgeries(leader: &StaticKeypair) -> Vec<Vec<u8>> {
    let mine = StaticKeypair::generate().unwrap();
    let own = HandshakeMac::new(
        &LinkIdentity {
            fleet: FleetTag::from_name("test"),
            local: mine,
            remote: leader.public(),
            psk: None,
        },
        NodeId(1),
        NodeId(0),
        true,
    );
    let mut rng = Draw(11);
    let mut out = Vec::with_capacity(2 * PER_PERIOD);
    for _ in 0..PER_PERIOD {
        let hello = Message {
            mac: rng.bytes(16).try_into().unwrap(),
            ..Message::unsigned(Kind::Hello, NodeId(1), NodeId(0), rng.u64(), Vec::new())
        };
        out.push(hello.encode());
        let body = rng.bytes(80);
        let init = own.sign(Message::unsigned(
            Kind::Init,
            NodeId(1),
            NodeId(0),
            rng.u64(),
            body,
        ));
        out.push(init.encode());
    }
    out
}

/// The leader's and the follower's records, with the flooder running when `flood` is true;
/// and the number of forged messages published.
fn run(
    s: &Scenario,
    (kps, roster): (&[StaticKeypair], &Roster),
    flood: bool,
) -> (NodeRecord, NodeRecord, u64) {
    let bus = MemoryBus::new();
    let origin = T0_NS + 100_000_000;
    let (leader_done, never) = (AtomicBool::new(false), AtomicBool::new(false));
    let forged = forgeries(&kps[0]);
    let (bus, leader_done, never, forged) = (&bus, &leader_done, &never, &forged);
    let node = move |robot: usize| {
        Box::new(move |clock: &LockstepClock| {
            let c = common::session_config(robot, "test", 1.0, origin, DURATION_S, kps, roster);
            let r = run_node_with(s, &c, bus, clock, never, |_| {}).unwrap();
            if robot == 0 {
                leader_done.store(true, Ordering::Relaxed);
            }
            (Some(r), 0u64)
        }) as Job<'_, (Option<NodeRecord>, u64)>
    };
    let mut jobs = vec![node(0), node(1)];
    if flood {
        jobs.push(Box::new(move |clock: &LockstepClock| {
            let p = bus
                .publisher(&hs_key("test", "follower", "leader"))
                .unwrap();
            let mut sent = 0u64;
            let mut m = forged.clone();
            while !leader_done.load(Ordering::Relaxed) {
                for bytes in &mut m {
                    // A new attempt id for every message: nothing to deduplicate.
                    bytes[16..24].copy_from_slice(&sent.to_le_bytes());
                    p.put(bytes).unwrap();
                    sent += 1;
                }
                clock.sleep(PERIOD);
            }
            (None, sent)
        }));
    }
    let mut out = on_lockstep(&common::lockstep(), jobs);
    let sent = out.get(2).map_or(0, |o| o.1);
    let follower = out[1].0.take().unwrap();
    let leader = out[0].0.take().unwrap();
    (leader, follower, sent)
}

#[test]
fn a_forged_handshake_flood_neither_delays_the_session_nor_costs_frames() {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::Session;
    let (kps, roster) = common::keys(&s, "test");
    let (_, quiet, _) = run(&s, (&kps, &roster), false);
    let (leader, follower, sent) = run(&s, (&kps, &roster), true);
    let first = follower.latency.recent.first().map(|l| l.t_s).unwrap();
    let quiet_first = quiet.latency.recent.first().map(|l| l.t_s).unwrap();
    println!(
        "{sent} forged messages; leader: {} handshakes, {} refused; follower: first frame at \
         {first:.3} s ({quiet_first:.3} s without the flood), {} frames accepted ({} without)",
        leader.stats.handshakes_completed,
        leader.stats.handshakes_refused,
        follower.stats.frames_accepted,
        quiet.stats.frames_accepted,
    );
    assert!(sent >= 80 * 2 * PER_PERIOD as u64, "the flood ran: {sent}");
    assert_eq!(
        follower.stats.handshakes_completed, 1,
        "{:?}",
        follower.stats
    );
    assert!(first < 0.2, "first frame at {first} s");
    assert!(
        follower.stats.frames_accepted * 10 >= quiet.stats.frames_accepted * 9,
        "{} frames accepted under the flood, {} without",
        follower.stats.frames_accepted,
        quiet.stats.frames_accepted
    );
    assert_eq!(leader.stats.handshakes_completed, 1);
    // Every forged message that reached the leader was refused, on arrival.
    assert!(
        leader.stats.handshakes_refused + 2 * PER_PERIOD as u64 >= sent
            && leader.stats.handshakes_refused <= sent,
        "{} refused of {sent}",
        leader.stats.handshakes_refused
    );
    assert_eq!(leader.stats.missed_deadlines, 0, "{:?}", leader.stats);
}
