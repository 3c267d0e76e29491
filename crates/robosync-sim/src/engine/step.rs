//! The step loop: a run in progress ([`Simulation`]) and one method per part of a step, in
//! the order a step runs them (broadcast, leader, packs, record).

use super::*;

/// The run on `pool`: blocks of steps to the end, then the metrics and the report.
pub(crate) fn run_reported_in(
    scenario: &Scenario,
    graph: Digraph,
    pool: &rayon::ThreadPool,
    started: Instant,
    path: FollowerPath,
    mut progress: impl FnMut(u64, u64),
) -> Result<(RunOutput, EngineReport), ScenarioError> {
    let mut sim = Simulation::new(scenario, graph, pool, path)?;
    let loop_start = Instant::now();
    let n_steps = sim.plan.n_steps;
    let mut last_progress = 0usize;
    while sim.step < n_steps {
        sim.step_block(pool)?;
        if sim.step - last_progress >= 4096 {
            last_progress = sim.step;
            progress(sim.step as u64, n_steps as u64);
        }
    }
    let finish_start = Instant::now();
    let (metrics, events) = sim.final_metrics(pool);
    progress(n_steps as u64, n_steps as u64);
    let mut report = sim.report(&metrics);
    let out = sim.finish(metrics, events);
    report.phases = Phases {
        setup_s: (loop_start - started).as_secs_f64(),
        steps_s: (finish_start - loop_start).as_secs_f64(),
        finish_s: finish_start.elapsed().as_secs_f64(),
    };
    Ok((out, report))
}

/// A run in progress: the plan and everything that changes from step to step.
pub(super) struct Simulation<'a> {
    pub(super) plan: Plan<'a>,
    pub(super) leader: Leader,
    pub(super) packs: Vec<Pack>,
    /// The followers' realism state per pack (`None` when it is off or runs lane by lane).
    /// The followers' realism packs, boxed: a run without `[realism]` holds a null pointer
    /// per pack.
    pub(super) realism_packs: Vec<Option<Box<RealismPack>>>,
    /// The realism models of the followers run lane by lane, per pack and lane (empty
    /// unless [`FollowerPath::Lanes`]).
    pub(super) realism_lanes: Vec<Vec<RealismState>>,
    /// Formation offsets δ_i(t) with their derivatives.
    pub(super) offsets: Vec<Offset>,
    pub(super) net: SimNetwork,
    /// The last frame each link accepted, one copy per link.
    pub(super) held: Vec<Broadcast>,
    pub(super) outgoing: Vec<LeaderState>,
    pub(super) series: Vec<RobotSeries>,
    pub(super) t_rec: Vec<f64>,
    /// True positions at the start of the current step (every robot when not blocked; the
    /// leader's entry is what blocked followers' metrics read).
    pub(super) pos: Vec<Vec2>,
    /// The leader's positions over the current block.
    pub(super) leader_path: Vec<Vec2>,
    /// `[safety]`: every robot's point ahead at the step's start, the grid over them, the
    /// collision meter and the leader's scratch list of neighbours.
    pub(super) ahead: Vec<Vec2>,
    pub(super) grid: NeighbourGrid,
    pub(super) meter: Option<CollisionMeter>,
    pub(super) scratch: Vec<Neighbour>,
    /// `[safety]` on packs: the neighbours of a pack's lanes, one storage per task of
    /// [`PACKS_PER_TASK`] packs.
    pub(super) pack_neighbours: Vec<PackNeighbours>,
    /// The velocity of the leader's point ahead over the current step (`[safety]`).
    pub(super) leader_velocity: Vec2,
    /// `[safety]` in blocks of steps ([`Plan::safe_blocks`]).
    pub(super) blocks: SafeBlocks,
    /// The first step not yet integrated.
    pub(super) step: usize,
}

