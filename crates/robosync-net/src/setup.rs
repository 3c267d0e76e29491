//! A node's setup from what its user asked for: which robot it is, its keys and identity,
//! its endpoints and its transport security — everything `robosync leader` and `robosync
//! follower` resolve before [`crate::run_node`], so the command only parses and prints.
//!
//! [`resolve`] turns a [`NodeRequest`] (the flags, as plain values) and the scenario into a
//! [`NodeSetup`]: the [`NodeConfig`] of the loop and the [`ZenohOptions`] of its session.
//! Every [`SetupError`] is the user's to fix (a name, a file, a flag), and says which.
//!
//! Defaults: a node started without `--listen`, `--connect` or a Zenoh configuration file
//! listens on (leader) or connects to (follower) [`DEFAULT_ENDPOINT`], `tls/…` when TLS is
//! on; a node in client mode connects to its router there, whatever its role. Secure by
//! default: with TLS the fleet's access control ([`fleet_acl`], or [`fleet_acl_via_router`]
//! in client mode, which also admits the router) is enforced unless the request turns it off.

use crate::node::{robot_index, NodeConfig, NodeError};
use crate::security::{fleet_acl, fleet_acl_via_router, AclError, Security, TlsFiles};
use crate::session::SessionIdentity;
use crate::zenoh_transport::{ZenohMode, ZenohOptions};
use robosync_link::identity::{load_identity_for, load_roster, IdentityError};
use robosync_link::{load_key_file, KeyFileError};
use robosync_scenario::{Role, Scenario};
use std::path::PathBuf;

/// Default endpoint of a leader started without `--listen` and `--connect` (followers and
/// stand-in robots started without either connect to it).
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The endpoint `tcp/…` as `tls/…` when TLS is on.
pub fn endpoint_for(tls: bool, tcp_endpoint: &str) -> String {
    match (tls, tcp_endpoint.strip_prefix("tcp/")) {
        (true, Some(rest)) => format!("tls/{rest}"),
        _ => tcp_endpoint.to_string(),
    }
}

/// What a user asks of one node: the flags of `robosync leader` / `robosync follower` as
/// plain values.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NodeRequest {
    /// The follower's robot id; `None` for the leader.
    pub follower: Option<String>,
    /// Fleet name (default: the scenario's name).
    pub fleet: Option<String>,
    /// Simulated seconds per wall-clock second.
    pub time_scale: f64,
    /// Wall-clock instant of `t = 0`, ns since the Unix epoch (default: now).
    pub origin_unix_ns: Option<u64>,
    /// Stop at this simulated time, s (default: the scenario's `duration_s`).
    pub duration_s: Option<f64>,
    /// Pre-shared key file.
    pub psk: Option<PathBuf>,
    /// Session modes: the roster file and this robot's key file.
    pub identity: Option<(PathBuf, PathBuf)>,
    /// Peer (default) or client of a router.
    pub mode: ZenohMode,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file, applied first.
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS with these files.
    pub tls: Option<TlsFiles>,
    /// With TLS: leave the fleet's access control off (debugging a deployment only).
    pub no_acl: bool,
}

/// A node ready to open its session and run.
#[derive(Debug)]
pub struct NodeSetup {
    /// The robot's id.
    pub name: String,
    /// Whether it is a follower.
    pub follower: bool,
    /// The loop's configuration.
    pub config: NodeConfig,
    /// The session's endpoints and security.
    pub zenoh: ZenohOptions,
    /// A follower in ROS 2 mode: the keys of its robot's `cmd_vel` and `odometry/filtered`.
    pub ros2_keys: Option<(String, String)>,
}

impl NodeSetup {
    /// Whether the session runs over mutual TLS with the fleet's access control enforced
    /// (`Some(true)`), over TLS without it (`Some(false)`), or without TLS (`None`).
    pub fn access_control(&self) -> Option<bool> {
        self.zenoh
            .security
            .as_ref()
            .map(|s| s.access_control.is_some())
    }
}

