//! One direction of one link: a [`Sender`] that seals leader states into frames and a
//! [`Receiver`] that opens them, in one of the six [`Mode`]s.
//!
//! # Streams
//!
//! Every frame belongs to a *stream* ([`StreamId`], in the header): in the session modes the
//! stream is one Noise session of the link (its id comes from the handshake, see
//! [`crate::handshake`]); in the other modes it is one start of the sender, which draws a
//! random 64-bit id from the operating system when it is created. A stream has its own key
//! (session modes: the handshake's split; aead modes: HKDF over the pre-shared secret, the
//! fleet, both ends, the stream id and the epoch), its own sequence numbers from 0, its own
//! replay window and, in the chaos modes, its own keystream (index = sequence number). So no
//! two starts and no two sessions ever share a (key, nonce) pair, whatever the clocks do: two
//! leader starts within one second differ in their random stream ids, or (session modes) in
//! both ends' fresh ephemeral keys.
//!
//! Receiving follows one order, whatever the mode:
//!
//! 1. check and parse the frame ([`Refusal::Malformed`]);
//! 2. the mode and the sender id must be the ones this link expects ([`Refusal::WrongMode`],
//!    [`Refusal::UnknownSender`]);
//! 3. find the frame's stream: session modes, one of the installed sessions
//!    ([`Refusal::UnknownSession`]); aead modes, the current start or — after the tag verifies
//!    under that start's key and its time stamp is newer than every accepted frame's — a newer
//!    start ([`Refusal::StaleStream`]); unauthenticated modes, any of the last
//!    [`UNAUTHENTICATED_STREAMS`] streams seen;
//! 4. authenticated modes: the epoch (one either side of the stream's, [`Refusal::WrongEpoch`]),
//!    then the tag over header and ciphertext ([`Refusal::Authentication`], one opaque variant);
//! 5. the replay window ([`Refusal::Replay`], [`Refusal::TooOld`]) — checked, not yet recorded;
//! 6. chaos modes: the keystream seek, at most `max_sequence_jump` frames per frame
//!    ([`Refusal::TooFarAhead`], [`Refusal::Syncing`]), then unmasking;
//! 7. the values must be finite ([`Refusal::Malformed`]);
//! 8. only now the sequence number is recorded (and an authenticated next-epoch frame moves the
//!    stream's epoch on).
//!
//! # What a forged frame can do
//!
//! In `plain` and `chaos` nothing is authenticated: anyone can forge frames (those modes exist
//! to reproduce the paper and to measure attacks). But no forged frame can lock a receiver
//! out: epochs are not followed there (they name no key), a new stream id only adds one of
//! [`UNAUTHENTICATED_STREAMS`] streams, and a stream that refuses
//! [`REJOIN_AFTER_REFUSALS`] frames in a row starts over, so a receiver hears its real sender
//! again within that many frames after a forgery stops. In the authenticated modes only a key
//! holder can move a receiver's state.
//!
//! # Stream order
//!
//! Every [`Accepted`] frame says its stream's [`StreamOrder`]: a counter of the receiver,
//! taken when it installs a session, follows a new start, or starts a stream over. Whoever
//! holds the newest state (a follower node) replaces it only with a frame of a higher order,
//! or of the same order and a higher sequence number, and so follows the receiver:
//!
//! * a stream started over after a forged far-ahead frame is newer than the forgery, so the
//!   real sender is followed again after at most [`REJOIN_AFTER_REFUSALS`] frames, and the
//!   same forgery never costs more;
//! * a frame of an older session or start never replaces state held from a newer one; the
//!   previous session ends at the first frame accepted under the new one (until then its
//!   frames, sealed before the sender switched, are still the newest);
//! * pre-shared-key modes keep one start: a newer one replaces it, and the older one's
//!   frames are refused ([`Refusal::StaleStream`]);
//! * unauthenticated modes cannot tell a forged stream id from a real one: an older stream
//!   that gets [`FOLLOW_OLDER_STREAM_AFTER`] frames accepted more than the newest becomes the
//!   newest again, so a forged stream id costs at most that many frames, while the frames
//!   of an old stream interleaved with a newer one that keeps speaking never win.
//!
//! # Chaos keystream seeks are bounded
//!
//! Unmasking frame `k` needs the map iterated `k` times from the key's initial state. A
//! receiver iterates at most `max_sequence_jump` frames' worth of keystream per frame
//! ([`DEFAULT_MAX_SEQUENCE_JUMP`] = 2¹⁶ ≈ a few ms): a receiver joining a stream late
//! (sequence 10⁶ after 5.5 h at 50 Hz) catches up over ⌈k / 2¹⁶⌉ frames, refusing them as
//! [`Refusal::Syncing`] meanwhile, and then decodes every frame; an authenticated stream
//! follows any jump this way. In `chaos` a synchronised stream refuses a jump beyond the
//! budget ([`Refusal::TooFarAhead`]); the catch-up there works on a copy of the keystream that
//! a forged far-ahead frame can delay but never push past the real sender.
//!
//! # Epochs and the usage limit (pre-shared-key modes)
//!
//! A sender seals at most `frames_per_epoch` frames per epoch (default
//! [`DEFAULT_FRAMES_PER_EPOCH`] = 2³⁰) and then refuses with [`SealError::UsageLimit`] until
//! [`Sender::rotate_epoch`] is called; the receiver follows an authenticated next-epoch frame.
//! Why 2³⁰: with counter nonces ChaCha20-Poly1305 never reuses a nonce below 2⁶⁴ frames and its
//! confidentiality bound is not reached by any realistic count, so the limit is a rotation
//! policy: it bounds how much traffic one derived key protects to about 124 days at 100 Hz,
//! below the conservative 2³² messages per key often used for AEADs. Sessions have their own
//! limits (see [`crate::handshake`]).
//!
//! # Files
//!
//! This file holds what both ends share (the modes' secrets, [`LinkConfig`], session keys);
//! `sender.rs` seals ([`Sender`]), `refusal.rs` names why a frame is refused ([`Refusal`]),
//! `receiver.rs` opens ([`Receiver`]).