impl<'a> Simulation<'a> {
    /// Every robot at its initial state on the validated scenario's coupling `graph`, the
    /// network set up, nothing yet sent; the followers' `[realism]` models on `path`.
    pub(super) fn new(
        scenario: &'a Scenario,
        graph: Digraph,
        pool: &rayon::ThreadPool,
        path: FollowerPath,
    ) -> Result<Self, ScenarioError> {
        let net = SimNetwork::new(scenario, &graph)
            .map_err(|e| invalid("link", format!("{:?}", scenario.link.cipher), e.to_string()))?;
        let (plan, mut packs) = Plan::new(scenario, graph, &net, pool, path);
        let n = plan.n;
        let mut offsets: Vec<Offset> = vec![Offset::default(); n];
        formation_offsets(&plan.base_offsets, &plan.motion, 0.0, &mut offsets);
        let mut realism_lanes: Vec<Vec<RealismState>> = vec![Vec::new(); packs.len()];
        let mut realism_packs: Vec<Option<Box<RealismPack>>> = vec![None; packs.len()];
        match (plan.realism.as_ref(), path) {
            (None, _) => {}
            (Some(params), FollowerPath::Packs) => {
                for ((rp, p), lanes) in realism_packs.iter_mut().zip(&packs).zip(&plan.lane_robot) {
                    *rp = Some(Box::new(RealismPack::new(
                        params,
                        p,
                        lanes,
                        scenario.channel.seed,
                    )));
                }
            }
            (Some(_), FollowerPath::Lanes) => {
                for (k, &i) in plan.followers.iter().enumerate() {
                    if let Some(rs) = plan.realism_state(i, &packs[k / LANES].state(k % LANES)) {
                        realism_lanes[k / LANES].push(rs);
                    }
                }
            }
        }
        let leader = Leader::new(&plan);
        let records = plan.n_steps / plan.per_record + 1;
        let mut series: Vec<RobotSeries> = (0..n).map(|_| RobotSeries::default()).collect();
        for &i in &plan.recorded {
            series[i].reserve(records);
        }
        if plan.blocked {
            for &i in &plan.followers {
                if let Some(s) = plan.slot_of[i] {
                    packs[s.pack].set_true(s.lane, offsets[i].position);
                }
            }
        }
        let pos: Vec<Vec2> = (0..n)
            .map(|i| plan.state_of(i, &leader, &packs).0.position)
            .collect();
        let outgoing = LeaderState {
            position: [0.0; 2],
            velocity: [0.0; 2],
            acceleration: None,
        };
        Ok(Simulation {
            held: vec![Broadcast::default(); net.len()],
            outgoing: vec![outgoing; n],
            t_rec: Vec::with_capacity(records),
            leader_path: Vec::with_capacity(MAX_BLOCK_STEPS),
            ahead: vec![Vec2::ZERO; if plan.safety.is_some() { n } else { 0 }],
            grid: NeighbourGrid::new(plan.safety.map_or(1.0, |s| s.sensing_m)),
            meter: plan.safety.map(|s| CollisionMeter::new(s.params.radius_m)),
            scratch: Vec::new(),
            pack_neighbours: Vec::new(),
            leader_velocity: Vec2::ZERO,
            blocks: SafeBlocks::default(),
            step: 0,
            plan,
            leader,
            packs,
            realism_packs,
            realism_lanes,
            offsets,
            net,
            series,
            pos,
        })
    }

