//! Neighbour poses between real nodes, and the safety filter in the node loop (with
//! `[safety]`).
//!
//! **Links.** Every robot publishes its pose to every other robot of the scenario, one link
//! per ordered pair, in the fleet's link mode (`link.cipher`; per-link overrides name graph
//! links, and a pose link is not one): `robosync/<fleet>/<sender>/pose/<receiver>`
//! ([`pose_key`]). Each is a [`Sender`]/[`Receiver`] pair like a state link, so it is sealed
//! exactly as the leader's state is: `plain` and `chaos` as they are; `aead` and `chaos+aead`
//! under the key HKDF derives from the fleet's pre-shared secret for *that sender*, that
//! receiver and the sender's random stream (keys per publisher and start); `session` and
//! `chaos+session` under a Noise KK session of the pair, the receiver initiating, its
//! messages on `robosync/<fleet>/<from>/pose-hs-i/<to>` and `…/pose-hs-r/…`
//! ([`pose_hs_key`]: initiator's and responder's, one link each way per pair), both ends checked
//! against the roster. Pose links are named fleet `<fleet>/pose` in every key derivation
//! and handshake prologue ([`pose_domain`]), so a pose frame or handshake message never
//! opens on a state link of the same pair, nor the other way round.
//!
//! **Frames.** A pose frame is an ordinary 32-byte state frame (docs/frame-format.md,
//! unchanged): the position is the sender's *point ahead* `p + l r` (the point the filter
//! keeps apart, `l` = `safety.look_ahead_m`), the velocity that point's velocity under the
//! command the sender applies (zero while it stands still). It is sent at the link rate
//! (every `link.period_s`), with the state frames.
//!
//! **Table.** One slot per other robot of the scenario, allocated at the start (memory does
//! not grow with run time): the newest pose accepted from it (highest sequence number of its
//! current stream, as for state frames) and the simulated time at which it was *sent*, from
//! the frame's authenticated time stamp and the run's shared origin. Every slot starts with
//! the robot's initial pose from the scenario, sent at t = 0.
//!
//! **Each step**, before the controller's command reaches the plant: a pose older than
//! `link.timeout_s` (simulated time since it was sent) is *stale*: it is dropped from the
//! filter (counted once per drop in `stale_neighbour_drops`). The fresh poses within
//! `safety.sensing_radius_m` of the robot's own point ahead go into the core filter
//! ([`robosync_core::safety::filter_neighbours`], at every RK4 stage, neighbours held over
//! the step), with the simulator's rule of who yields: followers take half of each pair among
//! themselves and the whole of a pair with the leader (using the velocity its pose frame
//! carries); the leader yields to nobody (its filter keeps the arena and speed limit only).
//! A robot whose stale neighbour was last seen within the sensing radius cannot trust what it
//! knows about it and stops (zero velocity, `blind_steps`) until a fresh pose arrives. With
//! `safety.filter = false` the poses are still published and received (the same traffic), but
//! nothing is filtered and nobody stops.

use super::links::{replaces_held, HeldFrom, LinkSetup};
use super::{secret_of, NodeError, NodeStats, FRAMES_PER_STEP};
use crate::keyexpr::{pose_domain, pose_hs_key, pose_key};
use crate::session::{HandshakeCounts, InitiatorLink, ResponderLink};
use crate::transport::{Inbox, Publish};
use robosync_core::safety::{
    ahead_velocity, filter_neighbours, point_ahead, Filtered, Neighbour, SafetyParams,
};
use robosync_core::{Twist, Vec2};
use robosync_link::{LeaderState, LinkConfig, NodeId, Receiver, Sender};
use robosync_scenario::Scenario;

/// One pose link to another robot.
struct PoseOut {
    tx: Sender,
    session: Option<ResponderLink>,
    publisher: Box<dyn Publish>,
}

