//! The per-link handshake of the session modes: Noise KK (optionally KKpsk2), receiver
//! initiates, a single-use challenge against replay, a key confirmation, and rekeying.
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
//! # Messages (on `robosync/<fleet>/<from>/hs/<to>`)
//!
//! ```text
//! offset size field
//!      0    4 magic "RSHS"
//!      4    1 version = 1
//!      5    1 kind: 1 hello | 2 challenge | 3 init | 4 response | 5 confirm
//!      6    2 body length u16 LE
//!      8    4 from (node id) u32 LE
//!     12    4 to (node id) u32 LE
//!     16    8 attempt id u64 LE (random per attempt of the initiator; echoed)
//!     24    n body:  hello —; challenge 16 random bytes; init Noise message 1 (payload = the
//!                    challenge, 64 bytes); response Noise message 2 (empty payload, 48 bytes);
//!                    confirm the initiator's first Noise transport message (empty payload,
//!                    16 bytes: the tag under the initiator→responder key, counter 0)
//! ```
//!
//! 1. The follower (receiver of the state, *initiator*) sends `hello`.
//! 2. The leader (sender, *responder*) answers a fresh random `challenge` (it keeps the last
//!    [`MAX_CHALLENGES`] per follower, each usable once).
//! 3. The follower sends Noise message 1 carrying the challenge, encrypted and authenticated
//!    under `es` and `ss`. A recorded message 1 carries a used or unknown challenge and is
//!    refused ([`HandshakeError::StaleChallenge`]): no clock decides freshness.
//! 4. The leader answers Noise message 2 and derives the session: the split gives the
//!    initiator→responder key (confirmation only) and the responder→initiator key (frames);
//!    the session id is the first 8 bytes of the handshake hash, read little-endian.
//! 5. The follower installs the session and sends `confirm`; the leader seals under the new
//!    session only after it verified the confirmation, so a lost message 2 or a replay never
//!    leaves it sealing for a session nobody holds.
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
//!
//! All times are read from a monotonic clock the caller passes in (ns); none of them decides
//! uniqueness.

use std::collections::VecDeque;

use snow::params::NoiseParams;

use crate::crypto::{session_nonce, Cipher};
use crate::frame::{NodeId, StreamId};
use crate::identity::{PublicKey, StaticKeypair};
use crate::keys::{FleetTag, LinkKey, PresharedKey};
use crate::link::SessionKeys;
use zeroize::Zeroize;

/// Noise protocol name without a pre-shared secret.
pub const PATTERN: &str = "Noise_KK_25519_ChaChaPoly_SHA256";
/// Noise protocol name with the fleet-wide pre-shared secret as a second factor.
pub const PATTERN_PSK: &str = "Noise_KKpsk2_25519_ChaChaPoly_SHA256";
/// Four bytes that open every handshake message.
pub const MAGIC: [u8; 4] = *b"RSHS";
/// Handshake message version.
pub const VERSION: u8 = 1;
/// Fixed part of a handshake message.
pub const HEADER_LEN: usize = 24;
/// Largest body (message 1: 32 + 16 + 16 bytes).
pub const MAX_BODY_LEN: usize = 64;
/// Challenges a responder keeps per initiator.
pub const MAX_CHALLENGES: usize = 4;
/// Length of a challenge.
pub const CHALLENGE_LEN: usize = 16;
/// First retry delay, ns.
pub const RETRY_INITIAL_NS: u64 = 100_000_000;
/// Largest retry delay, ns.
pub const RETRY_MAX_NS: u64 = 2_000_000_000;
/// A session this old is renewed, ns.
pub const REKEY_AFTER_NS: u64 = 120_000_000_000;
/// A session this old is no longer used, ns.
pub const REJECT_AFTER_NS: u64 = 180_000_000_000;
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
            Kind::Init => 32 + CHALLENGE_LEN + 16,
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
}

impl Message {
    /// The message's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER_LEN + self.body.len());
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

    /// Checks, then parses a message; never panics, never allocates more than the body.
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
        if len != kind.body_len() || bytes.len() != HEADER_LEN + len {
            return Err(bad("wrong length for its kind"));
        }
        let u32_at =
            |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
        let mut a = [0u8; 8];
        a.copy_from_slice(&head[16..24]);
        Ok(Self {
            kind,
            from: NodeId(u32_at(8)),
            to: NodeId(u32_at(12)),
            attempt: u64::from_le_bytes(a),
            body: bytes[HEADER_LEN..].to_vec(),
        })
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
    /// Message 1 carried no challenge this responder handed out and did not use yet (a
    /// recorded handshake).
    #[error("handshake refused: its challenge is not one this leader issued, or it was used already (a replayed handshake)")]
    StaleChallenge,
    /// The Noise message or the confirmation did not verify. Deliberately says nothing more.
    #[error("handshake authentication failed")]
    Authentication,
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
    me: NodeId,
    peer: NodeId,
    state: InitState,
    attempt: u64,
    next_try_ns: u64,
    backoff_ns: u64,
    established_ns: Option<u64>,
    /// Handshakes completed.
    pub completed: u64,
    /// Messages sent (hellos, inits, confirms).
    pub sent: u64,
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
    /// The initiator `me` of the handshakes with the sender `peer`.
    pub fn new(id: LinkIdentity, me: NodeId, peer: NodeId) -> Self {
        Self {
            id,
            me,
            peer,
            state: InitState::Idle,
            attempt: 0,
            next_try_ns: 0,
            backoff_ns: RETRY_INITIAL_NS,
            established_ns: None,
            completed: 0,
            sent: 0,
        }
    }

