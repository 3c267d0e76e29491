//! A node's links: what it keeps per link to and from another robot ([`OutLink`],
//! [`InLink`]), where a held frame came from ([`HeldFrom`]) and how the links are opened
//! from the scenario ([`LinkSetup`]). The node loop and the neighbour (pose) links both open
//! their links here.

use super::{link_secret, NodeConfig, NodeError};
use crate::keyexpr::state_key;
use crate::ros2::RosLink;
use crate::session::{InitiatorLink, ResponderLink, SessionIdentity};
use crate::transport::{Inbox, Publish, Transport, Urgency};
use robosync_core::controller::Reference;
use robosync_link::handshake::LinkIdentity;
use robosync_link::identity::PublicKey;
use robosync_link::{
    Accepted, ChaosMask, ConfigError, LinkConfig, LinkSecret, NodeId, Receiver, Sender, StreamOrder,
};
use robosync_scenario::{Mode, Scenario};
use std::collections::BTreeSet;

pub(super) struct OutLink {
    pub(super) to: usize,
    pub(super) cipher: Mode,
    pub(super) tx: Sender,
    /// Session modes: the handshakes with the receiver.
    pub(super) session: Option<ResponderLink>,
    pub(super) publisher: Box<dyn Publish>,
    /// A receiver with a slightly wrong chaos key, for the cipher trace.
    pub(super) eavesdropper: Option<Receiver>,
}

pub(super) struct InLink {
    pub(super) from: usize,
    pub(super) cipher: Mode,
    pub(super) rx: Receiver,
    /// Session modes: the handshakes with the sender.
    pub(super) session: Option<InitiatorLink>,
    /// Simulated time of the newest frame accepted on this link.
    pub(super) last_accept_t: Option<f64>,
    pub(super) inbox: Inbox,
    pub(super) held: Reference,
    /// Stream order and sequence number of the held frame.
    pub(super) held_from: Option<HeldFrom>,
    /// `(stream, sequence)` of the newest [`ACCEPTED_MEMORY`] accepted frames: a restarted
    /// sender reuses sequence numbers in a new stream.
    pub(super) accepted: BTreeSet<(u64, u64)>,
}

/// Where a held frame came from: its stream's order at the link's receiver and its sequence
/// number (ordered by both, in that order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct HeldFrom {
    order: StreamOrder,
    sequence: u64,
}

impl HeldFrom {
    /// Of an accepted frame.
    pub(super) fn of(a: &Accepted) -> Self {
        Self {
            order: a.order,
            sequence: a.header.sequence,
        }
    }
}

/// True when the accepted frame `from` replaces the held frame `held`: a stream the receiver
/// took on later (a restarted sender, a new session, a stream started over after a forgery),
/// or a higher sequence number of the same stream. A frame of an older stream never does,
/// whatever its sequence number (each stream counts from 0).
pub(super) fn replaces_held(from: HeldFrom, held: Option<HeldFrom>) -> bool {
    held.is_none_or(|h| from > h)
}

/// What a node needs to open its links.
pub(super) struct LinkSetup<'s> {
    pub(super) scenario: &'s Scenario,
    pub(super) config: &'s NodeConfig,
    pub(super) transport: &'s dyn Transport,
    pub(super) ids: Vec<&'s str>,
    pub(super) identity: Option<&'s SessionIdentity>,
    pub(super) me: usize,
}

