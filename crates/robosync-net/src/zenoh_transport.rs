//! The Zenoh transport: one session with explicit endpoints, a peer by default, a client of
//! a router, or a router ([`ZenohMode`]).
//!
//! Defaults are chosen so that a node opens only what it was told to: peer mode, no listener
//! unless endpoints are given (Zenoh peers otherwise listen on `tcp/[::]:0`, every
//! interface), multicast scouting off (no UDP multicast on the LAN) and gossip scouting off
//! (a peer does not learn other peers' locators through its neighbours). A user's JSON5
//! configuration file is loaded first; `--listen`/`--connect` endpoints replace its own, and
//! scouting stays off unless the file sets `scouting/multicast/enabled` or
//! `scouting/gossip/enabled` (read from the parsed file, not its text).
//!
//! Resources: a fragmented message larger than [`MAX_MESSAGE_SIZE`] is dropped by Zenoh
//! itself (its default is 1 GiB), each peer has one link, and at most [`MAX_SESSIONS`]
//! sessions; every subscription drops samples beyond its
//! [`InboxLimits::max_sample_len`](crate::transport::InboxLimits) before copying them.

use crate::transport::{Inbox, InboxLimits, Publish, Transport, TransportError, Urgency};
use crate::zenoh_config::insert;
use std::path::Path;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// The largest (reassembled) message a session takes, bytes: one Zenoh batch, so no
/// fragmented message is reassembled beyond it (`transport/link/rx/max_message_size`).
pub const MAX_MESSAGE_SIZE: usize = 65_536;

/// How long a client waits for its router when it opens its session, ms (Zenoh's own
/// default tries once): a node started before its router retries for this long.
pub const CLIENT_CONNECT_TIMEOUT_MS: u64 = 30_000;

/// The most unicast sessions a node keeps open (`transport/unicast/max_sessions`).
pub const MAX_SESSIONS: usize = 256;

/// The role of a Zenoh session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ZenohMode {
    /// A peer: it connects to its endpoints and accepts connections on its own (the nodes of
    /// one site, `robosync fleet`).
    #[default]
    Peer,
    /// A client of a router: everything it sends and receives goes through the router it
    /// connects to (fleets across sites, hosts that must not accept connections).
    Client,
    /// A router: it forwards between the clients and peers connected to it
    /// (`robosync router`).
    Router,
}

impl ZenohMode {
    /// The name Zenoh's configuration uses (`mode`).
    pub fn name(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

impl std::fmt::Display for ZenohMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ZenohMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "peer" => Ok(ZenohMode::Peer),
            "client" => Ok(ZenohMode::Client),
            "router" => Ok(ZenohMode::Router),
            other => Err(format!(
                "{other:?} is not a Zenoh mode; use peer, client or router"
            )),
        }
    }
}

/// Where a Zenoh session listens and what it connects to.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ZenohOptions {
    /// The session's role (peer unless asked otherwise).
    pub mode: ZenohMode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (retried until the peer is there).
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file applied first (it may enable scouting).
    pub config_file: Option<std::path::PathBuf>,
    // --- TLS and access control (crate::security) ---
    /// TLS / mutual TLS and access control, applied last (see [`crate::security`]).
    pub security: Option<crate::security::Security>,
}

/// A Zenoh peer session.
pub struct ZenohTransport {
    session: zenoh::Session,
    plan: SessionPlan,
}

