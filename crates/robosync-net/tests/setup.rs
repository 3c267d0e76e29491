//! A node's setup from its request: the default endpoints of leader and follower (tcp, and
//! tls with TLS), the access control on by default with TLS, keys loaded for the modes that
//! need them, and every mistake a [`SetupError`] that names it.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_link::generate_key_file;
use robosync_net::pki::{node_files, with_loopback, write_pki};
use robosync_net::setup::{resolve, NodeRequest, SetupError, DEFAULT_ENDPOINT};
use robosync_scenario::Scenario;

fn request(follower: Option<&str>) -> NodeRequest {
    NodeRequest {
        follower: follower.map(String::from),
        time_scale: 1.0,
        ..Default::default()
    }
}

#[test]
fn without_endpoints_the_leader_listens_and_a_follower_connects_on_the_default() {
    let s = Scenario::paper();
    let leader = resolve(&s, &request(None), 7).unwrap();
    assert_eq!(leader.name, "leader");
    assert!(!leader.follower);
    assert_eq!(leader.zenoh.listen, [DEFAULT_ENDPOINT]);
    assert!(leader.zenoh.connect.is_empty());
    assert_eq!(leader.config.robot, s.leader_index());
    assert_eq!(
        leader.config.origin_unix_ns, 7,
        "now when no origin is given"
    );
    assert_eq!(leader.config.fleet, s.name);
    assert_eq!(leader.config.duration_s, s.duration_s);
    assert_eq!(leader.access_control(), None);
    let follower = resolve(&s, &request(Some("follower")), 7).unwrap();
    assert!(follower.follower);
    assert_eq!(follower.zenoh.connect, [DEFAULT_ENDPOINT]);
    assert!(follower.zenoh.listen.is_empty());
    assert_eq!(
        follower.ros2_keys, None,
        "ROS 2 mode is off in the paper scenario"
    );
    // Given endpoints replace the default; so does a Zenoh configuration file.
    let mut r = request(Some("follower"));
    r.connect = vec!["tcp/127.0.0.1:9000".into()];
    r.origin_unix_ns = Some(42);
    r.fleet = Some("lab".into());
    let own = resolve(&s, &r, 7).unwrap();
    assert_eq!(own.zenoh.connect, ["tcp/127.0.0.1:9000"]);
    assert_eq!(
        (own.config.origin_unix_ns, own.config.fleet.as_str()),
        (42, "lab")
    );
    let mut r = request(None);
    r.zenoh_config = Some("zenoh.json5".into());
    let own = resolve(&s, &r, 7).unwrap();
    assert!(own.zenoh.listen.is_empty() && own.zenoh.connect.is_empty());
}

#[test]
fn with_tls_the_default_endpoint_is_tls_and_access_control_is_on_unless_turned_off() {
    let dir = tempfile::tempdir().unwrap();
    let ids = ["leader".to_string(), "follower".to_string()];
    write_pki(dir.path(), &ids, &with_loopback(&[]), 1).unwrap();
    let s = Scenario::paper();
    let mut r = request(Some("follower"));
    r.tls = Some(node_files(dir.path(), "follower"));
    let on = resolve(&s, &r, 0).unwrap();
    assert_eq!(on.zenoh.connect, ["tls/127.0.0.1:7447"]);
    assert_eq!(on.access_control(), Some(true));
    let acl = on
        .zenoh
        .security
        .as_ref()
        .unwrap()
        .access_control
        .as_ref()
        .unwrap();
    assert_eq!(acl["default_permission"], "deny", "{acl}");
    r.no_acl = true;
    assert_eq!(resolve(&s, &r, 0).unwrap().access_control(), Some(false));
}