use robosync_chaos::{ChaosKey, KeyError, MaskVariant, Masker};

use crate::frame::{KeyEpoch, Mode, NodeId, StreamId, MAX_VALUES};
use crate::keys::{FleetTag, LinkKey, PresharedKey};
use crate::replay::{ReplayWindow, WindowSizeError, DEFAULT_REPLAY_WINDOW};

mod receiver;
mod refusal;
mod sender;

pub use receiver::{Accepted, Receiver, StreamOrder};
pub use refusal::{Refusal, RefusalReason};
pub use sender::{SealError, Sender};

/// Default usage limit: frames sealed under one key epoch (2³⁰, see the module docs).
pub const DEFAULT_FRAMES_PER_EPOCH: u64 = 1 << 30;
/// Default keystream seek budget of the chaos modes: frames a receiver iterates the map
/// forward per received frame (2¹⁶ frames ≈ 1.3 ms of map iterations per sample here).
pub const DEFAULT_MAX_SEQUENCE_JUMP: u64 = 1 << 16;
/// Streams an unauthenticated receiver keeps apart (a forged stream id evicts the least
/// recently used one, never the one the real sender is using right now).
pub const UNAUTHENTICATED_STREAMS: usize = 4;
/// An unauthenticated stream that refuses this many frames in a row starts over.
pub const REJOIN_AFTER_REFUSALS: u32 = 64;
/// An unauthenticated stream older than the newest becomes the newest again once this many
/// more of its frames than of the newest one's were accepted (the real sender speaking on
/// after a forged frame opened a stream of its own).
pub const FOLLOW_OLDER_STREAM_AFTER: u32 = 64;
/// Sessions a receiver keeps: the current one and the one before it (during a rekey).
pub const SESSIONS_KEPT: usize = 2;

/// The chaotic mask of the chaos modes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChaosMask {
    /// The shared chaotic key (map parameters, initial state, masked component, amplitude).
    pub key: ChaosKey,
    /// Which keystream sample masks which value; the keystream has [`MAX_VALUES`] samples per
    /// frame in [`MaskVariant::PerValue`].
    pub variant: MaskVariant,
}

impl ChaosMask {
    fn masker(&self, cache_frames: usize) -> Masker {
        Masker::new(&self.key, self.variant, MAX_VALUES, cache_frames)
    }
}

