//! Helpers shared by the node tests.
// Each test binary uses a subset of these helpers.
#![allow(dead_code, clippy::unwrap_used)]

use robosync_link::identity::{Roster, StaticKeypair};
use robosync_net::{NodeConfig, SessionIdentity};
use robosync_scenario::Scenario;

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
