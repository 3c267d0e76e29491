//! The responder of a link's handshake (the sender of the frames): stateless challenges,
//! message 2, per-link budgets for hellos, and the counters of what it refused.

use super::*;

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
pub(super) struct ChallengeSecret(pub(super) [u8; 32]);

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
    pub(super) id: LinkIdentity,
    pub(super) mac: HandshakeMac,
    pub(super) remote_low_order: bool,
    pub(super) me: NodeId,
    pub(super) peer: NodeId,
    pub(super) secret: Option<ChallengeSecret>,
    /// `(second of the monotonic clock, hellos answered in it)`.
    pub(super) hello_window: (u64, u32),
    /// `(bucket, attempts answered in it)`.
    pub(super) answered: (u64, Vec<u64>),
    /// `(bucket of the challenge, attempt, challenge)` of every message 1 accepted whose
    /// challenge has not expired.
    pub(super) used: VecDeque<(u64, u64, [u8; CHALLENGE_LEN])>,
    pub(super) pending: Option<(u64, SessionKeys, Cipher)>,
    pub(super) counters: ResponderCounters,
    /// `(start id, monotonic time of the first poll, of the newest announcement)`.
    pub(super) announcing: Option<(u64, u64, u64)>,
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
            announcing: None,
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

    /// Called every control step with the monotonic time: an announcement to send when one is
    /// due — no handshake completed on this link yet, within [`ANNOUNCE_FOR_NS`] of the first
    /// call, [`ANNOUNCE_PERIOD_NS`] after the previous one (the first at once). Its attempt
    /// field is this responder's random start id, drawn at the first call.
    pub fn announce(&mut self, now_ns: u64) -> Result<Option<Message>, HandshakeError> {
        if self.remote_low_order || self.counters.completed > 0 || self.pending.is_some() {
            return Ok(None);
        }
        let (start, first_ns, last_ns) = match self.announcing {
            Some((start, first_ns, last_ns)) => {
                if now_ns.saturating_sub(first_ns) > ANNOUNCE_FOR_NS
                    || now_ns.saturating_sub(last_ns) < ANNOUNCE_PERIOD_NS
                {
                    return Ok(None);
                }
                (start, first_ns, now_ns)
            }
            None => (random_u64()?, now_ns, now_ns),
        };
        self.announcing = Some((start, first_ns, last_ns));
        Ok(Some(self.signed(Kind::Announce, start, Vec::new())))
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
    pub(super) fn challenge(&self, attempt: u64, bucket: u64) -> Option<[u8; CHALLENGE_LEN]> {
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

    pub(super) fn signed(&self, kind: Kind, attempt: u64, body: Vec<u8>) -> Message {
        self.mac
            .sign(Message::unsigned(kind, self.me, self.peer, attempt, body))
    }

    pub(super) fn on_hello(
        &mut self,
        attempt: u64,
        now_ns: u64,
    ) -> Result<ResponderStep, HandshakeError> {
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

    pub(super) fn on_init(
        &mut self,
        msg: &Message,
        now_ns: u64,
    ) -> Result<ResponderStep, HandshakeError> {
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

    pub(super) fn handle(
        &mut self,
        msg: &Message,
        now_ns: u64,
    ) -> Result<ResponderStep, HandshakeError> {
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
