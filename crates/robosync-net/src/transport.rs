//! How frames travel between nodes: a [`Transport`] publishes byte strings on key
//! expressions and hands subscribers what arrives, in order, through an [`Inbox`].
//!
//! An inbox is bounded: a sample longer than its largest ([`MAX_SAMPLE_LEN`] by default) is
//! dropped on arrival without being copied, and it holds the newest [`INBOX_CAPACITY`]
//! samples, dropping the oldest; both drops are counted ([`InboxCounters`]). A flood on a key
//! therefore costs a subscriber a fixed amount of memory however long it lasts. An inbox may
//! also check every sample on arrival ([`Inbox::check_on_arrival`], e.g. the link MAC of a
//! handshake message), so that a flood of samples that fail the check never pushes a good one
//! out.
//!
//! Two implementations: [`crate::zenoh_transport::ZenohTransport`] (real networks) and
//! [`MemoryBus`] (one process, for tests of the node logic). A transport moves bytes only;
//! the frames' authentication, replay protection and unmasking are `robosync-link`'s job.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, OnceLock};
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

/// The largest sample a subscription takes by default, bytes: the largest frame
/// ([`robosync_link::frame::MAX_FRAME_LEN`]) with headroom for a frame format that grows by a
/// few fields. Larger samples are dropped on arrival and counted
/// ([`InboxCounters::too_large`]).
pub const MAX_SAMPLE_LEN: usize = 256;

/// The samples a subscription holds by default; when a new one arrives at a full inbox the
/// oldest is dropped and counted ([`InboxCounters::overflowed`]).
pub const INBOX_CAPACITY: usize = 64;

const _: () = assert!(robosync_link::frame::MAX_FRAME_LEN + 16 <= MAX_SAMPLE_LEN);

/// What a subscription keeps: the largest sample it takes and how many it holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InboxLimits {
    /// Samples longer than this are dropped on arrival, bytes.
    pub max_sample_len: usize,
    /// Samples held; at a full inbox the oldest is dropped (at least 1).
    pub capacity: usize,
}

impl Default for InboxLimits {
    fn default() -> Self {
        Self {
            max_sample_len: MAX_SAMPLE_LEN,
            capacity: INBOX_CAPACITY,
        }
    }
}

impl InboxLimits {
    /// The default capacity with a different largest sample (e.g. ROS 2 odometry, ~724 bytes).
    pub fn with_max_sample_len(max_sample_len: usize) -> Self {
        Self {
            max_sample_len,
            ..Self::default()
        }
    }
}

/// What happened to the samples that arrived at an inbox.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct InboxCounters {
    /// Samples that arrived (taken, held or dropped).
    pub arrived: u64,
    /// Dropped on arrival: longer than [`InboxLimits::max_sample_len`].
    pub too_large: u64,
    /// Dropped because newer ones arrived at a full inbox.
    pub overflowed: u64,
}

struct InboxState {
    queue: VecDeque<Vec<u8>>,
    counters: InboxCounters,
    closed: bool,
}

/// A check of a sample on arrival: false drops it before it takes a place in the inbox. It
/// runs on the transport's delivery thread, so it must be cheap (one MAC, say).
pub type SampleCheck = Box<dyn Fn(&[u8]) -> bool + Send + Sync>;

struct InboxShared {
    limits: InboxLimits,
    check: OnceLock<SampleCheck>,
    state: Mutex<InboxState>,
    ready: Condvar,
}

impl InboxShared {
    fn lock(&self) -> std::sync::MutexGuard<'_, InboxState> {
        // The state stays consistent under a panic elsewhere (every update is one step).
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The writing end of an [`Inbox`], held by the transport's subscription.
#[derive(Clone)]
pub struct InboxFeed {
    shared: Arc<InboxShared>,
}

impl std::fmt::Debug for InboxFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InboxFeed")
            .field("limits", &self.shared.limits)
            .finish_non_exhaustive()
    }
}

