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

use robosync_chaos::{ChaosKey, KeyError, KeystreamError, MaskVariant, Masker};

use crate::crypto::{nonce, session_nonce, Cipher};
use crate::frame::{
    decode, read_values, state_from_values, write_values, FrameError, Header, KeyEpoch,
    LeaderState, Mode, NodeId, StreamId, HEADER_LEN, MAX_VALUES, PAYLOAD_LEN_PVA,
};
use crate::keys::{FleetTag, LinkKey, PresharedKey};
use crate::replay::{ReplayRefusal, ReplayWindow, WindowSizeError, DEFAULT_REPLAY_WINDOW};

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
    /// No secret.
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

impl LinkSecret {
    /// The mode these secrets select.
    pub fn mode(&self) -> Mode {
        match self {
            LinkSecret::Plain => Mode::Plain,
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
        mask.key.validate()?;
    }
    Ok(window)
}

/// Why a sender refused to seal a frame.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SealError {
    /// The state holds NaN or an infinity.
    #[error("leader state {field} is {value}; only finite values can be sent")]
    NonFinite {
        /// Which value.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The epoch's usage limit is reached.
    #[error("{limit} frames sealed in {epoch}, its usage limit; call rotate_epoch() to go on (frames_per_epoch sets the limit)")]
    UsageLimit {
        /// The exhausted epoch.
        epoch: KeyEpoch,
        /// The limit.
        limit: u64,
    },
    /// Sequence number `u64::MAX` was used: the stream can send no more frames.
    #[error("sequence numbers of this stream are exhausted (u64::MAX reached); start a new one")]
    SequenceExhausted,
    /// Epoch `u32::MAX` was reached and cannot rotate further.
    #[error("key epochs of this stream are exhausted (u32::MAX reached); restart the sender")]
    EpochExhausted,
    /// Session modes: no session is installed (the handshake has not completed), or the
    /// session reached its limit.
    #[error(
        "no session with the receiver yet (or the last one expired); the handshake installs one"
    )]
    NoSession,
    /// The chaotic keystream failed.
    #[error("chaotic mask: {0}")]
    Keystream(#[from] KeystreamError),
}

/// The sending side of one stream.
struct SendStream {
    id: StreamId,
    epoch: KeyEpoch,
    cipher: Option<Cipher>,
    masker: Option<Masker>,
    next_sequence: Option<u64>,
    frames_in_epoch: u64,
    /// Session modes: most frames this session may seal.
    frame_limit: u64,
}

/// The sending end of a link direction.
pub struct Sender {
    config: LinkConfig,
    mode: Mode,
    mask: Option<ChaosMask>,
    psk: Option<PresharedKey>,
    stream: Option<SendStream>,
}

impl core::fmt::Debug for Sender {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Sender")
            .field("config", &self.config)
            .field("mode", &self.mode)
            .field("stream", &self.stream.as_ref().map(|s| s.id))
            .field("next_sequence", &self.next_sequence())
            .finish_non_exhaustive()
    }
}

impl Sender {
    /// A sender for `config.sender → config.receiver`. In the pre-shared-key and
    /// unauthenticated modes it starts a stream with a random id from the operating system;
    /// in the session modes it seals nothing until [`install_session`](Self::install_session).
    pub fn new(config: LinkConfig, secret: &LinkSecret) -> Result<Self, ConfigError> {
        let id = if secret.mode().is_session() {
            StreamId(0)
        } else {
            StreamId::random().map_err(|e| ConfigError::Random(e.to_string()))?
        };
        Self::with_stream(config, secret, id)
    }

