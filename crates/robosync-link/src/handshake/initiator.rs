//! The initiator of a link's handshake (the receiver of the frames): hello, message 1 after a
//! challenge, the confirmation, retries with back-off and rekeying.

use super::*;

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
    /// An authentic message that changes nothing (an announcement not followed).
    Ignored,
}

pub(super) enum InitState {
    Idle,
    AwaitChallenge,
    AwaitResponse(Box<snow::HandshakeState>),
}

/// The follower's (initiator's) side of one link's handshakes, with retries and rekeying.
pub struct Initiator {
    pub(super) id: LinkIdentity,
    pub(super) mac: HandshakeMac,
    pub(super) me: NodeId,
    pub(super) peer: NodeId,
    pub(super) state: InitState,
    pub(super) attempt: u64,
    pub(super) next_try_ns: u64,
    pub(super) backoff_ns: u64,
    pub(super) established_ns: Option<u64>,
    /// Age of a session at which a new handshake starts, ns.
    pub(super) rekey_after_ns: u64,
    /// Handshakes completed.
    pub completed: u64,
    /// Messages sent (hellos, inits, confirms).
    pub sent: u64,
    /// Messages dropped because their link MAC failed (forged challenges and responses).
    pub forged: u64,
    /// Authentic announcements followed (a hello sent at once).
    pub announcements_followed: u64,
    /// Authentic announcements ignored (a session was up or under way, the start was
    /// followed already, or a hello went out less than [`ANNOUNCE_MIN_GAP_NS`] ago).
    pub announcements_ignored: u64,
    /// Start ids of the newest announcements followed.
    pub(super) followed_starts: VecDeque<u64>,
    /// Monotonic time the newest hello was sent.
    pub(super) hello_at_ns: Option<u64>,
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
            announcements_followed: 0,
            announcements_ignored: 0,
            followed_starts: VecDeque::with_capacity(ANNOUNCE_MEMORY),
            hello_at_ns: None,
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

    pub(super) fn signed(&self, kind: Kind, body: Vec<u8>) -> Message {
        self.mac.sign(Message::unsigned(
            kind,
            self.me,
            self.peer,
            self.attempt,
            body,
        ))
    }

    pub(super) fn hello(&mut self, now_ns: u64) -> Result<Message, HandshakeError> {
        if self.id.remote.is_low_order() {
            return Err(HandshakeError::LowOrderKey(self.id.remote));
        }
        self.attempt = random_u64()?;
        self.state = InitState::AwaitChallenge;
        self.next_try_ns = now_ns.saturating_add(self.backoff_ns);
        self.hello_at_ns = Some(now_ns);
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

    /// An authentic announcement of the responder's start `start` (module docs): a hello at
    /// once, or [`InitiatorStep::Ignored`] with nothing changed but a counter.
    fn on_announce(&mut self, start: u64, now_ns: u64) -> Result<InitiatorStep, HandshakeError> {
        // A hello of its own went out just now, or a leader answered and the handshake is
        // under way: nothing to hurry.
        let recent = self
            .hello_at_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < ANNOUNCE_MIN_GAP_NS);
        let answered = matches!(self.state, InitState::AwaitResponse(_));
        if self.established() || recent || answered || self.followed_starts.contains(&start) {
            self.announcements_ignored += 1;
            return Ok(InitiatorStep::Ignored);
        }
        if self.followed_starts.len() >= ANNOUNCE_MEMORY {
            self.followed_starts.pop_front();
        }
        self.followed_starts.push_back(start);
        self.announcements_followed += 1;
        self.backoff_ns = RETRY_INITIAL_NS;
        self.hello(now_ns).map(InitiatorStep::Send)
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
        if msg.kind == Kind::Announce {
            return self.on_announce(msg.attempt, now_ns);
        }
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