    /// One pass of the loop at the current step: offsets, frames, a recorded row, then a
    /// block of steps of every robot.
    pub(super) fn step_block(&mut self, pool: &rayon::ThreadPool) -> Result<(), ScenarioError> {
        let step = self.step;
        let t = step as f64 * self.plan.dt;
        if self.plan.motion.is_moving() && step > 0 {
            formation_offsets(
                &self.plan.base_offsets,
                &self.plan.motion,
                t,
                &mut self.offsets,
            );
        }
        if step % self.plan.per_frame == 0 {
            self.broadcast(t)?;
        }
        // Every receiver opens what has arrived by now and holds the last state it accepted.
        let held = &mut self.held;
        self.net
            .receive_links(t, |e, s| held[e] = Broadcast::from_state(s));
        let recording = step % self.plan.per_record == 0;
        if recording {
            self.record(t);
        }
        let mut len = self.plan.block_len(step);
        if self.plan.safe_blocks {
            len = self.blocks.admit(len);
            if len > 1 {
                self.safe_block(pool, t, len);
                self.step += len;
                self.pos[self.plan.leader_i] = self.leader.state.position;
                self.follower_positions(self.plan.parallel.then_some(pool));
                return Ok(());
            }
        }
        // Filtered packs measure the closest pair from the neighbours they gather.
        let packs_measure = self.packs_measure();
        let heading = self.leader.state.heading.vector();
        let pool_if = self.plan.parallel.then_some(pool);
        self.look_around(t, true, pool_if, !packs_measure, heading);
        // The leader first: its path over the block is what blocked followers' metrics use.
        self.step_leader(len);
        self.step_packs(pool, t, len);
        if packs_measure {
            self.record_closest(t);
        }
        if self.plan.realism.is_some() && recording {
            self.record_applied();
        }
        self.step += len;
        self.pos[self.plan.leader_i] = self.leader.state.position;
        if !self.plan.blocked {
            self.follower_positions(self.plan.parallel.then_some(pool));
        }
        Ok(())
    }

    /// Whether the filtered packs measure the closest pair from the neighbours they gather.
    fn packs_measure(&self) -> bool {
        self.plan.safety.is_some()
            && self.plan.path == FollowerPath::Packs
            && !self.packs.is_empty()
    }

    /// The closest pair the packs gathered at the step from `t`, into the meter.
    pub(super) fn record_closest(&mut self, t: f64) {
        if let Some(m) = self.meter.as_mut() {
            let closest = self
                .pack_neighbours
                .iter_mut()
                .map(PackNeighbours::take_closest)
                .fold(f64::INFINITY, f64::min);
            m.record(closest, t, true);
        }
    }

    /// Every sender samples its state (ξ̇ from the references in force before this frame
    /// arrives) and seals it on each of its links; then the network sends the frame.
    pub(super) fn broadcast(&mut self, t: f64) -> Result<(), ScenarioError> {
        let plan = &self.plan;
        let k_frame = (self.step / plan.per_frame) as u64;
        for &j in &plan.senders {
            let (true_st, last_rd, gains) = plan.state_of(j, &self.leader, &self.packs);
            // With realism a robot sends the pose it measures, not the true one.
            let (position, r, xi) = self.realism_of(j).map_or(
                (true_st.position, true_st.heading.vector(), true_st.xi),
                |m| m.measured(&true_st, self.step as u64),
            );
            let reference = plan.held_reference(j, &self.held, &self.offsets, t);
            let c = control(&gains, position, r, xi, &reference, last_rd);
            self.outgoing[j] = frame_of(position, r, &c, plan.ff);
            self.net
                .record_plain(j, k_frame, self.outgoing[j].to_values().0);
        }
        self.net
            .run_events(t)
            .map_err(|e| invalid("link.restarts", format!("t = {t} s"), e.to_string()))?;
        self.net.send_frame(&self.outgoing, t);
        Ok(())
    }

    /// The row at `t` of every recorded robot.
    pub(super) fn record(&mut self, t: f64) {
        self.t_rec.push(t);
        let plan = &self.plan;
        for &i in &plan.recorded {
            let (st, last_rd, gains) = plan.state_of(i, &self.leader, &self.packs);
            let reference = plan.held_reference(i, &self.held, &self.offsets, t);
            let (_, c) = closed_loop_derivative(
                &gains,
                st.position,
                st.heading.vector(),
                st.xi,
                &reference,
                last_rd,
                plan.drive.as_ref(),
            );
            let p_ref = plan.true_reference(i, &self.pos, &self.offsets, t);
            let e = (st.position - p_ref).norm();
            self.series[i].push(&st, c.twist.linear_mps, c.twist.angular_radps, e, p_ref);
        }
    }

