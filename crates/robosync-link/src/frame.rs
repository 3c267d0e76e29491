//! The wire format: one versioned frame for every channel mode.
//!
//! ```text
//! offset  size  field            encoding
//! ------  ----  ---------------  ------------------------------------------------------------
//!      0     4  magic            b"RSYN" (0x52 0x53 0x59 0x4E)
//!      4     1  version          u8, = 2
//!      5     1  mode             u8: 0 plain | 1 chaos | 2 aead | 3 chaos+aead | 4 session |
//!                                5 chaos+session
//!      6     2  payload length   u16 LE, bytes of payload (tag excluded): 32 or 48
//!      8     4  sender id        u32 LE
//!     12     4  key epoch        u32 LE (rotations within one start; 0 in session modes)
//!     16     8  stream id        u64 LE: session modes, the session id (from the handshake);
//!                                other modes, a random id drawn at every start of the sender
//!     24     8  sequence number  u64 LE, never repeats within one stream (also the keystream
//!                                index); the AEAD nonce counter
//!     32     8  time stamp       u64 LE, nanoseconds on the sender's clock (simulation time in
//!                                the simulator); informative, never used for uniqueness
//!     40     n  payload          n/8 f64 LE: p_x p_y v_x v_y [a_x a_y] (SI units, world frame);
//!                                masked in chaos modes, ciphertext in AEAD and session modes
//!   40+n    16  tag              Poly1305 tag, only in aead, chaos+aead and the session modes
//!
//!  0               4       5       6               8
//!  +---+---+---+---+-------+-------+-------+-------+
//!  | R | S | Y | N |  ver  | mode  |  payload len  |
//!  +---+---+---+---+-------+-------+-------+-------+
//!  |   sender id (u32)     |   key epoch (u32)     |  8..16
//!  +-----------------------+-----------------------+
//!  |          stream id (u64)                      |  16..24
//!  +-----------------------------------------------+
//!  |          sequence number (u64)                |  24..32
//!  +-----------------------------------------------+
//!  |          time stamp, ns (u64)                 |  32..40
//!  +-----------------------------------------------+
//!  |          payload (32 or 48 bytes) ...         |
//!  +-----------------------------------------------+
//!  |          tag (16 bytes, authenticated modes)  |
//!  +-----------------------------------------------+
//! ```
//!
//! The whole 40-byte header is the associated data of the authenticated modes, so every header
//! bit (the stream id included) is authenticated there. A frame is exactly `40 + n + tag` bytes
//! long; trailing bytes are refused. Version 1 (a 32-byte header without the stream id) is
//! refused with [`FrameError::UnsupportedVersion`].
//!
//! Decoding follows check-then-parse: [`check`] looks at the length, magic, version, mode and
//! payload length before any field is interpreted; [`decode`] then parses. Neither allocates and
//! neither panics on any input.

use core::fmt;
use core::str::FromStr;

/// The four magic bytes that open every frame.
pub const MAGIC: [u8; 4] = *b"RSYN";
/// The frame format version this crate writes and reads.
pub const VERSION: u8 = 2;
/// Length of the fixed header in bytes.
pub const HEADER_LEN: usize = 40;
/// Length of the Poly1305 tag in bytes (authenticated modes only).
pub const TAG_LEN: usize = 16;
/// Most `f64` values a payload carries (position, velocity, acceleration).
pub const MAX_VALUES: usize = 6;
/// Payload length without acceleration: 4 × f64.
pub const PAYLOAD_LEN_PV: usize = 32;
/// Payload length with acceleration: 6 × f64.
pub const PAYLOAD_LEN_PVA: usize = 48;
/// Longest possible frame (payload with acceleration and a tag).
pub const MAX_FRAME_LEN: usize = HEADER_LEN + PAYLOAD_LEN_PVA + TAG_LEN;