    /// As [`new`](Self::new) with a given stream id (deterministic simulations and tests;
    /// the id must never be reused with the same secret — use `new` on real robots).
    pub fn with_stream(
        config: LinkConfig,
        secret: &LinkSecret,
        id: StreamId,
    ) -> Result<Self, ConfigError> {
        validate(&config, secret)?;
        let (mask, psk) = secret.parts();
        let mode = secret.mode();
        let mut tx = Self {
            config,
            mode,
            mask: mask.copied(),
            psk: psk.cloned(),
            stream: None,
        };
        if !mode.is_session() {
            let cipher = tx
                .psk
                .as_ref()
                .map(|p| Cipher::new(&tx.derive(p, id, config.initial_epoch)));
            tx.stream = Some(SendStream {
                id,
                epoch: config.initial_epoch,
                cipher,
                masker: tx
                    .mask
                    .map(|m| m.masker(robosync_chaos::DEFAULT_CACHE_FRAMES)),
                next_sequence: Some(0),
                frames_in_epoch: 0,
                frame_limit: u64::MAX,
            });
        }
        Ok(tx)
    }

    fn derive(&self, psk: &PresharedKey, id: StreamId, epoch: KeyEpoch) -> LinkKey {
        psk.derive_link_key(
            &self.config.fleet,
            self.config.sender,
            self.config.receiver,
            id,
            epoch,
        )
    }

    /// Session modes: seal from now on under `keys`, from sequence number 0, at most
    /// `frame_limit` frames (the handshake's reject-after count). Replaces any earlier
    /// session (its receiver keeps the previous one for a grace period).
    pub fn install_session(&mut self, keys: &SessionKeys, frame_limit: u64) {
        self.stream = Some(SendStream {
            id: keys.id,
            epoch: KeyEpoch(0),
            cipher: Some(Cipher::new(&keys.key)),
            masker: self
                .mask
                .map(|m| m.masker(robosync_chaos::DEFAULT_CACHE_FRAMES)),
            next_sequence: Some(0),
            frames_in_epoch: 0,
            frame_limit,
        });
    }

    /// Session modes: stop sealing (the session expired or the receiver went away).
    pub fn drop_session(&mut self) {
        if self.mode.is_session() {
            self.stream = None;
        }
    }

    /// The mode of this link.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// The current stream (start or session), if any.
    pub fn stream(&self) -> Option<StreamId> {
        self.stream.as_ref().map(|s| s.id)
    }

    /// The current key epoch.
    pub fn epoch(&self) -> KeyEpoch {
        self.stream.as_ref().map(|s| s.epoch).unwrap_or_default()
    }

    /// The sequence number the next frame gets (`None` once exhausted or without a stream).
    pub fn next_sequence(&self) -> Option<u64> {
        self.stream.as_ref().and_then(|s| s.next_sequence)
    }

    /// Frames sealed in the current stream.
    pub fn frames_sealed(&self) -> u64 {
        self.stream
            .as_ref()
            .map(|s| s.next_sequence.unwrap_or(u64::MAX))
            .unwrap_or(0)
    }

    /// Frames left in the current epoch before [`SealError::UsageLimit`].
    pub fn frames_left_in_epoch(&self) -> u64 {
        self.config.frames_per_epoch - self.stream.as_ref().map(|s| s.frames_in_epoch).unwrap_or(0)
    }

    /// Continues the current stream at sequence number `sequence` (only forwards: a smaller
    /// number is ignored, so no number is ever used twice in a stream).
    pub fn resume_at(&mut self, sequence: u64) {
        if let Some(s) = &mut self.stream {
            if s.next_sequence.is_some_and(|n| n < sequence) {
                s.next_sequence = Some(sequence);
            }
        }
    }

    /// Moves to the next key epoch: a fresh derived key and a fresh usage budget.
    pub fn rotate_epoch(&mut self) -> Result<KeyEpoch, SealError> {
        let Some(s) = &self.stream else {
            return Err(SealError::NoSession);
        };
        let (id, next) = (
            s.id,
            KeyEpoch(s.epoch.0.checked_add(1).ok_or(SealError::EpochExhausted)?),
        );
        let cipher = self
            .psk
            .as_ref()
            .map(|p| Cipher::new(&self.derive(p, id, next)));
        if let Some(s) = &mut self.stream {
            if cipher.is_some() {
                s.cipher = cipher;
            }
            s.epoch = next;
            s.frames_in_epoch = 0;
        }
        Ok(next)
    }

