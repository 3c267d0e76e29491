//! The session modes' handshakes between real nodes (`robosync_link::handshake` over a
//! [`Transport`]).
//!
//! Every link `leader → follower` whose mode is `session` or `chaos+session` runs its own
//! Noise KK handshake (KKpsk2 with a fleet pre-shared secret). The follower (the receiver of
//! the state) initiates; the messages of `from` for `to` travel on
//! `robosync/<fleet>/<from>/hs/<to>` ([`hs_key`](crate::keyexpr::hs_key)), each at most
//! [`HS_MAX_SAMPLE_LEN`] bytes.
//!
//! * Follower ([`InitiatorLink`]): every control step it handles the messages that arrived,
//!   then polls its initiator with the monotonic clock (a hello when no session is up, a
//!   retry after 0.1 s doubling to 2 s, a rekey after 120 s). On `Established` it installs the
//!   keys into its receiver and sends the confirmation. The receiver ends the previous
//!   session at the first frame accepted under the new one, and the follower forgets it
//!   [`PREVIOUS_SESSION_GRACE_NS`] later at the latest; a frame of the previous session never
//!   replaces state held from the new one (its stream order is lower). When the link has been silent for `link.timeout_s`
//!   since its newest accepted frame (or since the session came up) it starts a new
//!   handshake, once per silent period — the leader may have restarted and lost its session.
//! * Leader ([`ResponderLink`]): it answers hellos with challenges and message 1 with
//!   message 2, and seals under a session only once the follower's confirmation verified. A
//!   session older than [`REJECT_AFTER_NS`] seals no more.
//!
//! * A (re)started leader *announces* itself on every out-link with no session (every 0.1 s
//!   for its first 5 s; `robosync_link::handshake`, the announcement): a follower waiting for
//!   it sends its hello at once instead of at the end of its backoff, so it tracks again
//!   within a handshake's round trips of the leader's start. Replayed and forged
//!   announcements cost a follower one HMAC each and change nothing while it has a session.
//!
//! Until its session is up a follower accepts no frame, so it commands zero velocity (the
//! node's timeout logic).
//!
//! # What a flood costs a node
//!
//! Every handshake inbox checks the link MAC of a message on arrival, on the transport's
//! delivery thread ([`Inbox::check_on_arrival`]): a forged message costs one HMAC there, is
//! counted in `handshakes_refused` and never takes one of the [`HS_INBOX_CAPACITY`] places,
//! so it cannot push the peer's genuine message out. Announcements are authentic when
//! replayed, so at most one waits in an inbox at a time: the others are dropped on arrival
//! (one HMAC each, counted in `announcements_ignored`). The control thread handles at most
//! [`HS_PER_STEP`] messages per link and step, each checked once more (one HMAC) before
//! anything else; only authentic ones go further, and those are budgeted by the responder
//! (`robosync_link::handshake`: 50 hellos a second, each attempt once per 2 s bucket, at most
//! one Noise state per answered hello). So per link and step the control thread spends at
//! most [`HS_PER_STEP`] HMACs on a flood, and Diffie–Hellman only on its peer's messages.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crate::keyexpr::hs_key;
use crate::transport::{Inbox, InboxLimits, Publish, Transport, TransportError};
use robosync_link::handshake::{
    HandshakeError, HandshakeMac, Initiator, InitiatorStep, Kind, LinkIdentity, Message, Responder,
    ResponderStep, MAX_MESSAGE_LEN, PREVIOUS_SESSION_GRACE_NS, REJECT_AFTER_FRAMES,
    REJECT_AFTER_NS, REJECT_MARGIN_NS,
};
use robosync_link::identity::{PublicKey, Roster, StaticKeypair};
use robosync_link::{FleetTag, NodeId, PresharedKey, Receiver, Sender};

/// Largest handshake message a node takes from the network, bytes.
pub const HS_MAX_SAMPLE_LEN: usize = MAX_MESSAGE_LEN;

/// Handshake messages a node holds per link (the newest; only messages whose link MAC
/// verified take a place, so a forged flood cannot push the peer's messages out).
pub const HS_INBOX_CAPACITY: usize = 16;

/// Handshake messages a node handles per link and control step at most.
pub const HS_PER_STEP: usize = 8;

