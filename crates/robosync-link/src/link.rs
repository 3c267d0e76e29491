//! One direction of one link: a [`Sender`] that seals leader states into frames and a
//! [`Receiver`] that opens them, in one of the four [`Mode`]s.
//!
//! Receiving follows one order, whatever the mode:
//!
//! 1. check and parse the frame ([`Refusal::Malformed`]);
//! 2. the mode, the sender id and the key epoch must be the ones this link expects
//!    ([`Refusal::WrongMode`], [`Refusal::UnknownSender`], [`Refusal::WrongEpoch`]);
//! 3. AEAD modes: verify the tag over header and ciphertext, decrypt ([`Refusal::Authentication`],
//!    one opaque variant whatever was wrong);
//! 4. the replay window ([`Refusal::Replay`], [`Refusal::TooOld`]) — checked, not yet recorded;
//! 5. chaos modes: bound the forward seek ([`Refusal::TooFarAhead`]), unmask with keystream
//!    index = sequence number;
//! 6. the values must be finite ([`Refusal::Malformed`]);
//! 7. only now the sequence number is recorded and a next-epoch frame moves the epoch on.
//!
//! In `plain` and `chaos` modes nothing is authenticated: anyone can forge frames, including
//! far-ahead sequence numbers that slide the replay window. Those modes exist to reproduce the
//! paper and to measure attacks, not for deployment.
//!
//! # Key epochs and the usage limit
//!
//! Sequence numbers run on across epochs (they never restart on a link), so the replay window
//! and the chaotic keystream index are unaffected by rotation. The receiver accepts frames of
//! the previous, the current and the next epoch; an authenticated next-epoch frame makes it the
//! current one. A sender seals at most `frames_per_epoch` frames per epoch (default
//! [`DEFAULT_FRAMES_PER_EPOCH`] = 2³⁰) and then refuses with [`SealError::UsageLimit`] until
//! [`Sender::rotate_epoch`] is called. Why 2³⁰: with counter nonces ChaCha20-Poly1305 never
//! reuses a nonce below 2⁶⁴ frames, and its confidentiality bound is not reached by any
//! realistic count, so the limit is a rotation policy, not a nonce-space limit: it bounds how
//! much traffic one derived key protects (and thereby what a key compromise exposes) to about
//! 124 days at 100 Hz, well below the conservative 2³² messages per key often used for AEADs,
//! while leaving every realistic run in a single epoch.
//!
//! # Restarts
//!
//! A sender that restarts cannot know which sequence numbers it used before. With
//! [`LinkConfig::accept_restarts`], a sender starts in a fresh epoch (the nodes take it from
//! their start time) and the receiver treats a frame of any *newer* epoch as the sender's
//! restart (a rotation then counts as one too, at no cost: its sequence numbers run on): in AEAD modes only after the frame authenticates under that epoch's
//! key; it then starts a fresh replay window (and keystream cache) in that epoch and refuses
//! every older epoch from then on. So a restarted sender's `(epoch, sequence)` nonces never
//! repeat those of an earlier start, and its receivers follow it without being restarted.

use robosync_chaos::{ChaosKey, KeyError, KeystreamError, MaskVariant, Masker};

use crate::crypto::{nonce, Cipher};
use crate::frame::{
    decode, read_values, state_from_values, write_values, FrameError, Header, KeyEpoch,
    LeaderState, Mode, NodeId, HEADER_LEN, MAX_VALUES, PAYLOAD_LEN_PVA,
};
use crate::keys::PresharedKey;
use crate::replay::{ReplayRefusal, ReplayWindow, WindowSizeError, DEFAULT_REPLAY_WINDOW};

/// Default usage limit: frames sealed under one key epoch (2³⁰, see the module docs).
pub const DEFAULT_FRAMES_PER_EPOCH: u64 = 1 << 30;
/// Default bound on how far ahead of the newest accepted frame a chaos-mode frame may be (the
/// receiver iterates the map forward that many frames; 2²⁰ ≈ 2.9 h at 100 Hz).
pub const DEFAULT_MAX_SEQUENCE_JUMP: u64 = 1 << 20;

