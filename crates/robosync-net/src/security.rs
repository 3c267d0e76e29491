//! Transport security of a Zenoh session: TLS or mutual TLS with certificate files, and
//! Zenoh access control (ACL) generated from a fleet.
//!
//! **TLS.** [`TlsFiles`] names a certificate authority, this node's certificate and its
//! private key (PEM). [`apply`] writes them into the Zenoh configuration as the listening
//! *and* the connecting identity (`transport/link/tls/listen_certificate`,
//! `connect_certificate`, …), turns on mutual authentication (`enable_mtls`): a listener
//! accepts only a peer whose certificate the CA signed, and a connector accepts only a
//! listener whose certificate the CA signed and whose name matches the endpoint
//! (`verify_name_on_connect`). Every endpoint must then be a `tls/…` one, and only the `tls`
//! protocol is enabled, so a misconfigured node cannot fall back to plain TCP.
//!
//! **Access control.** Zenoh 1.x filters messages per transport and per *subject*; a subject
//! is matched by the common name (CN) of the certificate its TLS link presented
//! (`cert_common_names`), by network interface, user name, link protocol or Zenoh id. The
//! rules name message kinds (`put`, `declare_subscriber`, …), directions (`ingress`,
//! `egress`) and key expressions. [`fleet_acl`] writes one configuration for a whole fleet,
//! with `default_permission: "deny"` and one subject per robot (its id is its certificate's
//! CN):
//!
//! * robot `R` may **put** (ingress) only on the keys it sends: `robosync/F/R/state/X` for
//!   each robot `X` that listens to it in the coupling graph, `robosync/F/R/hs/X` for each
//!   graph neighbour `X` (either direction: the handshake of a secure session), and in ROS 2
//!   mode `<namespace of R>/cmd_vel` for the follower that drives that robot; with
//!   `[safety]` its own pose under any cell, `robosync/F/cell/*/*/pose/R`;
//! * robot `R` may **declare a subscriber** (ingress), and be sent puts (egress), only on the
//!   keys it receives (`robosync/F/S/state/R`, `robosync/F/S/hs/R`, its own
//!   `odometry/filtered`, with `[safety]` every robot's pose under any cell,
//!   `robosync/F/cell/*/*/pose/*`);
//! * a node tells `R` about its own subscribers (egress `declare_subscriber`) only on keys
//!   that `R` may put on, and with `[safety]` on the cells' subscriptions
//!   `robosync/F/cell/*/*/pose/*` (without them `R` would not know where its pose is wanted).
//!
//! A stranger's certificate is not a subject, so it puts nothing; a robot of the fleet may put
//! a pose only on keys that end in its own id, and a receiver refuses a pose whose sender is
//! not a robot of the scenario or (session modes) whose signature is not that robot's.
//!
//! In ROS 2 mode each robot's bridge (zenoh-bridge-ros2dds, or `robosync ros2 robot`) is a
//! subject too, CN `<robot id>-bridge` ([`bridge_subject`]): it may put the robot's
//! `odometry/filtered` and subscribe to its `cmd_vel`, nothing else. Every node enforces the
//! rules on what reaches it, so a certificate of the fleet cannot inject frames under
//! another robot's key, and a peer whose CN is not in the fleet gets nothing through.
//!
//! Design choice: the rules follow the transport's keys exactly (no `**`), so what a robot
//! may do is what the scenario says it does; a changed graph needs a regenerated ACL, which
//! the nodes do themselves when started with `--acl` (see the CLI).

use crate::keyexpr::{cell_pose_key, state_key};
use crate::transport::TransportError;
use crate::zenoh_config::insert;
use robosync_scenario::Scenario;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::path::PathBuf;

/// The certificate files of one node (PEM).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlsFiles {
    /// The certificate authority that signed every node's certificate.
    pub ca: PathBuf,
    /// This node's certificate (its common name is its subject in access control).
    pub cert: PathBuf,
    /// This node's private key.
    pub key: PathBuf,
}

