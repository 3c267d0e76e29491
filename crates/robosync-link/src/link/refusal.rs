//! Why a receiver refuses a frame: one variant per check of [`Receiver::open`], and the
//! reasons to count them by.
//!
//! [`Receiver::open`]: super::Receiver::open

use robosync_chaos::KeystreamError;

use crate::frame::{FrameError, KeyEpoch, Mode, NodeId, StreamId};
use crate::replay::ReplayRefusal;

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
