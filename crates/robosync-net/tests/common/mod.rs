//! Helpers shared by the node tests.
// Each test binary uses a subset of these helpers.
#![allow(dead_code, clippy::unwrap_used)]

use robosync_link::identity::{Roster, StaticKeypair};
use robosync_link::PresharedKey;
use robosync_net::{
    run_node_with, Lockstep, LockstepClock, MemoryBus, NodeConfig, NodeRecord, SessionIdentity,
};
use robosync_scenario::{Mode, SafetyConfig, Scenario};
use std::sync::atomic::AtomicBool;

/// VmRSS of this test process, bytes (Linux; `None` elsewhere).
pub fn rss_bytes() -> Option<u64> {
    robosync_net::proc::vm_rss_bytes(std::process::id())
}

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

/// Robot `robot`'s configuration in fleet `test` in mode `cipher`: [`session_config`] with
/// the key pairs and roster of `keys` (from [`keys`]) in the session modes, [`psk_config`]
/// otherwise.
pub fn mode_config(
    cipher: Mode,
    robot: usize,
    time_scale: f64,
    origin_unix_ns: u64,
    duration_s: f64,
    keys: &(Vec<StaticKeypair>, Roster),
) -> NodeConfig {
    let (kps, roster) = keys;
    match cipher.is_session() {
        true => session_config(
            robot,
            "test",
            time_scale,
            origin_unix_ns,
            duration_s,
            kps,
            roster,
        ),
        false => psk_config(robot, time_scale, origin_unix_ns, duration_s),
    }
}

/// The paper's leader at the origin, its follower 0.5 m behind it and a second follower
/// (`follower2`) 0.6 m to its right, with `[safety]`, in mode `cipher`.
pub fn safe_three_robots(cipher: Mode) -> Scenario {
    let mut s = Scenario::paper();
    s.robots[1].x_m = -0.5;
    let mut f2 = s.robots[1].clone();
    f2.id = "follower2".into();
    f2.x_m = 0.0;
    f2.y_m = -0.6;
    s.robots.push(f2);
    s.link.cipher = cipher;
    s.safety = Some(SafetyConfig::default());
    s
}

/// The wall reading at which every lockstep run of the tests starts, ns since the Unix
/// epoch (2026-01-01T00:00:00Z).
pub const T0_NS: u64 = 1_767_225_600_000_000_000;

/// A lockstep run starting at [`T0_NS`].
pub fn lockstep() -> Lockstep {
    Lockstep::new(T0_NS)
}

/// A job of [`on_lockstep`]: what one participant does with its clock.
pub type Job<'a, R> = Box<dyn FnOnce(&LockstepClock) -> R + Send + 'a>;

/// Runs `jobs` as threads, each a participant of one lockstep run (numbered in the order of
/// `jobs`) with its own clock; their results in that order.
pub fn on_lockstep<'a, R: Send>(ls: &Lockstep, jobs: Vec<Job<'a, R>>) -> Vec<R> {
    let clocks: Vec<LockstepClock> = jobs.iter().map(|_| ls.participant()).collect();
    std::thread::scope(|scope| {
        let hs: Vec<_> = jobs
            .into_iter()
            .zip(clocks)
            .map(|(job, clock)| scope.spawn(move || job(&clock)))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

/// Runs the nodes of `robots` of `s` on one in-memory bus and one lockstep clock (the others
/// never start), their shared origin `lead_ns` after the start, each with
/// `config_of(robot, origin)`; their records in the order of `robots`. The same call gives
/// the same records on any machine.
pub fn run_on_bus(
    s: &Scenario,
    robots: &[usize],
    lead_ns: u64,
    config_of: impl Fn(usize, u64) -> NodeConfig + Sync,
) -> Vec<NodeRecord> {
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let origin = T0_NS + lead_ns;
    let (bus, stop, config_of) = (&bus, &stop, &config_of);
    let jobs = robots
        .iter()
        .map(|&i| {
            Box::new(move |clock: &LockstepClock| {
                run_node_with(s, &config_of(i, origin), bus, clock, stop, |_| {}).unwrap()
            }) as Job<'_, NodeRecord>
        })
        .collect();
    on_lockstep(&lockstep(), jobs)
}

/// Runs one node per configuration of `configs` on `bus` and one lockstep clock (numbered in
/// the order of `configs`); their records in that order.
pub fn run_configs(s: &Scenario, configs: &[NodeConfig], bus: &MemoryBus) -> Vec<NodeRecord> {
    let stop = AtomicBool::new(false);
    let stop = &stop;
    let jobs = configs
        .iter()
        .map(|c| {
            Box::new(move |clock: &LockstepClock| {
                run_node_with(s, c, bus, clock, stop, |_| {}).unwrap()
            }) as Job<'_, NodeRecord>
        })
        .collect();
    on_lockstep(&lockstep(), jobs)
}

/// Series and counters of two runs' records, which a deterministic run repeats exactly
/// (latency samples included: they are read on the simulated clock).
pub fn assert_same_records(a: &[NodeRecord], b: &[NodeRecord]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(
            x.stats, y.stats,
            "{}: counters differ between two runs",
            x.id
        );
        assert_eq!(
            x.series, y.series,
            "{}: series differ between two runs",
            x.id
        );
        assert_eq!(x.latency, y.latency, "{}: latencies differ", x.id);
        assert_eq!(x.received_x, y.received_x, "{}: received x differ", x.id);
    }
}
