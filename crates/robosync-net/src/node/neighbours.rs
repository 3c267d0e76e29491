//! Neighbour poses between real nodes, and the safety filter in the node loop (with
//! `[safety]`).
//!
//! **Where poses go.** Every robot publishes its pose once per link period on the key of the
//! pose-grid cell its point ahead is in, `robosync/<fleet>/cell/<i>/<j>/pose/<robot>`
//! (cells one sensing radius wide, [`super::cells`]), and subscribes to the 5 × 5 cells around
//! its own: the frames a robot sends per period do not grow with the fleet (one), and it
//! hears every robot within two sensing radii. It re-subscribes as its point ahead moves into
//! another cell (at most [`BLOCK_CELLS`] subscriptions at any time).
//!
//! **Frames.** A pose frame is a state frame (docs/frame-format.md) from the robot to
//! [`BROADCAST`] in the pose domain `<fleet>/pose` ([`pose_domain`], so a pose frame never
//! opens on a state link): the position is the sender's *point ahead* `p + l r` (the point
//! the filter keeps apart, `l` = `safety.look_ahead_m`), the velocity that point's velocity
//! under the command the sender applies (zero while it stands still). How it is
//! authenticated follows the fleet's mode (`link.cipher`; per-link overrides name graph
//! links, and poses are not one):
//! * `none`, `chaos`: as they are (nothing is authenticated);
//! * `aead`, `chaos+aead`: sealed once under the key HKDF derives from the fleet's
//!   pre-shared secret for the sender, [`BROADCAST`] and the sender's random stream (every
//!   holder of the secret can forge any robot's pose, as it can any state frame);
//! * `session`, `chaos+session`: the frame (`none`, or `chaos`-masked) followed by the
//!   sender's XEdDSA signature ([`robosync_link::xeddsa`]) of `<fleet>/pose ‖ 0 ‖ frame`,
//!   verified under the sender's roster key: only the robot itself can make its pose.
//!
//! **Checks, cheapest first**, each refusal counted in `pose_frames_refused`: the frame
//! decodes; its sender is another robot of the scenario (a stranger's junk costs a header
//! parse); its authenticated time stamp is fresh (sent at most `link.timeout_s` ago by the
//! run's shared origin, and not in the future by more) and later than the newest pose held
//! from that sender (a replay, or a recording of an earlier start, costs a comparison); then
//! the signature (one verify), then the link's receiver (AEAD tag, replay window).
//!
//! **Table.** One slot per other robot of the scenario, allocated at the start (memory does
//! not grow with run time): the newest pose accepted from it and the simulated time at which
//! it was *sent*. Every slot starts with the robot's initial pose from the scenario, sent at
//! t = 0.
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

use super::cells::{check_reach, Block, Cell, BLOCK_CELLS};
use super::links::LinkSetup;
use super::{secret_of, NodeError, NodeStats, FRAMES_PER_STEP};
use crate::keyexpr::pose_domain;
use crate::transport::{Inbox, Publish, Transport};
use robosync_core::safety::{
    ahead_velocity, filter_neighbours, point_ahead, Filtered, Neighbour, SafetyParams,
};
use robosync_core::{Twist, Vec2};
use robosync_link::xeddsa::{SigningKey, VerifyingKey, SIGNATURE_LEN};
use robosync_link::{LeaderState, LinkConfig, NodeId, Receiver, Sender};
use robosync_scenario::Mode;

/// The receiver id of every pose frame: all robots near the sender.
pub const BROADCAST: NodeId = NodeId(u32::MAX);

/// What a robot last heard from another one.
struct PoseIn {
    rx: Receiver,
    /// Session modes: the sender's roster key as an Ed25519 key.
    verify: Option<VerifyingKey>,
    /// The newest pose: its point ahead.
    ahead: Vec2,
    /// The velocity of that point, as its sender measured it.
    velocity: Vec2,
    /// The link comes from the leader, which does not yield: a follower takes the whole of
    /// the pair with it, using its velocity.
    from_leader: bool,
    /// Simulated time at which it was sent, s.
    sent_t: f64,
    /// Its time stamp (0 for the scenario's initial pose): a pose replaces it only when later.
    held_ns: u64,
    /// Older than the stale age (dropped from the filter).
    stale: bool,
}

