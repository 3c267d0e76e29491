//! # robosync-link: how the leader's state travels to the followers
//!
//! One versioned frame format ([`frame`]) carries the leader's state
//! ([`LeaderState`]: position, velocity and, in feed-forward mode, acceleration) in every
//! channel mode:
//!
//! | mode         | payload on the wire                        | integrity | freshness       |
//! |--------------|--------------------------------------------|-----------|-----------------|
//! | `plain`      | the values                                 | none      | replay window   |
//! | `chaos`      | the values + `A·s(k)` (the paper's mask)   | none      | replay window   |
//! | `aead`       | ChaCha20-Poly1305 ciphertext + tag         | yes       | replay window   |
//! | `chaos+aead` | the masked values, then encrypted          | yes       | replay window   |
//!
//! The chaotic mask reproduces the paper (keystream index `k` = the frame's sequence
//! number); it is not cryptography — it has no integrity, no freshness, and its state leaks
//! from a few known plaintexts. The authenticated modes are the ones for deployment: the
//! whole header is the associated data, the nonce is `epoch || sequence`, per-direction keys
//! come from HKDF-SHA256 over a pre-shared secret ([`keys`]), and a receiver accepts each
//! sequence number at most once through an RFC 6479-style sliding window ([`replay`]).
//!
//! Design choices: data types are apart from their encoding, and decoding is
//! check-then-parse with no allocation, so any byte string gives an error, never a panic.
//! A failed authentication is one opaque [`Refusal::Authentication`]; every refusal has a
//! countable [`RefusalReason`]. The crate reads no clock and no global RNG: time stamps
//! come from the caller and the [`channel`] model is seeded.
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

pub use channel::{ChannelModel, ChannelParams, ChannelStats, Delivery};
pub use frame::{FrameError, Header, KeyEpoch, LeaderState, Mode, NodeId, StreamId};
pub use keys::{generate_key_file, load_key_file, FleetTag, KeyFileError, LinkKey, PresharedKey};
pub use link::{
    Accepted, ChaosMask, ConfigError, LinkConfig, LinkSecret, Receiver, Refusal, RefusalReason,
    SealError, Sender, SessionKeys, DEFAULT_FRAMES_PER_EPOCH, DEFAULT_MAX_SEQUENCE_JUMP,
    REJOIN_AFTER_REFUSALS, SESSIONS_KEPT, UNAUTHENTICATED_STREAMS,
};
pub use replay::{ReplayWindow, DEFAULT_REPLAY_WINDOW};