/// The chaotic mask of the chaos modes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChaosMask {
    /// The shared chaotic key (map parameters, initial state, masked component, amplitude).
    pub key: ChaosKey,
    /// Which keystream sample masks which value; the keystream has [`MAX_VALUES`] samples per
    /// frame in [`MaskVariant::PerValue`].
    pub variant: MaskVariant,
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
}

impl LinkSecret {
    /// The mode these secrets select.
    pub fn mode(&self) -> Mode {
        match self {
            LinkSecret::Plain => Mode::Plain,
            LinkSecret::Chaos(_) => Mode::Chaos,
            LinkSecret::Aead(_) => Mode::Aead,
            LinkSecret::ChaosAead { .. } => Mode::ChaosAead,
        }
    }

    fn parts(&self) -> (Option<&ChaosMask>, Option<&PresharedKey>) {
        match self {
            LinkSecret::Plain => (None, None),
            LinkSecret::Chaos(m) => (Some(m), None),
            LinkSecret::Aead(k) => (None, Some(k)),
            LinkSecret::ChaosAead { mask, psk } => (Some(mask), Some(psk)),
        }
    }
}

/// Settings shared by both ends of one link direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkConfig {
    /// The sending node (the leader).
    pub sender: NodeId,
    /// The receiving node (a follower).
    pub receiver: NodeId,
    /// Replay window size in frames (multiple of 64; default 1024).
    pub replay_window: usize,
    /// Usage limit: frames sealed per key epoch (default 2³⁰).
    pub frames_per_epoch: u64,
    /// Epoch both ends start in.
    pub initial_epoch: KeyEpoch,
    /// Chaos modes: largest forward jump of the sequence number a receiver follows.
    pub max_sequence_jump: u64,
    /// Receiver: follow a sender that restarted in a newer epoch (see [Restarts](self#restarts)).
    pub accept_restarts: bool,
}

impl LinkConfig {
    /// Defaults for the link `sender → receiver`.
    pub fn new(sender: NodeId, receiver: NodeId) -> Self {
        Self {
            sender,
            receiver,
            replay_window: DEFAULT_REPLAY_WINDOW,
            frames_per_epoch: DEFAULT_FRAMES_PER_EPOCH,
            initial_epoch: KeyEpoch(0),
            max_sequence_jump: DEFAULT_MAX_SEQUENCE_JUMP,
            accept_restarts: false,
        }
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
    /// A max sequence jump of zero frames.
    #[error("max_sequence_jump is 0; use at least 1 (default {DEFAULT_MAX_SEQUENCE_JUMP})")]
    ZeroSequenceJump,
    /// The chaotic key is not usable.
    #[error("chaos key: {0}")]
    ChaosKey(#[from] KeyError),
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
    /// Sequence number `u64::MAX` was used: the link can send no more frames.
    #[error("sequence numbers of this link are exhausted (u64::MAX reached); set up a new link")]
    SequenceExhausted,
    /// Epoch `u32::MAX` was reached and cannot rotate further.
    #[error(
        "key epochs of this link are exhausted (u32::MAX reached); replace the pre-shared secret"
    )]
    EpochExhausted,
    /// The chaotic keystream failed.
    #[error("chaotic mask: {0}")]
    Keystream(#[from] KeystreamError),
}

/// The ChaCha20-Poly1305 key of one link direction in the current epoch.
struct EpochCipher {
    psk: PresharedKey,
    epoch: KeyEpoch,
    cipher: Cipher,
}

/// The sending end of a link direction.
pub struct Sender {
    config: LinkConfig,
    mode: Mode,
    masker: Option<Masker>,
    aead: Option<EpochCipher>,
    epoch: KeyEpoch,
    next_sequence: Option<u64>,
    frames_in_epoch: u64,
}

impl core::fmt::Debug for Sender {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Sender")
            .field("config", &self.config)
            .field("mode", &self.mode)
            .field("epoch", &self.epoch)
            .field("next_sequence", &self.next_sequence)
            .field("frames_in_epoch", &self.frames_in_epoch)
            .finish_non_exhaustive()
    }
}

