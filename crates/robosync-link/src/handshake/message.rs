//! A handshake message: its kinds, its byte layout (encode, check, parse) and the link MAC
//! every message carries.

use super::*;

/// The kind of a handshake message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Initiator → responder: asks for a challenge.
    Hello,
    /// Responder → initiator: a fresh challenge.
    Challenge,
    /// Initiator → responder: Noise message 1.
    Init,
    /// Responder → initiator: Noise message 2.
    Response,
    /// Initiator → responder: the key confirmation.
    Confirm,
    /// Responder → initiator: a (re)started sender says it is up and has no session; the
    /// attempt field carries its random start id.
    Announce,
}

impl Kind {
    const fn code(self) -> u8 {
        match self {
            Kind::Hello => 1,
            Kind::Challenge => 2,
            Kind::Init => 3,
            Kind::Response => 4,
            Kind::Confirm => 5,
            Kind::Announce => 6,
        }
    }

    const fn from_code(c: u8) -> Option<Self> {
        match c {
            1 => Some(Kind::Hello),
            2 => Some(Kind::Challenge),
            3 => Some(Kind::Init),
            4 => Some(Kind::Response),
            5 => Some(Kind::Confirm),
            6 => Some(Kind::Announce),
            _ => None,
        }
    }

    /// Exact body length of this kind (with the Noise messages of this crate's patterns).
    const fn body_len(self) -> usize {
        match self {
            Kind::Hello => 0,
            Kind::Challenge => CHALLENGE_LEN,
            Kind::Init => CHALLENGE_LEN + 32 + CHALLENGE_LEN + 16,
            Kind::Response => 32 + 16,
            Kind::Confirm => 16,
            Kind::Announce => 0,
        }
    }
}

/// One handshake message (see the byte diagram in the [module docs](self)).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    /// What it is.
    pub kind: Kind,
    /// Sending node.
    pub from: NodeId,
    /// Receiving node.
    pub to: NodeId,
    /// The initiator's attempt id.
    pub attempt: u64,
    /// The body.
    pub body: Vec<u8>,
    /// The link MAC over everything before it ([`HandshakeMac::sign`]).
    pub mac: [u8; MAC_LEN],
}

impl Message {
    /// A message with a zero MAC, to be signed with [`HandshakeMac::sign`].
    pub fn unsigned(kind: Kind, from: NodeId, to: NodeId, attempt: u64, body: Vec<u8>) -> Self {
        Self {
            kind,
            from,
            to,
            attempt,
            body,
            mac: [0; MAC_LEN],
        }
    }

    /// The bytes the MAC covers: the header and the body.
    pub(super) fn signed_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER_LEN + self.body.len() + MAC_LEN);
        b.extend_from_slice(&MAGIC);
        b.push(VERSION);
        b.push(self.kind.code());
        b.extend_from_slice(&(self.body.len() as u16).to_le_bytes());
        b.extend_from_slice(&self.from.0.to_le_bytes());
        b.extend_from_slice(&self.to.0.to_le_bytes());
        b.extend_from_slice(&self.attempt.to_le_bytes());
        b.extend_from_slice(&self.body);
        b
    }

    /// The message's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = self.signed_bytes();
        b.extend_from_slice(&self.mac);
        b
    }

    /// Checks, then parses a message; never panics, never allocates more than the body.
    /// The MAC is parsed, not verified (that is [`HandshakeMac::open`]).
    pub fn decode(bytes: &[u8]) -> Result<Self, HandshakeError> {
        let bad = |what: &'static str| HandshakeError::Malformed(what);
        let head = bytes
            .first_chunk::<HEADER_LEN>()
            .ok_or(bad("shorter than the header"))?;
        if head[0..4] != MAGIC {
            return Err(bad("not a robosync handshake message (magic)"));
        }
        if head[4] != VERSION {
            return Err(bad("unsupported handshake version"));
        }
        let kind = Kind::from_code(head[5]).ok_or(bad("unknown message kind"))?;
        let len = usize::from(u16::from_le_bytes([head[6], head[7]]));
        if len != kind.body_len() || bytes.len() != HEADER_LEN + len + MAC_LEN {
            return Err(bad("wrong length for its kind"));
        }
        let u32_at =
            |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
        let mut a = [0u8; 8];
        a.copy_from_slice(&head[16..24]);
        let mut mac = [0u8; MAC_LEN];
        mac.copy_from_slice(&bytes[HEADER_LEN + len..]);
        Ok(Self {
            kind,
            from: NodeId(u32_at(8)),
            to: NodeId(u32_at(12)),
            attempt: u64::from_le_bytes(a),
            body: bytes[HEADER_LEN..HEADER_LEN + len].to_vec(),
            mac,
        })
    }
}

