//! Nodes over TLS on loopback (tls/127.0.0.1, ephemeral ports), with a development CA made
//! here: mutual TLS carries a run's frames, a peer without a certificate of the fleet's CA
//! gets nothing through, and with access control a follower's certificate cannot put on the
//! leader's state key. Every wait is bounded; nothing is timed.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::free_port;
use robosync_net::pki::{node_files, with_loopback, write_pki};
use robosync_net::security::{fleet_acl, Security, TlsFiles};
use robosync_net::{
    run_node, state_key, unix_ns, Inbox, NodeConfig, Transport, ZenohOptions, ZenohTransport,
};
use robosync_scenario::Scenario;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// A CA and one certificate per name (CN = name, loopback names), made by `robosync_net::pki`
/// as `robosync certs --loopback` makes them.
fn pki(dir: &Path, names: &[&str]) -> Vec<TlsFiles> {
    let ids: Vec<String> = names.iter().map(|n| n.to_string()).collect();
    write_pki(dir, &ids, &with_loopback(&[]), 1).unwrap();
    names.iter().map(|n| node_files(dir, n)).collect()
}

fn tls(files: &TlsFiles) -> Option<Security> {
    Some(Security {
        tls: Some(files.clone()),
        access_control: None,
    })
}

fn three_robots() -> Scenario {
    let mut s = Scenario::paper();
    let mut f2 = s.robots[1].clone();
    f2.id = "follower2".into();
    f2.x_m = 0.2;
    f2.y_m = -0.1;
    s.robots.push(f2);
    s
}

fn drain(inbox: &Inbox) -> Vec<Vec<u8>> {
    std::iter::from_fn(|| inbox.try_recv()).collect()
}

/// Publishes `payload` every 20 ms until `inbox` has received `want` or `limit` passed;
/// returns everything received.
fn publish_until(
    put: &dyn Fn(&[u8]),
    payload: &[u8],
    inbox: &Inbox,
    want: &[u8],
    limit: Duration,
) -> Vec<Vec<u8>> {
    let until = Instant::now() + limit;
    let mut got = Vec::new();
    while Instant::now() < until {
        put(payload);
        std::thread::sleep(Duration::from_millis(20));
        got.extend(drain(inbox));
        if got.iter().any(|m| m == want) {
            break;
        }
    }
    got
}

#[test]
fn a_leader_and_a_follower_with_mutual_tls_exchange_frames() {
    let dir = tempfile::tempdir().unwrap();
    let files = pki(dir.path(), &["leader", "follower"]);
    let s = Scenario::paper();
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let follower = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        security: tls(&files[1]),
        ..Default::default()
    })
    .unwrap();
    let leader = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep],
        security: tls(&files[0]),
        ..Default::default()
    })
    .unwrap();
    let stop = AtomicBool::new(false);
    let origin = unix_ns() + 1_000_000_000;
    let config = |robot| NodeConfig {
        robot,
        fleet: "tls".into(),
        time_scale: 10.0,
        origin_unix_ns: origin,
        duration_s: 4.0,
        psk: None,
        identity: None,
    };
    let (l, f) = std::thread::scope(|scope| {
        let l = scope.spawn(|| run_node(&s, &config(0), &leader, &stop, |_| {}).unwrap());
        let f = scope.spawn(|| run_node(&s, &config(1), &follower, &stop, |_| {}).unwrap());
        (l.join().unwrap(), f.join().unwrap())
    });
    println!(
        "mTLS: leader sent {} frames, follower accepted {}",
        l.stats.frames_sent, f.stats.frames_accepted
    );
    assert!(l.stats.frames_sent > 100, "{:?}", l.stats);
    assert!(f.stats.frames_accepted > 100, "{:?}", f.stats);
    assert_eq!(f.stats.frames_accepted_twice, 0);
    assert!(f.stats.frames_refused.is_empty(), "{:?}", f.stats);
    let _ = leader.close();
    let _ = follower.close();
}