impl std::fmt::Debug for ZenohTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohTransport")
            .field("zid", &self.session.zid().to_string())
            .finish()
    }
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// The Zenoh configuration of `options` (see the module docs).
pub fn zenoh_config(options: &ZenohOptions) -> Result<zenoh::Config, TransportError> {
    let mut config = match &options.config_file {
        Some(path) => load_config_file(path)?,
        None => zenoh::Config::default(),
    };
    // Scouting stays off unless the configuration file sets it (an unset value is null).
    for key in ["scouting/multicast/enabled", "scouting/gossip/enabled"] {
        let set = config.get_json(key).is_ok_and(|v| v != "null");
        if !set {
            insert(&mut config, key, "false")?;
        }
    }
    insert(&mut config, "mode", &format!("{:?}", options.mode.name()))?;
    if !options.listen.is_empty() {
        insert(&mut config, "listen/endpoints", &json_list(&options.listen))?;
    } else if config.get_json("listen/endpoints").ok() == default_listen() {
        // Zenoh's default peer listener is tcp/[::]:0 on every interface: none instead.
        insert(&mut config, "listen/endpoints", "[]")?;
    }
    insert(
        &mut config,
        "transport/link/rx/max_message_size",
        &MAX_MESSAGE_SIZE.to_string(),
    )?;
    insert(&mut config, "transport/unicast/max_links", "1")?;
    insert(
        &mut config,
        "transport/unicast/max_sessions",
        &MAX_SESSIONS.to_string(),
    )?;
    if !options.connect.is_empty() {
        insert(
            &mut config,
            "connect/endpoints",
            &json_list(&options.connect),
        )?;
    }
    if options.mode == ZenohMode::Client
        && config.get_json("connect/timeout_ms").ok() == default_of("connect/timeout_ms")
    {
        // Zenoh's client tries its router once; a node may start before its router: it
        // waits up to CLIENT_CONNECT_TIMEOUT_MS for it (retrying), then fails with the reason.
        insert(
            &mut config,
            "connect/timeout_ms",
            &CLIENT_CONNECT_TIMEOUT_MS.to_string(),
        )?;
    }
    // --- TLS and access control (crate::security) ---
    if let Some(security) = &options.security {
        crate::security::apply(&mut config, security, &options.listen, &options.connect)?;
    }
    Ok(config)
}

fn load_config_file(path: &Path) -> Result<zenoh::Config, TransportError> {
    let text = std::fs::read_to_string(path).map_err(|e| TransportError::ConfigFile {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let c = zenoh::Config::from_json5(&text).map_err(|e| TransportError::ConfigFile {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    Ok(c)
}

fn default_listen() -> Option<String> {
    default_of("listen/endpoints")
}

fn default_of(key: &str) -> Option<String> {
    zenoh::Config::default().get_json(key).ok()
}

/// What a session opens and how it finds peers, read from its effective configuration.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SessionPlan {
    /// The session's role.
    pub mode: ZenohMode,
    /// Endpoints it listens on (none: it accepts no connection).
    pub listen: Vec<String>,
    /// Endpoints it connects to.
    pub connect: Vec<String>,
    /// UDP multicast scouting (`scouting/multicast/enabled`).
    pub multicast_scouting: bool,
    /// Gossip scouting (`scouting/gossip/enabled`).
    pub gossip_scouting: bool,
}

impl std::fmt::Display for SessionPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let on = |b: bool| if b { "on" } else { "off" };
        let list = |v: &[String]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        if self.mode != ZenohMode::Peer {
            write!(f, "{} mode, ", self.mode)?;
        }
        write!(
            f,
            "listen [{}], connect [{}], multicast scouting {}, gossip scouting {}",
            list(&self.listen),
            list(&self.connect),
            on(self.multicast_scouting),
            on(self.gossip_scouting)
        )
    }
}

/// The endpoints of a `listen/endpoints` or `connect/endpoints` value as a session of `mode`
/// sees them (a list, or an object by mode).
fn mode_endpoints(json: &str, mode: ZenohMode) -> Vec<String> {
    let v: serde_json::Value = serde_json::from_str(json).unwrap_or_default();
    let list = match &v {
        serde_json::Value::Object(m) => m.get(mode.name()).cloned().unwrap_or_default(),
        other => other.clone(),
    };
    list.as_array()
        .map(|a| {
            a.iter()
                .map(|e| match e {
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                })
                .collect()
        })
        .unwrap_or_default()
}

/// What a session with `config` opens (see [`SessionPlan`]).
pub fn session_plan(config: &zenoh::Config) -> SessionPlan {
    let get = |key: &str| config.get_json(key).unwrap_or_default();
    // Scouting counts as on unless it is explicitly off (Zenoh's default is on).
    let enabled = |key: &str| get(key) != "false";
    let mode = match get("mode").trim_matches('"') {
        "client" => ZenohMode::Client,
        "router" => ZenohMode::Router,
        _ => ZenohMode::Peer,
    };
    SessionPlan {
        mode,
        listen: mode_endpoints(&get("listen/endpoints"), mode),
        connect: mode_endpoints(&get("connect/endpoints"), mode),
        multicast_scouting: enabled("scouting/multicast/enabled"),
        gossip_scouting: enabled("scouting/gossip/enabled"),
    }
}

impl ZenohTransport {
    /// Opens a peer session.
    pub fn open(options: &ZenohOptions) -> Result<Self, TransportError> {
        let config = zenoh_config(options)?;
        let plan = session_plan(&config);
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| TransportError::Open(e.to_string()))?;
        Ok(Self { session, plan })
    }

    /// What this session opened: its listeners, its connections and its scouting.
    pub fn plan(&self) -> &SessionPlan {
        &self.plan
    }

    /// Closes the session (also done on drop).
    pub fn close(self) -> Result<(), TransportError> {
        self.session
            .close()
            .wait()
            .map_err(|e| TransportError::Open(format!("closing: {e}")))
    }
}