    fn hello(&mut self, now_ns: u64) -> Result<Message, HandshakeError> {
        self.attempt = random_u64()?;
        self.state = InitState::AwaitChallenge;
        self.next_try_ns = now_ns.saturating_add(self.backoff_ns);
        self.backoff_ns = (self.backoff_ns * 2).min(RETRY_MAX_NS);
        self.sent += 1;
        Ok(Message {
            kind: Kind::Hello,
            from: self.me,
            to: self.peer,
            attempt: self.attempt,
            body: Vec::new(),
        })
    }

    /// Called every control step with the monotonic time: a `hello` to send when a
    /// handshake is due — none running and no session, a retry after the backoff, or a rekey
    /// once the session is [`REKEY_AFTER_NS`] old.
    pub fn poll(&mut self, now_ns: u64) -> Result<Option<Message>, HandshakeError> {
        let rekey_due = self
            .established_ns
            .is_some_and(|t| now_ns.saturating_sub(t) >= REKEY_AFTER_NS);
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

    /// Handles a message from the responder.
    pub fn on_message(
        &mut self,
        msg: &Message,
        now_ns: u64,
    ) -> Result<InitiatorStep, HandshakeError> {
        check_peer(msg, self.peer, self.me)?;
        if msg.attempt != self.attempt {
            return Err(HandshakeError::Unexpected(msg.kind));
        }
        match (msg.kind, &mut self.state) {
            (Kind::Challenge, InitState::AwaitChallenge) => {
                let mut hs = build(&self.id, self.me, self.peer, true)?;
                let mut out = [0u8; 128];
                let n = hs
                    .write_message(&msg.body, &mut out)
                    .map_err(|_| HandshakeError::Authentication)?;
                self.state = InitState::AwaitResponse(Box::new(hs));
                self.sent += 1;
                Ok(InitiatorStep::Send(Message {
                    kind: Kind::Init,
                    from: self.me,
                    to: self.peer,
                    attempt: self.attempt,
                    body: out[..n].to_vec(),
                }))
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
                    confirm: Message {
                        kind: Kind::Confirm,
                        from: self.me,
                        to: self.peer,
                        attempt: self.attempt,
                        body: tag.to_vec(),
                    },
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

/// The leader's (responder's) side of the handshakes with one follower.
pub struct Responder {
    id: LinkIdentity,
    me: NodeId,
    peer: NodeId,
    challenges: VecDeque<(u64, [u8; CHALLENGE_LEN])>,
    pending: Option<(u64, SessionKeys, Cipher)>,
    /// Handshakes completed.
    pub completed: u64,
    /// Messages refused.
    pub refused: u64,
}

impl core::fmt::Debug for Responder {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Responder")
            .field("me", &self.me)
            .field("peer", &self.peer)
            .field("completed", &self.completed)
            .finish_non_exhaustive()
    }
}

impl Responder {
    /// The responder `me` of handshakes initiated by `peer`.
    pub fn new(id: LinkIdentity, me: NodeId, peer: NodeId) -> Self {
        Self {
            id,
            me,
            peer,
            challenges: VecDeque::with_capacity(MAX_CHALLENGES),
            pending: None,
            completed: 0,
            refused: 0,
        }
    }

    /// Handles a message from the initiator.
    pub fn on_message(&mut self, msg: &Message) -> Result<ResponderStep, HandshakeError> {
        let r = self.handle(msg);
        if r.is_err() {
            self.refused += 1;
        }
        r
    }

    fn handle(&mut self, msg: &Message) -> Result<ResponderStep, HandshakeError> {
        check_peer(msg, self.peer, self.me)?;
        let reply = |kind, body| Message {
            kind,
            from: self.me,
            to: self.peer,
            attempt: msg.attempt,
            body,
        };
        match msg.kind {
            Kind::Hello => {
                let mut c = [0u8; CHALLENGE_LEN];
                getrandom::fill(&mut c).map_err(|e| HandshakeError::Random(e.to_string()))?;
                if self.challenges.len() == MAX_CHALLENGES {
                    self.challenges.pop_front();
                }
                self.challenges.push_back((msg.attempt, c));
                Ok(ResponderStep::Send(reply(Kind::Challenge, c.to_vec())))
            }
            Kind::Init => {
                check_remote_ephemeral(&msg.body)?;
                let mut hs = build(&self.id, self.peer, self.me, false)?;
                let mut payload = [0u8; 64];
                let n = hs
                    .read_message(&msg.body, &mut payload)
                    .map_err(|_| HandshakeError::Authentication)?;
                // The challenge must be one handed out for this attempt, and is used once.
                let pos = self
                    .challenges
                    .iter()
                    .position(|(a, c)| {
                        *a == msg.attempt && n == CHALLENGE_LEN && c[..] == payload[..n]
                    })
                    .ok_or(HandshakeError::StaleChallenge)?;
                self.challenges.remove(pos);
                let mut out = [0u8; 128];
                let len = hs
                    .write_message(&[], &mut out)
                    .map_err(|_| HandshakeError::Authentication)?;
                let (keys, confirm) = split(&mut hs);
                self.pending = Some((msg.attempt, keys, confirm));
                Ok(ResponderStep::Send(reply(
                    Kind::Response,
                    out[..len].to_vec(),
                )))
            }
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
                self.completed += 1;
                Ok(ResponderStep::Established(keys))
            }
            k => Err(HandshakeError::Unexpected(k)),
        }
    }
}

/// Runs one complete handshake in memory between `initiator` and `responder` (the
/// simulator and the attack lab use it; real nodes exchange the same messages over the
/// network). Returns the keys both ends installed.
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
        match responder.on_message(&msg)? {
            ResponderStep::Send(reply) => match initiator.on_message(&reply, now_ns)? {
                InitiatorStep::Send(m) => msg = m,
                InitiatorStep::Established { confirm, keys } => {
                    match responder.on_message(&confirm)? {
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