/// What [`apply`] adds to a Zenoh configuration.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Security {
    /// TLS with mutual authentication, when set.
    pub tls: Option<TlsFiles>,
    /// The `access_control` section (as written by [`fleet_acl`]), when set.
    pub access_control: Option<Value>,
}

/// Why an access-control configuration could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AclError {
    /// The scenario's graph is invalid.
    #[error(transparent)]
    Scenario(Box<robosync_scenario::ScenarioError>),
    /// A name cannot be a chunk of a key expression.
    #[error("{what} {value:?} cannot be used in a key expression; use letters, digits, '-', '_' and '.' only")]
    BadName {
        /// Which name.
        what: &'static str,
        /// The value.
        value: String,
    },
    /// The ROS namespace is not a ROS name.
    #[error("ros2.namespace: {0}")]
    RosName(#[from] robosync_ros::NameError),
    /// Two followers would drive the same robot, so `cmd_vel` could not be tied to one.
    #[error("robots {first:?} and {second:?} both drive the robot on {key:?}; give each follower its own ROS namespace, e.g. --set 'ros2.namespace=\"/{{id}}\"'")]
    SharedRobot {
        /// One follower.
        first: String,
        /// The other.
        second: String,
        /// Their common `cmd_vel` key.
        key: String,
    },
}

/// The handshake key on which `sender` talks to `receiver`:
/// `robosync/<fleet>/<sender>/hs/<receiver>`.
pub fn handshake_key(fleet: &str, sender: &str, receiver: &str) -> String {
    format!("robosync/{fleet}/{sender}/hs/{receiver}")
}

/// The access-control subject (and certificate common name) of the bridge of robot `id` in
/// ROS 2 mode: `<id>-bridge`.
pub fn bridge_subject(id: &str) -> String {
    format!("{id}-bridge")
}