    /// Seals `state`, time-stamped `timestamp_ns`, into a new frame.
    pub fn seal(&mut self, state: &LeaderState, timestamp_ns: u64) -> Result<Vec<u8>, SealError> {
        let mut out = Vec::with_capacity(crate::frame::MAX_FRAME_LEN);
        self.seal_into(state, timestamp_ns, &mut out)?;
        Ok(out)
    }

    /// Seals `state` into `out` (cleared first) and returns the frame's header.
    pub fn seal_into(
        &mut self,
        state: &LeaderState,
        timestamp_ns: u64,
        out: &mut Vec<u8>,
    ) -> Result<Header, SealError> {
        if let Some((field, value)) = state.first_non_finite() {
            return Err(SealError::NonFinite { field, value });
        }
        let mode = self.mode;
        let limit = self.config.frames_per_epoch;
        let sender = self.config.sender;
        let Some(s) = &mut self.stream else {
            return Err(SealError::NoSession);
        };
        if !mode.is_session() && s.frames_in_epoch >= limit {
            return Err(SealError::UsageLimit {
                epoch: s.epoch,
                limit,
            });
        }
        let sequence = s.next_sequence.ok_or(SealError::SequenceExhausted)?;
        if mode.is_session() && sequence >= s.frame_limit {
            return Err(SealError::NoSession);
        }
        let (mut values, n) = state.to_values();
        if let Some(m) = &mut s.masker {
            m.mask(sequence, &mut values[..n])?;
        }
        let header = Header {
            mode,
            payload_len: if n == MAX_VALUES { 48 } else { 32 },
            sender,
            epoch: s.epoch,
            stream: s.id,
            sequence,
            timestamp_ns,
        };
        let header_bytes = header.to_bytes();
        out.clear();
        out.extend_from_slice(&header_bytes);
        write_values(&values[..n], out);
        if let Some(c) = &s.cipher {
            let n = if mode.is_session() {
                session_nonce(sequence)
            } else {
                nonce(s.epoch, sequence)
            };
            let tag = c.seal_in_place(&n, &header_bytes, &mut out[HEADER_LEN..]);
            out.extend_from_slice(&tag);
        }
        s.next_sequence = sequence.checked_add(1);
        s.frames_in_epoch += 1;
        Ok(header)
    }
}

