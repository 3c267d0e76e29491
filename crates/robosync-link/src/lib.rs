//! # robosync-link: how the leader's state travels to the followers
//!
//! One versioned frame format ([`frame`]) carries the leader's state
//! ([`LeaderState`]: position, velocity and, in feed-forward mode, acceleration) in every
//! channel mode:
//!
//! | mode            | payload on the wire                      | keys                                   | integrity | freshness        |
//! |-----------------|------------------------------------------|----------------------------------------|-----------|------------------|
//! | `plain`         | the values                               | none                                   | none      | replay window    |
//! | `chaos`         | the values + `A·s(k)` (the paper's mask) | the chaotic key                        | none      | replay window    |
//! | `aead`          | ChaCha20-Poly1305 ciphertext + tag       | HKDF of a fleet-wide pre-shared secret | yes       | window, per start|
//! | `chaos+aead`    | the masked values, then encrypted        | both                                   | yes       | window, per start|
//! | `session`       | ChaCha20-Poly1305 ciphertext + tag       | a Noise KK handshake per link and start| yes       | window, per session |
//! | `chaos+session` | the masked values, then encrypted        | the chaotic key and a session          | yes       | window, per session |
//!
//! The chaotic mask reproduces the paper (keystream index `k` = the frame's sequence
//! number); it is not cryptography — it has no integrity, no freshness, and its state leaks
//! from a few known plaintexts. The session modes are the ones for deployment: every robot
//! has its own X25519 identity ([`identity`]), every link and every start runs a Noise
//! handshake initiated by the receiver ([`handshake`]) that yields fresh keys and a random
//! session id, the nonce is the per-session frame counter, and a receiver accepts each
//! sequence number at most once through an RFC 6479-style sliding window ([`replay`]). The
//! pre-shared-key modes remain (every start of a sender draws a random stream id that enters
//! the key derivation, so no (key, nonce) pair ever repeats), but every robot holding the
//! secret can impersonate the leader and a restarted follower accepts old recordings; see
//! docs/security.md.
//!
//! Design choices: data types are apart from their encoding, and decoding is
//! check-then-parse with no allocation, so any byte string gives an error, never a panic.
//! A failed authentication is one opaque [`Refusal::Authentication`]; every refusal has a
//! countable [`RefusalReason`]. The crate reads no clock: time stamps and the monotonic
//! times of the handshake's timers come from the caller, and the [`channel`] model is
//! seeded. What must be unique (stream ids, attempt ids, the challenge secret, ephemeral
//! keys) comes from the operating system's random source, never from a clock.
//!
//! A session, as two robots run it (here in memory; nodes exchange the same messages over
//! Zenoh):
//!
//! ```
//! use robosync_link::handshake::{run_in_memory, Initiator, LinkIdentity, Responder, REJECT_AFTER_FRAMES};
//! use robosync_link::identity::StaticKeypair;
//! use robosync_link::{FleetTag, LeaderState, LinkConfig, LinkSecret, NodeId, Receiver, Sender};
//! let (leader, follower) = (StaticKeypair::generate()?, StaticKeypair::generate()?);
//! let fleet = FleetTag::from_name("paper");
//! let id = |local: &StaticKeypair, remote: &StaticKeypair| LinkIdentity {
//!     fleet, local: local.clone(), remote: remote.public(), psk: None,
//! };
//! let mut responder = Responder::new(id(&leader, &follower), NodeId(0), NodeId(1));
//! let mut initiator = Initiator::new(id(&follower, &leader), NodeId(1), NodeId(0));
//! let keys = run_in_memory(&mut initiator, &mut responder, 0)?;
//! let config = LinkConfig::new(NodeId(0), NodeId(1)).in_fleet("paper");
//! let mut tx = Sender::new(config, &LinkSecret::Session)?;
//! let mut rx = Receiver::new(config, &LinkSecret::Session)?;
//! tx.install_session(&keys, REJECT_AFTER_FRAMES);
//! rx.install_session(&keys);
//! let state = LeaderState { position: [0.8, 0.0], velocity: [0.1, 0.2], acceleration: None };
//! assert_eq!(rx.open(&tx.seal(&state, 0)?)?.state, state);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ```
//! use robosync_link::{LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Sender};
//! let psk = PresharedKey::from_bytes([7; 32]);
//! let config = LinkConfig::new(NodeId(0), NodeId(1));
//! let mut tx = Sender::new(config, &LinkSecret::Aead(psk.clone()))?;
//! let mut rx = Receiver::new(config, &LinkSecret::Aead(psk))?;
//! let state = LeaderState { position: [0.8, 0.0], velocity: [0.1, 0.2], acceleration: None };
//! let frame = tx.seal(&state, 1_000_000)?;
//! let accepted = rx.open(&frame)?;
//! assert_eq!(accepted.state, state);
//! assert!(rx.open(&frame).is_err()); // a replay is refused
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod channel;
pub mod crypto;
pub mod frame;
pub mod handshake;
pub mod identity;
pub mod keys;
pub mod link;
pub mod replay;
pub mod xeddsa;

pub use channel::{ChannelModel, ChannelParams, ChannelStats, Delivery};
pub use frame::{FrameError, Header, KeyEpoch, LeaderState, Mode, NodeId, StreamId};
pub use keys::{generate_key_file, load_key_file, FleetTag, KeyFileError, LinkKey, PresharedKey};
pub use link::{
    Accepted, ChaosMask, ConfigError, LinkConfig, LinkSecret, MissingPsk, Receiver, Refusal,
    RefusalReason, SealError, Sender, SessionKeys, StreamOrder, DEFAULT_FRAMES_PER_EPOCH,
    DEFAULT_MAX_SEQUENCE_JUMP, FOLLOW_OLDER_STREAM_AFTER, REJOIN_AFTER_REFUSALS, SESSIONS_KEPT,
    UNAUTHENTICATED_STREAMS,
};
pub use replay::{ReplayWindow, DEFAULT_REPLAY_WINDOW};
