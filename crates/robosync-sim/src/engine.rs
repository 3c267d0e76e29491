//! The closed-loop simulation of a leader–follower network.
//!
//! Timing model: every robot's plant and controller are integrated together with classical
//! RK4 at `step_s`. Every `link.period_s` each robot that somebody listens to broadcasts its
//! position `p`, velocity `ν r` and (used in feed-forward mode) `ξ̇`, sampled at that instant;
//! each receiver holds the last frame it accepted until the next one (zero-order hold).
//! All robots step from the same held values, so the result does not depend on the order in
//! which robots are visited.
//!
//! Data layout: the leader runs on the scalar path ([`rk4_step`] against the desired
//! trajectory); the followers live in structure-of-arrays packs of [`LANES`] robots
//! ([`crate::kernel`]) whose RK4 step is the same arithmetic, lane by lane, so a two-robot
//! run and a fleet of a million go through one code path. When nothing a follower uses can
//! change between frames (ideal channel, fixed formation, every follower listening to the
//! leader only) each pack integrates a whole block of steps at once, in cache; otherwise one
//! step at a time. Nothing is allocated inside the step loop except the time series rows.
//!
//! With `[realism]` on, each robot instead steps, on the scalar path, through [`crate::realism`] (a sampled-data
//! controller on the pose it measures, actuator delay, limits, exact unicycle arc, drifting
//! odometry) and broadcasts the pose it measures. Either way every robot's
//! `energy_rad2_per_s` sums `(ω_L² + ω_R²)·step_s` of the command applied in each step.
//!
//! Metrics use true states: the leader's error is `‖p_ℓ(t) − p_d(t)‖`; a follower's is
//! `‖p_i(t) − p_ref,i(t)‖` with `p_ref,i` built from the *current true* states of the robots
//! it listens to, not from its received copies.

use crate::kernel::{self, Block, Pack, TrueReference, LANES};
use crate::network::SimNetwork;
use crate::realism::{RealismParams, RealismState};
use rayon::prelude::*;
use robosync_core::controller::{
    closed_loop_derivative, control, rk4_step, Reference, TrackingState,
};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::trajectory::Trajectory;
use robosync_core::{ControlMode, Gains, Heading, Vec2};
use robosync_link::LeaderState;
use robosync_records::{
    wheel_energy, ErrorAccumulator, Events, MemoryUse, RobotMetrics, RobotSeries, RunOutput,
    Timeseries,
};
use robosync_scenario::{FormationMotion, Scenario, ScenarioError};

/// What a robot broadcasts in a frame.
#[derive(Clone, Copy, Debug, Default)]
struct Broadcast {
    position: Vec2,
    velocity: Vec2,
    acceleration: Vec2,
}

impl Broadcast {
    fn from_state(s: &LeaderState) -> Self {
        Broadcast {
            position: Vec2::from(s.position),
            velocity: Vec2::from(s.velocity),
            acceleration: s.acceleration.map(Vec2::from).unwrap_or(Vec2::ZERO),
        }
    }

    fn as_reference(&self) -> Reference {
        Reference {
            position: self.position,
            velocity: self.velocity,
            acceleration: self.acceleration,
        }
    }
}

/// The leader: one robot on the scalar path (its reference moves within a step).
struct Leader {
    state: TrackingState,
    last_rd: Heading,
    gains: Gains,
    err: ErrorAccumulator,
    energy: f64,
    events: Events,
    /// The `[realism]` model of the leader, when it is on.
    realism: Option<RealismState>,
}

/// How to run a scenario (not part of the scenario: it does not change the results).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// Worker threads for the followers (`None`: one per core). The results are
    /// bit-identical whatever the count: every follower's step reads only its own state, the
    /// reference built from its held frames and positions taken before the step.
    pub threads: Option<usize>,
}

/// Below this many followers the packs run on the calling thread (the same code).
const PARALLEL_MIN_ROBOTS: usize = 512;

/// Packs per parallel task.
const PACKS_PER_TASK: usize = 32;