impl InboxFeed {
    /// Offers a sample of `len` bytes; `bytes` makes its copy and is called only when the
    /// sample is not too large (so an oversized one is never copied). A sample that fails the
    /// inbox's [check](Inbox::check_on_arrival) is dropped (counted in `arrived` only).
    /// Returns false once the inbox has been dropped.
    pub fn offer(&self, len: usize, bytes: impl FnOnce() -> Vec<u8>) -> bool {
        let limits = self.shared.limits;
        {
            let mut st = self.shared.lock();
            if st.closed {
                return false;
            }
            st.counters.arrived += 1;
            if len > limits.max_sample_len {
                st.counters.too_large += 1;
                return true;
            }
        }
        let copy = bytes();
        if let Some(check) = self.shared.check.get() {
            if !check(&copy) {
                return true;
            }
        }
        let mut st = self.shared.lock();
        while st.queue.len() >= limits.capacity.max(1) {
            st.queue.pop_front();
            st.counters.overflowed += 1;
        }
        st.queue.push_back(copy);
        drop(st);
        self.shared.ready.notify_one();
        true
    }

    /// Offers a copy of `bytes` (see [`InboxFeed::offer`]).
    pub fn push(&self, bytes: &[u8]) -> bool {
        self.offer(bytes.len(), || bytes.to_vec())
    }
}

/// A handle that publishes on one key expression.
pub trait Publish: Send {
    /// Sends `bytes` to every matching subscriber (best effort: a transport may drop).
    fn put(&self, bytes: &[u8]) -> Result<(), TransportError>;
}

/// How urgently a publisher's messages must get through.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum Urgency {
    /// Ordinary data: under congestion a transport may drop (Zenoh's default).
    #[default]
    Data,
    /// Control messages such as velocity commands: the highest priority, but under
    /// congestion a transport may drop (Zenoh: `CongestionControl::Drop`,
    /// `Priority::RealTime`).
    Control,
    /// A message that must not be dropped, such as a robot's last zero command: under
    /// congestion the sender waits (Zenoh: `CongestionControl::Block`, `Priority::RealTime`).
    /// It has the priority of [`Urgency::Control`], so it never overtakes a control message
    /// sent before it.
    Critical,
}

/// Something that moves byte strings between nodes by key expression.
pub trait Transport: Send + Sync {
    /// A publisher for `key` (a key without wildcards).
    fn publisher(&self, key: &str) -> Result<Box<dyn Publish>, TransportError>;
    /// A publisher for `key` with the given urgency (default: [`Transport::publisher`], for
    /// transports that never drop).
    fn publisher_with(
        &self,
        key: &str,
        urgency: Urgency,
    ) -> Result<Box<dyn Publish>, TransportError> {
        let _ = urgency;
        self.publisher(key)
    }
    /// Every message published on a key matching `key_expr` from now on, in arrival order,
    /// within `limits`.
    fn subscribe_with(&self, key_expr: &str, limits: InboxLimits) -> Result<Inbox, TransportError>;
    /// [`Transport::subscribe_with`] the default limits (samples up to [`MAX_SAMPLE_LEN`]
    /// bytes, the newest [`INBOX_CAPACITY`] held).
    fn subscribe(&self, key_expr: &str) -> Result<Inbox, TransportError> {
        self.subscribe_with(key_expr, InboxLimits::default())
    }
}

/// What a subscription has received and not yet taken: at most [`InboxLimits::capacity`]
/// samples of at most [`InboxLimits::max_sample_len`] bytes each, the newest kept. Dropping
/// it ends the subscription.
pub struct Inbox {
    shared: Arc<InboxShared>,
    _guard: Box<dyn Send>,
}

impl std::fmt::Debug for Inbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inbox")
            .field("limits", &self.shared.limits)
            .finish_non_exhaustive()
    }
}

impl Drop for Inbox {
    fn drop(&mut self) {
        let mut st = self.shared.lock();
        st.closed = true;
        st.queue.clear();
    }
}

impl Inbox {
    /// A new inbox within `limits` and the feed that fills it; attach the subscription that
    /// owns the feed with [`Inbox::with_guard`].
    pub fn bounded(limits: InboxLimits) -> (InboxFeed, Self) {
        let shared = Arc::new(InboxShared {
            limits,
            check: OnceLock::new(),
            state: Mutex::new(InboxState {
                queue: VecDeque::with_capacity(limits.capacity.clamp(1, 4096)),
                counters: InboxCounters::default(),
                closed: false,
            }),
            ready: Condvar::new(),
        });
        (
            InboxFeed {
                shared: shared.clone(),
            },
            Self {
                shared,
                _guard: Box::new(()),
            },
        )
    }

    /// This inbox, keeping `guard` (the subscription) alive as long as itself.
    pub fn with_guard(mut self, guard: Box<dyn Send>) -> Self {
        self._guard = guard;
        self
    }

