//! Helpers shared by the node tests.
// Each test binary uses a subset of these helpers.
#![allow(dead_code, clippy::unwrap_used)]

use robosync_link::identity::{Roster, StaticKeypair};
use robosync_link::PresharedKey;
use robosync_net::{run_node, unix_ns, MemoryBus, NodeConfig, NodeRecord, SessionIdentity};
use robosync_scenario::Scenario;
use std::sync::atomic::AtomicBool;

/// A free TCP port on 127.0.0.1 (the OS picks it; the listener is closed again).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A fresh key pair per robot of `s`, and the roster of fleet `fleet` naming them.
pub fn keys(s: &Scenario, fleet: &str) -> (Vec<StaticKeypair>, Roster) {
    let kps: Vec<StaticKeypair> = s
        .robots
        .iter()
        .map(|_| StaticKeypair::generate().unwrap())
        .collect();
    let roster = Roster {
        fleet: fleet.into(),
        robots: s
            .robots
            .iter()
            .zip(&kps)
            .map(|(r, k)| (r.id.clone(), k.public()))
            .collect(),
    };
    (kps, roster)
}

/// The session-mode configuration of robot `robot` in fleet `fleet`: its own key pair from
/// `kps`, the roster, no pre-shared secret.
pub fn session_config(
    robot: usize,
    fleet: &str,
    time_scale: f64,
    origin_unix_ns: u64,
    duration_s: f64,
    kps: &[StaticKeypair],
    roster: &Roster,
) -> NodeConfig {
    NodeConfig {
        robot,
        fleet: fleet.into(),
        time_scale,
        origin_unix_ns,
        duration_s,
        psk: None,
        identity: Some(SessionIdentity {
            keypair: kps[robot].clone(),
            roster: roster.clone(),
        }),
    }
}

/// The pre-shared-key configuration of robot `robot` in fleet `test` (the secret `[9; 32]`).
pub fn psk_config(
    robot: usize,
    time_scale: f64,
    origin_unix_ns: u64,
    duration_s: f64,
) -> NodeConfig {
    NodeConfig {
        robot,
        fleet: "test".into(),
        time_scale,
        origin_unix_ns,
        duration_s,
        psk: Some(PresharedKey::from_bytes([9; 32])),
        identity: None,
    }
}

/// Runs the nodes of `robots` of `s` as threads on one in-memory bus (the others never start),
/// their shared origin `lead_ns` from now, each with `config_of(robot, origin)`; their records
/// in the order of `robots`.
pub fn run_on_bus(
    s: &Scenario,
    robots: &[usize],
    lead_ns: u64,
    config_of: impl Fn(usize, u64) -> NodeConfig + Sync,
) -> Vec<NodeRecord> {
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let origin = unix_ns() + lead_ns;
    std::thread::scope(|scope| {
        let hs: Vec<_> = robots
            .iter()
            .map(|&i| {
                let (bus, stop, config_of) = (&bus, &stop, &config_of);
                scope.spawn(move || run_node(s, &config_of(i, origin), bus, stop, |_| {}).unwrap())
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}