#[test]
fn mistakes_are_setup_errors_that_name_them() {
    let s = Scenario::paper();
    let e = resolve(&s, &request(Some("leader")), 0).unwrap_err();
    assert!(matches!(e, SetupError::LeaderAsFollower(_)), "{e}");
    assert!(e.to_string().contains("robosync leader"), "{e}");
    let e = resolve(&s, &request(Some("nobody")), 0).unwrap_err();
    assert!(matches!(e, SetupError::Robot(_)), "{e}");
    assert!(
        e.to_string().contains("follower"),
        "names the robots there are: {e}"
    );
    let mut r = request(None);
    r.psk = Some("/nonexistent/fleet.key".into());
    let e = resolve(&s, &r, 0).unwrap_err();
    assert!(matches!(e, SetupError::KeyFile(_)), "{e}");
    let mut r = request(None);
    r.identity = Some((
        "/nonexistent/roster.toml".into(),
        "/nonexistent/leader.key".into(),
    ));
    assert!(matches!(
        resolve(&s, &r, 0).unwrap_err(),
        SetupError::Identity(_)
    ));
}

#[test]
fn a_pre_shared_key_file_is_loaded_into_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fleet.key");
    generate_key_file(&path).unwrap();
    let mut r = request(None);
    r.psk = Some(path);
    assert!(resolve(&Scenario::paper(), &r, 0)
        .unwrap()
        .config
        .psk
        .is_some());
}

#[test]
fn a_ros2_follower_gets_its_robots_keys() {
    let mut s = Scenario::paper();
    s.ros2.enabled = true;
    let f = resolve(&s, &request(Some("follower")), 0).unwrap();
    let (cmd, odom) = f.ros2_keys.unwrap();
    assert!(cmd.ends_with("cmd_vel"), "{cmd}");
    assert!(odom.ends_with("odometry/filtered"), "{odom}");
    assert_eq!(
        resolve(&s, &request(None), 0).unwrap().ros2_keys,
        None,
        "the leader drives no robot"
    );
}

#[test]
fn in_client_mode_every_node_connects_to_its_router_and_admits_it() {
    use robosync_net::setup::{resolve_router, RouterRequest};
    use robosync_net::ZenohMode;
    let dir = tempfile::tempdir().unwrap();
    let ids = [
        "leader".to_string(),
        "follower".to_string(),
        "router".to_string(),
    ];
    write_pki(dir.path(), &ids, &with_loopback(&[]), 1).unwrap();
    let s = Scenario::paper();
    let mut r = request(None);
    r.mode = ZenohMode::Client;
    let leader = resolve(&s, &r, 0).unwrap();
    assert_eq!(leader.zenoh.mode, ZenohMode::Client);
    assert_eq!(
        leader.zenoh.connect,
        [DEFAULT_ENDPOINT],
        "a client leader connects too"
    );
    assert!(leader.zenoh.listen.is_empty());
    r.tls = Some(node_files(dir.path(), "leader"));
    let acl = resolve(&s, &r, 0)
        .unwrap()
        .zenoh
        .security
        .unwrap()
        .access_control
        .unwrap();
    let subjects = acl["subjects"].to_string();
    assert!(
        subjects.contains("\"router\""),
        "the router is admitted: {subjects}"
    );
    r.listen = vec!["tls/127.0.0.1:7000".into()];
    assert!(matches!(
        resolve(&s, &r, 0).unwrap_err(),
        SetupError::Mode(_)
    ));
    let mut r = request(None);
    r.mode = ZenohMode::Router;
    assert!(matches!(
        resolve(&s, &r, 0).unwrap_err(),
        SetupError::Mode(_)
    ));
    // The router: router mode on the default endpoint (tls with TLS), the fleet's rules.
    let (fleet, o) = resolve_router(&s, &RouterRequest::default()).unwrap();
    assert_eq!((fleet.as_str(), o.mode), ("paper", ZenohMode::Router));
    assert_eq!(o.listen, [DEFAULT_ENDPOINT]);
    let (_, o) = resolve_router(
        &s,
        &RouterRequest {
            tls: Some(node_files(dir.path(), "router")),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(o.listen, ["tls/127.0.0.1:7447"]);
    let acl = o.security.unwrap().access_control.unwrap();
    assert_eq!(acl["default_permission"], "deny");
}
