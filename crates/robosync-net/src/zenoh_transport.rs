//! The Zenoh transport: one peer-mode session with explicit endpoints.
//!
//! Defaults are chosen so that a node talks only to the endpoints it was given: peer mode,
//! multicast scouting off (no UDP multicast on the LAN) and gossip scouting off (a peer does
//! not learn other peers' locators through its neighbours). A user's JSON5 configuration
//! file is loaded first; `--listen`/`--connect` endpoints are added to it, and scouting stays
//! off unless that file turns it on.

use crate::transport::{Inbox, Publish, Transport, TransportError};
use std::path::Path;
use std::sync::mpsc;
use zenoh::Wait;

/// Where a Zenoh session listens and what it connects to.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ZenohOptions {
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
}

impl std::fmt::Debug for ZenohTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohTransport")
            .field("zid", &self.session.zid().to_string())
            .finish()
    }
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), TransportError> {
    config
        .insert_json5(key, value)
        .map_err(|e| TransportError::Config {
            key: key.into(),
            value: value.into(),
            message: e.to_string(),
        })
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// The Zenoh configuration of `options` (see the module docs).
pub fn zenoh_config(options: &ZenohOptions) -> Result<zenoh::Config, TransportError> {
    let mut config = match &options.config_file {
        Some(path) => load_config_file(path)?,
        None => {
            let mut c = zenoh::Config::default();
            insert(&mut c, "scouting/multicast/enabled", "false")?;
            insert(&mut c, "scouting/gossip/enabled", "false")?;
            c
        }
    };
    insert(&mut config, "mode", "\"peer\"")?;
    if !options.listen.is_empty() {
        insert(&mut config, "listen/endpoints", &json_list(&options.listen))?;
    }
    if !options.connect.is_empty() {
        insert(
            &mut config,
            "connect/endpoints",
            &json_list(&options.connect),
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
    let mut c = zenoh::Config::from_json5(&text).map_err(|e| TransportError::ConfigFile {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    // Scouting stays off unless the file says otherwise.
    let lower = text.to_ascii_lowercase();
    if !lower.contains("multicast") {
        insert(&mut c, "scouting/multicast/enabled", "false")?;
    }
    if !lower.contains("gossip") {
        insert(&mut c, "scouting/gossip/enabled", "false")?;
    }
    Ok(c)
}

impl ZenohTransport {
    /// Opens a peer session.
    pub fn open(options: &ZenohOptions) -> Result<Self, TransportError> {
        let config = zenoh_config(options)?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| TransportError::Open(e.to_string()))?;
        Ok(Self { session })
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
        let ke = zenoh::key_expr::KeyExpr::try_from(key.to_string()).map_err(|e| {
            TransportError::KeyExpr {
                key: key.into(),
                message: e.to_string(),
            }
        })?;
        let publisher =
            self.session
                .declare_publisher(ke)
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

    fn subscribe(&self, key_expr: &str) -> Result<Inbox, TransportError> {
        let ke = zenoh::key_expr::KeyExpr::try_from(key_expr.to_string()).map_err(|e| {
            TransportError::KeyExpr {
                key: key_expr.into(),
                message: e.to_string(),
            }
        })?;
        let (tx, rx) = mpsc::channel::<Vec<u8>>();
        let tx = std::sync::Mutex::new(tx);
        let sub = self
            .session
            .declare_subscriber(ke)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes().into_owned();
                if let Ok(tx) = tx.lock() {
                    let _ = tx.send(bytes);
                }
            })
            .wait()
            .map_err(|e| TransportError::Subscribe {
                key: key_expr.into(),
                message: e.to_string(),
            })?;
        Ok(Inbox::new(rx, Box::new(sub)))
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
    fn a_bad_endpoint_is_refused_with_its_value() {
        let e = zenoh_config(&ZenohOptions {
            listen: vec!["nonsense".into()],
            ..Default::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("nonsense"), "{e}");
    }
}