/// One pose link from another robot and what it last said.
struct PoseIn {
    rx: Receiver,
    session: Option<InitiatorLink>,
    inbox: Inbox,
    /// Simulated time of the newest accepted frame (session silence).
    last_accept_t: Option<f64>,
    /// The newest pose: its point ahead.
    ahead: Vec2,
    /// The velocity of that point, as its sender measured it.
    velocity: Vec2,
    /// The link comes from the leader, which does not yield: a follower takes the whole of
    /// the pair with it, using its velocity.
    from_leader: bool,
    /// Simulated time at which it was sent, s.
    sent_t: f64,
    /// Stream order and sequence number of the held pose (the state links' rule).
    held_from: Option<HeldFrom>,
    /// Older than the stale age (dropped from the filter).
    stale: bool,
}

/// What a node with `[safety]` knows of the other robots, and its filter.
pub(crate) struct Neighbours {
    params: SafetyParams,
    /// The filter acts (`safety.filter`).
    acting: bool,
    sensing_m: f64,
    stale_s: f64,
    /// Shared origin of simulated time and the time scale (the senders' time stamps).
    origin_unix_ns: u64,
    time_scale: f64,
    outs: Vec<PoseOut>,
    ins: Vec<PoseIn>,
    /// This robot is the leader: it yields to nobody (its filter keeps only the arena and
    /// the speed limit), as in the simulator.
    leader: bool,
    /// The fresh neighbours within the sensing radius, this step (capacity: every robot).
    near: Vec<Neighbour>,
    frame_buf: Vec<u8>,
}

impl LinkSetup<'_> {
    fn pose_config(&self, from: usize, to: usize) -> LinkConfig {
        let mut lc = LinkConfig::new(NodeId(from as u32), NodeId(to as u32))
            .in_fleet(&pose_domain(&self.config.fleet));
        lc.replay_window = self.scenario.link.replay_window;
        lc
    }

    /// The pose links from and to every other robot.
    fn pose_links(&self) -> Result<(Vec<PoseOut>, Vec<PoseIn>), NodeError> {
        let (scenario, config, me) = (self.scenario, self.config, self.me);
        let fleet = &config.fleet;
        let domain = pose_domain(fleet);
        let session = scenario.link.cipher.is_session();
        let (mut outs, mut ins) = (Vec::new(), Vec::new());
        for j in (0..scenario.robots.len()).filter(|&j| j != me) {
            let nodes = (NodeId(me as u32), NodeId(j as u32));
            let ids = (self.ids[me], self.ids[j]);
            let identity = self.link_identity_in(&domain, j).filter(|_| session);
            // The fleet's mode on both ends (no wrong-key experiment on poses).
            let secret = pose_secret(scenario, config.psk.as_ref(), me, j)?;
            let tx = Sender::new(self.pose_config(me, j), &secret).map_err(self.link_err(me, j))?;
            let publisher = self.transport.publisher(&pose_key(fleet, ids.0, ids.1))?;
            let out_hs = match identity.clone() {
                Some(id) => {
                    let mut hs = ResponderLink::open_on(
                        self.transport,
                        &pose_hs_key(fleet, ids.1, ids.0, true),
                        &pose_hs_key(fleet, ids.0, ids.1, false),
                        nodes,
                        id,
                    )?;
                    hs.set_rekey_after_ns(self.rekey_ns());
                    Some(hs)
                }
                None => None,
            };
            outs.push(PoseOut {
                tx,
                session: out_hs,
                publisher,
            });
            let secret = pose_secret(scenario, config.psk.as_ref(), j, me)?;
            let rx =
                Receiver::new(self.pose_config(j, me), &secret).map_err(self.link_err(j, me))?;
            let inbox = self.transport.subscribe(&pose_key(fleet, ids.1, ids.0))?;
            let in_hs = match identity {
                Some(id) => {
                    let mut hs = InitiatorLink::open_on(
                        self.transport,
                        &pose_hs_key(fleet, ids.1, ids.0, false),
                        &pose_hs_key(fleet, ids.0, ids.1, true),
                        nodes,
                        id,
                    )?;
                    hs.set_rekey_after_ns(self.rekey_ns());
                    Some(hs)
                }
                None => None,
            };
            let r = &scenario.robots[j];
            let look = scenario.safety.map_or(0.0, |s| s.look_ahead_m);
            ins.push(PoseIn {
                rx,
                session: in_hs,
                inbox,
                last_accept_t: None,
                ahead: point_ahead(
                    Vec2::new(r.x_m, r.y_m),
                    robosync_core::Heading::from_angle(r.theta_rad).vector(),
                    look,
                ),
                velocity: Vec2::ZERO,
                from_leader: j == scenario.leader_index(),
                sent_t: 0.0,
                held_from: None,
                stale: false,
            });
        }
        Ok((outs, ins))
    }
}

