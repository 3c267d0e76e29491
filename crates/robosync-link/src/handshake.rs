//! The per-link handshake of the session modes: Noise KK (optionally KKpsk2), receiver
//! initiates, a link MAC on every message, a stateless challenge against replay, a key
//! confirmation, and rekeying.
//!
//! # Why Noise KK
//!
//! Both ends of a link know each other's static key in advance (the roster), so the pattern
//! is `KK`: `-> e, es, ss` / `<- e, ee, se`. It authenticates both ends in one round trip and
//! sends no static key, even encrypted (the initiator's identity is no secret here: the Zenoh
//! key expression names the robot). `IK` would add the initiator's static key to the first
//! message for nothing. With a fleet-wide pre-shared secret configured the pattern becomes
//! `KKpsk2` (the secret mixed into the second message, as WireGuard's IKpsk2 does): a second
//! factor, so a stolen robot key alone is not enough to join the fleet. Names:
//! `Noise_KK_25519_ChaChaPoly_SHA256`, `Noise_KKpsk2_25519_ChaChaPoly_SHA256`, prologue
//! `"robosync-hs/v1" || fleet tag (32 bytes) || initiator id u32 LE || responder id u32 LE`.
//!
//! # The link MAC: cheap to check, dear to forge
//!
//! Noise authenticates message 1 only after two X25519 — too late to keep a flood off the
//! control thread. So every message also carries a 16-byte MAC under a key only the two
//! robots of the link can compute, derived once when the link is set up ([`HandshakeMac`]):
//!
//! ```text
//! ss   = X25519(own static private key, the peer's static public key from the roster)
//! ikm  = ss || fleet pre-shared secret (32 bytes, only when one is configured)
//! info = fleet tag (32) || initiator id u32 LE || responder id u32 LE || direction u8
//!        (1: initiator → responder, 2: responder → initiator)
//! key  = HKDF-SHA256(salt = "robosync-hs-mac/v2", ikm, info), 32 bytes
//! MAC  = HMAC-SHA256(key, every byte of the message before the MAC), first 16 bytes
//! ```
//!
//! A message whose MAC fails costs one HMAC and is dropped and counted, with no reply and no
//! state change. Each end checks the MAC before it looks at anything else, and the nodes check
//! it once more on arrival, so a forged message never takes a place in their bounded inboxes.
//!
//! # Messages (on `robosync/<fleet>/<from>/hs/<to>`)
//!
//! ```text
//! offset size field
//!      0    4 magic "RSHS"
//!      4    1 version = 2
//!      5    1 kind: 1 hello | 2 challenge | 3 init | 4 response | 5 confirm
//!      6    2 body length n u16 LE
//!      8    4 from (node id) u32 LE
//!     12    4 to (node id) u32 LE
//!     16    8 attempt id u64 LE (random per attempt of the initiator; echoed)
//!     24    n body:  hello —; challenge the 16-byte challenge; init the challenge (16 bytes,
//!                    in clear) then Noise message 1 (payload = the challenge again, 64
//!                    bytes); response Noise message 2 (empty payload, 48 bytes); confirm the
//!                    initiator's first Noise transport message (empty payload, 16 bytes: the
//!                    tag under the initiator→responder key, counter 0)
//!   24+n   16 MAC (above) over bytes 0 .. 24+n
//! ```
//!
//! 1. The follower (receiver of the state, *initiator*) sends `hello`.
//! 2. The leader (sender, *responder*) answers a `challenge` it does not store:
//!    `HMAC-SHA256(secret, "robosync-hs-challenge" || attempt u64 LE || bucket u64 LE)`, first
//!    16 bytes, where `secret` is 32 random bytes the responder draws once and `bucket` is
//!    its monotonic clock divided by [`CHALLENGE_BUCKET_NS`] (2 s).
//! 3. The follower sends Noise message 1 carrying the challenge, in clear (covered by the
//!    MAC) and as the payload encrypted under `es` and `ss`. The leader recomputes the
//!    challenge for the current and the previous bucket — so a challenge is good for 2 to 4 s
//!    — and keeps the `(attempt, challenge)` pairs it accepted until their bucket expires: a
//!    recorded message 1 carries an expired or used challenge and is refused
//!    ([`HandshakeError::StaleChallenge`]) before any Diffie–Hellman. Only the monotonic clock
//!    of the responder decides how long a challenge lives; nothing unique depends on a clock.
//! 4. The leader answers Noise message 2 and derives the session: the split gives the
//!    initiator→responder key (confirmation only) and the responder→initiator key (frames);
//!    the session id is the first 8 bytes of the handshake hash, read little-endian.
//! 5. The follower installs the session and sends `confirm`; the leader seals under the new
//!    session only after it verified the confirmation, so a lost message 2 or a replay never
//!    leaves it sealing for a session nobody holds.
//!
//! The initiator takes a challenge only when its MAC proves it is the leader's, so a forged
//! challenge racing the real one is ignored.
//!
//! Both ephemeral keys are fresh for every handshake, so every session key is new even if the
//! leader's clock (or its whole state) repeats. A low-order key (see [`crate::identity`])
//! fails the handshake: the peer's static key from the roster
//! ([`HandshakeError::LowOrderKey`]) and the other end's ephemeral in message 1 or 2 (an
//! opaque [`HandshakeError::Authentication`]); snow itself does not check them.
//!
//! # Timers and limits
//!
//! | name | value | source |
//! |---|---|---|
//! | retry after | 0.1 s, doubling to 2 s | a robot must be back within `link.timeout_s` (0.5 s) of a lost message; WireGuard's 5 s REKEY_TIMEOUT is for bulk traffic |
//! | rekey after | 120 s or 2³⁰ frames | WireGuard REKEY_AFTER_TIME; the frame count is the pre-shared-key modes' usage limit |
//! | reject after | 180 s or 2³¹ frames | WireGuard REJECT_AFTER_TIME; the sender stops sealing |
//! | previous session kept | until the first frame accepted under the new one, at most 10 s | frames sealed before the leader switched; never newer than the new session's ([`crate::link`], stream order) |
//! | challenge bucket | 2 s; a challenge is good in its bucket and the next | longer than a retry (at most 2 s), short enough that a recording goes stale quickly |
//! | hellos answered | [`MAX_HELLOS_PER_S`] (50) per second and link, each attempt id once per bucket | a follower retries at most 10 times a second; the rest of a replayed flood is dropped and counted |
//! | used challenges held | at most [`MAX_USED_CHALLENGES`] per link | two buckets of answered hellos |
//!
//! What a flood costs the responder: a forged message one HMAC; a replayed genuine hello one
//! more HMAC (its challenge) at most 50 times a second; a replayed message 1 two HMACs. Noise
//! states are built (two X25519) only for a message 1 whose MAC and challenge verified and
//! whose challenge is unused: at most one per answered hello, so at most 50 a second even from
//! the peer itself.
//!
//! All times are read from a monotonic clock the caller passes in (ns); none of them decides
//! uniqueness.

