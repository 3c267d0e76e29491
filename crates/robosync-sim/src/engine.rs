//! The closed-loop simulation of a leader–follower network.
//!
//! Timing model: every robot's plant and controller are integrated together with classical
//! RK4 at `step_s`. Every `link.period_s` each robot that somebody listens to broadcasts its
//! position `p`, velocity `ν r` and (used in feed-forward mode) `ξ̇`, sampled at that instant;
//! each receiver holds the last frame it accepted until the next one (zero-order hold).
//! All robots step from the same held values, so the result does not depend on the order in
//! which robots are visited.
//!
//! With `[realism]` on, each robot instead steps through [`crate::realism`] (a sampled-data
//! controller on the pose it measures, actuator delay, limits, exact unicycle arc, drifting
//! odometry) and broadcasts the pose it measures. Either way every robot's
//! `energy_rad2_per_s` sums `(ω_L² + ω_R²)·step_s` of the command applied in each step.
//!
//! Metrics use true states: the leader's error is `‖p_ℓ(t) − p_d(t)‖`; a follower's is
//! `‖p_i(t) − p_ref,i(t)‖` with `p_ref,i` built from the *current true* states of the robots
//! it listens to, not from its received copies.

use crate::link::{CipherTrace, LinkStats, SimNetwork};
use crate::metrics::{energy_increment, ErrorAccumulator, ErrorMetrics};
use crate::realism::{RealismParams, RealismReport, RealismState};
use crate::scenario::{FormationMotion, Role, Scenario, ScenarioError};
use rayon::prelude::*;
use robosync_core::controller::{control, rk4_step, Reference, TrackingState};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::graph::Digraph;
use robosync_core::trajectory::Trajectory;
use robosync_core::{ControlMode, DiffDrive, Gains, Heading, Twist, Vec2, WheelSpeeds};
use robosync_link::LeaderState;
use serde::Serialize;

/// Recorded signals of one robot, one entry per recorded instant.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RobotSeries {
    /// x, m.
    pub x_m: Vec<f64>,
    /// y, m.
    pub y_m: Vec<f64>,
    /// Heading θ, rad, in (−π, π].
    pub theta_rad: Vec<f64>,
    /// Forward speed ν, m/s.
    pub nu_mps: Vec<f64>,
    /// Turn rate ω, rad/s.
    pub omega_radps: Vec<f64>,
    /// ξ₁, m/s.
    pub xi_x_mps: Vec<f64>,
    /// ξ₂, m/s.
    pub xi_y_mps: Vec<f64>,
    /// Tracking (leader) or synchronisation (follower) error, m.
    pub error_m: Vec<f64>,
    /// The reference position this robot tracks (true-state version), x, m.
    pub ref_x_m: Vec<f64>,
    /// The reference position, y, m.
    pub ref_y_m: Vec<f64>,
}

impl RobotSeries {
    /// The wheel speeds of the recorded commands (ν, ω), through `drive` (erratum E1).
    pub fn wheel_speeds<'a>(
        &'a self,
        drive: &'a DiffDrive,
    ) -> impl Iterator<Item = WheelSpeeds> + 'a {
        self.nu_mps
            .iter()
            .zip(&self.omega_radps)
            .map(|(&linear_mps, &angular_radps)| {
                drive.wheels_from_twist(Twist {
                    linear_mps,
                    angular_radps,
                })
            })
    }

    fn reserve(&mut self, n: usize) {
        for v in [
            &mut self.x_m,
            &mut self.y_m,
            &mut self.theta_rad,
            &mut self.nu_mps,
            &mut self.omega_radps,
            &mut self.xi_x_mps,
            &mut self.xi_y_mps,
            &mut self.error_m,
            &mut self.ref_x_m,
            &mut self.ref_y_m,
        ] {
            v.reserve_exact(n);
        }
    }

    fn push(&mut self, st: &TrackingState, nu: f64, omega: f64, error: f64, p_ref: Vec2) {
        self.x_m.push(st.position.x);
        self.y_m.push(st.position.y);
        self.theta_rad.push(st.heading.angle());
        self.nu_mps.push(nu);
        self.omega_radps.push(omega);
        self.xi_x_mps.push(st.xi.x);
        self.xi_y_mps.push(st.xi.y);
        self.error_m.push(error);
        self.ref_x_m.push(p_ref.x);
        self.ref_y_m.push(p_ref.y);
    }
}