/// Who a node is in the session modes: its key pair and the fleet's roster.
#[derive(Clone, Debug)]
pub struct SessionIdentity {
    /// This robot's static key pair (its `ID.key`).
    pub keypair: StaticKeypair,
    /// The fleet's roster: every robot's public key.
    pub roster: Roster,
}

impl SessionIdentity {
    /// The handshake identity of the link with robot `peer` (a robot the roster names).
    pub(crate) fn link(
        &self,
        fleet: &str,
        peer: PublicKey,
        psk: Option<&PresharedKey>,
    ) -> LinkIdentity {
        LinkIdentity {
            fleet: FleetTag::from_name(fleet),
            local: self.keypair.clone(),
            remote: peer,
            psk: psk.cloned(),
        }
    }
}

/// Handshake counters of a node.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HandshakeCounts {
    /// Handshakes completed (sessions installed).
    pub completed: u64,
    /// Handshake messages refused (forged — their link MAC failed on arrival —, malformed,
    /// replayed, unauthenticated, unexpected, over the link's budget).
    pub refused: u64,
    /// A follower's authentic announcements of a (re)started leader followed at once.
    pub announcements_followed: u64,
    /// A follower's authentic announcements ignored (a session up or under way, the start
    /// followed already, a hello just sent): each cost one HMAC and changed nothing.
    pub announcements_ignored: u64,
}

fn limits() -> InboxLimits {
    InboxLimits {
        max_sample_len: HS_MAX_SAMPLE_LEN,
        capacity: HS_INBOX_CAPACITY,
    }
}

/// One end of a link's handshakes: its state `E`, the inbox of `peer → me` messages and the
/// publisher of `me → peer` ones.
pub(crate) struct HsLink<E> {
    end: E,
    publisher: Box<dyn Publish>,
    inbox: Inbox,
    /// Messages the inbox dropped on arrival because their link MAC failed.
    forged: Arc<AtomicU64>,
    /// Of those, the ones already counted in [`HandshakeCounts::refused`].
    forged_counted: u64,
    /// An announcement waits in the inbox: the next ones are dropped on arrival, so
    /// announcements (replayed ones are authentic) never take more than one place.
    announce_waiting: Arc<AtomicBool>,
    /// Authentic announcements dropped on arrival because one was waiting.
    announce_dropped: Arc<AtomicU64>,
    /// Of those, the ones already counted in [`HandshakeCounts::announcements_ignored`].
    announce_dropped_counted: u64,
}

/// The handshake state of a link end, made from the link's identity and its two nodes.
pub(crate) trait HsEnd {
    /// The state before any message.
    fn new(identity: LinkIdentity, nodes: (NodeId, NodeId)) -> Self;
    /// The link MAC keys the inbox checks arriving messages with.
    fn mac(&self) -> &HandshakeMac;
}

impl<E: HsEnd> HsLink<E> {
    /// Subscribes to `peer → me` handshake messages and publishes on `me → peer`.
    pub(crate) fn open(
        transport: &dyn Transport,
        fleet: &str,
        ids: (&str, &str),
        nodes: (NodeId, NodeId),
        identity: LinkIdentity,
    ) -> Result<Self, TransportError> {
        let (me, peer) = ids;
        Self::open_on(
            transport,
            &hs_key(fleet, peer, me),
            &hs_key(fleet, me, peer),
            nodes,
            identity,
        )
    }

