//! What a run fixes before its first step: the plan (the scenario's constants, the coupling
//! graph, where each robot lives, which held frames it reads), the memory a run will hold
//! ([`planned_state`]), and the formation offsets at an instant.

use super::*;

/// What the engine's fixed-size state is made of: per robot, per pack of followers, per
/// incoming edge and per link (the network's own state is [`SimNetwork::state_bytes`]).
pub(super) struct StateCounts {
    pub(super) robots: usize,
    pub(super) packs: usize,
    pub(super) in_edges: usize,
    pub(super) links: usize,
    /// Followers with a scalar realism model.
    pub(super) realism: usize,
    /// Packs with a realism pack, and the delay line's length of each.
    pub(super) realism_packs: usize,
    pub(super) delay_steps: usize,
    pub(super) safety: bool,
}

impl StateCounts {
    pub(super) fn bytes(&self) -> usize {
        use std::mem::size_of;
        let per_robot = size_of::<Option<Slot>>()
            + size_of::<Vec2>() // pos
            + size_of::<Vec2>() // base offset
            + size_of::<Offset>()
            + size_of::<LeaderState>() // outgoing
            + size_of::<usize>() // held_base
            + size_of::<usize>() // followers
            + size_of::<RobotSeries>()
            + if self.safety { size_of::<Vec2>() } else { 0 }; // point ahead
        self.robots * per_robot
            + self.packs
                * (size_of::<Pack>()
                    + size_of::<LaneRobots>()
                    + size_of::<Vec<RealismState>>()
                    + size_of::<Option<Box<RealismPack>>>())
            + self.in_edges * size_of::<u32>()
            + self.links * size_of::<Broadcast>()
            + self.realism * size_of::<RealismState>()
            + self.realism_packs
                * (size_of::<RealismPack>() + self.delay_steps * 2 * size_of::<[f64; LANES]>())
            + if self.safety {
                super::safe_block::state_bytes(self.robots, self.packs)
            } else {
                0
            }
    }
}

/// The bytes of integration state a run will hold ([`planned_state`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlannedState {
    /// At its end: equal to the run's own `memory.state_bytes` up to the accepted-frame bits
    /// of links that lose frames.
    pub at_end: u64,
    /// After its first step: the part no shorter duration can shrink (every link keeps one
    /// accepted bit per frame; the rest is per robot, pack and link).
    pub first_step: u64,
}

/// The integration state a run of `scenario` will hold, counted from the scenario without
/// building the run (what `robosync run` checks against free memory before it starts).
/// Frames in flight on a delaying channel and the coupling graph's adjacency lists are not
/// counted.
pub fn planned_state(scenario: &Scenario) -> Result<PlannedState, ScenarioError> {
    let graph = scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))?;
    let n = scenario.robots.len();
    let followers = n.saturating_sub(1);
    let in_edges = (0..n).map(|i| graph.in_degree(i)).sum();
    let (links, senders) = crate::network::planned_links(scenario, &graph);
    let steps = (scenario.duration_s / scenario.step_s).round() as usize;
    let per_frame = scenario.steps_per_frame().max(1);
    let packs = followers.div_ceil(LANES);
    let counts = StateCounts {
        robots: n,
        packs,
        in_edges,
        links,
        realism: 0,
        realism_packs: if scenario.realism.is_on() { packs } else { 0 },
        delay_steps: scenario.realism.delay_steps(scenario.step_s),
        safety: scenario.safety.is_some(),
    };
    let after = |steps: usize| {
        let net = SimNetwork::planned_state_bytes(
            n,
            links,
            in_edges,
            senders,
            steps.div_ceil(per_frame),
            scenario.link.replay_window,
        );
        (counts.bytes() + net) as u64
    };
    Ok(PlannedState {
        at_end: after(steps),
        first_step: after(steps.min(1)),
    })
}

/// Which scenario index each lane of a pack holds (None: padding).
pub(super) type LaneRobots = [Option<usize>; LANES];

/// Where follower `i` (a scenario index) lives: pack and lane.
#[derive(Clone, Copy, Debug)]
pub(super) struct Slot {
    pub(super) pack: usize,
    pub(super) lane: usize,
}