impl Sender {
    /// A sender for `config.sender → config.receiver`, starting at sequence number 0.
    pub fn new(config: LinkConfig, secret: &LinkSecret) -> Result<Self, ConfigError> {
        validate(&config, secret)?;
        let (mask, psk) = secret.parts();
        let epoch = config.initial_epoch;
        Ok(Self {
            config,
            mode: secret.mode(),
            masker: mask.map(|m| {
                Masker::new(
                    &m.key,
                    m.variant,
                    MAX_VALUES,
                    robosync_chaos::DEFAULT_CACHE_FRAMES,
                )
            }),
            aead: psk.map(|psk| EpochCipher {
                cipher: Cipher::new(&psk.derive_link_key(config.sender, config.receiver, epoch)),
                psk: psk.clone(),
                epoch,
            }),
            epoch,
            next_sequence: Some(0),
            frames_in_epoch: 0,
        })
    }

    /// The mode of this link.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The current key epoch.
    pub fn epoch(&self) -> KeyEpoch {
        self.epoch
    }

    /// The sequence number the next frame gets (`None` once exhausted).
    pub fn next_sequence(&self) -> Option<u64> {
        self.next_sequence
    }

    /// Frames left in the current epoch before [`SealError::UsageLimit`].
    pub fn frames_left_in_epoch(&self) -> u64 {
        self.config.frames_per_epoch - self.frames_in_epoch
    }

    /// Starts at sequence number `sequence` instead (a sender resuming a link must never
    /// reuse a number: persist the next one and resume from it).
    pub fn resume_at(&mut self, sequence: u64) {
        self.next_sequence = Some(sequence);
    }