/// The secrets of a link, one variant per [`Mode`]: a mode cannot be built without its keys.
#[derive(Clone, Debug)]
pub enum LinkSecret {
    /// No secret (mode `none`).
    Plain,
    /// The paper's mask only.
    Chaos(ChaosMask),
    /// ChaCha20-Poly1305 under keys derived from the pre-shared secret.
    Aead(PresharedKey),
    /// The mask inside ChaCha20-Poly1305.
    ChaosAead {
        /// The chaotic mask.
        mask: ChaosMask,
        /// The pre-shared secret.
        psk: PresharedKey,
    },
    /// ChaCha20-Poly1305 under per-link session keys, installed after each handshake
    /// ([`Sender::install_session`], [`Receiver::install_session`]).
    Session,
    /// The mask inside a per-link session.
    ChaosSession(ChaosMask),
}

/// A link in a pre-shared-key mode (`aead`, `chaos+aead`) built without its pre-shared key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("mode {mode} needs a pre-shared key (a `robosync keygen` key file)")]
pub struct MissingPsk {
    /// The mode that needs it.
    pub mode: Mode,
}

impl LinkSecret {
    /// The secret of a link in `mode`: the chaotic `mask` for the masked modes, the
    /// pre-shared key `psk` for `aead` and `chaos+aead` (an error without one); what the mode
    /// does not use is dropped. The session modes get their keys from each handshake.
    pub fn of_mode(
        mode: Mode,
        mask: ChaosMask,
        psk: Option<&PresharedKey>,
    ) -> Result<Self, MissingPsk> {
        let psk = || psk.cloned().ok_or(MissingPsk { mode });
        Ok(match mode {
            Mode::None => LinkSecret::Plain,
            Mode::Chaos => LinkSecret::Chaos(mask),
            Mode::Aead => LinkSecret::Aead(psk()?),
            Mode::ChaosAead => LinkSecret::ChaosAead { mask, psk: psk()? },
            Mode::Session => LinkSecret::Session,
            Mode::ChaosSession => LinkSecret::ChaosSession(mask),
        })
    }

    /// The mode these secrets select.
    pub fn mode(&self) -> Mode {
        match self {
            LinkSecret::Plain => Mode::None,
            LinkSecret::Chaos(_) => Mode::Chaos,
            LinkSecret::Aead(_) => Mode::Aead,
            LinkSecret::ChaosAead { .. } => Mode::ChaosAead,
            LinkSecret::Session => Mode::Session,
            LinkSecret::ChaosSession(_) => Mode::ChaosSession,
        }
    }

    fn parts(&self) -> (Option<&ChaosMask>, Option<&PresharedKey>) {
        match self {
            LinkSecret::Plain | LinkSecret::Session => (None, None),
            LinkSecret::Chaos(m) | LinkSecret::ChaosSession(m) => (Some(m), None),
            LinkSecret::Aead(k) => (None, Some(k)),
            LinkSecret::ChaosAead { mask, psk } => (Some(mask), Some(psk)),
        }
    }
}

/// The keys of one session of one link direction, as a handshake produced them: the session
/// id (in every frame's header) and the ChaCha20-Poly1305 key of the direction
/// sender → receiver. Wiped on drop.
#[derive(Clone)]
pub struct SessionKeys {
    /// The session id.
    pub id: StreamId,
    key: LinkKey,
}

impl SessionKeys {
    /// Keys from raw parts (the handshake, test vectors, the simulator).
    pub fn new(id: StreamId, key: LinkKey) -> Self {
        Self { id, key }
    }

    /// The frame key of the session.
    pub fn key(&self) -> &LinkKey {
        &self.key
    }
}

impl core::fmt::Debug for SessionKeys {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SessionKeys")
            .field("id", &self.id)
            .finish_non_exhaustive()
    }
}

/// Settings shared by both ends of one link direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkConfig {
    /// The fleet (part of every pre-shared-key derivation).
    pub fleet: FleetTag,
    /// The sending node (the leader).
    pub sender: NodeId,
    /// The receiving node (a follower).
    pub receiver: NodeId,
    /// Replay window size in frames (multiple of 64; default 1024).
    pub replay_window: usize,
    /// Usage limit: frames sealed per key epoch (default 2³⁰; pre-shared-key modes).
    pub frames_per_epoch: u64,
    /// Epoch a sender starts in (pre-shared-key modes; default 0).
    pub initial_epoch: KeyEpoch,
    /// Chaos modes: keystream seek budget, frames per received frame (default 2¹⁶).
    pub max_sequence_jump: u64,
}