/// How the payload of a frame is protected: the channel mode of a link, as scenarios, the
/// nodes, the attack lab and the Python package name it. Its name is what users type
/// (`none`, `chaos`, `aead`, `chaos+aead`, `session`, `chaos+session`); `plain` is accepted
/// for `none`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Mode {
    /// No protection: the leader state in clear (`none`, also spelt `plain`).
    #[default]
    None,
    /// The paper's additive chaotic mask (not cryptography: no integrity, no freshness).
    Chaos,
    /// ChaCha20-Poly1305 with the header as associated data.
    Aead,
    /// The chaotic mask inside ChaCha20-Poly1305.
    ChaosAead,
    /// ChaCha20-Poly1305 under the keys of a per-link Noise session (see [`crate::handshake`]).
    Session,
    /// The chaotic mask inside a per-link Noise session.
    ChaosSession,
}

impl Mode {
    /// Every mode, in wire-code order.
    pub const ALL: [Mode; 6] = [
        Mode::None,
        Mode::Chaos,
        Mode::Aead,
        Mode::ChaosAead,
        Mode::Session,
        Mode::ChaosSession,
    ];

    /// The byte that stands for this mode on the wire.
    pub const fn wire_code(self) -> u8 {
        match self {
            Mode::None => 0,
            Mode::Chaos => 1,
            Mode::Aead => 2,
            Mode::ChaosAead => 3,
            Mode::Session => 4,
            Mode::ChaosSession => 5,
        }
    }

    /// The mode of a wire byte, `None` for an unknown byte.
    pub const fn from_wire_code(code: u8) -> Option<Mode> {
        match code {
            0 => Some(Mode::None),
            1 => Some(Mode::Chaos),
            2 => Some(Mode::Aead),
            3 => Some(Mode::ChaosAead),
            4 => Some(Mode::Session),
            5 => Some(Mode::ChaosSession),
            _ => None,
        }
    }

    /// Whether frames of this mode carry a Poly1305 tag.
    pub const fn is_authenticated(self) -> bool {
        matches!(
            self,
            Mode::Aead | Mode::ChaosAead | Mode::Session | Mode::ChaosSession
        )
    }

    /// Whether the keys come from a per-link handshake (the session modes).
    pub const fn is_session(self) -> bool {
        matches!(self, Mode::Session | Mode::ChaosSession)
    }

    /// Whether the keys come from a pre-shared secret (`aead`, `chaos+aead`).
    pub const fn uses_psk(self) -> bool {
        matches!(self, Mode::Aead | Mode::ChaosAead)
    }

    /// Whether the payload values are masked with the chaotic keystream.
    pub const fn is_masked(self) -> bool {
        matches!(self, Mode::Chaos | Mode::ChaosAead | Mode::ChaosSession)
    }

    /// Tag length in bytes for this mode (0 or [`TAG_LEN`]).
    pub const fn tag_len(self) -> usize {
        if self.is_authenticated() {
            TAG_LEN
        } else {
            0
        }
    }

    /// The name used in scenarios, on the command line and in every report.
    pub const fn as_str(self) -> &'static str {
        match self {
            Mode::None => "none",
            Mode::Chaos => "chaos",
            Mode::Aead => "aead",
            Mode::ChaosAead => "chaos+aead",
            Mode::Session => "session",
            Mode::ChaosSession => "chaos+session",
        }
    }
}

/// A mode serialises as its name (`"chaos+aead"`), as the CLI and the reports write it.
impl serde::Serialize for Mode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl fmt::Display for Mode {
    /// The name; width and alignment (`{:<11}`) apply.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.as_str())
    }
}

/// A mode's name as scenarios read it: a string (`"chaos+aead"`; `"plain"` for `none`).
impl<'de> serde::Deserialize<'de> for Mode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// Another accepted spelling of [`Mode::None`].
pub const PLAIN_ALIAS: &str = "plain";

/// A mode name that is none of the six.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown channel mode {found:?}; use one of none, chaos, aead, chaos+aead, session, chaos+session")]
pub struct ParseModeError {
    /// The text that was given.
    pub found: String,
}

impl FromStr for Mode {
    type Err = ParseModeError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == PLAIN_ALIAS {
            return Ok(Mode::None);
        }
        Mode::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| ParseModeError {
                found: s.to_owned(),
            })
    }
}