fn valid_chunk(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// What one subject may send and receive.
#[derive(Default)]
struct Grants {
    sends: BTreeSet<String>,
    receives: BTreeSet<String>,
    /// Subscriptions a node may tell the subject of besides those on keys it sends (the
    /// pose cells: a subscription names every robot's poses of a cell).
    told: BTreeSet<String>,
}

/// The access-control subject (and certificate common name) of the fleet's Zenoh router.
pub const ROUTER_SUBJECT: &str = "router";

/// The Zenoh `access_control` section for the nodes of `scenario` in fleet `fleet` (see the
/// module docs): default deny, one subject per robot matched by its certificate's CN, and in
/// ROS 2 mode one per robot bridge.
pub fn fleet_acl(scenario: &Scenario, fleet: &str) -> Result<Value, AclError> {
    acl_of(scenario, fleet, false)
}

/// [`fleet_acl`] for a fleet whose nodes meet at a router (`robosync router`, nodes in
/// client mode): the same subjects, and the router ([`ROUTER_SUBJECT`], CN `router`), which
/// carries every robot's traffic, may put and be sent every key of the fleet and nothing
/// else. The router applies the same section, so there too each robot may put only on its
/// own keys and is sent only what it receives.
pub fn fleet_acl_via_router(scenario: &Scenario, fleet: &str) -> Result<Value, AclError> {
    acl_of(scenario, fleet, true)
}

fn acl_of(scenario: &Scenario, fleet: &str, router: bool) -> Result<Value, AclError> {
    if !valid_chunk(fleet) {
        return Err(AclError::BadName {
            what: "fleet name",
            value: fleet.into(),
        });
    }
    let graph = robosync_scenario::graph_of(scenario).map_err(|e| AclError::Scenario(e.into()))?;
    let ids: Vec<&str> = scenario.robots.iter().map(|r| r.id.as_str()).collect();
    for id in &ids {
        if !valid_chunk(id) {
            return Err(AclError::BadName {
                what: "robot id",
                value: (*id).into(),
            });
        }
    }
    if router && ids.contains(&ROUTER_SUBJECT) {
        return Err(AclError::BadName {
            what: "robot id (the router's certificate name)",
            value: ROUTER_SUBJECT.into(),
        });
    }
    let mut subjects: Vec<(String, Grants)> = Vec::new();
    let mut drivers: std::collections::BTreeMap<String, String> = Default::default();
    for (me, id) in ids.iter().enumerate() {
        let mut g = Grants::default();
        for &to in graph.out_neighbors(me) {
            g.sends.insert(state_key(fleet, id, ids[to]));
        }
        for &from in graph.in_neighbors(me) {
            g.receives.insert(state_key(fleet, ids[from], id));
        }
        let neighbours: BTreeSet<usize> = graph
            .out_neighbors(me)
            .iter()
            .chain(graph.in_neighbors(me))
            .copied()
            .collect();
        for other in neighbours {
            g.sends.insert(handshake_key(fleet, id, ids[other]));
            g.receives.insert(handshake_key(fleet, ids[other], id));
        }
        // `[safety]`: a robot puts its own pose under any cell, and subscribes to (and is
        // told of the subscriptions to) every robot's poses under any cell.
        if scenario.safety.is_some() {
            g.sends.insert(cell_pose_key(fleet, "*", "*", id));
            g.receives.insert(cell_pose_key(fleet, "*", "*", "*"));
            g.told.insert(cell_pose_key(fleet, "*", "*", "*"));
        }
        let mut bridge = None;
        if scenario.ros2.enabled && me != scenario.leader_index() {
            let (cmd, odom) = crate::ros2::robot_keys(&scenario.ros2.namespace_of(id))?;
            if let Some(first) = drivers.insert(cmd.clone(), (*id).to_string()) {
                return Err(AclError::SharedRobot {
                    first,
                    second: (*id).to_string(),
                    key: cmd,
                });
            }
            g.sends.insert(cmd.clone());
            g.receives.insert(odom.clone());
            bridge = Some(Grants {
                sends: BTreeSet::from([odom]),
                receives: BTreeSet::from([cmd]),
                told: BTreeSet::new(),
            });
        }
        subjects.push(((*id).to_string(), g));
        if let Some(b) = bridge {
            subjects.push((bridge_subject(id), b));
        }
    }
    if router {
        // What any subject sends, the router puts on to its receivers, and the other way round.
        let mut g = Grants::default();
        for (_, s) in &subjects {
            g.sends.extend(s.receives.iter().cloned());
            g.receives.extend(s.sends.iter().cloned());
            g.receives.extend(s.told.iter().cloned());
            g.told.extend(s.receives.iter().cloned());
        }
        subjects.push((ROUTER_SUBJECT.to_string(), g));
    }
    let mut rules = Vec::new();
    let mut subject_list = Vec::new();
    let mut policies = Vec::new();
    for (name, g) in &subjects {
        let mut names = Vec::new();
        let mut rule = |suffix: &str, message: &str, flow: &str, keys: &BTreeSet<String>| {
            if keys.is_empty() {
                return;
            }
            let id = format!("{name}-{suffix}");
            rules.push(json!({
                "id": id,
                "messages": [message],
                "flows": [flow],
                "permission": "allow",
                "key_exprs": keys.iter().collect::<Vec<_>>(),
            }));
            names.push(id);
        };
        rule("puts", "put", "ingress", &g.sends);
        rule("subscribes", "declare_subscriber", "ingress", &g.receives);
        rule("is-sent", "put", "egress", &g.receives);
        let told: BTreeSet<String> = g.sends.union(&g.told).cloned().collect();
        rule("is-told", "declare_subscriber", "egress", &told);
        subject_list.push(json!({ "id": name, "cert_common_names": [name] }));
        if !names.is_empty() {
            policies.push(json!({ "id": name, "rules": names, "subjects": [name] }));
        }
    }
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subject_list,
        "policies": policies,
    }))
}