    /// From now on, a sample that arrives is kept only when `check` accepts it; false when a
    /// check was set already (the first one stays).
    pub fn check_on_arrival(&self, check: SampleCheck) -> bool {
        self.shared.check.set(check).is_ok()
    }

    /// Its limits.
    pub fn limits(&self) -> InboxLimits {
        self.shared.limits
    }

    /// The next message, if one is waiting.
    pub fn try_recv(&self) -> Option<Vec<u8>> {
        self.shared.lock().queue.pop_front()
    }

    /// The next message, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Vec<u8>> {
        let until = std::time::Instant::now() + timeout;
        let mut st = self.shared.lock();
        loop {
            if let Some(b) = st.queue.pop_front() {
                return Some(b);
            }
            let left = until.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return None;
            }
            st = self
                .shared
                .ready
                .wait_timeout(st, left)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }

    /// Messages waiting.
    pub fn len(&self) -> usize {
        self.shared.lock().queue.len()
    }

    /// True when no message is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// What happened to the samples that arrived so far.
    pub fn counters(&self) -> InboxCounters {
        self.shared.lock().counters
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

type Subscribers = Arc<Mutex<Vec<(String, InboxFeed)>>>;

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
        subs.retain(|(expr, feed)| !key_matches(expr, &self.key) || feed.push(bytes));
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

    fn subscribe_with(&self, key_expr: &str, limits: InboxLimits) -> Result<Inbox, TransportError> {
        check_key(key_expr)?;
        let (feed, inbox) = Inbox::bounded(limits);
        self.subscribers
            .lock()
            .map_err(|_| TransportError::Subscribe {
                key: key_expr.into(),
                message: "the in-memory bus was poisoned by a panic".into(),
            })?
            .push((key_expr.into(), feed));
        Ok(inbox)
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

    #[test]
    fn an_inbox_drops_oversized_samples_uncopied_and_keeps_the_newest() {
        let (feed, inbox) = Inbox::bounded(InboxLimits {
            max_sample_len: 4,
            capacity: 3,
        });
        let mut copied = 0;
        assert!(feed.offer(1 << 26, || {
            copied += 1;
            vec![0; 1 << 26]
        }));
        assert_eq!(copied, 0, "an oversized sample is never copied");
        for b in [b"1", b"2", b"3", b"4", b"5"] {
            feed.push(b);
        }
        assert_eq!(inbox.len(), 3);
        assert_eq!(
            inbox.counters(),
            InboxCounters {
                arrived: 6,
                too_large: 1,
                overflowed: 2
            }
        );
        assert_eq!(inbox.try_recv().unwrap(), b"3");
        assert_eq!(inbox.recv_timeout(Duration::from_millis(1)).unwrap(), b"4");
        assert_eq!(inbox.try_recv().unwrap(), b"5");
        assert!(inbox.recv_timeout(Duration::from_millis(1)).is_none());
        drop(inbox);
        assert!(!feed.push(b"6"), "a dropped inbox refuses samples");
    }

    #[test]
    fn an_inbox_keeps_only_what_its_check_accepts() {
        let (feed, inbox) = Inbox::bounded(InboxLimits {
            max_sample_len: 8,
            capacity: 2,
        });
        assert!(inbox.check_on_arrival(Box::new(|b: &[u8]| b.first() == Some(&b'g'))));
        assert!(!inbox.check_on_arrival(Box::new(|_: &[u8]| true)));
        feed.push(b"good");
        for _ in 0..1000 {
            feed.push(b"bad");
        }
        assert_eq!(inbox.try_recv().unwrap(), b"good");
        assert!(inbox.try_recv().is_none());
        let c = inbox.counters();
        assert_eq!((c.arrived, c.overflowed), (1001, 0));
    }

    #[test]
    fn the_bus_honours_a_subscription_s_limits() {
        let bus = MemoryBus::new();
        let small = bus.subscribe("a/b").unwrap();
        let large = bus
            .subscribe_with("a/b", InboxLimits::with_max_sample_len(1024))
            .unwrap();
        let p = bus.publisher("a/b").unwrap();
        p.put(&[7; 724]).unwrap();
        assert!(small.try_recv().is_none());
        assert_eq!(small.counters().too_large, 1);
        assert_eq!(large.try_recv().unwrap().len(), 724);
    }
}