/// Why a receiver refused a frame. Count them by [`Refusal::reason`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Refusal {
    /// Not a well-formed frame (or, after opening, a non-finite value).
    #[error("malformed frame: {0}")]
    Malformed(#[from] FrameError),
    /// A frame of another mode.
    #[error("frame mode is {found}, this link expects {expected}; configure both ends with the same mode")]
    WrongMode {
        /// The link's mode.
        expected: Mode,
        /// The frame's mode.
        found: Mode,
    },
    /// A frame from a node this link does not listen to.
    #[error("frame is from {found}, this link listens to {expected}")]
    UnknownSender {
        /// The link's sender.
        expected: NodeId,
        /// The frame's sender.
        found: NodeId,
    },
    /// A key epoch other than the previous, current or next one of its stream.
    #[error(
        "frame is sealed in {found}, the stream is in {current} and accepts one epoch either side"
    )]
    WrongEpoch {
        /// The stream's current epoch.
        current: KeyEpoch,
        /// The frame's epoch.
        found: KeyEpoch,
    },
    /// The tag did not verify. Deliberately says nothing more.
    #[error("authentication failed")]
    Authentication,
    /// Session modes: the frame's session is not one the receiver holds (no handshake yet, a
    /// session of an earlier start, or one that expired).
    #[error("frame is of {stream}, which is not a session of this receiver")]
    UnknownSession {
        /// The frame's session id.
        stream: StreamId,
    },
    /// Aead modes: an authentic frame of another start of the sender, not newer than what was
    /// accepted (an old recording).
    #[error(
        "frame is of {stream}, an earlier start of the sender than the frames accepted so far"
    )]
    StaleStream {
        /// The frame's stream id.
        stream: StreamId,
    },
    /// The sequence number was accepted before.
    #[error("frame {sequence} was already accepted (replay or duplicate)")]
    Replay {
        /// The frame's sequence number.
        sequence: u64,
    },
    /// Left of the replay window.
    #[error(
        "frame {sequence} is left of the replay window (oldest acceptable {oldest_acceptable})"
    )]
    TooOld {
        /// The frame's sequence number.
        sequence: u64,
        /// The oldest sequence number the window accepts.
        oldest_acceptable: u64,
    },
    /// `chaos`: further ahead than the seek budget of one frame.
    #[error("frame {sequence} is {jump} frames ahead of the keystream, more than max_sequence_jump = {max_jump}")]
    TooFarAhead {
        /// The frame's sequence number.
        sequence: u64,
        /// How far ahead.
        jump: u64,
        /// The limit.
        max_jump: u64,
    },
    /// Chaos modes: the receiver is still iterating its keystream towards the stream's
    /// sequence numbers (a late join); later frames will decode.
    #[error("keystream catching up: {remaining} frames to go before frame {sequence} decodes")]
    Syncing {
        /// The frame's sequence number.
        sequence: u64,
        /// Frames of keystream still to compute.
        remaining: u64,
    },
    /// Chaos modes: the keystream could not produce the mask.
    #[error("chaotic mask: {0}")]
    Keystream(KeystreamError),
}

/// The kind of a [`Refusal`], for counting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[non_exhaustive]
pub enum RefusalReason {
    /// [`Refusal::Malformed`].
    Malformed,
    /// [`Refusal::WrongMode`].
    WrongMode,
    /// [`Refusal::UnknownSender`].
    UnknownSender,
    /// [`Refusal::WrongEpoch`].
    WrongEpoch,
    /// [`Refusal::Authentication`].
    Authentication,
    /// [`Refusal::UnknownSession`].
    UnknownSession,
    /// [`Refusal::StaleStream`].
    StaleStream,
    /// [`Refusal::Replay`].
    Replay,
    /// [`Refusal::TooOld`].
    TooOld,
    /// [`Refusal::TooFarAhead`].
    TooFarAhead,
    /// [`Refusal::Syncing`].
    Syncing,
    /// [`Refusal::Keystream`].
    Keystream,
}

impl RefusalReason {
    /// Every reason, in declaration order.
    pub const ALL: [RefusalReason; 12] = [
        RefusalReason::Malformed,
        RefusalReason::WrongMode,
        RefusalReason::UnknownSender,
        RefusalReason::WrongEpoch,
        RefusalReason::Authentication,
        RefusalReason::UnknownSession,
        RefusalReason::StaleStream,
        RefusalReason::Replay,
        RefusalReason::TooOld,
        RefusalReason::TooFarAhead,
        RefusalReason::Syncing,
        RefusalReason::Keystream,
    ];

    /// A snake_case name for summaries.
    pub const fn as_str(self) -> &'static str {
        match self {
            RefusalReason::Malformed => "malformed",
            RefusalReason::WrongMode => "wrong_mode",
            RefusalReason::UnknownSender => "unknown_sender",
            RefusalReason::WrongEpoch => "wrong_epoch",
            RefusalReason::Authentication => "authentication",
            RefusalReason::UnknownSession => "unknown_session",
            RefusalReason::StaleStream => "stale_stream",
            RefusalReason::Replay => "replay",
            RefusalReason::TooOld => "too_old",
            RefusalReason::TooFarAhead => "too_far_ahead",
            RefusalReason::Syncing => "syncing",
            RefusalReason::Keystream => "keystream",
        }
    }
}