/// The secret of the pose link `from → to`: the fleet's mode (`link.cipher`), the
/// scenario's chaos key on both ends.
fn pose_secret(
    scenario: &Scenario,
    psk: Option<&robosync_link::PresharedKey>,
    from: usize,
    to: usize,
) -> Result<robosync_link::LinkSecret, NodeError> {
    secret_of(
        scenario,
        scenario.link.cipher,
        scenario.link.chaos_key(),
        psk,
        from,
        to,
    )
}

impl Neighbours {
    /// The pose links of a node and its table, when the scenario has `[safety]`.
    pub(crate) fn open(setup: &LinkSetup<'_>) -> Result<Option<Self>, NodeError> {
        let Some(cfg) = setup.scenario.safety else {
            return Ok(None);
        };
        let (outs, ins) = setup.pose_links()?;
        Ok(Some(Self {
            params: cfg.params(),
            acting: cfg.filter,
            sensing_m: cfg.sensing_radius_m,
            stale_s: setup.scenario.link.timeout_s,
            origin_unix_ns: setup.config.origin_unix_ns,
            time_scale: setup.config.time_scale,
            leader: setup.me == setup.scenario.leader_index(),
            near: Vec::with_capacity(ins.len()),
            outs,
            ins,
            frame_buf: Vec::with_capacity(robosync_link::frame::MAX_FRAME_LEN),
        }))
    }

    /// Whether the filter acts.
    pub(crate) fn acting(&self) -> bool {
        self.acting
    }

    /// The look-ahead of the filter's points, m.
    pub(crate) fn look_ahead_m(&self) -> f64 {
        self.params.look_ahead_m
    }

    /// Session modes: the pose links' handshakes (as the state links', see `NodeLoop`).
    pub(crate) fn handshake(
        &mut self,
        t: f64,
        now_hs: u64,
        timeout_s: f64,
        counts: &mut HandshakeCounts,
    ) -> Result<(), NodeError> {
        let time_scale = self.time_scale;
        for link in self.ins.iter_mut() {
            if let Some(hs) = &mut link.session {
                let session_s = hs
                    .established_at_ns()
                    .map(|e| now_hs.saturating_sub(e) as f64 * 1e-9 * time_scale);
                let silent = session_s.is_some_and(|s| s > timeout_s)
                    && link.last_accept_t.is_none_or(|ta| t - ta > timeout_s);
                hs.step(&mut link.rx, now_hs, silent, counts)?;
            }
        }
        for link in self.outs.iter_mut() {
            if let Some(hs) = &mut link.session {
                hs.step(&mut link.tx, now_hs, counts)?;
            }
        }
        Ok(())
    }

    /// Opens the pose frames that arrived (at most [`FRAMES_PER_STEP`] per link) and holds
    /// the newest of each sender.
    pub(crate) fn receive(&mut self, t: f64, stats: &mut NodeStats) {
        let (origin, scale) = (self.origin_unix_ns, self.time_scale);
        for link in self.ins.iter_mut() {
            for _ in 0..FRAMES_PER_STEP {
                let Some(bytes) = link.inbox.try_recv() else {
                    break;
                };
                let a = match link.rx.open(&bytes) {
                    Ok(a) => a,
                    Err(_) => {
                        stats.pose_frames_refused += 1;
                        continue;
                    }
                };
                stats.pose_frames_accepted += 1;
                let from = HeldFrom::of(&a);
                if !replaces_held(from, link.held_from) {
                    continue;
                }
                link.held_from = Some(from);
                link.ahead = Vec2::from(a.state.position);
                link.velocity = Vec2::from(a.state.velocity);
                link.sent_t =
                    (i128::from(a.header.timestamp_ns) - i128::from(origin)) as f64 * 1e-9 * scale;
                link.stale = false;
                link.last_accept_t = Some(t);
                if let Some(hs) = &mut link.session {
                    hs.frame_accepted();
                }
            }
        }
    }