    /// With realism, what a robot applied during the step is what its row records.
    pub(super) fn record_applied(&mut self) {
        for &i in &self.plan.recorded {
            let Some(a) = self.realism_of(i).map(|m| m.last_applied()) else {
                continue;
            };
            let row = &mut self.series[i];
            if let (Some(nu), Some(om)) = (row.nu_mps.last_mut(), row.omega_radps.last_mut()) {
                (*nu, *om) = (a.linear_mps, a.angular_radps);
            }
        }
    }

    /// With `[safety]`: every robot's point ahead and the grid over them at the current
    /// step's start (the leader's heading `leader_r`), and, when `measure`, the closest pair
    /// measured (`counts`: the instant stands for a step), on `pool` when given.
    pub(super) fn look_around(
        &mut self,
        t: f64,
        counts: bool,
        pool: Option<&rayon::ThreadPool>,
        measure: bool,
        leader_r: Vec2,
    ) {
        let Some(sp) = self.plan.safety else { return };
        let l = sp.params.look_ahead_m;
        let (packs, slot_of, pos) = (&self.packs, &self.plan.slot_of, &self.pos);
        let point = |(i, a): (usize, &mut Vec2)| {
            let r = match slot_of[i] {
                Some(s) => {
                    let p = &packs[s.pack];
                    Vec2::new(p.rx[s.lane], p.ry[s.lane])
                }
                None => leader_r,
            };
            *a = point_ahead(pos[i], r, l);
        };
        per_robot(pool, &mut self.ahead, point);
        let (grid, ahead, pos) = (&mut self.grid, &self.ahead, &self.pos);
        let parallel = pool.is_some();
        let mut work = || {
            grid.rebuild(ahead, parallel);
            let view = safety_view(
                self.plan.safety,
                grid,
                ahead,
                self.plan.leader_i,
                Vec2::ZERO,
            );
            if let (Some(m), Some(v), true) = (self.meter.as_mut(), view, measure) {
                m.measure(&v, pos, t, counts, parallel);
            }
        };
        match pool {
            Some(pool) => pool.install(work),
            None => work(),
        }
    }

    /// The leader through `len` steps, its path kept (with `[safety]`, its point ahead,
    /// heading and the velocity of its point ahead too).
    pub(super) fn step_leader(&mut self, len: usize) {
        self.leader_path.clear();
        self.blocks.leader.clear();
        let safety = safety_view(
            self.plan.safety,
            &self.grid,
            &self.ahead,
            self.plan.leader_i,
            Vec2::ZERO,
        );
        for s in 0..len {
            let k = self.step + s;
            let ts = k as f64 * self.plan.dt;
            let (position, heading) = (
                self.leader.state.position,
                self.leader.state.heading.vector(),
            );
            self.leader_path.push(position);
            self.leader.step(
                &self.plan,
                &self.held,
                &self.offsets,
                ts,
                k as u64,
                safety.as_ref(),
                &mut self.scratch,
            );
            // What the followers read of the leader's motion over the step.
            if let Some(sp) = self.plan.safety {
                let la = sp.params.look_ahead_m;
                let steps = &mut self.blocks.leader;
                steps.ahead.push(point_ahead(position, heading, la));
                steps.heading.push(heading);
                self.leader_velocity = ahead_velocity(heading, self.leader.applied, la);
                steps.velocity.push(self.leader_velocity);
            }
        }
    }