impl Refusal {
    /// The kind of this refusal.
    pub fn reason(&self) -> RefusalReason {
        match self {
            Refusal::Malformed(_) => RefusalReason::Malformed,
            Refusal::WrongMode { .. } => RefusalReason::WrongMode,
            Refusal::UnknownSender { .. } => RefusalReason::UnknownSender,
            Refusal::WrongEpoch { .. } => RefusalReason::WrongEpoch,
            Refusal::Authentication => RefusalReason::Authentication,
            Refusal::UnknownSession { .. } => RefusalReason::UnknownSession,
            Refusal::StaleStream { .. } => RefusalReason::StaleStream,
            Refusal::Replay { .. } => RefusalReason::Replay,
            Refusal::TooOld { .. } => RefusalReason::TooOld,
            Refusal::TooFarAhead { .. } => RefusalReason::TooFarAhead,
            Refusal::Syncing { .. } => RefusalReason::Syncing,
            Refusal::Keystream(_) => RefusalReason::Keystream,
        }
    }
}

impl From<ReplayRefusal> for Refusal {
    fn from(r: ReplayRefusal) -> Self {
        match r {
            ReplayRefusal::Duplicate { sequence } => Refusal::Replay { sequence },
            ReplayRefusal::TooOld {
                sequence,
                oldest_acceptable,
            } => Refusal::TooOld {
                sequence,
                oldest_acceptable,
            },
        }
    }
}

/// An accepted frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accepted {
    /// Its header (stream, sequence number, time stamp, epoch, …).
    pub header: Header,
    /// The leader state it carried.
    pub state: LeaderState,
}

/// Where a receiving stream's keystream stands.
#[derive(Clone, Debug)]
enum Keystream {
    /// Frames are unmasked directly (within the seek budget).
    Synced(Masker),
    /// Catching up: a copy iterated towards the stream's frames, adopted once it reaches one.
    Joining(Masker),
}

/// The receiving side of one stream.
struct RecvStream {
    id: StreamId,
    epoch: KeyEpoch,
    /// Authenticated modes: ciphers of the epochs accepted (aead: previous, current, next;
    /// session: the one key).
    ciphers: Vec<(KeyEpoch, Cipher)>,
    window: ReplayWindow,
    keystream: Option<Keystream>,
    refusals_in_a_row: u32,
    last_used: u64,
    newest_timestamp_ns: u64,
}

/// The receiving end of a link direction.
pub struct Receiver {
    config: LinkConfig,
    mode: Mode,
    mask: Option<ChaosMask>,
    psk: Option<PresharedKey>,
    /// Unauthenticated: up to [`UNAUTHENTICATED_STREAMS`]; aead: the current start; session:
    /// newest first, up to [`SESSIONS_KEPT`].
    streams: Vec<RecvStream>,
    uses: u64,
}

impl core::fmt::Debug for Receiver {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Receiver")
            .field("config", &self.config)
            .field("mode", &self.mode)
            .field(
                "streams",
                &self.streams.iter().map(|s| s.id).collect::<Vec<_>>(),
            )
            .finish_non_exhaustive()
    }
}

impl Receiver {
    /// A receiver for `config.sender → config.receiver`. In chaos modes the keystream cache
    /// covers the whole replay window, so every frame the window accepts can be unmasked.
    pub fn new(config: LinkConfig, secret: &LinkSecret) -> Result<Self, ConfigError> {
        validate(&config, secret)?;
        let (mask, psk) = secret.parts();
        Ok(Self {
            config,
            mode: secret.mode(),
            mask: mask.copied(),
            psk: psk.cloned(),
            streams: Vec::new(),
            uses: 0,
        })
    }

    /// The mode of this link.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// The key epoch of the most recently used stream.
    pub fn epoch(&self) -> KeyEpoch {
        self.newest().map(|s| s.epoch).unwrap_or_default()
    }

