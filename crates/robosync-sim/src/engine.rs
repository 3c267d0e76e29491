//! The closed-loop simulation of a leader–follower network.
//!
//! Timing model: every robot's plant and controller are integrated together with classical
//! RK4 at `step_s`. Every `link.period_s` each robot that somebody listens to broadcasts its
//! position `p`, velocity `ν r` and (used in feed-forward mode) `ξ̇`, sampled at that instant;
//! each receiver holds the last frame it accepted until the next one (zero-order hold).
//! All robots step from the same held values, so the result does not depend on the order in
//! which robots are visited.
//!
//! Metrics use true states: the leader's error is `‖p_ℓ(t) − p_d(t)‖`; a follower's is
//! `‖p_i(t) − p_ref,i(t)‖` with `p_ref,i` built from the *current true* states of the robots
//! it listens to, not from its received copies.

use crate::link::{CipherTrace, LinkStats, SimNetwork};
use crate::metrics::{ErrorAccumulator, ErrorMetrics};
use crate::scenario::{Role, Scenario, ScenarioError};
use robosync_core::controller::{control, rk4_step, Reference, TrackingState};
use robosync_core::formation::{neighbor_reference, Offset};
use robosync_core::graph::Digraph;
use robosync_core::trajectory::Trajectory;
use robosync_core::{ControlMode, DiffDrive, Gains, Heading, Vec2};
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
    offset: Vec2,
    /// One held copy per incoming edge, in `in_neighbors` order.
    held: Vec<Broadcast>,
    err: ErrorAccumulator,
}