/// Everything recorded during a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timeseries {
    /// Recorded instants, s.
    pub t_s: Vec<f64>,
    /// One series per robot, in scenario order.
    pub robots: Vec<RobotSeries>,
}

/// Counters of exceptional events.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Events {
    /// Steps in which some stage met ‖ξ‖ ≈ 0 and held the desired heading.
    pub singular_steps: u64,
    /// Steps in which the wheel-speed limit scaled a command down.
    pub wheel_limited_steps: u64,
}

/// Metrics of one robot.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotMetrics {
    /// Robot id.
    pub id: String,
    /// Leader or follower.
    pub role: Role,
    /// Error statistics.
    #[serde(flatten)]
    pub errors: ErrorMetrics,
    /// Drive-energy proxy Σ (ω_L² + ω_R²)·step_s over the integration steps, rad²/s, with
    /// (ω_L, ω_R) = `robot_model.drive().wheels_from_twist(command)` and `command` the twist
    /// applied during the step: the RK4 step's command at its start (after the wheel limit),
    /// or with `[realism]` the command the realism model applies. Compares gain choices; it
    /// is not a battery model.
    pub energy_rad2_per_s: f64,
}

/// The result of [`run`].
#[derive(Clone, Debug, Serialize)]
pub struct RunOutput {
    /// Per-robot metrics in scenario order.
    pub metrics: Vec<RobotMetrics>,
    /// Recorded signals.
    pub timeseries: Timeseries,
    /// Exceptional events.
    pub events: Events,
    /// Link statistics.
    pub link: LinkStats,
    /// The leader's x plain, encrypted, decrypted and with a wrong key, per frame.
    pub cipher_trace: CipherTrace,
    /// Per robot in scenario order, what the `[realism]` model saw (empty when it is off).
    pub realism: Vec<RealismReport>,
    /// Integration steps taken.
    pub steps: u64,
}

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

struct Robot {
    state: TrackingState,
    last_rd: Heading,
    gains: Gains,
    /// One held copy per incoming edge, in `in_neighbors` order.
    held: Vec<Broadcast>,
    err: ErrorAccumulator,
    series: RobotSeries,
    events: Events,
    /// Σ (ω_L² + ω_R²)·dt so far (`RobotMetrics::energy_rad2_per_s`).
    energy: f64,
    /// The realism model of this robot, when `[realism]` is on.
    realism: Option<RealismState>,
}

/// How to run a scenario (not part of the scenario: it does not change the results).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// Worker threads for the robot loop (`None`: one per core). The results are
    /// bit-identical whatever the count: every robot's step reads only its own state, its
    /// held frames and a snapshot of positions taken before the step.
    pub threads: Option<usize>,
}