use std::collections::VecDeque;

use snow::params::NoiseParams;

use crate::crypto::{session_nonce, Cipher};
use crate::frame::{NodeId, StreamId};
use crate::identity::{PublicKey, StaticKeypair};
use crate::keys::{hkdf_sha256, hmac_sha256, FleetTag, LinkKey, PresharedKey};
use crate::link::SessionKeys;
use zeroize::{Zeroize, ZeroizeOnDrop};

/// Noise protocol name without a pre-shared secret.
pub const PATTERN: &str = "Noise_KK_25519_ChaChaPoly_SHA256";
/// Noise protocol name with the fleet-wide pre-shared secret as a second factor.
pub const PATTERN_PSK: &str = "Noise_KKpsk2_25519_ChaChaPoly_SHA256";
/// Four bytes that open every handshake message.
pub const MAGIC: [u8; 4] = *b"RSHS";
/// Handshake message version (2: the link MAC, the challenge in clear in message 1).
pub const VERSION: u8 = 2;
/// Fixed part of a handshake message before the body.
pub const HEADER_LEN: usize = 24;
/// Length of the link MAC that ends every message.
pub const MAC_LEN: usize = 16;
/// Largest body (message 1: the challenge, then 32 + 16 + 16 bytes of Noise).
pub const MAX_BODY_LEN: usize = CHALLENGE_LEN + 64;
/// Largest handshake message, bytes.
pub const MAX_MESSAGE_LEN: usize = HEADER_LEN + MAX_BODY_LEN + MAC_LEN;
/// Length of a challenge.
pub const CHALLENGE_LEN: usize = 16;
/// Length of a bucket of the responder's monotonic clock: a challenge is good in the bucket
/// it was made in and the next, ns.
pub const CHALLENGE_BUCKET_NS: u64 = 2_000_000_000;
/// Hellos a responder answers per second and link at most.
pub const MAX_HELLOS_PER_S: u32 = 50;
/// Accepted `(attempt, challenge)` pairs a responder holds at most (two buckets of answered
/// hellos); when full, message 1 is refused rather than a pair forgotten.
pub const MAX_USED_CHALLENGES: usize = 2 * 2 * MAX_HELLOS_PER_S as usize;
/// Attempt ids a responder remembers having answered in the current bucket at most.
pub const MAX_ANSWERED: usize = 2 * MAX_HELLOS_PER_S as usize;
/// Salt of the link MAC key derivation.
pub const MAC_SALT: &[u8] = b"robosync-hs-mac/v2";
/// Prefix of the stateless challenge's MAC input.
pub const CHALLENGE_LABEL: &[u8] = b"robosync-hs-challenge";
/// First retry delay, ns.
pub const RETRY_INITIAL_NS: u64 = 100_000_000;
/// Largest retry delay, ns.
pub const RETRY_MAX_NS: u64 = 2_000_000_000;
/// A session this old is renewed, ns.
pub const REKEY_AFTER_NS: u64 = 120_000_000_000;
/// A session this old is no longer used, ns.
pub const REJECT_AFTER_NS: u64 = 180_000_000_000;
/// How much longer than its rekey age a session may seal: [`REJECT_AFTER_NS`] −
/// [`REKEY_AFTER_NS`] (WireGuard's 180 s − 120 s), the time a rekey has to complete.
pub const REJECT_MARGIN_NS: u64 = REJECT_AFTER_NS - REKEY_AFTER_NS;
/// A session that sealed this many frames is renewed.
pub const REKEY_AFTER_FRAMES: u64 = 1 << 30;
/// A session that sealed this many frames seals no more.
pub const REJECT_AFTER_FRAMES: u64 = 1 << 31;
/// How long the previous session stays acceptable after a new one at most, ns (the receiver
/// ends it earlier, at the first frame accepted under the new one).
pub const PREVIOUS_SESSION_GRACE_NS: u64 = 10_000_000_000;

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
}