/// Adds `security` to `config`, whose endpoints are `listen` and `connect` (with TLS on,
/// each must be a `tls/…` endpoint; the message names the one that is not).
pub fn apply(
    config: &mut zenoh::Config,
    security: &Security,
    listen: &[String],
    connect: &[String],
) -> Result<(), TransportError> {
    if let Some(tls) = &security.tls {
        for ep in listen.iter().chain(connect) {
            if !ep.starts_with("tls/") {
                return Err(TransportError::Config {
                    key: "endpoint".into(),
                    value: ep.clone(),
                    message: format!(
                        "TLS is on, so every endpoint must be a TLS one; write tls/{}",
                        ep.split_once('/').map_or(ep.as_str(), |(_, rest)| rest)
                    ),
                });
            }
        }
        for (what, path) in [
            ("CA certificate", &tls.ca),
            ("certificate", &tls.cert),
            ("private key", &tls.key),
        ] {
            if !path.is_file() {
                return Err(TransportError::ConfigFile {
                    path: path.display().to_string(),
                    message: format!(
                        "the TLS {what} file does not exist; make a development CA and node certificates with `robosync certs --out DIR --nodes ID,...`"
                    ),
                });
            }
        }
        let quoted = |p: &PathBuf| format!("{:?}", p.display().to_string());
        let base = "transport/link/tls";
        insert(
            config,
            &format!("{base}/root_ca_certificate"),
            &quoted(&tls.ca),
        )?;
        insert(
            config,
            &format!("{base}/listen_certificate"),
            &quoted(&tls.cert),
        )?;
        insert(
            config,
            &format!("{base}/listen_private_key"),
            &quoted(&tls.key),
        )?;
        insert(
            config,
            &format!("{base}/connect_certificate"),
            &quoted(&tls.cert),
        )?;
        insert(
            config,
            &format!("{base}/connect_private_key"),
            &quoted(&tls.key),
        )?;
        insert(config, &format!("{base}/enable_mtls"), "true")?;
        insert(config, &format!("{base}/verify_name_on_connect"), "true")?;
        insert(config, "transport/link/protocols", "[\"tls\"]")?;
        // Zenoh's default listening endpoint (a peer listens on tcp/[::]:0) is not TLS: keep
        // only the TLS endpoints of whatever the configuration listens on.
        if let Ok(current) = config.get_json("listen/endpoints") {
            if let Ok(mut v) = serde_json::from_str::<Value>(&current) {
                keep_tls_endpoints(&mut v);
                insert(config, "listen/endpoints", &v.to_string())?;
            }
        }
    }
    if let Some(acl) = &security.access_control {
        insert(config, "access_control", &acl.to_string())?;
    }
    Ok(())
}