/// Why a node cannot be set up; every case is the user's to fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetupError {
    /// `robosync follower --id` named the leader.
    #[error("robot {0:?} is the leader; start it with `robosync leader`")]
    LeaderAsFollower(String),
    /// The id is not a robot of the scenario.
    #[error(transparent)]
    Robot(#[from] NodeError),
    /// The pre-shared key file.
    #[error(transparent)]
    KeyFile(#[from] KeyFileError),
    /// The roster or the robot's key file.
    #[error(transparent)]
    Identity(#[from] IdentityError),
    /// The fleet's access control cannot be made (a name unfit for a key expression).
    #[error(transparent)]
    Acl(#[from] AclError),
    /// A client or a router asked of a node that cannot be one.
    #[error("{0}")]
    Mode(String),
    /// The robot's ROS 2 namespace cannot be a key expression.
    #[error("ros2 namespace of {robot}: {source}")]
    Ros2 {
        /// The robot.
        robot: String,
        /// Why.
        #[source]
        source: robosync_ros::NameError,
    },
}

/// Resolves `request` against `scenario`; `now_unix_ns` is the origin when the request
/// names none.
pub fn resolve(
    scenario: &Scenario,
    request: &NodeRequest,
    now_unix_ns: u64,
) -> Result<NodeSetup, SetupError> {
    let robot = match &request.follower {
        None => scenario.leader_index(),
        Some(id) => {
            let i = robot_index(scenario, id)?;
            if scenario.robots[i].role != Role::Follower {
                return Err(SetupError::LeaderAsFollower(id.clone()));
            }
            i
        }
    };
    let name = scenario.robots[robot].id.clone();
    let psk = request.psk.as_deref().map(load_key_file).transpose()?;
    let identity = match &request.identity {
        Some((roster, key)) => {
            let roster = load_roster(roster)?;
            let keypair = load_identity_for(key, &roster, &name)?;
            Some(SessionIdentity { keypair, roster })
        }
        None => None,
    };
    let fleet = request
        .fleet
        .clone()
        .unwrap_or_else(|| scenario.name.clone());
    let (mut listen, mut connect) = (request.listen.clone(), request.connect.clone());
    match request.mode {
        ZenohMode::Peer => {}
        ZenohMode::Client if listen.is_empty() => {}
        ZenohMode::Client => {
            return Err(SetupError::Mode(
                "--listen with --mode client: a client accepts no connections; connect it to \
                 its router with --connect (or run it as a peer)"
                    .into(),
            ))
        }
        ZenohMode::Router => {
            return Err(SetupError::Mode(
                "a node is a peer or a client; run the router itself with `robosync router`".into(),
            ))
        }
    }
    if listen.is_empty() && connect.is_empty() && request.zenoh_config.is_none() {
        let default = endpoint_for(request.tls.is_some(), DEFAULT_ENDPOINT);
        match (request.mode, &request.follower) {
            (ZenohMode::Peer, None) => listen.push(default),
            _ => connect.push(default),
        }
    }
    let security = match &request.tls {
        Some(tls) => Some(Security {
            tls: Some(tls.clone()),
            access_control: match (request.no_acl, request.mode) {
                (true, _) => None,
                (false, ZenohMode::Client) => Some(fleet_acl_via_router(scenario, &fleet)?),
                (false, _) => Some(fleet_acl(scenario, &fleet)?),
            },
        }),
        None => None,
    };
    // A follower in ROS 2 mode, and every robot of a physics plant.
    let on_ros =
        (scenario.ros2.enabled && request.follower.is_some()) || scenario.plant.is_physics();
    let ros2_keys = match on_ros {
        true => Some(
            crate::ros2::robot_keys(&scenario.ros2.namespace_of(&name)).map_err(|source| {
                SetupError::Ros2 {
                    robot: name.clone(),
                    source,
                }
            })?,
        ),
        _ => None,
    };
    Ok(NodeSetup {
        follower: request.follower.is_some(),
        config: NodeConfig {
            robot,
            fleet,
            time_scale: request.time_scale,
            origin_unix_ns: request.origin_unix_ns.unwrap_or(now_unix_ns),
            duration_s: request.duration_s.unwrap_or(scenario.duration_s),
            psk,
            identity,
        },
        zenoh: ZenohOptions {
            mode: request.mode,
            listen,
            connect,
            config_file: request.zenoh_config.clone(),
            security,
        },
        ros2_keys,
        name,
    })
}

/// What a user asks of a fleet's router (the flags of `robosync router`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RouterRequest {
    /// Fleet name (default: the scenario's name).
    pub fleet: Option<String>,
    /// Endpoints to listen on (default: [`DEFAULT_ENDPOINT`], `tls/…` with TLS).
    pub listen: Vec<String>,
    /// Routers or peers to connect to.
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file, applied first.
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS with these files (the certificate's common name should be
    /// [`crate::security::ROUTER_SUBJECT`], as the nodes' access control expects).
    pub tls: Option<TlsFiles>,
    /// With TLS: leave the fleet's access control off at the router.
    pub no_acl: bool,
}

/// The router's session: router mode, its endpoints, and with TLS the fleet's access control
/// ([`fleet_acl_via_router`]) enforced at the router unless turned off. Returns the fleet
/// name with the options.
pub fn resolve_router(
    scenario: &Scenario,
    request: &RouterRequest,
) -> Result<(String, ZenohOptions), SetupError> {
    let fleet = request
        .fleet
        .clone()
        .unwrap_or_else(|| scenario.name.clone());
    let mut listen = request.listen.clone();
    if listen.is_empty() && request.zenoh_config.is_none() {
        listen.push(endpoint_for(request.tls.is_some(), DEFAULT_ENDPOINT));
    }
    let security = match &request.tls {
        Some(tls) => Some(Security {
            tls: Some(tls.clone()),
            access_control: match request.no_acl {
                true => None,
                false => Some(fleet_acl_via_router(scenario, &fleet)?),
            },
        }),
        None => None,
    };
    Ok((
        fleet,
        ZenohOptions {
            mode: ZenohMode::Router,
            listen,
            connect: request.connect.clone(),
            config_file: request.zenoh_config.clone(),
            security,
        },
    ))
}