    /// At `t`, for a robot whose point ahead is `me`: drops the stale poses, keeps the fresh
    /// ones within the sensing radius for the filter; true when the robot must stop (a stale
    /// neighbour last seen within the sensing radius, while the filter acts). The leader
    /// looks at nobody: it does not yield, so neither a neighbour nor a stale one changes its
    /// command (the poses still age and are counted).
    pub(crate) fn look(&mut self, t: f64, me: Vec2, stats: &mut NodeStats) -> bool {
        self.near.clear();
        let r2 = self.sensing_m * self.sensing_m;
        let mut blind = false;
        for link in self.ins.iter_mut() {
            let within = (link.ahead - me).norm_sq() < r2;
            if t - link.sent_t > self.stale_s {
                if !link.stale {
                    link.stale = true;
                    stats.stale_neighbour_drops += 1;
                }
                blind |= within;
            } else if within && !self.leader {
                self.near.push(if link.from_leader {
                    Neighbour {
                        ahead: link.ahead,
                        velocity: link.velocity,
                        yields: false,
                    }
                } else {
                    Neighbour::yielding(link.ahead)
                });
            }
        }
        blind && self.acting && !self.leader
    }

    /// The filtered command of a robot at `p` facing `r` against this step's neighbours.
    pub(crate) fn filter(&self, p: Vec2, r: Vec2, nominal: Twist) -> Filtered {
        filter_neighbours(&self.params, p, r, nominal, &self.near)
    }

    /// Seals the robot's point ahead and its velocity under `applied` (zero when it stands
    /// still) on every pose link and publishes it; `sequence` as the state frames'.
    pub(crate) fn send(
        &mut self,
        p: Vec2,
        r: Vec2,
        applied: Option<Twist>,
        sequence: u64,
        unix_ns: u64,
        stats: &mut NodeStats,
    ) -> Result<(), NodeError> {
        let l = self.params.look_ahead_m;
        let velocity = applied.map_or(Vec2::ZERO, |tw| ahead_velocity(r, tw, l));
        let state = LeaderState {
            position: point_ahead(p, r, l).to_array(),
            velocity: velocity.to_array(),
            acceleration: None,
        };
        for link in self.outs.iter_mut() {
            if !link.tx.mode().is_session() && link.tx.next_sequence().is_some_and(|s| s < sequence)
            {
                link.tx.resume_at(sequence);
            }
            self.frame_buf.clear();
            // Not sealed: non-finite, or no session yet.
            if link
                .tx
                .seal_into(&state, unix_ns, &mut self.frame_buf)
                .is_err()
            {
                continue;
            }
            link.publisher.put(&self.frame_buf)?;
            stats.pose_frames_sent += 1;
        }
        Ok(())
    }

    /// What the pose inboxes and handshake inboxes dropped, `(too large, overflowed)`.
    pub(crate) fn dropped(&self) -> (u64, u64) {
        let mut d = (0, 0);
        for link in &self.ins {
            let c = link.inbox.counters();
            d.0 += c.too_large;
            d.1 += c.overflowed;
        }
        let hs = self
            .ins
            .iter()
            .filter_map(|l| l.session.as_ref().map(InitiatorLink::dropped))
            .chain(
                self.outs
                    .iter()
                    .filter_map(|l| l.session.as_ref().map(ResponderLink::dropped)),
            );
        for (a, b) in hs {
            d.0 += a;
            d.1 += b;
        }
        d
    }
}