/// Below this many robots the robot loop runs on the calling thread (the same code).
const PARALLEL_MIN_ROBOTS: usize = 512;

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
        ScenarioError::Invalid(vec![crate::scenario::FieldError {
            field: "threads".into(),
            value: format!("{:?}", options.threads),
            allowed: format!("a thread count the system can start: {e}"),
        }])
    })?;
    run_in_pool(scenario, &pool, progress)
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
    let leader = scenario.leader_index();
    let dt = scenario.step_s;
    let n_steps = scenario.step_count();
    let per_frame = scenario.steps_per_frame();
    let per_record = scenario.steps_per_record();
    let ff = scenario.follower.mode == ControlMode::Feedforward;
    let drive = scenario
        .robot_model
        .max_wheel_speed_radps
        .map(|_| scenario.robot_model.drive());
    let traj = scenario.trajectory;
    let settle = scenario.metrics.settle_s;
    // The wheel conversion of the energy proxy (independent of the wheel limit).
    let wheels_of = scenario.robot_model.drive();
    let realism = RealismParams::of(scenario);
    let records = n_steps / per_record + 1;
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

    let mut robots: Vec<Robot> = scenario
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let xi = Vec2::from(r.xi0_mps);
            let mut series = RobotSeries::default();
            series.reserve(records);
            let state = TrackingState {
                position: Vec2::new(r.x_m, r.y_m),
                heading: Heading::from_angle(r.theta_rad),
                xi,
            };
            Robot {
                realism: realism.map(|p| RealismState::new(p, &state, i, scenario.channel.seed)),
                energy: 0.0,
                state,
                last_rd: Heading::from_vector(xi).unwrap_or_default(),
                gains: scenario.gains_of(i),
                held: vec![Broadcast::default(); graph.in_degree(i)],
                err: ErrorAccumulator::default(),
                series,
                events: Events::default(),
            }
        })
        .collect();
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
        ScenarioError::Invalid(vec![crate::scenario::FieldError {
            field: "link".into(),
            value: format!("{:?}", scenario.link.cipher),
            allowed: e.to_string(),
        }])
    })?;

    // The reference robot i tracks from its held copies — constant over a step for followers.
    let held_reference = |i: usize, held: &[Broadcast], off: &[Offset], t: f64| -> Reference {
        if i == leader {
            let d = traj.sample(t);
            return Reference {
                position: d.position,
                velocity: d.velocity,
                acceleration: d.acceleration,
            };
        }
        let r = neighbor_reference(&graph, i, |k, _| held[k].as_reference(), |j| off[j])
            .unwrap_or_default();
        Reference {
            acceleration: if ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    };
    // The position reference from the true current positions `pos`, for metrics.
    let true_reference = |i: usize, pos: &[Vec2], off: &[Offset], t: f64| -> Vec2 {
        if i == leader {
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
    // One robot's step from t = step·dt to t + dt: measure at t, record, integrate.
    let step_robot =
        |i: usize, r: &mut Robot, pos: &[Vec2], off: &[Offset], step: usize, record: bool| {
            let t = step as f64 * dt;
            let p_ref_true = true_reference(i, pos, off, t);
            let e = (r.state.position - p_ref_true).norm();
            r.err.push(e, t >= settle);
            // --- realism: the sampled-data model of crate::realism instead of RK4 ---
            if let Some(rs) = r.realism.as_mut() {
                let reference = held_reference(i, &r.held, off, t);
                let out = rs.step(&r.gains, &reference, &r.state, r.last_rd, dt, step as u64);
                r.events.singular_steps += u64::from(out.command.singular);
                r.events.wheel_limited_steps += u64::from(out.wheel_limited);
                r.energy += energy_increment(out.wheels, dt);
                if record {
                    let st = &r.state;
                    let a = out.applied;
                    r.series
                        .push(st, a.linear_mps, a.angular_radps, e, p_ref_true);
                }
                r.state = out.state;
                r.last_rd = out.last_rd;
                return;
            }
            // --- end realism ---
            let out = if i == leader {
                rk4_step(
                    &r.gains,
                    &r.state,
                    dt,
                    |tau| held_reference(i, &r.held, off, t + tau),
                    r.last_rd,
                    drive.as_ref(),
                )
            } else {
                let reference = held_reference(i, &r.held, off, t);
                rk4_step(
                    &r.gains,
                    &r.state,
                    dt,
                    |_| reference,
                    r.last_rd,
                    drive.as_ref(),
                )
            };
            r.events.singular_steps += u64::from(out.singular);
            r.events.wheel_limited_steps += u64::from(out.wheel_limited);
            r.energy += energy_increment(wheels_of.wheels_from_twist(out.command.twist), dt);
            if record {
                let st = &r.state;
                r.series.push(
                    st,
                    out.command.twist.linear_mps,
                    out.command.twist.angular_radps,
                    e,
                    p_ref_true,
                );
            }
            r.state = out.state;
            r.last_rd = out.last_rd;
        };

    let parallel = n >= PARALLEL_MIN_ROBOTS;
    let mut pos: Vec<Vec2> = robots.iter().map(|r| r.state.position).collect();
    for step in 0..n_steps {
        let t = step as f64 * dt;
        if motion.is_moving() && step > 0 {
            formation_offsets(&base_offsets, &motion, t, &mut offsets);
        }
        if step % per_frame == 0 {
            let k_frame = (step / per_frame) as u64;
            // Every sender samples its state (ξ̇ from the references in force before this
            // frame arrives) and seals it on each of its links.
            for &j in &senders {
                let r = &robots[j];
                let reference = held_reference(j, &r.held, &offsets, t);
                // With realism a robot sends the pose it measures, not the true one.
                let seen = match &r.realism {
                    Some(rs) => rs.measured(&r.state, step as u64),
                    None => r.state,
                };
                let c = control(
                    &r.gains,
                    seen.position,
                    seen.heading.vector(),
                    seen.xi,
                    &reference,
                    r.last_rd,
                );
                let velocity = seen.heading.vector() * c.twist.linear_mps;
                outgoing[j] = LeaderState {
                    position: seen.position.to_array(),
                    velocity: velocity.to_array(),
                    acceleration: ff.then(|| c.xi_dot.to_array()),
                };
                net.record_plain(j, k_frame, outgoing[j].to_values().0);
            }
            net.send_frame(&outgoing, t);
        }
        // Every receiver opens what has arrived by now and holds the last state it accepted.
        net.receive_all(t, |i, k, s| robots[i].held[k] = Broadcast::from_state(s));
        let record = step % per_record == 0;
        if record {
            t_rec.push(t);
        }
        if parallel {
            pool.install(|| {
                robots
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(256)
                    .for_each(|(i, r)| step_robot(i, r, &pos, &offsets, step, record));
                pos.par_iter_mut()
                    .zip(robots.par_iter())
                    .with_min_len(1024)
                    .for_each(|(p, r)| *p = r.state.position);
            });
        } else {
            for (i, r) in robots.iter_mut().enumerate() {
                step_robot(i, r, &pos, &offsets, step, record);
            }
            for (p, r) in pos.iter_mut().zip(&robots) {
                *p = r.state.position;
            }
        }
        if step % 4096 == 0 {
            progress(step as u64, n_steps as u64);
        }
    }
    // The error at the final instant.
    let t_end = n_steps as f64 * dt;
    formation_offsets(&base_offsets, &motion, t_end, &mut offsets);
    for (i, r) in robots.iter_mut().enumerate() {
        let e = (r.state.position - true_reference(i, &pos, &offsets, t_end)).norm();
        r.err.push(e, t_end >= settle);
    }
    progress(n_steps as u64, n_steps as u64);
    net.finish();
    let mut events = Events::default();
    for r in &robots {
        events.singular_steps += r.events.singular_steps;
        events.wheel_limited_steps += r.events.wheel_limited_steps;
    }
    let metrics = scenario
        .robots
        .iter()
        .zip(&robots)
        .map(|(cfg, r)| RobotMetrics {
            id: cfg.id.clone(),
            role: cfg.role,
            errors: r.err.finish(),
            energy_rad2_per_s: r.energy,
        })
        .collect();
    let realism = robots
        .iter()
        .filter_map(|r| r.realism.as_ref().map(RealismState::report))
        .collect();
    let timeseries = Timeseries {
        t_s: t_rec,
        robots: robots.into_iter().map(|r| r.series).collect(),
    };
    Ok(RunOutput {
        metrics,
        timeseries,
        events,
        link: net.stats,
        cipher_trace: net.trace,
        realism,
        steps: n_steps as u64,
    })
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

/// The coupling graph of a validated scenario (re-exported for the CLI's diagnostics).
pub fn graph_of(scenario: &Scenario) -> Result<Digraph, ScenarioError> {
    scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))
}