    /// The streams held, most recently used first.
    pub fn streams(&self) -> Vec<StreamId> {
        let mut v: Vec<&RecvStream> = self.streams.iter().collect();
        v.sort_by_key(|s| core::cmp::Reverse(s.last_used));
        v.into_iter().map(|s| s.id).collect()
    }

    /// The replay window of the most recently used stream.
    pub fn window(&self) -> Option<&ReplayWindow> {
        self.newest().map(|s| &s.window)
    }

    fn newest(&self) -> Option<&RecvStream> {
        self.streams.iter().max_by_key(|s| s.last_used)
    }

    fn fresh_stream(
        &self,
        id: StreamId,
        epoch: KeyEpoch,
        ciphers: Vec<(KeyEpoch, Cipher)>,
    ) -> RecvStream {
        RecvStream {
            id,
            epoch,
            ciphers,
            // validate() checked the size in new().
            window: ReplayWindow::new(self.config.replay_window).unwrap_or_default(),
            keystream: self
                .mask
                .map(|m| Keystream::Joining(m.masker(self.config.replay_window))),
            refusals_in_a_row: 0,
            last_used: 0,
            newest_timestamp_ns: 0,
        }
    }

    /// Session modes: accept frames of `keys` from now on. The session installed before stays
    /// acceptable (a rekey in flight) until the next one or [`drop_previous_session`]; older
    /// ones are forgotten, so their frames are refused.
    ///
    /// [`drop_previous_session`]: Self::drop_previous_session
    pub fn install_session(&mut self, keys: &SessionKeys) {
        if !self.mode.is_session() || self.streams.iter().any(|s| s.id == keys.id) {
            return;
        }
        self.uses += 1;
        let mut s = self.fresh_stream(
            keys.id,
            KeyEpoch(0),
            vec![(KeyEpoch(0), Cipher::new(&keys.key))],
        );
        s.last_used = self.uses;
        // Newest first; keep SESSIONS_KEPT.
        self.streams.insert(0, s);
        self.streams.truncate(SESSIONS_KEPT);
    }

    /// Session modes: forget every session but the newest (its grace period is over).
    pub fn drop_previous_session(&mut self) {
        if self.mode.is_session() {
            self.streams.truncate(1);
        }
    }

    /// Session modes: forget every session (the sender restarted or went silent).
    pub fn drop_sessions(&mut self) {
        if self.mode.is_session() {
            self.streams.clear();
        }
    }

    /// The newest installed session, if any.
    pub fn current_session(&self) -> Option<StreamId> {
        if self.mode.is_session() {
            self.streams.first().map(|s| s.id)
        } else {
            None
        }
    }

    fn aead_ciphers(
        &self,
        psk: &PresharedKey,
        id: StreamId,
        epoch: KeyEpoch,
    ) -> Vec<(KeyEpoch, Cipher)> {
        [
            epoch.0.checked_sub(1),
            Some(epoch.0),
            epoch.0.checked_add(1),
        ]
        .into_iter()
        .flatten()
        .map(|e| {
            let key = psk.derive_link_key(
                &self.config.fleet,
                self.config.sender,
                self.config.receiver,
                id,
                KeyEpoch(e),
            );
            (KeyEpoch(e), Cipher::new(&key))
        })
        .collect()
    }