    /// The follower packs through `len` steps from `t`, in parallel for large fleets.
    pub(super) fn step_packs(&mut self, pool: &rayon::ThreadPool, t: f64, len: usize) {
        let plan = &self.plan;
        let work = PackStep {
            plan,
            held: &self.held,
            offsets: &self.offsets,
            pos: &self.pos,
            t,
            step: self.step,
            block: Block {
                steps: len,
                first_step: self.step,
                dt: plan.dt,
                settle_s: plan.settle,
                truth: if plan.blocked {
                    TrueReference::LeaderPath {
                        path: &self.leader_path,
                        leader_offset: self.offsets[plan.leader_i].position,
                    }
                } else {
                    TrueReference::PerLane
                },
                drive: plan.drive.as_ref(),
                energy_drive: &plan.energy_drive,
            },
            safety: safety_view(
                plan.safety,
                &self.grid,
                &self.ahead,
                plan.leader_i,
                self.leader_velocity,
            ),
        };
        if let (Some(sf), FollowerPath::Packs) = (&work.safety, plan.path) {
            let tasks = self.packs.len().div_ceil(PACKS_PER_TASK);
            self.pack_neighbours
                .resize_with(tasks, PackNeighbours::default);
            let advance = |((ps, ls), nb): ((&mut [Pack], &[LaneRobots]), &mut PackNeighbours)| {
                for (p, lanes) in ps.iter_mut().zip(ls) {
                    work.advance_safe(p, lanes, sf, nb);
                }
            };
            let (packs, scratch) = (&mut self.packs, &mut self.pack_neighbours);
            if plan.parallel {
                pool.install(|| {
                    packs
                        .par_chunks_mut(PACKS_PER_TASK)
                        .zip(plan.lane_robot.par_chunks(PACKS_PER_TASK))
                        .zip(scratch.par_iter_mut())
                        .for_each(advance)
                });
            } else {
                packs
                    .chunks_mut(PACKS_PER_TASK)
                    .zip(plan.lane_robot.chunks(PACKS_PER_TASK))
                    .zip(scratch.iter_mut())
                    .for_each(advance);
            }
            return;
        }
        type Item<'x> = (
            ((&'x mut Pack, &'x LaneRobots), &'x mut Vec<RealismState>),
            &'x mut Option<Box<RealismPack>>,
        );
        let advance = |scratch: &mut Vec<Neighbour>, (((p, lanes), models), rp): Item<'_>| {
            work.advance(p, lanes, models, rp.as_deref_mut(), scratch)
        };
        if plan.parallel {
            pool.install(|| {
                self.packs
                    .par_iter_mut()
                    .zip(plan.lane_robot.par_iter())
                    .zip(self.realism_lanes.par_iter_mut())
                    .zip(self.realism_packs.par_iter_mut())
                    .with_min_len(PACKS_PER_TASK)
                    .for_each_init(Vec::new, advance)
            });
        } else {
            let scratch = &mut self.scratch;
            self.packs
                .iter_mut()
                .zip(plan.lane_robot.iter())
                .zip(self.realism_lanes.iter_mut())
                .zip(self.realism_packs.iter_mut())
                .for_each(|x| advance(scratch, x));
        }
    }

    /// Every follower's true position from its pack (every robot in a pack is a
    /// follower), on `pool` when given.
    pub(super) fn follower_positions(&mut self, pool: Option<&rayon::ThreadPool>) {
        let (packs, slot_of) = (&self.packs, &self.plan.slot_of);
        let take = |(i, p): (usize, &mut Vec2)| {
            if let Some(s) = slot_of[i] {
                *p = packs[s.pack].position(s.lane);
            }
        };
        per_robot(pool, &mut self.pos, take);
    }
}

/// `f(i, &mut item)` for every robot's item, on `pool` in tasks of [`ROBOTS_PER_TASK`] when
/// given (each call writes only its own item, so the result is the same).
pub(super) fn per_robot<T: Send>(
    pool: Option<&rayon::ThreadPool>,
    items: &mut [T],
    f: impl Fn((usize, &mut T)) + Send + Sync,
) {
    match pool {
        Some(pool) => pool.install(|| {
            items
                .par_iter_mut()
                .enumerate()
                .with_min_len(ROBOTS_PER_TASK)
                .for_each(f)
        }),
        None => items.iter_mut().enumerate().for_each(f),
    }
}