impl LinkSetup<'_> {
    // Every start of a sender is a new stream with a random id (see the module docs).
    pub(super) fn link_config(&self, from: usize, to: usize) -> LinkConfig {
        let mut lc =
            LinkConfig::new(NodeId(from as u32), NodeId(to as u32)).in_fleet(&self.config.fleet);
        lc.replay_window = self.scenario.link.replay_window;
        lc
    }

    pub(super) fn link_err(&self, from: usize, to: usize) -> impl FnOnce(ConfigError) -> NodeError {
        let (f, t) = (self.ids[from].to_string(), self.ids[to].to_string());
        move |source| NodeError::Link {
            from: f,
            to: t,
            source: Box::new(source),
        }
    }

    pub(super) fn link_identity(&self, peer: usize) -> Option<LinkIdentity> {
        self.link_identity_in(&self.config.fleet, peer)
    }

    /// `link.rekey_s` on the node's monotonic clock, ns (handshake timers are monotonic).
    pub(super) fn rekey_ns(&self) -> u64 {
        crate::session::rekey_wall_ns(self.scenario.link.rekey_s, self.config.time_scale)
    }

    /// The handshake identity of the link with `peer`, fleet `fleet` in its prologue.
    pub(super) fn link_identity_in(&self, fleet: &str, peer: usize) -> Option<LinkIdentity> {
        let config = self.config;
        self.identity.map(|id| {
            // `check_identity` found every robot of the graph (and with `[safety]` every
            // robot) in the roster.
            let key = id.roster.robots.get(self.ids[peer]).copied();
            id.link(
                fleet,
                key.unwrap_or(PublicKey([0; 32])),
                config.psk.as_ref(),
            )
        })
    }

    /// The link from robot `j` (its frames subscribed to, its handshakes opened).
    pub(super) fn input(&self, j: usize) -> Result<InLink, NodeError> {
        let (scenario, config, ids, me) = (self.scenario, self.config, &self.ids, self.me);
        let node_id = |i: usize| NodeId(i as u32);
        let secret = link_secret(scenario, j, me, config.psk.as_ref(), true)?;
        let rx = Receiver::new(self.link_config(j, me), &secret).map_err(self.link_err(j, me))?;
        let inbox = self
            .transport
            .subscribe(&state_key(&config.fleet, ids[j], ids[me]))?;
        let session = match self.link_identity(j) {
            Some(id) if scenario.cipher_of(j, me).is_session() => {
                let mut hs = InitiatorLink::open(
                    self.transport,
                    &config.fleet,
                    (ids[me], ids[j]),
                    (node_id(me), node_id(j)),
                    id,
                )?;
                hs.set_rekey_after_ns(self.rekey_ns());
                Some(hs)
            }
            _ => None,
        };
        Ok(InLink {
            from: j,
            cipher: scenario.cipher_of(j, me),
            rx,
            session,
            last_accept_t: None,
            inbox,
            held: Reference::default(),
            held_from: None,
            accepted: BTreeSet::new(),
        })
    }

    /// The link to robot `i`; `trace`: the leader's first out-link (a `chaos` one gets an
    /// eavesdropper).
    pub(super) fn output(&self, i: usize, trace: bool) -> Result<OutLink, NodeError> {
        let (scenario, config, ids, me) = (self.scenario, self.config, &self.ids, self.me);
        let node_id = |i: usize| NodeId(i as u32);
        let secret = link_secret(scenario, me, i, config.psk.as_ref(), false)?;
        let tx = Sender::new(self.link_config(me, i), &secret).map_err(self.link_err(me, i))?;
        let eavesdropper = if trace && scenario.cipher_of(me, i) == Mode::Chaos {
            let wrong = scenario
                .link
                .chaos_key()
                .with_perturbed_xa1(scenario.link.wrong_key_relative);
            let secret = LinkSecret::Chaos(ChaosMask {
                key: wrong,
                variant: scenario.link.masking,
            });
            Some(Receiver::new(self.link_config(me, i), &secret).map_err(self.link_err(me, i))?)
        } else {
            None
        };
        // In a lockstep physics run a frame goes at the priority of the requests that end a
        // turn: a lower priority may be held in the transport's queue while time moves on,
        // and reach its follower some turns late in one run and not in the next.
        let urgency = match scenario.plant.is_physics() && scenario.plant.lockstep {
            true => Urgency::Control,
            false => Urgency::Data,
        };
        let publisher = self
            .transport
            .publisher_with(&state_key(&config.fleet, ids[me], ids[i]), urgency)?;
        let session = match self.link_identity(i) {
            Some(id) if scenario.cipher_of(me, i).is_session() => {
                let mut hs = ResponderLink::open(
                    self.transport,
                    &config.fleet,
                    (ids[me], ids[i]),
                    (node_id(me), node_id(i)),
                    id,
                )?;
                hs.set_rekey_after_ns(self.rekey_ns());
                Some(hs)
            }
            _ => None,
        };
        Ok(OutLink {
            to: i,
            cipher: scenario.cipher_of(me, i),
            tx,
            session,
            publisher,
            eavesdropper,
        })
    }

    /// ROS 2 mode (a follower): the robot is reached through cmd_vel / odometry/filtered.
    pub(super) fn ros(&self, is_leader: bool) -> Result<Option<RosLink>, NodeError> {
        let scenario = self.scenario;
        // Physics bodies (`[plant] kind = "mujoco"`) are all behind ROS 2, the leader's too.
        if (scenario.ros2.enabled && !is_leader) || scenario.plant.is_physics() {
            let id = &scenario.robots[self.me].id;
            let (cmd_key, odom_key) = crate::ros2::robot_keys(&scenario.ros2.namespace_of(id))?;
            Ok(Some(RosLink::open(self.transport, &cmd_key, &odom_key)?))
        } else {
            Ok(None)
        }
    }
}