    /// Opens one frame (see the [module docs](self) for the order of the checks).
    pub fn open(&mut self, bytes: &[u8]) -> Result<Accepted, Refusal> {
        let frame = decode(bytes)?;
        let h = frame.header;
        if h.mode != self.mode {
            return Err(Refusal::WrongMode {
                expected: self.mode,
                found: h.mode,
            });
        }
        if h.sender != self.config.sender {
            return Err(Refusal::UnknownSender {
                expected: self.config.sender,
                found: h.sender,
            });
        }
        let mut payload_buf = [0u8; PAYLOAD_LEN_PVA];
        let payload = &mut payload_buf[..frame.payload.len()];
        payload.copy_from_slice(frame.payload);

        // 3–4. Find (or, after authentication, make) the frame's stream.
        let mut candidate: Option<RecvStream> = None;
        let index = self.streams.iter().position(|s| s.id == h.stream);
        let open_with =
            |ciphers: &[(KeyEpoch, Cipher)], payload: &mut [u8]| -> Result<(), Refusal> {
                let cipher = ciphers
                    .iter()
                    .find(|(e, _)| *e == h.epoch)
                    .map(|(_, c)| c)
                    .ok_or(Refusal::Authentication)?;
                let tag = frame.tag.ok_or(Refusal::Authentication)?;
                let n = if h.mode.is_session() {
                    session_nonce(h.sequence)
                } else {
                    nonce(h.epoch, h.sequence)
                };
                cipher
                    .open_in_place(&n, frame.header_bytes, payload, tag)
                    .map_err(|_| Refusal::Authentication)
            };
        match (self.mode.is_session(), &self.psk, index) {
            (true, _, None) => return Err(Refusal::UnknownSession { stream: h.stream }),
            (true, _, Some(i)) => {
                if h.epoch != self.streams[i].epoch {
                    return Err(Refusal::WrongEpoch {
                        current: self.streams[i].epoch,
                        found: h.epoch,
                    });
                }
                open_with(&self.streams[i].ciphers, payload)?;
            }
            (false, Some(_), Some(i)) => {
                let s = &self.streams[i];
                if h.epoch.0.abs_diff(s.epoch.0) > 1 {
                    return Err(Refusal::WrongEpoch {
                        current: s.epoch,
                        found: h.epoch,
                    });
                }
                open_with(&s.ciphers, payload)?;
            }
            (false, Some(psk), None) => {
                // Another start of the sender: authentic under its own key, and newer than
                // everything accepted, or an old recording.
                let ciphers = self.aead_ciphers(psk, h.stream, h.epoch);
                open_with(&ciphers, payload)?;
                let newest = self.streams.iter().map(|s| s.newest_timestamp_ns).max();
                if newest.is_some_and(|t| h.timestamp_ns <= t) {
                    return Err(Refusal::StaleStream { stream: h.stream });
                }
                candidate = Some(self.fresh_stream(h.stream, h.epoch, ciphers));
            }
            (false, None, None) => {
                candidate = Some(self.fresh_stream(h.stream, h.epoch, Vec::new()));
            }
            (false, None, Some(_)) => {}
        }
        let authenticated = self.mode.is_authenticated();
        let budget = self.config.max_sequence_jump;
        let mask = self.mask;
        let cache_frames = self.config.replay_window;
        let result = match (&mut candidate, index) {
            (Some(c), _) => open_stream(
                c,
                &h,
                payload,
                authenticated,
                budget,
                mask.as_ref().map(|m| (m, cache_frames)),
            ),
            (None, Some(i)) => {
                let s = &mut self.streams[i];
                let r = open_stream(
                    s,
                    &h,
                    payload,
                    authenticated,
                    budget,
                    mask.as_ref().map(|m| (m, cache_frames)),
                );
                if r.is_err() && !authenticated {
                    s.refusals_in_a_row += 1;
                    if s.refusals_in_a_row >= REJOIN_AFTER_REFUSALS {
                        // The stream is lost (a forgery moved it, or the sender restarted
                        // at the same id): start it over.
                        let (id, epoch) = (s.id, s.epoch);
                        self.streams[i] = self.fresh_stream(id, epoch, Vec::new());
                    }
                }
                r
            }
            (None, None) => return Err(Refusal::UnknownSession { stream: h.stream }),
        };
        // A new stream is kept once its first frame decoded or started its keystream
        // catch-up (an aead one only after it authenticated and proved newer, above).
        let keep = matches!(result, Ok(_) | Err(Refusal::Syncing { .. }));
        self.uses += 1;
        let uses = self.uses;
        if let Some(mut c) = candidate {
            if keep {
                c.last_used = uses;
                c.newest_timestamp_ns = c.newest_timestamp_ns.max(h.timestamp_ns);
                if self.psk.is_some() {
                    // One start at a time: the newer start replaces the older.
                    self.streams.clear();
                } else if self.streams.len() >= UNAUTHENTICATED_STREAMS {
                    if let Some(lru) =
                        (0..self.streams.len()).min_by_key(|&i| self.streams[i].last_used)
                    {
                        self.streams.swap_remove(lru);
                    }
                }
                self.streams.push(c);
            }
        } else if let (Some(i), Ok(_)) = (index, &result) {
            let next = match &self.psk {
                Some(psk) if h.epoch.0 > self.streams[i].epoch.0 => {
                    Some(self.aead_ciphers(psk, h.stream, h.epoch))
                }
                _ => None,
            };
            let s = &mut self.streams[i];
            s.last_used = uses;
            s.refusals_in_a_row = 0;
            if let Some(ciphers) = next {
                s.ciphers = ciphers;
                s.epoch = h.epoch;
            }
        }
        let state = result?;
        Ok(Accepted { header: h, state })
    }
}