/// The subscriptions of the cells around the robot.
struct Subscriptions {
    block: Block,
    cells: Vec<(Cell, Inbox)>,
    /// What the inboxes dropped (those already closed included), `(too large, overflowed)`.
    closed_dropped: (u64, u64),
}

/// What a node with `[safety]` knows of the other robots, and its filter.
pub(crate) struct Neighbours<'t> {
    transport: &'t dyn Transport,
    params: SafetyParams,
    /// The filter acts (`safety.filter`).
    acting: bool,
    sensing_m: f64,
    stale_s: f64,
    /// Shared origin of simulated time and the time scale (the senders' time stamps).
    origin_unix_ns: u64,
    time_scale: f64,
    fleet: String,
    id: String,
    tx: Sender,
    /// Session modes: this robot's signing key.
    sign: Option<SigningKey>,
    domain: Vec<u8>,
    /// The cell published to and its publisher.
    publishing: Option<(Cell, Box<dyn Publish>)>,
    subs: Subscriptions,
    /// One slot per robot of the scenario (`None`: this robot).
    ins: Vec<Option<PoseIn>>,
    /// This robot is the leader: it yields to nobody (its filter keeps only the arena and
    /// the speed limit), as in the simulator.
    leader: bool,
    /// The fresh neighbours within the sensing radius, this step (capacity: every robot).
    near: Vec<Neighbour>,
    frame_buf: Vec<u8>,
    msg_buf: Vec<u8>,
}

/// What became of one sample of a cell.
enum Taken {
    /// Its pose is held.
    Accepted,
    /// A check refused it.
    Refused,
    /// This robot's own pose (it hears its own cell).
    Own,
}

/// How the pose frames of a fleet in `cipher` are sealed: the frame's mode and whether a
/// signature follows (module docs).
fn pose_mode(cipher: Mode) -> (Mode, bool) {
    match cipher {
        Mode::Session => (Mode::None, true),
        Mode::ChaosSession => (Mode::Chaos, true),
        m => (m, false),
    }
}

impl LinkSetup<'_> {
    fn pose_config(&self, from: usize) -> LinkConfig {
        let mut lc = LinkConfig::new(NodeId(from as u32), BROADCAST)
            .in_fleet(&pose_domain(&self.config.fleet));
        lc.replay_window = self.scenario.link.replay_window;
        lc
    }

    /// The secret of the pose frames of robot `from` (the scenario's chaos key on both ends).
    fn pose_secret(&self, from: usize) -> Result<robosync_link::LinkSecret, NodeError> {
        let scenario = self.scenario;
        let to = if from == self.me {
            (self.me + 1) % scenario.robots.len()
        } else {
            self.me
        };
        secret_of(
            scenario,
            pose_mode(scenario.link.cipher).0,
            scenario.link.chaos_key(),
            self.config.psk.as_ref(),
            from,
            to,
        )
    }

    /// The slot of robot `j`'s poses.
    fn pose_in(&self, j: usize, signed: bool) -> Result<PoseIn, NodeError> {
        let scenario = self.scenario;
        let secret = self.pose_secret(j)?;
        let rx = Receiver::new(self.pose_config(j), &secret).map_err(self.link_err(j, self.me))?;
        let verify = match (signed, self.identity) {
            (true, Some(id)) => {
                let key = id.roster.robots.get(self.ids[j]).and_then(VerifyingKey::of);
                Some(key.ok_or_else(|| NodeError::BadName {
                    what: "roster key (of order 8, or not on the curve) of robot",
                    value: self.ids[j].to_string(),
                })?)
            }
            _ => None,
        };
        let r = &scenario.robots[j];
        let look = scenario.safety.map_or(0.0, |s| s.look_ahead_m);
        Ok(PoseIn {
            rx,
            verify,
            ahead: point_ahead(
                Vec2::new(r.x_m, r.y_m),
                robosync_core::Heading::from_angle(r.theta_rad).vector(),
                look,
            ),
            velocity: Vec2::ZERO,
            from_leader: j == scenario.leader_index(),
            sent_t: 0.0,
            held_ns: 0,
            stale: false,
        })
    }
}