/// What stays fixed through a run: the scenario's constants, the coupling graph, where each
/// robot lives and which entries of the held frames it reads.
pub(super) struct Plan<'a> {
    pub(super) scenario: &'a Scenario,
    pub(super) graph: Digraph,
    pub(super) n: usize,
    pub(super) leader_i: usize,
    pub(super) dt: f64,
    pub(super) n_steps: usize,
    pub(super) per_frame: usize,
    pub(super) per_record: usize,
    pub(super) ff: bool,
    pub(super) drive: Option<DiffDrive>,
    pub(super) energy_drive: DiffDrive,
    pub(super) traj: TrajectoryKind,
    pub(super) settle: f64,
    /// With `[realism]` every robot is a sampled-data system (crate::realism): the leader on
    /// the scalar path, the followers in realism packs; otherwise followers go through the
    /// vector kernel.
    pub(super) realism: Option<RealismParams>,
    /// Formation offsets δ_i(0); δ_i(t) is recomputed every step when the formation moves
    /// (`formation.spin_radps`, `formation.growth_per_s`).
    pub(super) base_offsets: Vec<Vec2>,
    pub(super) motion: FormationMotion,
    /// Followers in scenario order, packed LANES at a time.
    pub(super) followers: Vec<usize>,
    pub(super) slot_of: Vec<Option<Slot>>,
    /// Which scenario index each lane holds (None: padding).
    pub(super) lane_robot: Vec<LaneRobots>,
    /// Incoming edge `slot` of robot i is entry `held_base[i] + slot`.
    pub(super) held_base: Vec<usize>,
    /// Which link each incoming edge hears.
    pub(super) held_link: Vec<u32>,
    /// Time series: the leader and the first `recorded_followers` followers.
    pub(super) recorded: Vec<usize>,
    /// The robots somebody listens to.
    pub(super) senders: Vec<usize>,
    /// Blocks of several steps are exact when nothing a follower uses changes inside them:
    /// frames arrive only when they are sent (ideal channel), the offsets are fixed, and
    /// every follower listens to the leader alone (so its metric needs only the leader's
    /// path).
    pub(super) blocked: bool,
    /// `[safety]` on packs where a block would be exact without it: blocks of steps whose
    /// filter is checked after them ([`super::safe_block`]).
    pub(super) safe_blocks: bool,
    /// Every follower listens to the leader alone: its metric's reference point is the
    /// leader's position plus the offsets ([`Plan::star_base`]).
    pub(super) star: bool,
    /// Whether the packs run on the pool (at least [`PARALLEL_MIN_ROBOTS`] followers).
    pub(super) parallel: bool,
    /// `[safety]`: the filter's parameters, whether it acts, the sensing radius.
    pub(super) safety: Option<SafetyPlan>,
    /// How the followers run `[realism]` and `[safety]`.
    pub(super) path: FollowerPath,
}

/// The constants of `[safety]`.
#[derive(Clone, Copy, Debug)]
pub(super) struct SafetyPlan {
    pub(super) params: SafetyParams,
    pub(super) active: bool,
    pub(super) sensing_m: f64,
}