/// Steps 5–8 on one stream: window, keystream, values; records the frame on success.
fn open_stream(
    s: &mut RecvStream,
    h: &Header,
    payload: &[u8],
    authenticated: bool,
    budget: u64,
    mask: Option<(&ChaosMask, usize)>,
) -> Result<LeaderState, Refusal> {
    s.window.check(h.sequence)?;
    let mut values = [0.0; MAX_VALUES];
    let n = read_values(payload, &mut values)?;
    if let Some(ks) = &mut s.keystream {
        let seq = h.sequence;
        match ks {
            Keystream::Synced(m) => {
                let ahead = seq.saturating_sub(m.ready_frame());
                if ahead > budget {
                    if !authenticated {
                        return Err(Refusal::TooFarAhead {
                            sequence: seq,
                            jump: ahead,
                            max_jump: budget,
                        });
                    }
                    // Authentic: the sender really is there; catch up a budget per frame.
                    let target = m.ready_frame().saturating_add(budget);
                    m.seek_frame(target).map_err(Refusal::Keystream)?;
                    return Err(Refusal::Syncing {
                        sequence: seq,
                        remaining: seq.saturating_sub(m.ready_frame()),
                    });
                }
                m.unmask(seq, &mut values[..n])
                    .map_err(Refusal::Keystream)?;
            }
            Keystream::Joining(probe) => {
                let cache = mask.map_or(0, |(_, c)| c as u64);
                if !authenticated && probe.ready_frame() > seq.saturating_add(cache) {
                    // A forged far-ahead frame drew the copy past the real sender: start the
                    // copy over (costs nothing but time; the real frames lead it back).
                    if let Some((m, cache_frames)) = mask {
                        *probe = m.masker(cache_frames);
                    }
                }
                let ahead = seq.saturating_sub(probe.ready_frame());
                if ahead > budget {
                    let target = probe.ready_frame().saturating_add(budget);
                    probe.seek_frame(target).map_err(Refusal::Keystream)?;
                    return Err(Refusal::Syncing {
                        sequence: seq,
                        remaining: seq.saturating_sub(probe.ready_frame()),
                    });
                }
                probe
                    .unmask(seq, &mut values[..n])
                    .map_err(Refusal::Keystream)?;
                let synced = probe.clone();
                *ks = Keystream::Synced(synced);
            }
        }
    }
    let state = state_from_values(&values[..n])?;
    s.window.accept(h.sequence)?;
    s.newest_timestamp_ns = s.newest_timestamp_ns.max(h.timestamp_ns);
    Ok(state)
}