struct ZenohPublisher {
    key: String,
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl Publish for ZenohPublisher {
    fn put(&self, bytes: &[u8]) -> Result<(), TransportError> {
        self.publisher
            .put(bytes.to_vec())
            .wait()
            .map_err(|e| TransportError::Publish {
                key: self.key.clone(),
                message: e.to_string(),
            })
    }
}

impl Transport for ZenohTransport {
    fn publisher(&self, key: &str) -> Result<Box<dyn Publish>, TransportError> {
        self.publisher_with(key, Urgency::Data)
    }

    fn publisher_with(
        &self,
        key: &str,
        urgency: Urgency,
    ) -> Result<Box<dyn Publish>, TransportError> {
        let ke = zenoh::key_expr::KeyExpr::try_from(key.to_string()).map_err(|e| {
            TransportError::KeyExpr {
                key: key.into(),
                message: e.to_string(),
            }
        })?;
        let (congestion, priority) = match urgency {
            Urgency::Critical => (CongestionControl::Block, Priority::RealTime),
            Urgency::Control => (CongestionControl::Drop, Priority::RealTime),
            Urgency::Data => (CongestionControl::Drop, Priority::Data),
        };
        let publisher = self
            .session
            .declare_publisher(ke)
            .congestion_control(congestion)
            .priority(priority)
            .wait()
            .map_err(|e| TransportError::Publish {
                key: key.into(),
                message: e.to_string(),
            })?;
        Ok(Box::new(ZenohPublisher {
            key: key.into(),
            publisher,
        }))
    }