    /// [`open`](Self::open) with the peer's messages on `inbox_key` and this end's on
    /// `publish_key`.
    pub(crate) fn open_on(
        transport: &dyn Transport,
        inbox_key: &str,
        publish_key: &str,
        nodes: (NodeId, NodeId),
        identity: LinkIdentity,
    ) -> Result<Self, TransportError> {
        let end = E::new(identity, nodes);
        let inbox = transport.subscribe_with(inbox_key, limits())?;
        let forged = Arc::new(AtomicU64::new(0));
        let (mac, counter) = (end.mac().clone(), forged.clone());
        let announce_waiting = Arc::new(AtomicBool::new(false));
        let announce_dropped = Arc::new(AtomicU64::new(0));
        let (waiting, dropped) = (announce_waiting.clone(), announce_dropped.clone());
        inbox.check_on_arrival(Box::new(move |bytes: &[u8]| match mac.open(bytes) {
            Ok(m) if m.kind == Kind::Announce => {
                let admitted = !waiting.swap(true, Ordering::AcqRel);
                if !admitted {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                admitted
            }
            Ok(_) => true,
            Err(_) => {
                counter.fetch_add(1, Ordering::Relaxed);
                false
            }
        }));
        let publisher = transport.publisher(publish_key)?;
        Ok(Self {
            end,
            publisher,
            inbox,
            forged,
            forged_counted: 0,
            announce_waiting,
            announce_dropped,
            announce_dropped_counted: 0,
        })
    }
}

impl<E> HsLink<E> {
    /// Hands at most [`HS_PER_STEP`] arrived messages, decoded, to `handle` with the state and
    /// the publisher for the answers; stops at the first error of `handle`.
    fn handle_arrived(
        &mut self,
        mut handle: impl FnMut(
            Result<Message, HandshakeError>,
            &mut E,
            &dyn Publish,
        ) -> Result<(), TransportError>,
    ) -> Result<(), TransportError> {
        for _ in 0..HS_PER_STEP {
            let Some(bytes) = self.inbox.try_recv() else {
                break;
            };
            let message = Message::decode(&bytes);
            if message.as_ref().is_ok_and(|m| m.kind == Kind::Announce) {
                self.announce_waiting.store(false, Ordering::Release);
            }
            handle(message, &mut self.end, self.publisher.as_ref())?;
        }
        Ok(())
    }

    /// Adds the messages dropped on arrival since the last call to `counts.refused`.
    fn count_forged(&mut self, counts: &mut HandshakeCounts) {
        let forged = self.forged.load(Ordering::Relaxed);
        counts.refused += forged.saturating_sub(self.forged_counted);
        self.forged_counted = forged;
        let dropped = self.announce_dropped.load(Ordering::Relaxed);
        counts.announcements_ignored += dropped.saturating_sub(self.announce_dropped_counted);
        self.announce_dropped_counted = dropped;
    }

    /// Samples dropped by the handshake inbox `(too large, overflowed)`.
    pub(crate) fn dropped(&self) -> (u64, u64) {
        let c = self.inbox.counters();
        (c.too_large, c.overflowed)
    }
}

/// The follower's handshake state of one in-link.
pub(crate) struct FollowerEnd {
    initiator: Initiator,
    /// Monotonic time at which the previous session is forgotten.
    drop_previous_at_ns: Option<u64>,
    /// True after a restart for silence, until a frame is accepted or a session comes up.
    restarted_for_silence: bool,
}

impl HsEnd for FollowerEnd {
    fn new(identity: LinkIdentity, nodes: (NodeId, NodeId)) -> Self {
        Self {
            initiator: Initiator::new(identity, nodes.0, nodes.1),
            drop_previous_at_ns: None,
            restarted_for_silence: false,
        }
    }

    fn mac(&self) -> &HandshakeMac {
        self.initiator.mac()
    }
}

/// A follower's side of the handshakes of one in-link.
pub(crate) type InitiatorLink = HsLink<FollowerEnd>;

impl InitiatorLink {
    /// One control step at monotonic time `now_ns`: handles arrived messages, installs a new
    /// session into `rx`, sends what is due. `silent` says whether the link has accepted no
    /// frame for `link.timeout_s` since its newest frame or since its session came up.
    pub(crate) fn step(
        &mut self,
        rx: &mut Receiver,
        now_ns: u64,
        silent: bool,
        counts: &mut HandshakeCounts,
    ) -> Result<(), TransportError> {
        self.count_forged(counts);
        self.handle_arrived(|message, end, publisher| {
            let announce = message.as_ref().is_ok_and(|m| m.kind == Kind::Announce);
            match message.and_then(|m| end.initiator.on_message(&m, now_ns)) {
                Ok(InitiatorStep::Send(m)) => {
                    counts.announcements_followed += u64::from(announce);
                    publisher.put(&m.encode())?;
                }
                Ok(InitiatorStep::Ignored) => counts.announcements_ignored += 1,
                Ok(InitiatorStep::Established { confirm, keys }) => {
                    rx.install_session(&keys);
                    publisher.put(&confirm.encode())?;
                    end.drop_previous_at_ns =
                        Some(now_ns.saturating_add(PREVIOUS_SESSION_GRACE_NS));
                    end.restarted_for_silence = false;
                    counts.completed += 1;
                }
                Ok(_) => {}
                Err(_) => counts.refused += 1,
            }
            Ok(())
        })?;
        let end = &mut self.end;
        if silent && end.initiator.established() && !end.restarted_for_silence {
            end.initiator.restart();
            end.restarted_for_silence = true;
        }
        match end.initiator.poll(now_ns) {
            Ok(Some(hello)) => self.publisher.put(&hello.encode())?,
            Ok(None) => {}
            // The random source failed: try again at the next step.
            Err(_) => {}
        }
        if end.drop_previous_at_ns.is_some_and(|t| now_ns >= t) {
            rx.drop_previous_session();
            end.drop_previous_at_ns = None;
        }
        Ok(())
    }