/// Drops every non-`tls/` endpoint of a list, or of each list of a per-mode object.
fn keep_tls_endpoints(v: &mut Value) {
    match v {
        Value::Array(items) => {
            items.retain(|e| e.as_str().is_some_and(|s| s.starts_with("tls/")));
        }
        Value::Object(modes) => modes.values_mut().for_each(keep_tls_endpoints),
        _ => {}
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    fn three() -> Scenario {
        let mut s = Scenario::preset("paper").unwrap();
        let mut f2 = s.robots[1].clone();
        f2.id = "follower2".into();
        s.robots.push(f2);
        s
    }

    fn rule<'a>(acl: &'a Value, id: &str) -> &'a Value {
        acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("no rule {id} in {acl:#}"))
    }

    fn keys(acl: &Value, id: &str) -> Vec<String> {
        rule(acl, id)["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap().to_string())
            .collect()
    }

    #[test]
    fn the_leader_may_put_only_its_own_state_and_handshake_keys() {
        let acl = fleet_acl(&three(), "f").unwrap();
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["enabled"], true);
        assert_eq!(
            keys(&acl, "leader-puts"),
            [
                "robosync/f/leader/hs/follower",
                "robosync/f/leader/hs/follower2",
                "robosync/f/leader/state/follower",
                "robosync/f/leader/state/follower2",
            ]
        );
        let r = rule(&acl, "leader-puts");
        assert_eq!(r["messages"], json!(["put"]));
        assert_eq!(r["flows"], json!(["ingress"]));
        assert_eq!(r["permission"], "allow");
    }

    #[test]
    fn through_a_router_the_robots_rules_stay_and_the_router_carries_only_the_fleets_keys() {
        let plain = fleet_acl(&three(), "f").unwrap();
        let routed = fleet_acl_via_router(&three(), "f").unwrap();
        for id in ["leader-puts", "follower-puts", "follower2-subscribes"] {
            assert_eq!(keys(&plain, id), keys(&routed, id), "{id}");
        }
        // The router puts what any robot receives and is sent what any robot puts.
        let all: std::collections::BTreeSet<String> = ["leader", "follower", "follower2"]
            .iter()
            .flat_map(|r| keys(&plain, &format!("{r}-puts")))
            .collect();
        let router_puts: std::collections::BTreeSet<String> =
            keys(&routed, "router-puts").into_iter().collect();
        assert_eq!(router_puts, all);
        let router_sent: std::collections::BTreeSet<String> =
            keys(&routed, "router-is-sent").into_iter().collect();
        assert_eq!(router_sent, all);
        assert!(router_puts.iter().all(|k| k.starts_with("robosync/f/")));
        let subjects = routed["subjects"].as_array().unwrap();
        assert!(subjects
            .iter()
            .any(|s| s["cert_common_names"] == json!(["router"])));
        assert!(plain["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["id"] != "router"));
        // A robot cannot be named like the router.
        let mut s = three();
        s.robots[1].id = "router".into();
        assert!(fleet_acl_via_router(&s, "f").is_err());
    }

    #[test]
    fn a_follower_may_put_only_its_own_keys_and_receive_only_its_own() {
        let acl = fleet_acl(&three(), "f").unwrap();
        let puts = keys(&acl, "follower2-puts");
        assert_eq!(puts, ["robosync/f/follower2/hs/leader"]);
        assert!(puts.iter().all(|k| !k.contains("leader/state")));
        assert_eq!(
            keys(&acl, "follower2-subscribes"),
            [
                "robosync/f/leader/hs/follower2",
                "robosync/f/leader/state/follower2"
            ]
        );
        assert_eq!(
            keys(&acl, "follower2-is-sent"),
            keys(&acl, "follower2-subscribes")
        );
    }

    #[test]
    fn with_safety_every_robot_may_put_only_its_own_pose_under_any_cell() {
        let mut s = three();
        s.safety = Some(Default::default());
        s.link.cipher = robosync_scenario::Mode::Session;
        let acl = fleet_acl(&s, "f").unwrap();
        assert_eq!(
            keys(&acl, "follower2-puts"),
            [
                "robosync/f/cell/*/*/pose/follower2",
                "robosync/f/follower2/hs/leader",
            ]
        );
        let any = "robosync/f/cell/*/*/pose/*".to_string();
        for rule in ["subscribes", "is-sent", "is-told"] {
            assert!(
                keys(&acl, &format!("follower2-{rule}")).contains(&any),
                "{rule}"
            );
        }
        assert!(!keys(&acl, "follower2-puts").contains(&any));
        let routed = fleet_acl_via_router(&s, "f").unwrap();
        for rule in ["puts", "subscribes", "is-sent", "is-told"] {
            let k = keys(&routed, &format!("router-{rule}"));
            assert!(
                k.iter().any(|k| k.starts_with("robosync/f/cell/")),
                "{rule}: {k:?}"
            );
        }
    }

    #[test]
    fn subjects_are_certificate_common_names_and_every_policy_names_known_rules() {
        let acl = fleet_acl(&three(), "f").unwrap();
        let subjects = acl["subjects"].as_array().unwrap();
        assert_eq!(subjects.len(), 3);
        for s in subjects {
            assert_eq!(s["cert_common_names"], json!([s["id"]]));
        }
        let rule_ids: BTreeSet<&str> = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["id"].as_str().unwrap())
            .collect();
        for p in acl["policies"].as_array().unwrap() {
            assert_eq!(p["subjects"], json!([p["id"]]));
            for r in p["rules"].as_array().unwrap() {
                assert!(rule_ids.contains(r.as_str().unwrap()), "{r}");
            }
        }
    }

    #[test]
    fn in_ros2_mode_cmd_vel_comes_only_from_the_follower_that_drives_the_robot() {
        let mut s = three();
        s.ros2.enabled = true;
        s.ros2.namespace = "/{id}".into();
        let acl = fleet_acl(&s, "f").unwrap();
        let cmd = |id: &str| crate::ros2::robot_keys(&s.ros2.namespace_of(id)).unwrap().0;
        let odom = |id: &str| crate::ros2::robot_keys(&s.ros2.namespace_of(id)).unwrap().1;
        for (id, other) in [("follower", "follower2"), ("follower2", "follower")] {
            let puts = keys(&acl, &format!("{id}-puts"));
            assert!(puts.contains(&cmd(id)), "{puts:?}");
            assert!(!puts.contains(&cmd(other)), "{puts:?}");
            let b = bridge_subject(id);
            assert_eq!(keys(&acl, &format!("{b}-puts")), [odom(id)]);
            assert_eq!(keys(&acl, &format!("{b}-subscribes")), [cmd(id)]);
        }
        assert!(!keys(&acl, "leader-puts")
            .iter()
            .any(|k| k.ends_with("cmd_vel")));
    }

    #[test]
    fn the_generated_section_is_accepted_by_zenoh() {
        let mut s = three();
        s.ros2.enabled = true;
        s.ros2.namespace = "/{id}".into();
        let mut c = zenoh::Config::default();
        apply(
            &mut c,
            &Security {
                tls: None,
                access_control: Some(fleet_acl(&s, "fleet-1").unwrap()),
            },
            &[],
            &[],
        )
        .unwrap();
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");
    }

    #[test]
    fn with_tls_a_tcp_endpoint_is_refused_with_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        let f = |n: &str| {
            let p = dir.path().join(n);
            std::fs::write(&p, "x").unwrap();
            p
        };
        let sec = Security {
            tls: Some(TlsFiles {
                ca: f("ca.pem"),
                cert: f("n.pem"),
                key: f("n.key"),
            }),
            access_control: None,
        };
        let e = apply(
            &mut zenoh::Config::default(),
            &sec,
            &["tcp/127.0.0.1:7447".into()],
            &[],
        )
        .unwrap_err();
        assert!(e.to_string().contains("tls/127.0.0.1:7447"), "{e}");
        let mut c = zenoh::Config::default();
        apply(&mut c, &sec, &[], &["tls/127.0.0.1:7447".into()]).unwrap();
        assert_eq!(
            c.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        // Zenoh's default tcp listener is gone.
        assert!(!c.get_json("listen/endpoints").unwrap().contains("tcp/"));
    }

    #[test]
    fn missing_certificate_files_are_named() {
        let sec = Security {
            tls: Some(TlsFiles {
                ca: "/nonexistent/ca.pem".into(),
                cert: "/nonexistent/n.pem".into(),
                key: "/nonexistent/n.key".into(),
            }),
            access_control: None,
        };
        let e = apply(&mut zenoh::Config::default(), &sec, &[], &[]).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/ca.pem"), "{e}");
        assert!(e.to_string().contains("robosync certs"), "{e}");
    }

    #[test]
    fn two_followers_on_one_ros_namespace_are_refused() {
        let mut s = three();
        s.ros2.enabled = true;
        let e = fleet_acl(&s, "f").unwrap_err();
        assert!(e.to_string().contains("follower2"), "{e}");
        assert!(e.to_string().contains("ros2.namespace"), "{e}");
    }

    #[test]
    fn a_bad_fleet_name_is_refused() {
        let e = fleet_acl(&three(), "a/b").unwrap_err();
        assert!(e.to_string().contains("a/b"), "{e}");
    }
}