/// Identifier of a node (robot) on the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct NodeId(pub u32);

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}", self.0)
    }
}

/// Key epoch: which derived key of a link sealed a frame. Rotation increments it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct KeyEpoch(pub u32);

impl fmt::Display for KeyEpoch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "epoch {}", self.0)
    }
}

/// Which stream of frames a frame belongs to: the session id in the session modes, the
/// sender's random per-start id in the others. Frames of one stream share a key and a
/// sequence-number space; a new start or a new session is a new stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct StreamId(pub u64);

impl StreamId {
    /// A fresh id from the operating system's random source (never from a clock).
    pub fn random() -> Result<Self, getrandom::Error> {
        let mut b = [0u8; 8];
        getrandom::fill(&mut b)?;
        Ok(Self(u64::from_le_bytes(b)))
    }
}

impl fmt::Display for StreamId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "stream {:016x}", self.0)
    }
}

/// The leader's state as sent to the followers (SI units, world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeaderState {
    /// Position `(x, y)` in metres.
    pub position: [f64; 2],
    /// Velocity `(x, y)` in metres per second.
    pub velocity: [f64; 2],
    /// Acceleration `(x, y)` in m/s², sent in feed-forward mode only.
    pub acceleration: Option<[f64; 2]>,
}

impl LeaderState {
    /// The values in wire order, padded with zeros to [`MAX_VALUES`], and how many are used.
    pub fn to_values(&self) -> ([f64; MAX_VALUES], usize) {
        let [px, py] = self.position;
        let [vx, vy] = self.velocity;
        match self.acceleration {
            Some([ax, ay]) => ([px, py, vx, vy, ax, ay], 6),
            None => ([px, py, vx, vy, 0.0, 0.0], 4),
        }
    }

    /// The state from wire-order values; `values.len()` must be 4 or 6.
    pub fn from_values(values: &[f64]) -> Result<Self, FrameError> {
        match *values {
            [px, py, vx, vy] => Ok(LeaderState {
                position: [px, py],
                velocity: [vx, vy],
                acceleration: None,
            }),
            [px, py, vx, vy, ax, ay] => Ok(LeaderState {
                position: [px, py],
                velocity: [vx, vy],
                acceleration: Some([ax, ay]),
            }),
            _ => Err(FrameError::BadPayloadLength {
                found: values.len().saturating_mul(8),
            }),
        }
    }

    /// Payload length in bytes of this state on the wire.
    pub fn payload_len(&self) -> usize {
        if self.acceleration.is_some() {
            PAYLOAD_LEN_PVA
        } else {
            PAYLOAD_LEN_PV
        }
    }

    /// The first non-finite value, as `(field name, value)`, if any.
    pub fn first_non_finite(&self) -> Option<(&'static str, f64)> {
        let (values, n) = self.to_values();
        const NAMES: [&str; MAX_VALUES] = [
            "position.x",
            "position.y",
            "velocity.x",
            "velocity.y",
            "acceleration.x",
            "acceleration.y",
        ];
        values[..n]
            .iter()
            .zip(NAMES)
            .find(|(v, _)| !v.is_finite())
            .map(|(v, name)| (name, *v))
    }
}

/// The fixed header of a frame (see the byte diagram in the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Header {
    /// How the payload is protected.
    pub mode: Mode,
    /// Payload length in bytes (32 or 48), tag excluded.
    pub payload_len: u16,
    /// Sending node.
    pub sender: NodeId,
    /// Key epoch of the sealing key (carried in every mode, authenticated in AEAD modes).
    pub epoch: KeyEpoch,
    /// Session id (session modes) or the sender's random per-start id (other modes).
    pub stream: StreamId,
    /// Sequence number; unique per link, also the chaotic keystream index.
    pub sequence: u64,
    /// Sender's time stamp in nanoseconds.
    pub timestamp_ns: u64,
}

impl Header {
    /// Total frame length in bytes for this header (header + payload + tag).
    pub fn frame_len(&self) -> usize {
        HEADER_LEN + usize::from(self.payload_len) + self.mode.tag_len()
    }