    fn subscribe_with(&self, key_expr: &str, limits: InboxLimits) -> Result<Inbox, TransportError> {
        let ke = zenoh::key_expr::KeyExpr::try_from(key_expr.to_string()).map_err(|e| {
            TransportError::KeyExpr {
                key: key_expr.into(),
                message: e.to_string(),
            }
        })?;
        let (feed, inbox) = Inbox::bounded(limits);
        let sub = self
            .session
            .declare_subscriber(ke)
            .callback(move |sample| {
                // The length first: an oversized sample is counted, never copied.
                let payload = sample.payload();
                feed.offer(payload.len(), || payload.to_bytes().into_owned());
            })
            .wait()
            .map_err(|e| TransportError::Subscribe {
                key: key_expr.into(),
                message: e.to_string(),
            })?;
        Ok(inbox.with_guard(Box::new(sub)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_peer_with_scouting_off() {
        let c = zenoh_config(&ZenohOptions {
            listen: vec!["tcp/127.0.0.1:7999".into()],
            ..Default::default()
        })
        .unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert!(c
            .get_json("listen/endpoints")
            .unwrap()
            .contains("127.0.0.1:7999"));
    }

    #[test]
    fn a_client_waits_for_its_router_and_says_its_mode() {
        let options = ZenohOptions {
            mode: ZenohMode::Client,
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..Default::default()
        };
        let c = zenoh_config(&options).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            c.get_json("connect/timeout_ms").unwrap(),
            CLIENT_CONNECT_TIMEOUT_MS.to_string()
        );
        let plan = session_plan(&c);
        assert_eq!(plan.mode, ZenohMode::Client);
        assert_eq!(plan.connect, ["tcp/127.0.0.1:7447"]);
        assert!(plan.to_string().starts_with("client mode, "), "{plan}");
        let router = zenoh_config(&ZenohOptions {
            mode: ZenohMode::Router,
            listen: vec!["tcp/127.0.0.1:7447".into()],
            ..Default::default()
        })
        .unwrap();
        assert_eq!(session_plan(&router).listen, ["tcp/127.0.0.1:7447"]);
        assert_eq!(session_plan(&router).mode, ZenohMode::Router);
        assert_eq!("router".parse::<ZenohMode>(), Ok(ZenohMode::Router));
        assert!("hub".parse::<ZenohMode>().is_err());
    }

    #[test]
    fn a_bad_endpoint_is_refused_with_its_value() {
        let e = zenoh_config(&ZenohOptions {
            listen: vec!["nonsense".into()],
            ..Default::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("nonsense"), "{e}");
    }

    #[test]
    fn a_connect_only_peer_listens_nowhere_and_limits_messages() {
        let c = zenoh_config(&ZenohOptions {
            connect: vec!["tcp/127.0.0.1:7999".into()],
            ..Default::default()
        })
        .unwrap();
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[]");
        assert_eq!(
            c.get_json("transport/link/rx/max_message_size").unwrap(),
            MAX_MESSAGE_SIZE.to_string()
        );
        assert_eq!(c.get_json("transport/unicast/max_links").unwrap(), "1");
        let plan = session_plan(&c);
        assert_eq!(
            plan,
            SessionPlan {
                mode: ZenohMode::Peer,
                listen: vec![],
                connect: vec!["tcp/127.0.0.1:7999".into()],
                multicast_scouting: false,
                gossip_scouting: false,
            }
        );
        assert_eq!(
            plan.to_string(),
            "listen [none], connect [tcp/127.0.0.1:7999], multicast scouting off, gossip scouting off"
        );
    }

    fn with_file(text: &str) -> zenoh::Config {
        let dir = std::env::temp_dir().join(format!(
            "robosync-zcfg-{}-{}",
            std::process::id(),
            text.len()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("zenoh.json5");
        std::fs::write(&path, text).unwrap();
        let c = zenoh_config(&ZenohOptions {
            config_file: Some(path),
            ..Default::default()
        })
        .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        c
    }

    #[test]
    fn scouting_is_read_from_the_parsed_file_not_its_text() {
        // Comments that mention multicast and gossip do not turn scouting on.
        let c = with_file("// no multicast here, and no gossip either\n{ mode: \"peer\" }\n");
        let plan = session_plan(&c);
        assert!(!plan.multicast_scouting && !plan.gossip_scouting, "{plan}");
        assert!(plan.listen.is_empty(), "{plan}");
        // A file that sets them is obeyed.
        let c = with_file(
            "{ scouting: { multicast: { enabled: true }, gossip: { enabled: false } },\n  \
             listen: { endpoints: [\"tcp/127.0.0.1:7998\"] } }",
        );
        let plan = session_plan(&c);
        assert!(plan.multicast_scouting && !plan.gossip_scouting, "{plan}");
        assert_eq!(plan.listen, ["tcp/127.0.0.1:7998"]);
    }
}