impl Kind {
    const fn code(self) -> u8 {
        match self {
            Kind::Hello => 1,
            Kind::Challenge => 2,
            Kind::Init => 3,
            Kind::Response => 4,
            Kind::Confirm => 5,
        }
    }

    const fn from_code(c: u8) -> Option<Self> {
        match c {
            1 => Some(Kind::Hello),
            2 => Some(Kind::Challenge),
            3 => Some(Kind::Init),
            4 => Some(Kind::Response),
            5 => Some(Kind::Confirm),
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
    fn signed_bytes(&self) -> Vec<u8> {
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
fn ct_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Which way a handshake message travels (part of its MAC key).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Follower → leader: hello, init, confirm.
    InitiatorToResponder,
    /// Leader → follower: challenge, response.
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
    send: [u8; 32],
    receive: [u8; 32],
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

    fn tag(key: &[u8; 32], msg: &Message) -> [u8; MAC_LEN] {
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

/// Why a handshake message was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum HandshakeError {
    /// Not a well-formed handshake message.
    #[error("malformed handshake message: {0}")]
    Malformed(&'static str),
    /// From or to another node than this handshake's.
    #[error("handshake message from {from} to {to}, this handshake is between {expected_from} and {expected_to}")]
    WrongPeer {
        /// Its sender.
        from: NodeId,
        /// Its receiver.
        to: NodeId,
        /// The expected sender.
        expected_from: NodeId,
        /// The expected receiver.
        expected_to: NodeId,
    },
    /// A message this side does not expect now (a late retransmission, a replay).
    #[error("unexpected {0:?} message now")]
    Unexpected(Kind),
    /// Message 1 carried no challenge this responder handed out for its attempt in the
    /// current or the previous bucket, or one it used already (a recorded handshake).
    #[error("handshake refused: its challenge is not one this leader issued, has expired, or was used already (a replayed handshake)")]
    StaleChallenge,
    /// The link MAC, the Noise message or the confirmation did not verify. Deliberately says
    /// nothing more.
    #[error("handshake authentication failed")]
    Authentication,
    /// Authentic but over this link's budget: an attempt answered already in this bucket,
    /// more than [`MAX_HELLOS_PER_S`] hellos in a second, or the used challenges full.
    #[error("handshake message dropped: over the link's handshake budget")]
    Throttled,
    /// The operating system's random source failed.
    #[error("random source: {0}")]
    Random(String),
    /// The peer's static key (from the roster) is a low-order point of Curve25519: a
    /// handshake with it would give secrets an attacker knows.
    #[error("the peer's public key {0} is a low-order point of Curve25519, not a robot's key; run `robosync keygen` for that robot and put its .pub in the roster")]
    LowOrderKey(PublicKey),
}

fn random_u64() -> Result<u64, HandshakeError> {
    let mut b = [0u8; 8];
    getrandom::fill(&mut b).map_err(|e| HandshakeError::Random(e.to_string()))?;
    Ok(u64::from_le_bytes(b))
}

/// A message must come from `from` and be addressed to `to`.
fn check_peer(msg: &Message, from: NodeId, to: NodeId) -> Result<(), HandshakeError> {
    if msg.from != from || msg.to != to {
        return Err(HandshakeError::WrongPeer {
            from: msg.from,
            to: msg.to,
            expected_from: from,
            expected_to: to,
        });
    }
    Ok(())
}

/// What both ends of one link's handshake share.
#[derive(Clone)]
pub struct LinkIdentity {
    /// The fleet (in the prologue).
    pub fleet: FleetTag,
    /// This end's key pair.
    pub local: StaticKeypair,
    /// The other end's public key (from the roster).
    pub remote: PublicKey,
    /// The optional fleet-wide second factor.
    pub psk: Option<PresharedKey>,
}

impl core::fmt::Debug for LinkIdentity {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LinkIdentity")
            .field("local", &self.local.public())
            .field("remote", &self.remote)
            .field("psk", &self.psk.is_some())
            .finish()
    }
}

/// The prologue of the handshake `initiator → responder` in `fleet`.
pub fn prologue(fleet: &FleetTag, initiator: NodeId, responder: NodeId) -> Vec<u8> {
    let mut p = b"robosync-hs/v1".to_vec();
    p.extend_from_slice(&fleet.0);
    p.extend_from_slice(&initiator.0.to_le_bytes());
    p.extend_from_slice(&responder.0.to_le_bytes());
    p
}

/// The other end's ephemeral key, the first 32 bytes of Noise message 1 or 2 (in clear in
/// both patterns): a low-order one fails the handshake like a bad tag. snow does not check.
fn check_remote_ephemeral(body: &[u8]) -> Result<(), HandshakeError> {
    let e = body
        .first_chunk::<32>()
        .ok_or(HandshakeError::Authentication)?;
    if PublicKey(*e).is_low_order() {
        return Err(HandshakeError::Authentication);
    }
    Ok(())
}

fn build(
    id: &LinkIdentity,
    initiator: NodeId,
    responder: NodeId,
    as_initiator: bool,
) -> Result<snow::HandshakeState, HandshakeError> {
    if id.remote.is_low_order() {
        return Err(HandshakeError::LowOrderKey(id.remote));
    }
    let name = if id.psk.is_some() {
        PATTERN_PSK
    } else {
        PATTERN
    };
    let params: NoiseParams = name
        .parse()
        .map_err(|_| HandshakeError::Malformed("noise parameters"))?;
    let p = prologue(&id.fleet, initiator, responder);
    let auth = |_| HandshakeError::Authentication;
    let mut b = snow::Builder::new(params)
        .local_private_key(id.local.private_bytes())
        .map_err(auth)?
        .remote_public_key(&id.remote.0)
        .map_err(auth)?
        .prologue(&p)
        .map_err(auth)?;
    if let Some(psk) = &id.psk {
        b = b.psk(2, psk.as_bytes()).map_err(auth)?;
    }
    if as_initiator {
        b.build_initiator().map_err(auth)
    } else {
        b.build_responder().map_err(auth)
    }
}

/// The session of a finished handshake: `(session keys for frames responder → initiator,
/// cipher of the initiator → responder direction for the confirmation)`.
fn split(hs: &mut snow::HandshakeState) -> (SessionKeys, Cipher) {
    let h = hs.get_handshake_hash();
    let mut id = [0u8; 8];
    id.copy_from_slice(&h[..8]);
    let (mut k1, mut k2) = hs.dangerously_get_raw_split();
    let keys = SessionKeys::new(StreamId(u64::from_le_bytes(id)), LinkKey::from_bytes(k2));
    let confirm = Cipher::new(&LinkKey::from_bytes(k1));
    k1.zeroize();
    k2.zeroize();
    (keys, confirm)
}

/// What the initiator does next.
#[derive(Debug)]
#[non_exhaustive]
pub enum InitiatorStep {
    /// Send this message.
    Send(Message),
    /// The session is up: install the keys in the receiver and send the confirmation.
    Established {
        /// The confirmation to send.
        confirm: Message,
        /// The session's keys.
        keys: SessionKeys,
    },
}

enum InitState {
    Idle,
    AwaitChallenge,
    AwaitResponse(Box<snow::HandshakeState>),
}

/// The follower's (initiator's) side of one link's handshakes, with retries and rekeying.
pub struct Initiator {
    id: LinkIdentity,
    mac: HandshakeMac,
    me: NodeId,
    peer: NodeId,
    state: InitState,
    attempt: u64,
    next_try_ns: u64,
    backoff_ns: u64,
    established_ns: Option<u64>,
    /// Age of a session at which a new handshake starts, ns.
    rekey_after_ns: u64,
    /// Handshakes completed.
    pub completed: u64,
    /// Messages sent (hellos, inits, confirms).
    pub sent: u64,
    /// Messages dropped because their link MAC failed (forged challenges and responses).
    pub forged: u64,
}

impl core::fmt::Debug for Initiator {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Initiator")
            .field("me", &self.me)
            .field("peer", &self.peer)
            .field("completed", &self.completed)
            .finish_non_exhaustive()
    }
}

impl Initiator {
    /// The initiator `me` of the handshakes with the sender `peer` (one X25519: the link MAC
    /// keys).
    pub fn new(id: LinkIdentity, me: NodeId, peer: NodeId) -> Self {
        let mac = HandshakeMac::new(&id, me, peer, true);
        Self {
            id,
            mac,
            me,
            peer,
            state: InitState::Idle,
            attempt: 0,
            next_try_ns: 0,
            backoff_ns: RETRY_INITIAL_NS,
            established_ns: None,
            rekey_after_ns: REKEY_AFTER_NS,
            completed: 0,
            sent: 0,
            forged: 0,
        }
    }

    /// Rekeys once a session is `ns` old (at least 1 ns) instead of [`REKEY_AFTER_NS`]
    /// (`link.rekey_s`).
    pub fn set_rekey_after_ns(&mut self, ns: u64) {
        self.rekey_after_ns = ns.max(1);
    }

    /// Age of a session at which this initiator starts a new handshake, ns.
    pub fn rekey_after_ns(&self) -> u64 {
        self.rekey_after_ns
    }

    /// The link MAC keys of this end (a node checks arriving messages with them).
    pub fn mac(&self) -> &HandshakeMac {
        &self.mac
    }

    fn signed(&self, kind: Kind, body: Vec<u8>) -> Message {
        self.mac.sign(Message::unsigned(
            kind,
            self.me,
            self.peer,
            self.attempt,
            body,
        ))
    }

    fn hello(&mut self, now_ns: u64) -> Result<Message, HandshakeError> {
        if self.id.remote.is_low_order() {
            return Err(HandshakeError::LowOrderKey(self.id.remote));
        }
        self.attempt = random_u64()?;
        self.state = InitState::AwaitChallenge;
        self.next_try_ns = now_ns.saturating_add(self.backoff_ns);
        self.backoff_ns = (self.backoff_ns * 2).min(RETRY_MAX_NS);
        self.sent += 1;
        Ok(self.signed(Kind::Hello, Vec::new()))
    }

    /// Called every control step with the monotonic time: a `hello` to send when a
    /// handshake is due — none running and no session, a retry after the backoff, or a rekey
    /// once the session is [`REKEY_AFTER_NS`] old (or what [`Initiator::set_rekey_after_ns`]
    /// set).
    pub fn poll(&mut self, now_ns: u64) -> Result<Option<Message>, HandshakeError> {
        let rekey_after_ns = self.rekey_after_ns;
        let rekey_due = self
            .established_ns
            .is_some_and(|t| now_ns.saturating_sub(t) >= rekey_after_ns);
        let due = match self.state {
            InitState::Idle => self.established_ns.is_none() || rekey_due,
            _ => now_ns >= self.next_try_ns,
        };
        if due {
            return self.hello(now_ns).map(Some);
        }
        Ok(None)
    }

    /// The sender restarted or went silent: start a new handshake at the next poll.
    pub fn restart(&mut self) {
        self.state = InitState::Idle;
        self.established_ns = None;
        self.backoff_ns = RETRY_INITIAL_NS;
    }

    /// Whether a session is up.
    pub fn established(&self) -> bool {
        self.established_ns.is_some()
    }

    /// Monotonic time the current session was established.
    pub fn established_at_ns(&self) -> Option<u64> {
        self.established_ns
    }

    /// Handles a message from the responder. Its link MAC is checked first: a forged one is
    /// counted ([`Initiator::forged`]) and refused with no state change.
    pub fn on_message(
        &mut self,
        msg: &Message,
        now_ns: u64,
    ) -> Result<InitiatorStep, HandshakeError> {
        if !self.mac.verify(msg) {
            self.forged += 1;
            return Err(HandshakeError::Authentication);
        }
        check_peer(msg, self.peer, self.me)?;
        if msg.attempt != self.attempt {
            return Err(HandshakeError::Unexpected(msg.kind));
        }
        match (msg.kind, &mut self.state) {
            (Kind::Challenge, InitState::AwaitChallenge) => {
                let mut hs = build(&self.id, self.me, self.peer, true)?;
                let mut out = [0u8; MAX_BODY_LEN];
                out[..CHALLENGE_LEN].copy_from_slice(&msg.body);
                let n = hs
                    .write_message(&msg.body, &mut out[CHALLENGE_LEN..])
                    .map_err(|_| HandshakeError::Authentication)?;
                self.state = InitState::AwaitResponse(Box::new(hs));
                self.sent += 1;
                Ok(InitiatorStep::Send(
                    self.signed(Kind::Init, out[..CHALLENGE_LEN + n].to_vec()),
                ))
            }
            (Kind::Response, InitState::AwaitResponse(hs)) => {
                check_remote_ephemeral(&msg.body)?;
                let mut payload = [0u8; 64];
                hs.read_message(&msg.body, &mut payload)
                    .map_err(|_| HandshakeError::Authentication)?;
                let (keys, confirm_cipher) = split(hs);
                let tag = confirm_cipher.seal_in_place(&session_nonce(0), &[], &mut []);
                self.state = InitState::Idle;
                self.established_ns = Some(now_ns);
                self.backoff_ns = RETRY_INITIAL_NS;
                self.completed += 1;
                self.sent += 1;
                Ok(InitiatorStep::Established {
                    confirm: self.signed(Kind::Confirm, tag.to_vec()),
                    keys,
                })
            }
            (k, _) => Err(HandshakeError::Unexpected(k)),
        }
    }
}

/// What the responder does next.
#[derive(Debug)]
#[non_exhaustive]
pub enum ResponderStep {
    /// Send this message.
    Send(Message),
    /// The initiator confirmed the session: seal under these keys from now on.
    Established(SessionKeys),
}

/// The random secret of a responder's challenges. Wiped on drop.
#[derive(Zeroize, ZeroizeOnDrop)]
struct ChallengeSecret([u8; 32]);

/// What a responder has spent and refused (see [`Responder::counters`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ResponderCounters {
    /// Handshakes completed.
    pub completed: u64,
    /// Messages refused (every reason below included).
    pub refused: u64,
    /// Messages whose link MAC failed: one HMAC each, nothing stored, no reply.
    pub forged: u64,
    /// Authentic messages over the budget (a repeated attempt, the hello rate, the used
    /// challenges full).
    pub throttled: u64,
    /// Noise handshake states built (each costs two X25519 on message 1).
    pub noise_states: u64,
}

/// The leader's (responder's) side of the handshakes with one follower.
pub struct Responder {
    id: LinkIdentity,
    mac: HandshakeMac,
    remote_low_order: bool,
    me: NodeId,
    peer: NodeId,
    secret: Option<ChallengeSecret>,
    /// `(second of the monotonic clock, hellos answered in it)`.
    hello_window: (u64, u32),
    /// `(bucket, attempts answered in it)`.
    answered: (u64, Vec<u64>),
    /// `(bucket of the challenge, attempt, challenge)` of every message 1 accepted whose
    /// challenge has not expired.
    used: VecDeque<(u64, u64, [u8; CHALLENGE_LEN])>,
    pending: Option<(u64, SessionKeys, Cipher)>,
    counters: ResponderCounters,
}

impl core::fmt::Debug for Responder {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Responder")
            .field("me", &self.me)
            .field("peer", &self.peer)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl Responder {
    /// The responder `me` of handshakes initiated by `peer` (one X25519: the link MAC keys).
    pub fn new(id: LinkIdentity, me: NodeId, peer: NodeId) -> Self {
        let mac = HandshakeMac::new(&id, peer, me, false);
        Self {
            remote_low_order: id.remote.is_low_order(),
            id,
            mac,
            me,
            peer,
            secret: None,
            hello_window: (0, 0),
            answered: (0, Vec::new()),
            used: VecDeque::new(),
            pending: None,
            counters: ResponderCounters::default(),
        }
    }

    /// The link MAC keys of this end (a node checks arriving messages with them).
    pub fn mac(&self) -> &HandshakeMac {
        &self.mac
    }

    /// What this responder has completed, refused and spent.
    pub fn counters(&self) -> ResponderCounters {
        self.counters
    }

    /// Entries it holds for initiator messages: attempts answered in this bucket, used
    /// challenges, a pending session. Bounded by the budgets, never grown by a forgery.
    pub fn held(&self) -> usize {
        self.answered.1.len() + self.used.len() + usize::from(self.pending.is_some())
    }

    /// Handles a message from the initiator at monotonic time `now_ns`. Its link MAC is
    /// checked before anything else: a forged one is counted and refused with no reply and
    /// no state change.
    pub fn on_message(
        &mut self,
        msg: &Message,
        now_ns: u64,
    ) -> Result<ResponderStep, HandshakeError> {
        let r = self.handle(msg, now_ns);
        match &r {
            Ok(ResponderStep::Established(_)) => self.counters.completed += 1,
            Ok(_) => {}
            Err(e) => {
                self.counters.refused += 1;
                if *e == HandshakeError::Throttled {
                    self.counters.throttled += 1;
                }
            }
        }
        r
    }

    /// The challenge of `attempt` in `bucket`; `None` before the first hello drew the secret.
    fn challenge(&self, attempt: u64, bucket: u64) -> Option<[u8; CHALLENGE_LEN]> {
        let secret = self.secret.as_ref()?;
        let mut full = hmac_sha256(
            &secret.0,
            &[
                CHALLENGE_LABEL,
                &attempt.to_le_bytes(),
                &bucket.to_le_bytes(),
            ],
        );
        let mut c = [0u8; CHALLENGE_LEN];
        c.copy_from_slice(&full[..CHALLENGE_LEN]);
        full.zeroize();
        Some(c)
    }

    fn signed(&self, kind: Kind, attempt: u64, body: Vec<u8>) -> Message {
        self.mac
            .sign(Message::unsigned(kind, self.me, self.peer, attempt, body))
    }

    fn on_hello(&mut self, attempt: u64, now_ns: u64) -> Result<ResponderStep, HandshakeError> {
        let bucket = now_ns / CHALLENGE_BUCKET_NS;
        let second = now_ns / 1_000_000_000;
        if self.answered.0 != bucket {
            self.answered = (bucket, Vec::new());
        }
        if self.hello_window.0 != second {
            self.hello_window = (second, 0);
        }
        if self.answered.1.contains(&attempt)
            || self.answered.1.len() >= MAX_ANSWERED
            || self.hello_window.1 >= MAX_HELLOS_PER_S
        {
            return Err(HandshakeError::Throttled);
        }
        if self.secret.is_none() {
            let mut s = ChallengeSecret([0; 32]);
            getrandom::fill(&mut s.0).map_err(|e| HandshakeError::Random(e.to_string()))?;
            self.secret = Some(s);
        }
        let c = self
            .challenge(attempt, bucket)
            .ok_or(HandshakeError::StaleChallenge)?;
        self.hello_window.1 += 1;
        self.answered.1.push(attempt);
        Ok(ResponderStep::Send(self.signed(
            Kind::Challenge,
            attempt,
            c.to_vec(),
        )))
    }

    fn on_init(&mut self, msg: &Message, now_ns: u64) -> Result<ResponderStep, HandshakeError> {
        let bucket = now_ns / CHALLENGE_BUCKET_NS;
        let (clear, noise) = msg.body.split_at(CHALLENGE_LEN);
        // The challenge must be this responder's for the attempt, in this bucket or the last.
        let made_in = [Some(bucket), bucket.checked_sub(1)]
            .into_iter()
            .flatten()
            .find(|&b| {
                self.challenge(msg.attempt, b)
                    .is_some_and(|c| ct_eq(&c, clear))
            })
            .ok_or(HandshakeError::StaleChallenge)?;
        self.used.retain(|(b, _, _)| b.saturating_add(1) >= bucket);
        if self
            .used
            .iter()
            .any(|(_, a, c)| *a == msg.attempt && c[..] == *clear)
        {
            return Err(HandshakeError::StaleChallenge);
        }
        if self.used.len() >= MAX_USED_CHALLENGES {
            return Err(HandshakeError::Throttled);
        }
        check_remote_ephemeral(noise)?;
        let mut challenge = [0u8; CHALLENGE_LEN];
        challenge.copy_from_slice(clear);
        // Used from here on, whatever Noise says: one Noise state per answered hello at most.
        self.used.push_back((made_in, msg.attempt, challenge));
        self.counters.noise_states += 1;
        let mut hs = build(&self.id, self.peer, self.me, false)?;
        let mut payload = [0u8; 64];
        let n = hs
            .read_message(noise, &mut payload)
            .map_err(|_| HandshakeError::Authentication)?;
        if !ct_eq(&payload[..n], &challenge) {
            return Err(HandshakeError::Authentication);
        }
        let mut out = [0u8; 128];
        let len = hs
            .write_message(&[], &mut out)
            .map_err(|_| HandshakeError::Authentication)?;
        let (keys, confirm) = split(&mut hs);
        self.pending = Some((msg.attempt, keys, confirm));
        Ok(ResponderStep::Send(self.signed(
            Kind::Response,
            msg.attempt,
            out[..len].to_vec(),
        )))
    }

    fn handle(&mut self, msg: &Message, now_ns: u64) -> Result<ResponderStep, HandshakeError> {
        if self.remote_low_order {
            return Err(HandshakeError::LowOrderKey(self.id.remote));
        }
        if !self.mac.verify(msg) {
            self.counters.forged += 1;
            return Err(HandshakeError::Authentication);
        }
        check_peer(msg, self.peer, self.me)?;
        match msg.kind {
            Kind::Hello => self.on_hello(msg.attempt, now_ns),
            Kind::Init => self.on_init(msg, now_ns),
            Kind::Confirm => {
                let Some((attempt, _, cipher)) = &self.pending else {
                    return Err(HandshakeError::Unexpected(Kind::Confirm));
                };
                if *attempt != msg.attempt {
                    return Err(HandshakeError::Unexpected(Kind::Confirm));
                }
                let tag: [u8; 16] = msg
                    .body
                    .as_slice()
                    .try_into()
                    .map_err(|_| HandshakeError::Malformed("confirmation length"))?;
                cipher
                    .open_in_place(&session_nonce(0), &[], &mut [], &tag)
                    .map_err(|_| HandshakeError::Authentication)?;
                let Some((_, keys, _)) = self.pending.take() else {
                    return Err(HandshakeError::Unexpected(Kind::Confirm));
                };
                Ok(ResponderStep::Established(keys))
            }
            k => Err(HandshakeError::Unexpected(k)),
        }
    }
}

/// Runs one complete handshake in memory between `initiator` and `responder` at monotonic
/// time `now_ns` (the simulator and the attack lab use it; real nodes exchange the same
/// messages over the network). Returns the keys both ends installed.
pub fn run_in_memory(
    initiator: &mut Initiator,
    responder: &mut Responder,
    now_ns: u64,
) -> Result<SessionKeys, HandshakeError> {
    let mut msg = match initiator.poll(now_ns)? {
        Some(m) => m,
        None => {
            initiator.restart();
            initiator
                .poll(now_ns)?
                .ok_or(HandshakeError::Unexpected(Kind::Hello))?
        }
    };
    for _ in 0..4 {
        match responder.on_message(&msg, now_ns)? {
            ResponderStep::Send(reply) => match initiator.on_message(&reply, now_ns)? {
                InitiatorStep::Send(m) => msg = m,
                InitiatorStep::Established { confirm, keys } => {
                    match responder.on_message(&confirm, now_ns)? {
                        ResponderStep::Established(k) if k.id == keys.id => return Ok(keys),
                        _ => return Err(HandshakeError::Authentication),
                    }
                }
            },
            ResponderStep::Established(_) => return Err(HandshakeError::Unexpected(Kind::Confirm)),
        }
    }
    Err(HandshakeError::Unexpected(Kind::Init))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
    use super::*;

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    /// Two fixed robots of fleet "paper": the leader (id 0, private key bytes 1..=32) and
    /// follower 1 (private key bytes 33..=64).
    fn fixed(psk: Option<PresharedKey>) -> (LinkIdentity, LinkIdentity) {
        let leader = StaticKeypair::from_private(core::array::from_fn(|i| i as u8 + 1));
        let follower = StaticKeypair::from_private(core::array::from_fn(|i| i as u8 + 33));
        let id = |local: &StaticKeypair, remote: &StaticKeypair| LinkIdentity {
            fleet: FleetTag::from_name("paper"),
            local: local.clone(),
            remote: remote.public(),
            psk: psk.clone(),
        };
        (id(&leader, &follower), id(&follower, &leader))
    }

    /// Known answers computed apart from this crate (Python's `cryptography` X25519,
    /// `hashlib` and `hmac`), the same code tests/python/noise_interop.py runs.
    #[test]
    fn link_mac_keys_and_a_hello_match_known_answers() {
        let (leader, follower) = fixed(None);
        assert_eq!(
            hex(&leader.local.public().0),
            "07a37cbc142093c8b755dc1b10e86cb426374ad16aa853ed0bdfc0b2b86d1c7c"
        );
        let i2r = "31ef77cb567b524233dc09f94c8237c47af26cef6c2a72408bdf1ad1924f60e6";
        assert_eq!(
            hex(&mac_key(
                &follower,
                NodeId(1),
                NodeId(0),
                Direction::InitiatorToResponder
            )),
            i2r
        );
        assert_eq!(
            hex(&mac_key(
                &leader,
                NodeId(1),
                NodeId(0),
                Direction::InitiatorToResponder
            )),
            i2r,
            "both ends derive the same key"
        );
        let (leader_psk, _) = fixed(Some(PresharedKey::from_bytes([9; 32])));
        assert_eq!(
            hex(&mac_key(
                &leader_psk,
                NodeId(1),
                NodeId(0),
                Direction::ResponderToInitiator
            )),
            "9f87f507f2566b740ef62bbd8d39ec0946cff74426d62b6052efed3bc6921da8"
        );
        let mac = HandshakeMac::new(&follower, NodeId(1), NodeId(0), true);
        let hello = mac.sign(Message::unsigned(
            Kind::Hello,
            NodeId(1),
            NodeId(0),
            0x0123_4567_89ab_cdef,
            Vec::new(),
        ));
        assert_eq!(
            hex(&hello.encode()),
            "52534853020100000100000000000000efcdab8967452301b923a1e128a4277672b09e8835823daf"
        );
        let leader_mac = HandshakeMac::new(&leader, NodeId(1), NodeId(0), false);
        assert_eq!(leader_mac.open(&hello.encode()).unwrap(), hello);
    }

    #[test]
    fn the_challenge_matches_its_known_answer() {
        let (leader, _) = fixed(None);
        let mut r = Responder::new(leader, NodeId(0), NodeId(1));
        assert_eq!(
            r.challenge(1, 3),
            None,
            "no challenge before the secret is drawn"
        );
        r.secret = Some(ChallengeSecret([7; 32]));
        assert_eq!(
            hex(&r.challenge(0x0123_4567_89ab_cdef, 3).unwrap()),
            "b546946844cd4a978738001f063f104f"
        );
    }

    #[test]
    fn every_changed_byte_fails_the_mac_and_every_wrong_length_is_malformed() {
        let (leader, follower) = fixed(None);
        let mac = HandshakeMac::new(&follower, NodeId(1), NodeId(0), true);
        let check = HandshakeMac::new(&leader, NodeId(1), NodeId(0), false);
        let bytes = mac
            .sign(Message::unsigned(
                Kind::Confirm,
                NodeId(1),
                NodeId(0),
                5,
                vec![3; 16],
            ))
            .encode();
        assert!(check.open(&bytes).is_ok());
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x01;
            assert!(check.open(&b).is_err(), "byte {i} changed, still accepted");
        }
        for n in 0..bytes.len() {
            assert!(matches!(
                Message::decode(&bytes[..n]),
                Err(HandshakeError::Malformed(_))
            ));
        }
        // The sender's own key does not verify its messages (one key per direction).
        assert!(mac.open(&bytes).is_err());
    }
}