    /// The 32 header bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4] = VERSION;
        b[5] = self.mode.wire_code();
        b[6..8].copy_from_slice(&self.payload_len.to_le_bytes());
        b[8..12].copy_from_slice(&self.sender.0.to_le_bytes());
        b[12..16].copy_from_slice(&self.epoch.0.to_le_bytes());
        b[16..24].copy_from_slice(&self.stream.0.to_le_bytes());
        b[24..32].copy_from_slice(&self.sequence.to_le_bytes());
        b[32..40].copy_from_slice(&self.timestamp_ns.to_le_bytes());
        b
    }
}

/// Why a byte string is not a well-formed frame.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// Fewer bytes than a header.
    #[error("frame is {len} bytes, shorter than the {HEADER_LEN}-byte header")]
    TooShort {
        /// Bytes received.
        len: usize,
    },
    /// The first four bytes are not `RSYN`.
    #[error("frame magic is {found:02x?}, expected {MAGIC:02x?} (\"RSYN\"); not a robosync frame")]
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// A version this crate does not read.
    #[error("frame version is {found}, this build reads version {VERSION}; upgrade the older end")]
    UnsupportedVersion {
        /// The version byte found.
        found: u8,
    },
    /// A mode byte that names no mode.
    #[error(
        "frame mode byte is {found}, expected 0 (plain), 1 (chaos), 2 (aead), 3 (chaos+aead), 4 (session) or 5 (chaos+session)"
    )]
    UnknownMode {
        /// The mode byte found.
        found: u8,
    },
    /// A payload length other than 32 or 48.
    #[error("payload length is {found} bytes, expected {PAYLOAD_LEN_PV} or {PAYLOAD_LEN_PVA}")]
    BadPayloadLength {
        /// The payload length found.
        found: usize,
    },
    /// The frame is not exactly header + payload + tag long.
    #[error("frame is {found} bytes, its header announces {expected}")]
    LengthMismatch {
        /// Length announced by the header.
        expected: usize,
        /// Bytes received.
        found: usize,
    },
    /// A payload value is NaN or infinite.
    #[error("payload value {field} is {value}, expected a finite number")]
    NonFinite {
        /// Which value.
        field: &'static str,
        /// The value found.
        value: f64,
    },
}

/// A decoded frame borrowing its payload and tag from the input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRef<'a> {
    /// The parsed header.
    pub header: Header,
    /// The raw header bytes (associated data of the AEAD modes).
    pub header_bytes: &'a [u8; HEADER_LEN],
    /// The payload bytes (clear, masked or ciphertext, by mode).
    pub payload: &'a [u8],
    /// The tag, present exactly in the AEAD modes.
    pub tag: Option<&'a [u8; TAG_LEN]>,
}

/// Checks that `bytes` hold exactly one whole frame: length, magic, version, mode, payload
/// length and total length, in this order. Interprets no other field.
pub fn check(bytes: &[u8]) -> Result<Mode, FrameError> {
    let Some(head) = bytes.first_chunk::<HEADER_LEN>() else {
        return Err(FrameError::TooShort { len: bytes.len() });
    };
    let magic = [head[0], head[1], head[2], head[3]];
    if magic != MAGIC {
        return Err(FrameError::BadMagic { found: magic });
    }
    if head[4] != VERSION {
        return Err(FrameError::UnsupportedVersion { found: head[4] });
    }
    let mode = Mode::from_wire_code(head[5]).ok_or(FrameError::UnknownMode { found: head[5] })?;
    let payload_len = usize::from(u16::from_le_bytes([head[6], head[7]]));
    if payload_len != PAYLOAD_LEN_PV && payload_len != PAYLOAD_LEN_PVA {
        return Err(FrameError::BadPayloadLength { found: payload_len });
    }
    let expected = HEADER_LEN + payload_len + mode.tag_len();
    if bytes.len() != expected {
        return Err(FrameError::LengthMismatch {
            expected,
            found: bytes.len(),
        });
    }
    Ok(mode)
}