    /// A frame was accepted on this link: a silent period ended.
    pub(crate) fn frame_accepted(&mut self) {
        self.end.restarted_for_silence = false;
    }

    /// Monotonic time the current session came up.
    pub(crate) fn established_at_ns(&self) -> Option<u64> {
        self.end.initiator.established_at_ns()
    }

    /// Rekeys once a session is `ns` old (`link.rekey_s` on the node's clock).
    pub(crate) fn set_rekey_after_ns(&mut self, ns: u64) {
        self.end.initiator.set_rekey_after_ns(ns);
    }
}

/// The leader's handshake state of one out-link.
pub(crate) struct LeaderEnd {
    responder: Responder,
    established_ns: Option<u64>,
    /// Age of a session at which it seals no more, ns.
    reject_after_ns: u64,
}

impl HsEnd for LeaderEnd {
    fn new(identity: LinkIdentity, nodes: (NodeId, NodeId)) -> Self {
        Self {
            responder: Responder::new(identity, nodes.0, nodes.1),
            established_ns: None,
            reject_after_ns: REJECT_AFTER_NS,
        }
    }

    fn mac(&self) -> &HandshakeMac {
        self.responder.mac()
    }
}

/// A leader's side of the handshakes of one out-link.
pub(crate) type ResponderLink = HsLink<LeaderEnd>;

/// The monotonic ns of `rekey_s` simulated seconds on a node running at `time_scale` (its
/// handshake timers run on the monotonic clock, as its deadlines do).
pub(crate) fn rekey_wall_ns(rekey_s: f64, time_scale: f64) -> u64 {
    (rekey_s / time_scale * 1e9)
        .round()
        .clamp(0.0, u64::MAX as f64) as u64
}

impl ResponderLink {
    /// A session seals no more once it is the follower's rekey age (`ns`) plus
    /// [`REJECT_MARGIN_NS`] old (default: [`REJECT_AFTER_NS`]).
    pub(crate) fn set_rekey_after_ns(&mut self, ns: u64) {
        self.end.reject_after_ns = ns.saturating_add(REJECT_MARGIN_NS);
    }

    /// One control step at monotonic time `now_ns`: answers arrived messages, installs a
    /// confirmed session into `tx`, stops sealing under a session [`REJECT_AFTER_NS`] old (or
    /// the age [`ResponderLink::set_rekey_after_ns`] set).
    pub(crate) fn step(
        &mut self,
        tx: &mut Sender,
        now_ns: u64,
        counts: &mut HandshakeCounts,
    ) -> Result<(), TransportError> {
        self.count_forged(counts);
        self.handle_arrived(|message, end, publisher| {
            match message.and_then(|m| end.responder.on_message(&m, now_ns)) {
                Ok(ResponderStep::Send(m)) => publisher.put(&m.encode())?,
                Ok(ResponderStep::Established(keys)) => {
                    tx.install_session(&keys, REJECT_AFTER_FRAMES);
                    end.established_ns = Some(now_ns);
                    counts.completed += 1;
                }
                Ok(_) => {}
                Err(_) => counts.refused += 1,
            }
            Ok(())
        })?;
        // A (re)started leader announces itself until the follower's handshake completes.
        if let Ok(Some(a)) = self.end.responder.announce(now_ns) {
            self.publisher.put(&a.encode())?;
        }
        let reject_after_ns = self.end.reject_after_ns;
        if self
            .end
            .established_ns
            .is_some_and(|t| now_ns.saturating_sub(t) >= reject_after_ns)
        {
            tx.drop_session();
            self.end.established_ns = None;
        }
        Ok(())
    }
}