#[test]
fn a_peer_without_a_certificate_of_the_fleet_ca_gets_nothing_through() {
    let dir = tempfile::tempdir().unwrap();
    let fleet = pki(&dir.path().join("fleet"), &["leader", "follower"]);
    let other = pki(&dir.path().join("other"), &["leader"]);
    let key = state_key("tls", "leader", "follower");
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let follower = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        security: tls(&fleet[1]),
        ..Default::default()
    })
    .unwrap();
    let inbox = follower.subscribe(&key).unwrap();
    // 1. A certificate named "leader" but signed by another CA.
    let forged = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep.clone()],
        security: tls(&other[0]),
        ..Default::default()
    })
    .unwrap();
    // 2. TLS that trusts the fleet's CA but presents no certificate of its own.
    let anon_config = dir.path().join("anonymous.json5");
    std::fs::write(
        &anon_config,
        format!(
            "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {:?} }} }} }} }}",
            fleet[0].ca.display().to_string()
        ),
    )
    .unwrap();
    let anonymous = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep.clone()],
        config_file: Some(anon_config),
        ..Default::default()
    })
    .unwrap();
    // 3. The real leader, so that we know the follower is reachable and subscribed.
    let leader = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep],
        security: tls(&fleet[0]),
        ..Default::default()
    })
    .unwrap();
    let (p_forged, p_anon, p_leader) = (
        forged.publisher(&key).unwrap(),
        anonymous.publisher(&key).unwrap(),
        leader.publisher(&key).unwrap(),
    );
    let put_all = |_: &[u8]| {
        p_forged.put(b"other-ca").unwrap();
        p_anon.put(b"no-cert").unwrap();
        p_leader.put(b"genuine").unwrap();
    };
    let got = publish_until(&put_all, b"", &inbox, b"genuine", Duration::from_secs(15));
    assert!(
        got.iter().any(|m| m == b"genuine"),
        "the genuine leader never got through"
    );
    // Keep publishing a while longer: the impostors have had every chance to connect.
    for _ in 0..50 {
        put_all(b"");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    let mut all = got;
    all.extend(drain(&inbox));
    let genuine = all.iter().filter(|m| m.as_slice() == b"genuine").count();
    let impostor = all.len() - genuine;
    println!("no valid client certificate: {genuine} genuine messages arrived, {impostor} from impostors");
    assert_eq!(impostor, 0, "{all:?}");
    for t in [forged, anonymous, leader, follower] {
        let _ = t.close();
    }
}

/// The follower listens with the fleet's access control; the leader and follower2 connect
/// with their certificates, and both put on the leader's state key for the follower.
/// Returns (genuine, forged) message counts at the follower.
fn forge_on_the_leader_key(acl: bool) -> (usize, usize) {
    let dir = tempfile::tempdir().unwrap();
    let files = pki(dir.path(), &["leader", "follower", "follower2"]);
    let s = three_robots();
    let security = |f: &TlsFiles| {
        Some(Security {
            tls: Some(f.clone()),
            access_control: acl.then(|| fleet_acl(&s, "tls").unwrap()),
        })
    };
    let key = state_key("tls", "leader", "follower");
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let follower = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        security: security(&files[1]),
        ..Default::default()
    })
    .unwrap();
    let inbox = follower.subscribe(&key).unwrap();
    // follower2 runs without access control of its own: an attacker holding its key.
    let follower2 = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep.clone()],
        security: tls(&files[2]),
        ..Default::default()
    })
    .unwrap();
    let leader = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep],
        security: security(&files[0]),
        ..Default::default()
    })
    .unwrap();
    let (p_forged, p_leader) = (
        follower2.publisher(&key).unwrap(),
        leader.publisher(&key).unwrap(),
    );
    let put_both = |_: &[u8]| {
        p_forged.put(b"forged").unwrap();
        p_leader.put(b"genuine").unwrap();
    };
    let mut all = publish_until(&put_both, b"", &inbox, b"genuine", Duration::from_secs(15));
    for _ in 0..50 {
        put_both(b"");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    all.extend(drain(&inbox));
    let genuine = all.iter().filter(|m| m.as_slice() == b"genuine").count();
    for t in [follower2, leader, follower] {
        let _ = t.close();
    }
    (genuine, all.len() - genuine)
}

#[test]
fn with_access_control_a_follower_certificate_cannot_put_on_the_leader_state_key() {
    // Without access control the forgery arrives (so the test can see it) ...
    let (genuine, forged) = forge_on_the_leader_key(false);
    println!("without ACL: {genuine} genuine, {forged} forged messages arrived");
    assert!(genuine > 0);
    assert!(forged > 0, "the control run saw no forged message");
    // ... with the fleet's ACL it does not, and the leader's messages still do.
    let (genuine, forged) = forge_on_the_leader_key(true);
    println!("with ACL: {genuine} genuine, {forged} forged messages arrived");
    assert!(genuine > 0, "the ACL blocked the leader");
    assert_eq!(forged, 0);
}