fn u32_at(b: &[u8; HEADER_LEN], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u64_at(b: &[u8; HEADER_LEN], at: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(w)
}

/// Checks (see [`check`]) and then parses a frame. Does not look inside the payload.
pub fn decode(bytes: &[u8]) -> Result<FrameRef<'_>, FrameError> {
    let mode = check(bytes)?;
    let (header_bytes, rest) = bytes
        .split_first_chunk::<HEADER_LEN>()
        .ok_or(FrameError::TooShort { len: bytes.len() })?;
    let payload_len = u16::from_le_bytes([header_bytes[6], header_bytes[7]]);
    let (payload, tag_bytes) = rest.split_at(usize::from(payload_len));
    let tag = if mode.is_authenticated() {
        Some(
            tag_bytes
                .first_chunk::<TAG_LEN>()
                .ok_or(FrameError::TooShort { len: bytes.len() })?,
        )
    } else {
        None
    };
    let header = Header {
        mode,
        payload_len,
        sender: NodeId(u32_at(header_bytes, 8)),
        epoch: KeyEpoch(u32_at(header_bytes, 12)),
        stream: StreamId(u64_at(header_bytes, 16)),
        sequence: u64_at(header_bytes, 24),
        timestamp_ns: u64_at(header_bytes, 32),
    };
    Ok(FrameRef {
        header,
        header_bytes,
        payload,
        tag,
    })
}

/// Reads payload bytes (length 32 or 48) as `f64` values into `out`; returns how many.
/// Does not check finiteness (masked values are checked after unmasking).
pub fn read_values(payload: &[u8], out: &mut [f64; MAX_VALUES]) -> Result<usize, FrameError> {
    if payload.len() != PAYLOAD_LEN_PV && payload.len() != PAYLOAD_LEN_PVA {
        return Err(FrameError::BadPayloadLength {
            found: payload.len(),
        });
    }
    let n = payload.len() / 8;
    for (slot, chunk) in out.iter_mut().zip(payload.chunks_exact(8)) {
        let mut w = [0u8; 8];
        w.copy_from_slice(chunk);
        *slot = f64::from_le_bytes(w);
    }
    Ok(n)
}

/// Appends `values` as little-endian `f64` bytes to `out`.
pub fn write_values(values: &[f64], out: &mut Vec<u8>) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Builds the leader state from decoded values, refusing NaN and infinities.
pub fn state_from_values(values: &[f64]) -> Result<LeaderState, FrameError> {
    let state = LeaderState::from_values(values)?;
    match state.first_non_finite() {
        Some((field, value)) => Err(FrameError::NonFinite { field, value }),
        None => Ok(state),
    }
}