/// Longest block of steps between two looks at the network, the recorder and the progress.
const MAX_BLOCK_STEPS: usize = 1024;

/// Runs a validated scenario on one thread per core. `progress(done, total)` is called every
/// few thousand steps and at the end (use `|_, _| {}` for none).
pub fn run(
    scenario: &Scenario,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, ScenarioError> {
    run_with(scenario, &RunOptions::default(), progress)
}

/// [`run`] with explicit [`RunOptions`].
pub fn run_with(
    scenario: &Scenario,
    options: &RunOptions,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, ScenarioError> {
    scenario.validate()?;
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(t) = options.threads {
        builder = builder.num_threads(t.max(1));
    }
    let pool = builder.build().map_err(|e| {
        ScenarioError::Invalid(vec![robosync_scenario::FieldError {
            field: "threads".into(),
            value: format!("{:?}", options.threads),
            allowed: format!("a thread count the system can start: {e}"),
        }])
    })?;
    run_in_pool(scenario, &pool, progress)
}

/// Where follower `i` (a scenario index) lives: pack and lane.
#[derive(Clone, Copy, Debug)]
struct Slot {
    pack: usize,
    lane: usize,
}

fn run_in_pool(
    scenario: &Scenario,
    pool: &rayon::ThreadPool,
    mut progress: impl FnMut(u64, u64),
) -> Result<RunOutput, ScenarioError> {
    let graph = scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))?;
    let n = scenario.robots.len();
    let leader_i = scenario.leader_index();
    let dt = scenario.step_s;
    let n_steps = scenario.step_count();
    let per_frame = scenario.steps_per_frame();
    let per_record = scenario.steps_per_record();
    let ff = scenario.follower.mode == ControlMode::Feedforward;
    let drive = scenario
        .robot_model
        .max_wheel_speed_radps
        .map(|_| scenario.robot_model.drive());
    let energy_drive = scenario.robot_model.drive();
    let traj = scenario.trajectory;
    let settle = scenario.metrics.settle_s;
    let records = n_steps / per_record + 1;
    // With `[realism]` every robot is a sampled-data system (crate::realism) stepped on the
    // scalar path; otherwise followers go through the vector kernel.
    let realism = RealismParams::of(scenario);
    let realism_state = |i: usize, s: &TrackingState| {
        realism.map(|p| RealismState::new(p, s, i, scenario.channel.seed))
    };
    // Formation offsets δ_i(t) with their derivatives; recomputed every step when the
    // formation moves (`formation.spin_radps`, `formation.growth_per_s`).
    let base_offsets: Vec<Vec2> = scenario
        .robots
        .iter()
        .map(|r| Vec2::from(r.offset_m))
        .collect();
    let motion = scenario.formation;
    let mut offsets: Vec<Offset> = vec![Offset::default(); n];
    formation_offsets(&base_offsets, &motion, 0.0, &mut offsets);

    // Followers in scenario order, packed LANES at a time.
    let followers: Vec<usize> = (0..n).filter(|&i| i != leader_i).collect();
    let mut slot_of: Vec<Option<Slot>> = vec![None; n];
    let mut packs: Vec<Pack> = vec![Pack::default(); followers.len().div_ceil(LANES)];
    for (k, &i) in followers.iter().enumerate() {
        let r = &scenario.robots[i];
        let xi = Vec2::from(r.xi0_mps);
        let slot = Slot {
            pack: k / LANES,
            lane: k % LANES,
        };
        packs[slot.pack].set_robot(
            slot.lane,
            &TrackingState {
                position: Vec2::new(r.x_m, r.y_m),
                heading: Heading::from_angle(r.theta_rad),
                xi,
            },
            Heading::from_vector(xi).unwrap_or_default(),
            &scenario.gains_of(i),
        );
        slot_of[i] = Some(slot);
    }
    // Which scenario index each lane holds (None: padding).
    let mut lane_robot: Vec<[Option<usize>; LANES]> = vec![[None; LANES]; packs.len()];
    for (k, &i) in followers.iter().enumerate() {
        lane_robot[k / LANES][k % LANES] = Some(i);
    }
    // The realism models of the followers, per pack and lane (empty when it is off).
    let mut realism_lanes: Vec<Vec<RealismState>> = vec![Vec::new(); packs.len()];
    for (k, &i) in followers.iter().enumerate() {
        if let Some(rs) = realism_state(i, &packs[k / LANES].state(k % LANES)) {
            realism_lanes[k / LANES].push(rs);
        }
    }
    let mut leader = {
        let r = &scenario.robots[leader_i];
        let xi = Vec2::from(r.xi0_mps);
        let state = TrackingState {
            position: Vec2::new(r.x_m, r.y_m),
            heading: Heading::from_angle(r.theta_rad),
            xi,
        };
        Leader {
            realism: realism_state(leader_i, &state),
            state,
            last_rd: Heading::from_vector(xi).unwrap_or_default(),
            gains: scenario.gains_of(leader_i),
            err: ErrorAccumulator::default(),
            energy: 0.0,
            events: Events::default(),
        }
    };

    // Incoming edge `slot` of robot i is entry `held_base[i] + slot`.
    let mut held_base = Vec::with_capacity(n + 1);
    held_base.push(0usize);
    for i in 0..n {
        held_base.push(held_base[i] + graph.in_degree(i));
    }

    // Time series: the leader and the first `recorded_followers` followers.
    let recorded: Vec<usize> = std::iter::once(leader_i)
        .chain(
            followers
                .iter()
                .copied()
                .take(scenario.output.recorded_followers),
        )
        .collect();
    let mut series: Vec<RobotSeries> = (0..n).map(|_| RobotSeries::default()).collect();
    for &i in &recorded {
        series[i].reserve(records);
    }

    let senders: Vec<usize> = (0..n).filter(|&j| graph.out_degree(j) > 0).collect();
    let mut outgoing = vec![
        LeaderState {
            position: [0.0; 2],
            velocity: [0.0; 2],
            acceleration: None
        };
        n
    ];
    let mut t_rec: Vec<f64> = Vec::with_capacity(records);
    let mut net = SimNetwork::new(scenario, &graph).map_err(|e| {
        ScenarioError::Invalid(vec![robosync_scenario::FieldError {
            field: "link".into(),
            value: format!("{:?}", scenario.link.cipher),
            allowed: e.to_string(),
        }])
    })?;
    // The last frame each link accepted, one copy per link (a broadcast link serves all its
    // listeners with one), and which link each incoming edge hears.
    let mut held: Vec<Broadcast> = vec![Broadcast::default(); net.len()];
    let mut held_link: Vec<u32> = vec![0; held_base[n]];
    for e in 0..net.len() {
        for &(i, slot) in net.destinations(e) {
            held_link[held_base[i] + slot] = e as u32;
        }
    }

    // Blocks of several steps are exact when nothing a follower uses changes inside them:
    // frames arrive only when they are sent (ideal channel), the offsets are fixed, and every
    // follower listens to the leader alone (so its metric needs only the leader's path).
    let ideal = scenario.channel.params() == robosync_link::ChannelParams::IDEAL;
    let star_like = followers
        .iter()
        .all(|&i| graph.in_neighbors(i) == [leader_i]);
    let blocked = ideal && !motion.is_moving() && star_like && realism.is_none();
    if blocked {
        for &i in &followers {
            if let Some(s) = slot_of[i] {
                packs[s.pack].set_true(s.lane, offsets[i].position);
            }
        }
    }

    // The reference robot i tracks from its held copies — constant over a step for followers.
    let held_reference = |i: usize, held: &[Broadcast], off: &[Offset], t: f64| -> Reference {
        if i == leader_i {
            return Reference::from(traj.sample(t));
        }
        let base = held_base[i];
        let r = neighbor_reference(
            &graph,
            i,
            |k, _| held[held_link[base + k] as usize].as_reference(),
            |j| off[j],
        )
        .unwrap_or_default();
        Reference {
            acceleration: if ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    };
    // The position reference from the true current positions `pos`, for metrics.
    let true_reference = |i: usize, pos: &[Vec2], off: &[Offset], t: f64| -> Vec2 {
        if i == leader_i {
            return traj.sample(t).position;
        }
        neighbor_reference(
            &graph,
            i,
            |_, j| Reference {
                position: pos[j],
                ..Default::default()
            },
            |j| off[j],
        )
        .map(|r| r.position)
        .unwrap_or(pos[i])
    };
    let state_of = |i: usize, leader: &Leader, packs: &[Pack]| -> (TrackingState, Heading, Gains) {
        match slot_of[i] {
            Some(s) => {
                let p = &packs[s.pack];
                (p.state(s.lane), p.last_rd(s.lane), p.gains(s.lane))
            }
            None => (leader.state, leader.last_rd, leader.gains),
        }
    };

    let parallel = followers.len() >= PARALLEL_MIN_ROBOTS;
    // True positions at the start of the current step (every robot when not blocked; the
    // leader's entry is what blocked followers' metrics read).
    let mut pos: Vec<Vec2> = (0..n)
        .map(|i| state_of(i, &leader, &packs).0.position)
        .collect();
    let mut leader_path: Vec<Vec2> = Vec::with_capacity(MAX_BLOCK_STEPS);
    let mut step = 0usize;
    let mut last_progress = 0usize;
    while step < n_steps {
        let t = step as f64 * dt;
        if motion.is_moving() && step > 0 {
            formation_offsets(&base_offsets, &motion, t, &mut offsets);
        }
        if step % per_frame == 0 {
            let k_frame = (step / per_frame) as u64;
            // Every sender samples its state (ξ̇ from the references in force before this
            // frame arrives) and seals it on each of its links.
            for &j in &senders {
                let (true_st, last_rd, gains) = state_of(j, &leader, &packs);
                // With realism a robot sends the pose it measures, not the true one.
                let st = match realism_at(slot_of[j], &leader, &realism_lanes) {
                    Some(rs) => rs.measured(&true_st, step as u64),
                    None => true_st,
                };
                let reference = held_reference(j, &held, &offsets, t);
                let c = control(
                    &gains,
                    st.position,
                    st.heading.vector(),
                    st.xi,
                    &reference,
                    last_rd,
                );
                let velocity = st.heading.vector() * c.twist.linear_mps;
                outgoing[j] = LeaderState {
                    position: st.position.to_array(),
                    velocity: velocity.to_array(),
                    acceleration: ff.then(|| c.xi_dot.to_array()),
                };
                net.record_plain(j, k_frame, outgoing[j].to_values().0);
            }
            net.run_events(t).map_err(|e| {
                ScenarioError::Invalid(vec![robosync_scenario::FieldError {
                    field: "link.restarts".into(),
                    value: format!("t = {t} s"),
                    allowed: e.to_string(),
                }])
            })?;
            net.send_frame(&outgoing, t);
        }
        // Every receiver opens what has arrived by now and holds the last state it accepted.
        net.receive_links(t, |e, s| held[e] = Broadcast::from_state(s));
        if step % per_record == 0 {
            t_rec.push(t);
            for &i in &recorded {
                let (st, last_rd, gains) = state_of(i, &leader, &packs);
                let reference = held_reference(i, &held, &offsets, t);
                let (_, c) = closed_loop_derivative(
                    &gains,
                    st.position,
                    st.heading.vector(),
                    st.xi,
                    &reference,
                    last_rd,
                    drive.as_ref(),
                );
                let p_ref = true_reference(i, &pos, &offsets, t);
                let e = (st.position - p_ref).norm();
                series[i].push(&st, c.twist.linear_mps, c.twist.angular_radps, e, p_ref);
            }
        }
        // The block: up to the next frame, record or progress report.
        let len = if blocked {
            let next = |every: usize| (step / every + 1) * every;
            next(per_frame)
                .min(next(per_record))
                .min(step + MAX_BLOCK_STEPS)
                .min(n_steps)
                - step
        } else {
            1
        };
        // The leader first: its path over the block is what blocked followers' metrics use.
        leader_path.clear();
        for s in 0..len {
            let ts = (step + s) as f64 * dt;
            let p = leader.state.position;
            leader_path.push(p);
            let e2 = (p - traj.sample(ts).position).norm_sq();
            leader.err.push_sq(e2, ts >= settle);
            if let Some(rs) = leader.realism.as_mut() {
                let reference = held_reference(leader_i, &held, &offsets, ts);
                let out = rs.step(
                    &leader.gains,
                    &reference,
                    &leader.state,
                    leader.last_rd,
                    dt,
                    (step + s) as u64,
                );
                leader.energy += wheel_energy(&energy_drive, out.applied, dt);
                leader.events.singular_steps += u64::from(out.command.singular);
                leader.events.wheel_limited_steps += u64::from(out.wheel_limited);
                leader.state = out.state;
                leader.last_rd = out.last_rd;
                continue;
            }
            let out = rk4_step(
                &leader.gains,
                &leader.state,
                dt,
                |tau| held_reference(leader_i, &held, &offsets, ts + tau),
                leader.last_rd,
                drive.as_ref(),
            );
            leader.energy += wheel_energy(&energy_drive, out.command.twist, dt);
            leader.events.singular_steps += u64::from(out.singular);
            leader.events.wheel_limited_steps += u64::from(out.wheel_limited);
            leader.state = out.state;
            leader.last_rd = out.last_rd;
        }
        let block = Block {
            steps: len,
            first_step: step,
            dt,
            settle_s: settle,
            truth: if blocked {
                TrueReference::LeaderPath {
                    path: &leader_path,
                    leader_offset: offsets[leader_i].position,
                }
            } else {
                TrueReference::PerLane
            },
            drive: drive.as_ref(),
            energy_drive: &energy_drive,
        };
        let advance_pack = |((p, lanes), models): (
            (&mut Pack, &[Option<usize>; LANES]),
            &mut Vec<RealismState>,
        )| {
            for (l, i) in lanes.iter().enumerate() {
                let Some(i) = *i else { continue };
                let reference = held_reference(i, &held, &offsets, t);
                p.set_reference(l, &reference);
                if !blocked {
                    p.set_true(l, true_reference(i, &pos, &offsets, t));
                }
                if let Some(rs) = models.get_mut(l) {
                    // The sampled-data model instead of the kernel (never blocked: one step).
                    let e2 = (p.position(l) - Vec2::new(p.true_x[l], p.true_y[l])).norm_sq();
                    p.push_error(l, e2, t >= settle);
                    let out = rs.step(
                        &p.gains(l),
                        &reference,
                        &p.state(l),
                        p.last_rd(l),
                        dt,
                        step as u64,
                    );
                    p.set_state(l, &out.state, out.last_rd);
                    p.energy[l] += wheel_energy(&energy_drive, out.applied, dt);
                    p.singular_steps[l] += u32::from(out.command.singular);
                    p.limited_steps[l] += u32::from(out.wheel_limited);
                }
            }
            if models.is_empty() {
                kernel::advance(p, &block);
            }
        };
        if parallel {
            pool.install(|| {
                packs
                    .par_iter_mut()
                    .zip(lane_robot.par_iter())
                    .zip(realism_lanes.par_iter_mut())
                    .with_min_len(PACKS_PER_TASK)
                    .for_each(advance_pack)
            });
        } else {
            packs
                .iter_mut()
                .zip(lane_robot.iter())
                .zip(realism_lanes.iter_mut())
                .for_each(advance_pack);
        }
        // With realism, what a robot applied during the step is what its row records.
        if realism.is_some() && step % per_record == 0 {
            for &i in &recorded {
                let Some(rs) = realism_at(slot_of[i], &leader, &realism_lanes) else {
                    continue;
                };
                let a = rs.last_applied();
                let row = &mut series[i];
                if let (Some(nu), Some(om)) = (row.nu_mps.last_mut(), row.omega_radps.last_mut()) {
                    (*nu, *om) = (a.linear_mps, a.angular_radps);
                }
            }
        }
        step += len;
        pos[leader_i] = leader.state.position;
        if !blocked {
            for &i in &followers {
                if let Some(s) = slot_of[i] {
                    pos[i] = packs[s.pack].position(s.lane);
                }
            }
        }
        if step - last_progress >= 4096 {
            last_progress = step;
            progress(step as u64, n_steps as u64);
        }
    }
    // The error at the final instant.
    let t_end = n_steps as f64 * dt;
    formation_offsets(&base_offsets, &motion, t_end, &mut offsets);
    for &i in &followers {
        if let Some(s) = slot_of[i] {
            pos[i] = packs[s.pack].position(s.lane);
        }
    }
    let settled_end = t_end >= settle;
    leader.err.push_sq(
        (pos[leader_i] - traj.sample(t_end).position).norm_sq(),
        settled_end,
    );
    let count = n_steps as u64 + 1;
    let mut events = leader.events;
    let mut metrics = Vec::with_capacity(n);
    for (i, cfg) in scenario.robots.iter().enumerate() {
        let (err, energy) = match slot_of[i] {
            None => (leader.err.finish(), leader.energy),
            Some(s) => {
                let p = &mut packs[s.pack];
                let l = s.lane;
                let e2 = (pos[i] - true_reference(i, &pos, &offsets, t_end)).norm_sq();
                p.push_error(l, e2, settled_end);
                events.singular_steps += u64::from(p.singular_steps[l]);
                events.wheel_limited_steps += u64::from(p.limited_steps[l]);
                let acc = ErrorAccumulator::from_parts(
                    p.sum_sq[l],
                    count,
                    p.max_sq[l],
                    p.max_settled_sq[l],
                    p.last_sq[l],
                );
                (acc.finish(), p.energy[l])
            }
        };
        metrics.push(RobotMetrics {
            id: cfg.id.clone(),
            role: cfg.role,
            errors: err,
            energy_rad2_per_s: energy,
        });
    }
    progress(n_steps as u64, n_steps as u64);
    net.finish();
    let memory = MemoryUse {
        state_bytes: (packs.len() * std::mem::size_of::<Pack>()
            + lane_robot.len() * std::mem::size_of::<[Option<usize>; LANES]>()
            + slot_of.len() * std::mem::size_of::<Option<Slot>>()
            + held.len() * std::mem::size_of::<Broadcast>()
            + held_base.len() * std::mem::size_of::<usize>()
            + held_link.len() * std::mem::size_of::<u32>()
            + pos.len() * std::mem::size_of::<Vec2>()
            + offsets.len() * std::mem::size_of::<Offset>() * 2
            + outgoing.len() * std::mem::size_of::<LeaderState>()) as u64,
        series_bytes: series.iter().map(RobotSeries::heap_bytes).sum::<usize>() as u64,
        robots: n as u64,
    };
    let realism_reports = if realism.is_some() {
        (0..n)
            .filter_map(|i| {
                realism_at(slot_of[i], &leader, &realism_lanes).map(RealismState::report)
            })
            .collect()
    } else {
        Vec::new()
    };
    let timeseries = Timeseries {
        t_s: t_rec,
        robots: series,
    };
    Ok(RunOutput {
        metrics,
        timeseries,
        events,
        link: net.stats,
        cipher_trace: net.trace,
        realism: realism_reports,
        steps: n_steps as u64,
        memory,
    })
}

/// The realism model of the robot in `slot` (the leader's when `None`).
fn realism_at<'a>(
    slot: Option<Slot>,
    leader: &'a Leader,
    lanes: &'a [Vec<RealismState>],
) -> Option<&'a RealismState> {
    match slot {
        Some(s) => lanes[s.pack].get(s.lane),
        None => leader.realism.as_ref(),
    }
}

/// δ_i(t) = (1 + g t) R(Ω t) δ_i(0) with its first two derivatives, for every robot
/// (the rotation and scale are shared, so they are computed once).
fn formation_offsets(base: &[Vec2], m: &FormationMotion, t: f64, out: &mut [Offset]) {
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