    /// Moves to the next key epoch: a fresh derived key and a fresh usage budget.
    pub fn rotate_epoch(&mut self) -> Result<KeyEpoch, SealError> {
        let next = KeyEpoch(
            self.epoch
                .0
                .checked_add(1)
                .ok_or(SealError::EpochExhausted)?,
        );
        if let Some(a) = &mut self.aead {
            a.cipher = Cipher::new(&a.psk.derive_link_key(
                self.config.sender,
                self.config.receiver,
                next,
            ));
            a.epoch = next;
        }
        self.epoch = next;
        self.frames_in_epoch = 0;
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
        if self.frames_in_epoch >= self.config.frames_per_epoch {
            return Err(SealError::UsageLimit {
                epoch: self.epoch,
                limit: self.config.frames_per_epoch,
            });
        }
        let sequence = self.next_sequence.ok_or(SealError::SequenceExhausted)?;
        let (mut values, n) = state.to_values();
        if let Some(m) = &mut self.masker {
            m.mask(sequence, &mut values[..n])?;
        }
        let header = Header {
            mode: self.mode,
            payload_len: if n == MAX_VALUES { 48 } else { 32 },
            sender: self.config.sender,
            epoch: self.epoch,
            sequence,
            timestamp_ns,
        };
        let header_bytes = header.to_bytes();
        out.clear();
        out.extend_from_slice(&header_bytes);
        write_values(&values[..n], out);
        if let Some(a) = &self.aead {
            let tag = a.cipher.seal_in_place(
                &nonce(self.epoch, sequence),
                &header_bytes,
                &mut out[HEADER_LEN..],
            );
            out.extend_from_slice(&tag);
        }
        self.next_sequence = sequence.checked_add(1);
        self.frames_in_epoch += 1;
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
    /// A key epoch other than the previous, current or next one.
    #[error("frame is sealed in {found}, the receiver is in {current} and accepts one epoch either side")]
    WrongEpoch {
        /// The receiver's current epoch.
        current: KeyEpoch,
        /// The frame's epoch.
        found: KeyEpoch,
    },
    /// The tag did not verify. Deliberately says nothing more.
    #[error("authentication failed")]
    Authentication,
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
    /// Chaos modes: further ahead than the receiver follows the keystream.
    #[error("frame {sequence} is {jump} frames ahead of the newest accepted one, more than max_sequence_jump = {max_jump}")]
    TooFarAhead {
        /// The frame's sequence number.
        sequence: u64,
        /// How far ahead.
        jump: u64,
        /// The limit.
        max_jump: u64,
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
    /// [`Refusal::Replay`].
    Replay,
    /// [`Refusal::TooOld`].
    TooOld,
    /// [`Refusal::TooFarAhead`].
    TooFarAhead,
    /// [`Refusal::Keystream`].
    Keystream,
}

impl RefusalReason {
    /// Every reason, in declaration order.
    pub const ALL: [RefusalReason; 9] = [
        RefusalReason::Malformed,
        RefusalReason::WrongMode,
        RefusalReason::UnknownSender,
        RefusalReason::WrongEpoch,
        RefusalReason::Authentication,
        RefusalReason::Replay,
        RefusalReason::TooOld,
        RefusalReason::TooFarAhead,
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
            RefusalReason::Replay => "replay",
            RefusalReason::TooOld => "too_old",
            RefusalReason::TooFarAhead => "too_far_ahead",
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
            Refusal::Replay { .. } => RefusalReason::Replay,
            Refusal::TooOld { .. } => RefusalReason::TooOld,
            Refusal::TooFarAhead { .. } => RefusalReason::TooFarAhead,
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
    /// Its header (sequence number, time stamp, epoch, …).
    pub header: Header,
    /// The leader state it carried.
    pub state: LeaderState,
}

/// Ciphers of the previous, current and next epoch (`None` where the epoch does not exist).
struct ReceiverKeys {
    psk: PresharedKey,
    ciphers: [(KeyEpoch, Option<Cipher>); 3],
}

impl ReceiverKeys {
    fn new(psk: PresharedKey, config: &LinkConfig, current: KeyEpoch) -> Self {
        let mut k = Self {
            psk,
            ciphers: [
                (KeyEpoch(0), None),
                (KeyEpoch(0), None),
                (KeyEpoch(0), None),
            ],
        };
        k.set_current(config, current);
        k
    }

    fn set_current(&mut self, config: &LinkConfig, current: KeyEpoch) {
        let around = [
            current.0.checked_sub(1),
            Some(current.0),
            current.0.checked_add(1),
        ];
        for (slot, e) in self.ciphers.iter_mut().zip(around) {
            *slot = match e {
                Some(e) => (
                    KeyEpoch(e),
                    Some(Cipher::new(&self.psk.derive_link_key(
                        config.sender,
                        config.receiver,
                        KeyEpoch(e),
                    ))),
                ),
                None => (KeyEpoch(0), None),
            };
        }
    }

    fn cipher(&self, epoch: KeyEpoch) -> Option<&Cipher> {
        self.ciphers
            .iter()
            .find(|(e, c)| *e == epoch && c.is_some())
            .and_then(|(_, c)| c.as_ref())
    }
}

/// The receiving end of a link direction.
pub struct Receiver {
    config: LinkConfig,
    mode: Mode,
    mask: Option<ChaosMask>,
    /// Epochs below this one are refused (set when the sender restarted).
    min_epoch: KeyEpoch,
    masker: Option<Masker>,
    keys: Option<ReceiverKeys>,
    epoch: KeyEpoch,
    window: ReplayWindow,
}

impl core::fmt::Debug for Receiver {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Receiver")
            .field("config", &self.config)
            .field("mode", &self.mode)
            .field("epoch", &self.epoch)
            .field("window_top", &self.window.top())
            .finish_non_exhaustive()
    }
}

impl Receiver {
    /// A receiver for `config.sender → config.receiver`. In chaos modes the keystream cache
    /// covers the whole replay window, so every frame the window accepts can be unmasked.
    pub fn new(config: LinkConfig, secret: &LinkSecret) -> Result<Self, ConfigError> {
        let window = validate(&config, secret)?;
        let (mask, psk) = secret.parts();
        Ok(Self {
            config,
            mode: secret.mode(),
            mask: mask.copied(),
            min_epoch: KeyEpoch(0),
            masker: mask.map(|m| Masker::new(&m.key, m.variant, MAX_VALUES, config.replay_window)),
            keys: psk.map(|psk| ReceiverKeys::new(psk.clone(), &config, config.initial_epoch)),
            epoch: config.initial_epoch,
            window,
        })
    }

    /// The mode of this link.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The receiver's current key epoch.
    pub fn epoch(&self) -> KeyEpoch {
        self.epoch
    }

    /// The replay window.
    pub fn window(&self) -> &ReplayWindow {
        &self.window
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
        let restart = self.config.accept_restarts && h.epoch.0 > self.epoch.0;
        if !restart && (h.epoch.0.abs_diff(self.epoch.0) > 1 || h.epoch.0 < self.min_epoch.0) {
            return Err(Refusal::WrongEpoch {
                current: self.epoch,
                found: h.epoch,
            });
        }
        let mut buf = [0u8; PAYLOAD_LEN_PVA];
        let payload = &mut buf[..frame.payload.len()];
        payload.copy_from_slice(frame.payload);
        if let Some(keys) = &self.keys {
            let restart_cipher = restart.then(|| {
                Cipher::new(&keys.psk.derive_link_key(
                    self.config.sender,
                    self.config.receiver,
                    h.epoch,
                ))
            });
            let cipher = match &restart_cipher {
                Some(c) => Some(c),
                None => keys.cipher(h.epoch),
            };
            let (Some(cipher), Some(tag)) = (cipher, frame.tag) else {
                return Err(Refusal::Authentication);
            };
            cipher
                .open_in_place(
                    &nonce(h.epoch, h.sequence),
                    frame.header_bytes,
                    payload,
                    tag,
                )
                .map_err(|_| Refusal::Authentication)?;
        }
        // A restart starts a fresh window and keystream cache, committed only on acceptance.
        let mut fresh = None;
        if restart {
            let window =
                ReplayWindow::new(self.config.replay_window).map_err(|_| Refusal::WrongEpoch {
                    current: self.epoch,
                    found: h.epoch,
                })?;
            let masker = self
                .mask
                .map(|m| Masker::new(&m.key, m.variant, MAX_VALUES, self.config.replay_window));
            fresh = Some((window, masker));
        }
        // The forward-seek bound counts from the newest frame before any restart.
        let newest = self.window.top().unwrap_or(0);
        let (window, masker) = match &mut fresh {
            Some((w, m)) => (w, m),
            None => (&mut self.window, &mut self.masker),
        };
        window.check(h.sequence)?;
        let mut values = [0.0; MAX_VALUES];
        let n = read_values(payload, &mut values)?;
        if let Some(m) = masker {
            let jump = h.sequence.saturating_sub(newest);
            if jump > self.config.max_sequence_jump {
                return Err(Refusal::TooFarAhead {
                    sequence: h.sequence,
                    jump,
                    max_jump: self.config.max_sequence_jump,
                });
            }
            m.unmask(h.sequence, &mut values[..n])
                .map_err(Refusal::Keystream)?;
        }
        let state = state_from_values(&values[..n])?;
        window.accept(h.sequence)?;
        if let Some((w, m)) = fresh {
            self.window = w;
            self.masker = m;
            self.min_epoch = h.epoch;
        }
        if h.epoch.0 > self.epoch.0 {
            self.epoch = h.epoch;
            if let Some(keys) = &mut self.keys {
                keys.set_current(&self.config, h.epoch);
            }
        }
        Ok(Accepted { header: h, state })
    }
}