/// Encodes a plain (mode [`Mode::None`]) frame. Convenience for tests and tools; links use
/// [`crate::Sender`].
pub fn encode_plain(
    sender: NodeId,
    epoch: KeyEpoch,
    stream: StreamId,
    sequence: u64,
    timestamp_ns: u64,
    state: &LeaderState,
) -> Vec<u8> {
    let (values, n) = state.to_values();
    let header = Header {
        mode: Mode::None,
        payload_len: if n == 6 { 48 } else { 32 },
        sender,
        epoch,
        stream,
        sequence,
        timestamp_ns,
    };
    let mut out = Vec::with_capacity(header.frame_len());
    out.extend_from_slice(&header.to_bytes());
    write_values(&values[..n], &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mode_is_printed_by_name_with_width_and_alignment() {
        assert_eq!(format!("[{:>12}]", Mode::ChaosAead), "[  chaos+aead]");
        assert_eq!(format!("[{:<7}]", Mode::Aead), "[aead   ]");
        assert_eq!(Mode::ChaosSession.to_string(), "chaos+session");
    }

    fn state() -> LeaderState {
        LeaderState {
            position: [0.5, -0.25],
            velocity: [0.1, 0.2],
            acceleration: Some([-0.01, 0.02]),
        }
    }

    #[test]
    fn header_golden_bytes() {
        let h = Header {
            mode: Mode::Session,
            payload_len: 48,
            sender: NodeId(0x0403_0201),
            epoch: KeyEpoch(7),
            stream: StreamId(0xa1a2_a3a4_a5a6_a7a8),
            sequence: 0x1122_3344_5566_7788,
            timestamp_ns: 1_000_000_000,
        };
        let b = h.to_bytes();
        assert_eq!(&b[0..8], &[b'R', b'S', b'Y', b'N', 2, 4, 48, 0]);
        assert_eq!(&b[8..16], &[1, 2, 3, 4, 7, 0, 0, 0]);
        assert_eq!(
            &b[16..24],
            &[0xa8, 0xa7, 0xa6, 0xa5, 0xa4, 0xa3, 0xa2, 0xa1]
        );
        assert_eq!(
            &b[24..32],
            &[0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11]
        );
        assert_eq!(&b[32..40], &1_000_000_000u64.to_le_bytes());
        assert_eq!(h.frame_len(), 40 + 48 + 16);
    }

    #[test]
    fn plain_round_trip_both_layouts() {
        for s in [
            state(),
            LeaderState {
                acceleration: None,
                ..state()
            },
        ] {
            let bytes = encode_plain(NodeId(1), KeyEpoch(0), StreamId(5), 42, 99, &s);
            let f = decode(&bytes).unwrap();
            assert_eq!(f.header.sequence, 42);
            assert_eq!(f.header.stream, StreamId(5));
            assert_eq!(f.header.timestamp_ns, 99);
            assert_eq!(f.tag, None);
            let mut v = [0.0; MAX_VALUES];
            let n = read_values(f.payload, &mut v).unwrap();
            assert_eq!(state_from_values(&v[..n]).unwrap(), s);
        }
    }

    #[test]
    fn check_order_and_errors() {
        let good = encode_plain(NodeId(1), KeyEpoch(0), StreamId(5), 1, 2, &state());
        assert_eq!(check(&good[..39]), Err(FrameError::TooShort { len: 39 }));
        let mut b = good.clone();
        b[0] = b'X';
        assert!(matches!(check(&b), Err(FrameError::BadMagic { .. })));
        let mut b = good.clone();
        b[4] = 1;
        assert_eq!(check(&b), Err(FrameError::UnsupportedVersion { found: 1 }));
        let mut b = good.clone();
        b[5] = 6;
        assert_eq!(check(&b), Err(FrameError::UnknownMode { found: 6 }));
        let mut b = good.clone();
        b[6] = 40;
        assert_eq!(check(&b), Err(FrameError::BadPayloadLength { found: 40 }));
        let mut b = good.clone();
        b.push(0);
        assert_eq!(
            check(&b),
            Err(FrameError::LengthMismatch {
                expected: 88,
                found: 89
            })
        );
        // An aead mode byte on a plain-length frame: the tag is missing.
        let mut b = good.clone();
        b[5] = 2;
        assert_eq!(
            check(&b),
            Err(FrameError::LengthMismatch {
                expected: 104,
                found: 88
            })
        );
    }

    #[test]
    fn non_finite_values_refused() {
        let mut s = state();
        s.velocity[1] = f64::NAN;
        let bytes = encode_plain(NodeId(1), KeyEpoch(0), StreamId(5), 1, 2, &s);
        let f = decode(&bytes).unwrap();
        let mut v = [0.0; MAX_VALUES];
        let n = read_values(f.payload, &mut v).unwrap();
        assert!(matches!(
            state_from_values(&v[..n]),
            Err(FrameError::NonFinite {
                field: "velocity.y",
                ..
            })
        ));
    }

    #[test]
    fn mode_names_round_trip() {
        for m in Mode::ALL {
            assert_eq!(m.as_str().parse::<Mode>().unwrap(), m);
            assert_eq!(Mode::from_wire_code(m.wire_code()), Some(m));
        }
        let e = "aes".parse::<Mode>().unwrap_err();
        assert!(e.to_string().contains("chaos+aead"));
    }
}
