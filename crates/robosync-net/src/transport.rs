//! How frames travel between nodes: a [`Transport`] publishes byte strings on key
//! expressions and hands subscribers what arrives, in order, through an [`Inbox`].
//!
//! Two implementations: [`crate::zenoh_transport::ZenohTransport`] (real networks) and
//! [`MemoryBus`] (one process, for tests of the node logic). A transport moves bytes only;
//! the frames' authentication, replay protection and unmasking are `robosync-link`'s job.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// The Zenoh session could not be opened.
    #[error("opening the Zenoh session: {0}")]
    Open(String),
    /// A configuration value was refused.
    #[error("Zenoh configuration {key} = {value}: {message}")]
    Config {
        /// The configuration key.
        key: String,
        /// The value that was refused.
        value: String,
        /// Zenoh's explanation.
        message: String,
    },
    /// The user's configuration file could not be read.
    #[error(
        "reading Zenoh configuration file {path}: {message}; give a JSON5 Zenoh configuration"
    )]
    ConfigFile {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A key expression is not valid.
    #[error("key expression {key:?}: {message}")]
    KeyExpr {
        /// The key expression.
        key: String,
        /// Why it is refused.
        message: String,
    },
    /// Publishing failed.
    #[error("publishing on {key}: {message}")]
    Publish {
        /// The key expression.
        key: String,
        /// What went wrong.
        message: String,
    },
    /// Subscribing failed.
    #[error("subscribing to {key}: {message}")]
    Subscribe {
        /// The key expression.
        key: String,
        /// What went wrong.
        message: String,
    },
}

/// A handle that publishes on one key expression.
pub trait Publish: Send {
    /// Sends `bytes` to every matching subscriber (best effort: a transport may drop).
    fn put(&self, bytes: &[u8]) -> Result<(), TransportError>;
}

/// Something that moves byte strings between nodes by key expression.
pub trait Transport: Send + Sync {
    /// A publisher for `key` (a key without wildcards).
    fn publisher(&self, key: &str) -> Result<Box<dyn Publish>, TransportError>;
    /// Every message published on a key matching `key_expr` from now on, in arrival order.
    fn subscribe(&self, key_expr: &str) -> Result<Inbox, TransportError>;
}

/// What a subscription has received and not yet taken. Dropping it ends the subscription.
pub struct Inbox {
    rx: mpsc::Receiver<Vec<u8>>,
    _guard: Box<dyn Send>,
}

impl std::fmt::Debug for Inbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inbox").finish_non_exhaustive()
    }
}

impl Inbox {
    /// An inbox fed by `rx`; `guard` keeps the subscription alive as long as the inbox.
    pub fn new(rx: mpsc::Receiver<Vec<u8>>, guard: Box<dyn Send>) -> Self {
        Self { rx, _guard: guard }
    }

    /// The next message, if one is waiting.
    pub fn try_recv(&self) -> Option<Vec<u8>> {
        self.rx.try_recv().ok()
    }

    /// The next message, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Vec<u8>> {
        self.rx.recv_timeout(timeout).ok()
    }
}

/// True when the key `key` matches the key expression `expr`: chunks separated by `/`,
/// `*` matches exactly one chunk, `**` any number of chunks (zero included).
pub fn key_matches(expr: &str, key: &str) -> bool {
    fn go(e: &[&str], k: &[&str]) -> bool {
        match e.split_first() {
            None => k.is_empty(),
            Some((&"**", rest)) => (0..=k.len()).any(|n| go(rest, &k[n..])),
            Some((&c, rest)) => match k.split_first() {
                Some((&kc, krest)) => (c == "*" || c == kc) && go(rest, krest),
                None => false,
            },
        }
    }
    let e: Vec<&str> = expr.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    go(&e, &k)
}

type Subscribers = Arc<Mutex<Vec<(String, mpsc::Sender<Vec<u8>>)>>>;

