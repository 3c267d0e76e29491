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
//!      5    1 kind: 1 hello | 2 challenge | 3 init | 4 response | 5 confirm | 6 announce
//!      6    2 body length n u16 LE
//!      8    4 from (node id) u32 LE
//!     12    4 to (node id) u32 LE
//!     16    8 attempt id u64 LE (random per attempt of the initiator; echoed; in an
//!                    announce the responder's random start id)
//!     24    n body:  hello —; announce —; challenge the 16-byte challenge; init the challenge (16 bytes,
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
//! # The announcement: a restarted leader is followed at once
//!
//! A restarted responder holds no session and seals nothing; its followers notice only when
//! `link.timeout_s` has passed, and by then their retries may have backed off to 2 s. So a
//! responder that has completed no handshake on a link yet sends an `announce` on it (kind 6,
//! no body, the attempt field its random *start id*, drawn once per responder), every
//! [`ANNOUNCE_PERIOD_NS`] for the first [`ANNOUNCE_FOR_NS`] after its first poll
//! ([`Responder::announce`]), signed with the responder→initiator link MAC like a
//! challenge. An initiator ([`Initiator::on_message`]) checks the MAC first, and *follows*
//! an authentic announcement — drops the attempt it has running, resets its backoff and
//! sends a hello at once — only when all of these hold:
//!
//! * it has no session up (never had one, or it restarted for silence): an announcement,
//!   replayed or genuine, never touches a working session;
//! * the start id is none of the last [`ANNOUNCE_MEMORY`] it followed: a start announces
//!   itself up to 50 times, and it is followed once;
//! * it sent no hello in the last [`ANNOUNCE_MIN_GAP_NS`] (its own first retry delay), and
//!   no leader has answered its current attempt (no handshake under way).
//!
//! Otherwise the announcement is counted ([`Initiator::announcements_ignored`]) and
//! changes nothing. What a replayed or forged announcement costs: a forged one one HMAC; a
//! replayed one one HMAC while the follower tracks or already followed that start, and, while
//! it waits for a leader anyway, at most one early hello per 0.1 s (the rate of its own first
//! retries) for a start id it has not followed lately. A hello commits the follower to
//! nothing: the leader's stateless challenge still proves it is alive before any
//! Diffie–Hellman.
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
//! | announce | every 0.1 s for the first 5 s of a responder, on a link with no handshake completed | a restarted leader is found within one period of the network carrying it again; 50 messages of 40 bytes per link and start |
//! | announcements followed | one per 0.1 s, each start id once (the last 8 remembered), only without a session | a replay never costs a working link anything |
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
/// A (re)started responder announces itself on a link without a session this often, ns.
pub const ANNOUNCE_PERIOD_NS: u64 = 100_000_000;
/// … for this long after its start at most, ns (50 announcements of 40 bytes per link).
pub const ANNOUNCE_FOR_NS: u64 = 5_000_000_000;
/// Start ids of announcements an initiator remembers having followed (the newest): an
/// announcement of one of them is ignored after its MAC check.
pub const ANNOUNCE_MEMORY: usize = 8;
/// An initiator follows an announcement only when its last hello is this old, ns (its first
/// retry delay, so announcements never make it send hellos faster than it does on its own).
pub const ANNOUNCE_MIN_GAP_NS: u64 = RETRY_INITIAL_NS;

mod initiator;
mod message;
mod responder;

pub use initiator::{Initiator, InitiatorStep};
use message::ct_eq;
pub use message::{mac_key, Direction, HandshakeMac, Kind, Message};
pub use responder::{Responder, ResponderCounters, ResponderStep};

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
                InitiatorStep::Ignored => return Err(HandshakeError::Unexpected(reply.kind)),
            },
            ResponderStep::Established(_) => return Err(HandshakeError::Unexpected(Kind::Confirm)),
        }
    }
    Err(HandshakeError::Unexpected(Kind::Init))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
    use super::responder::ChallengeSecret;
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
