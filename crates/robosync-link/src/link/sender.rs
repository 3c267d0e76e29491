//! The sending end of a link direction: streams, epochs and the usage limit, sealing.

use robosync_chaos::{KeystreamError, Masker};

use super::{validate, ChaosMask, ConfigError, LinkConfig, LinkSecret, SessionKeys};
use crate::crypto::{nonce, session_nonce, Cipher};
use crate::frame::{
    write_values, Header, KeyEpoch, LeaderState, Mode, StreamId, HEADER_LEN, MAX_VALUES,
};
use crate::keys::{LinkKey, PresharedKey};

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