/// Runs a validated scenario. `progress(done, total)` is called every few thousand steps
/// and at the end (use `|_, _| {}` for none).
pub fn run(
    scenario: &Scenario,
    mut progress: impl FnMut(u64, u64),
) -> Result<RunOutput, ScenarioError> {
    scenario.validate()?;
    let graph = scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))?;
    let leader = scenario.leader_index();
    let dt = scenario.step_s;
    let n_steps = scenario.step_count();
    let per_frame = scenario.steps_per_frame();
    let per_record = scenario.steps_per_record();
    let ff = scenario.follower.mode == ControlMode::Feedforward;
    let drive = scenario
        .robot_model
        .max_wheel_speed_radps
        .map(|w| DiffDrive {
            wheel_radius_m: scenario.robot_model.wheel_radius_m,
            wheel_separation_m: scenario.robot_model.wheel_separation_m,
            max_wheel_speed_radps: w,
        });
    let traj = scenario.trajectory;
    let settle = scenario.metrics.settle_s;

    let mut robots: Vec<Robot> = scenario
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let xi = Vec2::from(r.xi0_mps);
            Robot {
                state: TrackingState {
                    position: Vec2::new(r.x_m, r.y_m),
                    heading: Heading::from_angle(r.theta_rad),
                    xi,
                },
                last_rd: Heading::from_vector(xi).unwrap_or_default(),
                gains: scenario.gains_of(i),
                offset: Vec2::from(r.offset_m),
                held: vec![Broadcast::default(); graph.in_degree(i)],
                err: ErrorAccumulator::default(),
            }
        })
        .collect();
    let senders: Vec<usize> = (0..robots.len())
        .filter(|&j| graph.out_degree(j) > 0)
        .collect();
    let mut outgoing = vec![
        LeaderState {
            position: [0.0; 2],
            velocity: [0.0; 2],
            acceleration: None
        };
        robots.len()
    ];
    let mut ts = Timeseries {
        t_s: Vec::with_capacity(n_steps / per_record + 1),
        robots: vec![RobotSeries::default(); robots.len()],
    };
    let mut events = Events::default();
    let mut net = SimNetwork::new(scenario, &graph).map_err(|e| {
        ScenarioError::Invalid(vec![crate::scenario::FieldError {
            field: "link".into(),
            value: format!("{:?}", scenario.link.cipher),
            allowed: e.to_string(),
        }])
    })?;

    let offset_of = |robots: &[Robot], j: usize| Offset {
        position: robots[j].offset,
        ..Default::default()
    };
    // The reference robot i tracks, from its held copies (for control) — constant over a step.
    let held_reference = |robots: &[Robot], i: usize, t: f64| -> Reference {
        if i == leader {
            let d = traj.sample(t);
            return Reference {
                position: d.position,
                velocity: d.velocity,
                acceleration: d.acceleration,
            };
        }
        let r = neighbor_reference(
            &graph,
            i,
            |k, _| robots[i].held[k].as_reference(),
            |j| offset_of(robots, j),
        )
        .unwrap_or_default();
        Reference {
            acceleration: if ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    };
    // The reference from true current states, for metrics.
    let true_position_reference = |robots: &[Robot], i: usize, t: f64| -> Vec2 {
        if i == leader {
            return traj.sample(t).position;
        }
        neighbor_reference(
            &graph,
            i,
            |_, j| Reference {
                position: robots[j].state.position,
                ..Default::default()
            },
            |j| offset_of(robots, j),
        )
        .map(|r| r.position)
        .unwrap_or(robots[i].state.position)
    };
    let measure = |robots: &mut [Robot], t: f64| {
        for i in 0..robots.len() {
            let e = (robots[i].state.position - true_position_reference(robots, i, t)).norm();
            robots[i].err.push(e, t >= settle);
        }
    };

    measure(&mut robots, 0.0);
    for step in 0..n_steps {
        let t = step as f64 * dt;
        if step % per_frame == 0 {
            let k_frame = (step / per_frame) as u64;
            // Every sender samples its state (ξ̇ from the references in force before this
            // frame arrives) and seals it on each of its links.
            for &j in &senders {
                let r = &robots[j];
                let reference = held_reference(&robots, j, t);
                let c = control(
                    &r.gains,
                    r.state.position,
                    r.state.heading.vector(),
                    r.state.xi,
                    &reference,
                    r.last_rd,
                );
                let velocity = r.state.heading.vector() * c.twist.linear_mps;
                outgoing[j] = LeaderState {
                    position: r.state.position.to_array(),
                    velocity: velocity.to_array(),
                    acceleration: ff.then(|| c.xi_dot.to_array()),
                };
                net.record_plain(j, k_frame, outgoing[j].to_values().0);
            }
            let mut edge = 0;
            for i in 0..robots.len() {
                for &j in graph.in_neighbors(i) {
                    net.send(edge, &outgoing[j], t);
                    edge += 1;
                }
            }
        }
        // Every receiver opens what has arrived by now and holds the last state it accepted.
        let mut edge = 0;
        for robot in robots.iter_mut() {
            for k in 0..robot.held.len() {
                net.receive(edge, t, |s| robot.held[k] = Broadcast::from_state(s));
                edge += 1;
            }
        }
        let record = step % per_record == 0;
        let mut next: Vec<(TrackingState, Heading)> = Vec::with_capacity(robots.len());
        for i in 0..robots.len() {
            let r = &robots[i];
            let out = if i == leader {
                rk4_step(
                    &r.gains,
                    &r.state,
                    dt,
                    |tau| held_reference(&robots, i, t + tau),
                    r.last_rd,
                    drive.as_ref(),
                )
            } else {
                let reference = held_reference(&robots, i, t);
                rk4_step(
                    &r.gains,
                    &r.state,
                    dt,
                    |_| reference,
                    r.last_rd,
                    drive.as_ref(),
                )
            };
            events.singular_steps += u64::from(out.singular);
            events.wheel_limited_steps += u64::from(out.wheel_limited);
            if record {
                let s = &mut ts.robots[i];
                let st = &r.state;
                s.x_m.push(st.position.x);
                s.y_m.push(st.position.y);
                s.theta_rad.push(st.heading.angle());
                s.nu_mps.push(out.command.twist.linear_mps);
                s.omega_radps.push(out.command.twist.angular_radps);
                s.xi_x_mps.push(st.xi.x);
                s.xi_y_mps.push(st.xi.y);
                let p_ref = true_position_reference(&robots, i, t);
                s.error_m.push((st.position - p_ref).norm());
                s.ref_x_m.push(p_ref.x);
                s.ref_y_m.push(p_ref.y);
            }
            next.push((out.state, out.last_rd));
        }
        if record {
            ts.t_s.push(t);
        }
        for (r, (s, rd)) in robots.iter_mut().zip(next) {
            r.state = s;
            r.last_rd = rd;
        }
        measure(&mut robots, t + dt);
        if step % 4096 == 0 {
            progress(step as u64, n_steps as u64);
        }
    }
    progress(n_steps as u64, n_steps as u64);
    net.finish();
    let metrics = scenario
        .robots
        .iter()
        .zip(&robots)
        .map(|(cfg, r)| RobotMetrics {
            id: cfg.id.clone(),
            role: cfg.role,
            errors: r.err.finish(),
        })
        .collect();
    Ok(RunOutput {
        metrics,
        timeseries: ts,
        events,
        link: net.stats,
        cipher_trace: net.trace,
        steps: n_steps as u64,
    })
}

/// The coupling graph of a validated scenario (re-exported for the CLI's diagnostics).
pub fn graph_of(scenario: &Scenario) -> Result<Digraph, ScenarioError> {
    scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))
}