impl<'a> Plan<'a> {
    /// The plan of `scenario` and its followers' packs in their initial state.
    pub(super) fn new(
        scenario: &'a Scenario,
        graph: Digraph,
        net: &SimNetwork,
        pool: &rayon::ThreadPool,
        path: FollowerPath,
    ) -> (Self, Vec<Pack>) {
        let n = scenario.robots.len();
        let leader_i = scenario.leader_index();
        let followers: Vec<usize> = (0..n).filter(|&i| i != leader_i).collect();
        let parallel = followers.len() >= PARALLEL_MIN_ROBOTS;
        let (packs, slot_of, lane_robot) =
            pack_followers(scenario, &followers, parallel.then_some(pool));
        let held_base = held_base_of(&graph, n);
        let held_link = held_link_of(net, &held_base);
        let recorded: Vec<usize> = std::iter::once(leader_i)
            .chain(
                followers
                    .iter()
                    .copied()
                    .take(scenario.output.recorded_followers),
            )
            .collect();
        let senders: Vec<usize> = (0..n).filter(|&j| graph.out_degree(j) > 0).collect();
        let realism = RealismParams::of(scenario);
        let motion = scenario.formation;
        let ideal = scenario.channel.model == robosync_link::ChannelParams::IDEAL;
        let star_like = followers
            .iter()
            .all(|&i| graph.in_neighbors(i) == [leader_i]);
        let plan = Plan {
            scenario,
            n,
            leader_i,
            dt: scenario.step_s,
            n_steps: scenario.step_count(),
            per_frame: scenario.steps_per_frame(),
            per_record: scenario.steps_per_record(),
            ff: scenario.follower.mode == ControlMode::Feedforward,
            drive: scenario
                .robot_model
                .max_wheel_speed_radps
                .map(|_| scenario.robot_model.drive()),
            energy_drive: scenario.robot_model.drive(),
            traj: scenario.trajectory,
            settle: scenario.metrics.settle_s,
            realism,
            base_offsets: scenario
                .robots
                .iter()
                .map(|r| Vec2::from(r.offset_m))
                .collect(),
            motion,
            // The filter couples every robot to its neighbours at every step; realism packs
            // step through a block themselves, the lane-by-lane reference path one step.
            blocked: ideal
                && !motion.is_moving()
                && star_like
                && (realism.is_none() || path == FollowerPath::Packs)
                && scenario.safety.is_none(),
            safe_blocks: ideal
                && !motion.is_moving()
                && star_like
                && realism.is_none()
                && path == FollowerPath::Packs
                && scenario.safety.is_some()
                && !followers.is_empty(),
            star: star_like,
            safety: scenario.safety.map(|c| SafetyPlan {
                params: c.params(),
                active: c.filter,
                sensing_m: c.sensing_radius_m,
            }),
            parallel,
            path,
            followers,
            slot_of,
            lane_robot,
            held_base,
            held_link,
            recorded,
            senders,
            graph,
        };
        (plan, packs)
    }

    /// The `[realism]` model of robot `i` starting from `s`, when it is on.
    pub(super) fn realism_state(&self, i: usize, s: &TrackingState) -> Option<RealismState> {
        self.realism
            .map(|p| RealismState::new(p, s, i, self.scenario.channel.seed))
    }

    /// The reference robot i tracks from its held copies — constant over a step for
    /// followers.
    pub(super) fn held_reference(
        &self,
        i: usize,
        held: &[Broadcast],
        off: &[Offset],
        t: f64,
    ) -> Reference {
        if i == self.leader_i {
            return Reference::from(self.traj.sample(t));
        }
        let base = self.held_base[i];
        let r = neighbor_reference(
            &self.graph,
            i,
            |k, _| held[self.held_link[base + k] as usize].as_reference(),
            |j| off[j],
        )
        .unwrap_or_default();
        Reference {
            acceleration: if self.ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    }

    /// The position reference from the true current positions `pos`, for metrics.
    pub(super) fn true_reference(&self, i: usize, pos: &[Vec2], off: &[Offset], t: f64) -> Vec2 {
        if i == self.leader_i {
            return self.traj.sample(t).position;
        }
        neighbor_reference(
            &self.graph,
            i,
            |_, j| Reference {
                position: pos[j],
                ..Default::default()
            },
            |j| off[j],
        )
        .map(|r| r.position)
        .unwrap_or(pos[i])
    }

    /// [`Plan::true_reference`] of every follower of a star, as `(a, own)` ↦ `a·1 + own`:
    /// `a` the leader's position minus its offset (returned), `own` a follower's offset
    /// position: the arithmetic of [`neighbor_reference`] with one neighbour, bit for bit.
    pub(super) fn star_base(&self, pos: &[Vec2], off: &[Offset]) -> Vec2 {
        let l = self.leader_i;
        Vec2::ZERO + (pos[l] - off[l].position)
    }

    /// On an ideal channel frames arrive only when they are sent: with fixed offsets the
    /// references set at the last send still hold at `step` (setting them again would
    /// write the same bits).
    pub(super) fn held_fixed(&self, step: usize) -> bool {
        step % self.per_frame != 0
            && self.scenario.channel.model == robosync_link::ChannelParams::IDEAL
            && !self.motion.is_moving()
    }

    /// Robot i's state, last desired heading and gains.
    pub(super) fn state_of(
        &self,
        i: usize,
        leader: &Leader,
        packs: &[Pack],
    ) -> (TrackingState, Heading, Gains) {
        match self.slot_of[i] {
            Some(s) => {
                let p = &packs[s.pack];
                (p.state(s.lane), p.last_rd(s.lane), p.gains(s.lane))
            }
            None => (leader.state, leader.last_rd, leader.gains),
        }
    }

    /// Steps in the block from `step`: up to the next frame, record or progress report when
    /// blocked, else one.
    pub(super) fn block_len(&self, step: usize) -> usize {
        // With realism a recorded row shows the command applied during its own step.
        if !(self.blocked || self.safe_blocks)
            || (self.realism.is_some() && step % self.per_record == 0)
        {
            return 1;
        }
        let next = |every: usize| (step / every + 1) * every;
        next(self.per_frame)
            .min(next(self.per_record))
            .min(step + MAX_BLOCK_STEPS)
            .min(self.n_steps)
            - step
    }
}

/// The followers in `followers` order packed LANES at a time, where each one lives, and
/// which robot each lane holds; the packs are filled on `pool` when given (each pack reads
/// only its own robots, so the result is the same).
pub(super) fn pack_followers(
    scenario: &Scenario,
    followers: &[usize],
    pool: Option<&rayon::ThreadPool>,
) -> (Vec<Pack>, Vec<Option<Slot>>, Vec<LaneRobots>) {
    let mut slot_of: Vec<Option<Slot>> = vec![None; scenario.robots.len()];
    let mut lane_robot: Vec<LaneRobots> = vec![[None; LANES]; followers.len().div_ceil(LANES)];
    for (k, &i) in followers.iter().enumerate() {
        let slot = Slot {
            pack: k / LANES,
            lane: k % LANES,
        };
        slot_of[i] = Some(slot);
        lane_robot[slot.pack][slot.lane] = Some(i);
    }
    let fill = |lanes: &LaneRobots| {
        let mut p = Pack::default();
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            let r = &scenario.robots[i];
            let xi = Vec2::from(r.xi0_mps);
            p.set_robot(
                l,
                &TrackingState {
                    position: Vec2::new(r.x_m, r.y_m),
                    heading: Heading::from_angle(r.theta_rad),
                    xi,
                },
                Heading::from_vector(xi).unwrap_or_default(),
                &scenario.gains_of(i),
            );
        }
        p
    };
    let packs: Vec<Pack> = match pool {
        Some(pool) => pool.install(|| lane_robot.par_iter().map(fill).collect()),
        None => lane_robot.iter().map(fill).collect(),
    };
    (packs, slot_of, lane_robot)
}