impl<'t> Neighbours<'t> {
    /// The pose frames of a node, its table and its first subscriptions, when the scenario
    /// has `[safety]`.
    pub(crate) fn open(
        setup: &LinkSetup<'_>,
        transport: &'t dyn Transport,
    ) -> Result<Option<Self>, NodeError> {
        let Some(cfg) = setup.scenario.safety else {
            return Ok(None);
        };
        check_reach(setup.scenario)?;
        let (me, n) = (setup.me, setup.scenario.robots.len());
        let signed = pose_mode(setup.scenario.link.cipher).1;
        let sign = match (signed, setup.identity) {
            (false, _) => None,
            (true, Some(id)) => Some(SigningKey::of(&id.keypair)),
            (true, None) => {
                return Err(NodeError::MissingIdentity {
                    from: setup.ids[me].to_string(),
                    to: "every robot (poses)".into(),
                    mode: setup.scenario.link.cipher.as_str(),
                })
            }
        };
        let tx = Sender::new(setup.pose_config(me), &setup.pose_secret(me)?)
            .map_err(setup.link_err(me, me))?;
        let mut ins = Vec::with_capacity(n);
        for j in 0..n {
            ins.push(match j == me {
                true => None,
                false => Some(setup.pose_in(j, signed)?),
            });
        }
        let r = &setup.scenario.robots[me];
        let start = point_ahead(
            Vec2::new(r.x_m, r.y_m),
            robosync_core::Heading::from_angle(r.theta_rad).vector(),
            cfg.look_ahead_m,
        );
        let fleet = setup.config.fleet.clone();
        let mut subs = Subscriptions {
            block: Block {
                centre: Cell::of(start, cfg.sensing_radius_m),
            },
            cells: Vec::with_capacity(BLOCK_CELLS),
            closed_dropped: (0, 0),
        };
        for c in subs.block.cells() {
            subs.cells
                .push((c, transport.subscribe(&c.poses_key(&fleet))?));
        }
        Ok(Some(Self {
            params: cfg.params(),
            acting: cfg.filter,
            sensing_m: cfg.sensing_radius_m,
            stale_s: setup.scenario.link.timeout_s,
            origin_unix_ns: setup.config.origin_unix_ns,
            time_scale: setup.config.time_scale,
            domain: pose_domain(&fleet).into_bytes(),
            fleet,
            id: setup.ids[me].to_string(),
            tx,
            sign,
            publishing: None,
            subs,
            leader: me == setup.scenario.leader_index(),
            near: Vec::with_capacity(n),
            ins,
            frame_buf: Vec::with_capacity(robosync_link::frame::MAX_FRAME_LEN + SIGNATURE_LEN),
            msg_buf: Vec::new(),
            transport,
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

    /// Opens the pose frames that arrived (at most [`FRAMES_PER_STEP`] per subscribed cell
    /// and robot of the scenario) and holds the newest of each sender.
    pub(crate) fn receive(&mut self, t: f64, stats: &mut NodeStats) {
        let budget = FRAMES_PER_STEP * self.ins.len().max(1);
        for c in 0..self.subs.cells.len() {
            for _ in 0..budget {
                let Some(bytes) = self.subs.cells[c].1.try_recv() else {
                    break;
                };
                match self.take(t, &bytes) {
                    Taken::Accepted => stats.pose_frames_accepted += 1,
                    Taken::Refused => stats.pose_frames_refused += 1,
                    Taken::Own => {}
                }
            }
        }
    }

    /// Checks one sample, cheapest check first (module docs), and holds its pose.
    fn take(&mut self, t: f64, bytes: &[u8]) -> Taken {
        let signed = self.sign.is_some();
        let (frame, signature) = match signed {
            true if bytes.len() > SIGNATURE_LEN => bytes.split_at(bytes.len() - SIGNATURE_LEN),
            true => return Taken::Refused,
            false => (bytes, &[][..]),
        };
        let Ok(decoded) = robosync_link::frame::decode(frame) else {
            return Taken::Refused;
        };
        let h = decoded.header;
        let from = h.sender.0 as usize;
        let slot = match self.ins.get_mut(from) {
            Some(Some(slot)) => slot,
            Some(None) => return Taken::Own,
            None => return Taken::Refused,
        };
        let sent_t = (i128::from(h.timestamp_ns) - i128::from(self.origin_unix_ns)) as f64
            * 1e-9
            * self.time_scale;
        let fresh = sent_t >= t - self.stale_s && sent_t <= t + self.stale_s;
        if !fresh || h.timestamp_ns <= slot.held_ns {
            return Taken::Refused;
        }
        if let Some(key) = &slot.verify {
            self.msg_buf.clear();
            self.msg_buf.extend_from_slice(&self.domain);
            self.msg_buf.push(0);
            self.msg_buf.extend_from_slice(frame);
            if !key.verify(&self.msg_buf, signature) {
                return Taken::Refused;
            }
        }
        let Ok(a) = slot.rx.open(frame) else {
            return Taken::Refused;
        };
        slot.held_ns = h.timestamp_ns;
        slot.ahead = Vec2::from(a.state.position);
        slot.velocity = Vec2::from(a.state.velocity);
        slot.sent_t = sent_t;
        slot.stale = false;
        Taken::Accepted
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
        for link in self.ins.iter_mut().flatten() {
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

    /// Moves the publisher and the subscriptions to the cells of the point ahead `ahead`.
    fn follow(&mut self, ahead: Vec2) -> Result<(), NodeError> {
        let cell = Cell::of(ahead, self.sensing_m);
        if self.publishing.as_ref().is_none_or(|(c, _)| *c != cell) {
            let publisher = self
                .transport
                .publisher(&cell.pose_key(&self.fleet, &self.id))?;
            self.publishing = Some((cell, publisher));
        }
        let subs = &mut self.subs;
        if subs.block.centre == cell {
            return Ok(());
        }
        subs.block = Block { centre: cell };
        let block = subs.block;
        let mut kept = Vec::with_capacity(BLOCK_CELLS);
        for (c, inbox) in subs.cells.drain(..) {
            if block.contains(c) {
                kept.push((c, inbox));
            } else {
                let d = inbox.counters();
                subs.closed_dropped.0 += d.too_large;
                subs.closed_dropped.1 += d.overflowed;
            }
        }
        for c in block.cells() {
            if !kept.iter().any(|(k, _)| *k == c) {
                kept.push((c, self.transport.subscribe(&c.poses_key(&self.fleet))?));
            }
        }
        subs.cells = kept;
        Ok(())
    }

    /// Seals the robot's point ahead and its velocity under `applied` (zero when it stands
    /// still), signs it in the session modes, and publishes it once on its cell's key;
    /// `sequence` as the state frames'.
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
        let ahead = point_ahead(p, r, l);
        if !ahead.x.is_finite() || !ahead.y.is_finite() {
            return Ok(());
        }
        self.follow(ahead)?;
        let velocity = applied.map_or(Vec2::ZERO, |tw| ahead_velocity(r, tw, l));
        let state = LeaderState {
            position: ahead.to_array(),
            velocity: velocity.to_array(),
            acceleration: None,
        };
        if self.tx.next_sequence().is_some_and(|s| s < sequence) {
            self.tx.resume_at(sequence);
        }
        self.frame_buf.clear();
        // Not sealed: non-finite.
        if self
            .tx
            .seal_into(&state, unix_ns, &mut self.frame_buf)
            .is_err()
        {
            return Ok(());
        }
        if let Some(key) = &self.sign {
            self.msg_buf.clear();
            self.msg_buf.extend_from_slice(&self.domain);
            self.msg_buf.push(0);
            self.msg_buf.extend_from_slice(&self.frame_buf);
            let Ok(sig) = key.sign(&self.msg_buf) else {
                return Ok(());
            };
            self.frame_buf.extend_from_slice(&sig);
        }
        if let Some((_, publisher)) = &self.publishing {
            publisher.put(&self.frame_buf)?;
            stats.pose_frames_sent += 1;
        }
        Ok(())
    }

    /// What the pose inboxes dropped, `(too large, overflowed)`.
    pub(crate) fn dropped(&self) -> (u64, u64) {
        let mut d = self.subs.closed_dropped;
        for (_, inbox) in &self.subs.cells {
            let c = inbox.counters();
            d.0 += c.too_large;
            d.1 += c.overflowed;
        }
        d
    }
}