/// Equality of two byte strings in time that depends on their length only.
pub(super) fn ct_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Which way a handshake message travels (part of its MAC key).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Follower → leader: hello, init, confirm.
    InitiatorToResponder,
    /// Leader → follower: challenge, response, announce.
    ResponderToInitiator,
}

impl Direction {
    const fn code(self) -> u8 {
        match self {
            Direction::InitiatorToResponder => 1,
            Direction::ResponderToInitiator => 2,
        }
    }
}

/// The link MAC keys of one link's handshakes (see the [module docs](self)): one key per
/// direction, derived once from the two robots' static–static X25519, the fleet, both node
/// ids and the optional fleet pre-shared secret. Wiped on drop.
#[derive(Clone, Zeroize, ZeroizeOnDrop)]
pub struct HandshakeMac {
    pub(super) send: [u8; 32],
    pub(super) receive: [u8; 32],
}

impl core::fmt::Debug for HandshakeMac {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("HandshakeMac(<redacted>)")
    }
}

/// The MAC key of `direction` of the link `initiator → responder` (module docs).
pub fn mac_key(
    id: &LinkIdentity,
    initiator: NodeId,
    responder: NodeId,
    direction: Direction,
) -> [u8; 32] {
    let mut ikm = [0u8; 64];
    let ss = curve25519_dalek::MontgomeryPoint(id.remote.0).mul_clamped(*id.local.private_bytes());
    ikm[..32].copy_from_slice(ss.as_bytes());
    let n = match &id.psk {
        Some(psk) => {
            ikm[32..].copy_from_slice(psk.as_bytes());
            64
        }
        None => 32,
    };
    let mut info = [0u8; 32 + 4 + 4 + 1];
    info[..32].copy_from_slice(&id.fleet.0);
    info[32..36].copy_from_slice(&initiator.0.to_le_bytes());
    info[36..40].copy_from_slice(&responder.0.to_le_bytes());
    info[40] = direction.code();
    let key = hkdf_sha256(MAC_SALT, &ikm[..n], &info);
    ikm.zeroize();
    key
}

impl HandshakeMac {
    /// The keys of the end `me` of the link `initiator → responder`: it signs what it sends
    /// and verifies what it receives.
    pub fn new(
        id: &LinkIdentity,
        initiator: NodeId,
        responder: NodeId,
        as_initiator: bool,
    ) -> Self {
        let i2r = mac_key(id, initiator, responder, Direction::InitiatorToResponder);
        let r2i = mac_key(id, initiator, responder, Direction::ResponderToInitiator);
        if as_initiator {
            Self {
                send: i2r,
                receive: r2i,
            }
        } else {
            Self {
                send: r2i,
                receive: i2r,
            }
        }
    }

    pub(super) fn tag(key: &[u8; 32], msg: &Message) -> [u8; MAC_LEN] {
        let full = hmac_sha256(key, &[&msg.signed_bytes()]);
        let mut t = [0u8; MAC_LEN];
        t.copy_from_slice(&full[..MAC_LEN]);
        t
    }

    /// `msg` with its MAC set under this end's sending key.
    pub fn sign(&self, mut msg: Message) -> Message {
        msg.mac = Self::tag(&self.send, &msg);
        msg
    }

    /// Whether `msg`'s MAC verifies under the peer's key.
    pub fn verify(&self, msg: &Message) -> bool {
        ct_eq(&Self::tag(&self.receive, msg), &msg.mac)
    }

    /// Decodes `bytes` and verifies their MAC: the check a node runs on arrival, before the
    /// message takes a place in its inbox. One HMAC; any failure is the same opaque error.
    pub fn open(&self, bytes: &[u8]) -> Result<Message, HandshakeError> {
        let m = Message::decode(bytes)?;
        if !self.verify(&m) {
            return Err(HandshakeError::Authentication);
        }
        Ok(m)
    }
}