/// Where each robot's incoming edges start among the held entries (n + 1 bounds).
pub(crate) fn held_base_of(graph: &Digraph, n: usize) -> Vec<usize> {
    let mut held_base = Vec::with_capacity(n + 1);
    held_base.push(0usize);
    for i in 0..n {
        held_base.push(held_base[i] + graph.in_degree(i));
    }
    held_base
}

/// Which link each incoming edge hears (a broadcast link serves all its listeners).
pub(crate) fn held_link_of(net: &SimNetwork, held_base: &[usize]) -> Vec<u32> {
    let mut held_link: Vec<u32> = vec![0; held_base[held_base.len() - 1]];
    for e in 0..net.len() {
        for &(i, slot) in net.destinations(e) {
            held_link[held_base[i] + slot] = e as u32;
        }
    }
    held_link
}

/// δ_i(t) = (1 + g t) R(Ω t) δ_i(0) with its first two derivatives, for every robot
/// (the rotation and scale are shared, so they are computed once).
pub(crate) fn formation_offsets(base: &[Vec2], m: &FormationMotion, t: f64, out: &mut [Offset]) {
    if !m.is_moving() {
        for (o, b) in out.iter_mut().zip(base) {
            *o = Offset {
                position: *b,
                ..Default::default()
            };
        }
        return;
    }
    let unit = robosync_core::formation::moving_offset(
        Vec2::new(1.0, 0.0),
        m.spin_radps,
        m.growth_per_s,
        t,
    );
    let perp = robosync_core::formation::moving_offset(
        Vec2::new(0.0, 1.0),
        m.spin_radps,
        m.growth_per_s,
        t,
    );
    // The map δ₀ ↦ δ(t) is linear: combine the images of the two unit vectors.
    for (o, b) in out.iter_mut().zip(base) {
        *o = Offset {
            position: unit.position * b.x + perp.position * b.y,
            velocity: unit.velocity * b.x + perp.velocity * b.y,
            acceleration: unit.acceleration * b.x + perp.acceleration * b.y,
        };
    }
}