/// An in-process transport: every publisher delivers to every matching subscriber of the
/// same bus, immediately and in order. Clones share the bus.
#[derive(Clone, Default)]
pub struct MemoryBus {
    subscribers: Subscribers,
}

impl std::fmt::Debug for MemoryBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MemoryBus").finish_non_exhaustive()
    }
}

impl MemoryBus {
    /// An empty bus.
    pub fn new() -> Self {
        Self::default()
    }
}

struct MemoryPublisher {
    key: String,
    subscribers: Subscribers,
}

impl Publish for MemoryPublisher {
    fn put(&self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut subs = self
            .subscribers
            .lock()
            .map_err(|_| TransportError::Publish {
                key: self.key.clone(),
                message: "the in-memory bus was poisoned by a panic".into(),
            })?;
        // Subscribers whose inbox was dropped are removed.
        subs.retain(|(expr, tx)| !key_matches(expr, &self.key) || tx.send(bytes.to_vec()).is_ok());
        Ok(())
    }
}

fn check_key(key: &str) -> Result<(), TransportError> {
    if key.is_empty() || key.split('/').any(str::is_empty) {
        return Err(TransportError::KeyExpr {
            key: key.into(),
            message:
                "empty chunk; use chunks separated by single '/' like robosync/fleet/leader/state"
                    .into(),
        });
    }
    Ok(())
}

impl Transport for MemoryBus {
    fn publisher(&self, key: &str) -> Result<Box<dyn Publish>, TransportError> {
        check_key(key)?;
        if key.contains('*') {
            return Err(TransportError::KeyExpr {
                key: key.into(),
                message: "a publisher needs a key without wildcards".into(),
            });
        }
        Ok(Box::new(MemoryPublisher {
            key: key.into(),
            subscribers: self.subscribers.clone(),
        }))
    }

    fn subscribe(&self, key_expr: &str) -> Result<Inbox, TransportError> {
        check_key(key_expr)?;
        let (tx, rx) = mpsc::channel();
        self.subscribers
            .lock()
            .map_err(|_| TransportError::Subscribe {
                key: key_expr.into(),
                message: "the in-memory bus was poisoned by a panic".into(),
            })?
            .push((key_expr.into(), tx));
        Ok(Inbox::new(rx, Box::new(())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_expressions_match_like_zenoh() {
        assert!(key_matches(
            "robosync/f/leader/state/*",
            "robosync/f/leader/state/follower"
        ));
        assert!(!key_matches(
            "robosync/f/leader/state/*",
            "robosync/f/leader/state"
        ));
        assert!(key_matches("robosync/**", "robosync/f/leader/state/x"));
        assert!(key_matches("robosync/f/**/state/x", "robosync/f/state/x"));
        assert!(!key_matches("robosync/g/**", "robosync/f/leader"));
        assert!(key_matches("a/b", "a/b"));
        assert!(!key_matches("a/b", "a/b/c"));
    }

    #[test]
    fn the_bus_delivers_in_order_to_matching_subscribers_only() {
        let bus = MemoryBus::new();
        let all = bus.subscribe("robosync/f/*/state/**").unwrap();
        let other = bus.subscribe("robosync/g/**").unwrap();
        let p = bus.publisher("robosync/f/leader/state/follower").unwrap();
        p.put(b"one").unwrap();
        p.put(b"two").unwrap();
        assert_eq!(all.try_recv().unwrap(), b"one");
        assert_eq!(all.try_recv().unwrap(), b"two");
        assert!(all.try_recv().is_none());
        assert!(other.try_recv().is_none());
        drop(all);
        p.put(b"three").unwrap();
    }

    #[test]
    fn bad_keys_are_refused() {
        let bus = MemoryBus::new();
        assert!(bus.publisher("robosync//x").is_err());
        assert!(bus.publisher("robosync/*").is_err());
        assert!(bus.subscribe("").is_err());
    }
}