impl LinkConfig {
    /// Defaults for the link `sender → receiver` of the unnamed fleet.
    pub fn new(sender: NodeId, receiver: NodeId) -> Self {
        Self {
            fleet: FleetTag::default(),
            sender,
            receiver,
            replay_window: DEFAULT_REPLAY_WINDOW,
            frames_per_epoch: DEFAULT_FRAMES_PER_EPOCH,
            initial_epoch: KeyEpoch(0),
            max_sequence_jump: DEFAULT_MAX_SEQUENCE_JUMP,
        }
    }

    /// The same link in fleet `name`.
    pub fn in_fleet(mut self, name: &str) -> Self {
        self.fleet = FleetTag::from_name(name);
        self
    }
}

/// A link configuration that cannot work.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// Bad replay window size.
    #[error(transparent)]
    ReplayWindow(#[from] WindowSizeError),
    /// A usage limit of zero frames.
    #[error("frames_per_epoch is 0; use at least 1 (default {DEFAULT_FRAMES_PER_EPOCH})")]
    ZeroUsageLimit,
    /// A seek budget of zero frames.
    #[error("max_sequence_jump is 0; use at least 1 (default {DEFAULT_MAX_SEQUENCE_JUMP})")]
    ZeroSequenceJump,
    /// The chaotic key is not usable.
    #[error("chaos key: {0}")]
    ChaosKey(#[from] KeyError),
    /// The operating system's random source failed (a stream id could not be drawn).
    #[error("could not draw a random stream id from the operating system: {0}")]
    Random(String),
}

fn validate(config: &LinkConfig, secret: &LinkSecret) -> Result<ReplayWindow, ConfigError> {
    let window = ReplayWindow::new(config.replay_window)?;
    if config.frames_per_epoch == 0 {
        return Err(ConfigError::ZeroUsageLimit);
    }
    if config.max_sequence_jump == 0 {
        return Err(ConfigError::ZeroSequenceJump);
    }
    if let (Some(mask), _) = secret.parts() {
        validate_key(&mask.key)?;
    }
    Ok(window)
}

/// Keys that passed [`ChaosKey::validate`] on this thread, most recent first.
const VALID_KEYS_KEPT: usize = 4;

thread_local! {
    static VALID_KEYS: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`ChaosKey::validate`] (10⁴ warm-up iterations of the map), remembered for the last few
/// keys that passed on this thread: a simulation builds a sender and a receiver per link and
/// a sweep a network per point, all with the same key. The verdict is a function of the key's
/// bits (compared through their round-trip text), so remembering it changes nothing.
fn validate_key(key: &ChaosKey) -> Result<(), KeyError> {
    let bits = format!("{key:?}");
    if VALID_KEYS.with(|v| v.borrow().contains(&bits)) {
        return Ok(());
    }
    key.validate()?;
    VALID_KEYS.with(|v| {
        let mut v = v.borrow_mut();
        v.insert(0, bits);
        v.truncate(VALID_KEYS_KEPT);
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_remembered_key_verdict_is_the_verdict_of_the_key() {
        let good = ChaosKey::paper();
        let mut bad = good;
        bad.params.b = 1.5; // the x_2 recursion expands: the warm-up diverges
        let mut tiny = good;
        tiny.initial.0[0] = -0.0;
        for _ in 0..2 {
            assert_eq!(validate_key(&good), good.validate());
            assert_eq!(validate_key(&bad), bad.validate());
            assert!(validate_key(&bad).is_err());
            assert_eq!(validate_key(&tiny), tiny.validate());
        }
        // More keys than are kept: the oldest is checked again, with the same verdict.
        for k in 0..(2 * VALID_KEYS_KEPT) {
            let key = good.with_perturbed_xa1(1e-9 * (k + 1) as f64);
            assert_eq!(validate_key(&key), key.validate());
        }
        assert_eq!(validate_key(&good), Ok(()));
    }
}
