//! Real robots in the loop: command limits, wheel odometry with slip and encoder noise, pose
//! measurement noise and actuator delay (the scenario's `[realism]` table).
//!
//! # The model
//!
//! With any `[realism]` option on, a robot is a sampled-data system at `step_s`. One step
//! `k → k + 1` ([`RealismState::step`]):
//!
//! 1. **Measure.** The controller reads the pose it measures
//!    ([`RealismState::measured`]): the odometry estimate (or, without `odometry`, the true
//!    pose), plus Gaussian pose noise when `pose_noise_std_m` / `heading_noise_std_rad` are
//!    set. Its ξ is its own memory, exact.
//! 2. **Control.** [`robosync_core::controller::control`] on the measured pose gives (ν, ω)
//!    and ξ̇; the controller integrates `ξ ← ξ + ξ̇·dt` (forward Euler, as a digital
//!    controller at `step_s` does).
//! 3. **Delay.** The command enters a delay line of `actuator_delay_s / step_s` steps; what
//!    leaves it is the command of `d` steps ago (rest, ν = ω = 0, before the first one).
//! 4. **Limits.** The delayed command is scaled down by one factor until |ν| and |ω| are
//!    within their limits (with `limits`), then by the wheel-speed limit of `robot_model`
//!    through [`DiffDrive::limit_twist`]; both keep the curvature ω/ν. The applied command
//!    then moves from the last applied one towards this target with |Δν| ≤ ν̇_max·dt and
//!    |Δω| ≤ ω̇_max·dt, each rate clamped on its own; when that would leave the wheel-speed
//!    limit, the whole change is scaled by one factor instead. The target and the last
//!    applied command both lie in the convex set the speed and wheel limits allow, so the
//!    result does too: **every applied command satisfies every limit, rates included**.
//!    (Rate-limiting first and clipping speeds afterwards could break the rate.)
//! 5. **Plant.** The true pose moves exactly along the unicycle arc of the applied twist
//!    held over the step ([`arc`]; the straight line when ω·dt ≈ 0).
//! 6. **Odometry.** The encoders read the applied wheel speeds times `(1 + slip)` plus
//!    noise, with `slip = slip_bias + slip_std·N(0, 1)` per wheel and step and noise
//!    `encoder_noise_std_radps·N(0, 1)`; the estimate integrates the twist of those readings
//!    along the same arc. With no slip and no noise it equals the true pose to rounding.
//!
//! Metrics use the true pose; the robot broadcasts what it measures.
//!
//! # Randomness
//!
//! Every draw is a pure function of (`seed`, robot index, step, draw number)
//! ([`uniform`], [`normal_pair`]): a counter-based generator (SplitMix64 finaliser chained
//! over the key, Box–Muller for normals; a draw whose standard deviation is zero is not
//! made). Results therefore depend neither on the thread
//! count nor on the order in which robots are stepped, and [`RealismState::measured`] can be
//! called for a broadcast and return exactly what the controller reads in the same step.
//!
//! # Energy
//!
//! [`RealismStep::wheels`] are the wheel speeds of the applied twist; the engine sums
//! `(ω_L² + ω_R²)·dt` of them into `RobotMetrics::energy_rad2_per_s`.

use crate::lanemath;
use robosync_core::controller::{control, Command, Reference, TrackingState};
use robosync_core::{DiffDrive, Gains, Heading, Twist, Vec2, WheelSpeeds};
use robosync_records::RealismReport;
use robosync_scenario::{Limits, RealismConfig};

/// The stream of the realism draws (the channel model uses its own generator).
pub(crate) const STREAM: u64 = 0x7265_616c_6973_6d00; // "realism\0"

/// Draw numbers within one (seed, robot, step): pairs of normals.
pub(crate) const PAIR_SLIP: u64 = 0;
pub(crate) const PAIR_ENCODER: u64 = 1;
pub(crate) const PAIR_POSITION: u64 = 2;
pub(crate) const PAIR_HEADING: u64 = 3;

/// The SplitMix64 finaliser: a bijection of u64 with full avalanche.
#[inline(always)]
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform number in (0, 1) (never 0 or 1), a pure function of its key.
#[inline]
pub fn uniform(seed: u64, robot: u64, step: u64, draw: u64) -> f64 {
    let h = mix(mix(mix(mix(seed ^ STREAM) ^ robot) ^ step) ^ draw);
    ((h >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// Two independent standard normals (Box–Muller) from the uniforms `2·pair` and `2·pair + 1`,
/// with the straight-line [`lanemath::ln`] and [`lanemath::sin_cos`] (so that the packs'
/// lane loops draw the same bits).
#[inline]
pub fn normal_pair(seed: u64, robot: u64, step: u64, pair: u64) -> (f64, f64) {
    let u1 = uniform(seed, robot, step, 2 * pair);
    let u2 = uniform(seed, robot, step, 2 * pair + 1);
    let r = (-2.0 * lanemath::ln(u1)).sqrt();
    let (s, c) = lanemath::sin_cos(std::f64::consts::TAU * u2);
    (r * c, r * s)
}

/// `h` turned by `angle_rad`: as [`Heading::rotated`] (renormalised; `h` itself when that
/// fails), with [`lanemath::sin_cos`].
pub(crate) fn turn(h: Heading, angle_rad: f64) -> Heading {
    let (s, c) = lanemath::sin_cos(angle_rad);
    let r = h.vector();
    Heading::from_vector(Vec2::new(c * r.x - s * r.y, s * r.x + c * r.y)).unwrap_or(h)
}

/// The pose after holding `twist` for `dt_s` from `(p, r)`: the exact unicycle flow,
/// `θ' = θ + ω dt`, `p' = p + ν dt · sinc(ω dt / 2) · r(θ + ω dt / 2)` (a chord of the arc;
/// the straight line when ω = 0, with a series for small angles). The sines and cosines
/// are [`lanemath::sin_cos`]'s.
pub fn arc(position: Vec2, heading: Heading, twist: Twist, dt_s: f64) -> (Vec2, Heading) {
    let half = twist.angular_radps * dt_s / 2.0;
    let sinc = if half.abs() < 1e-4 {
        let h2 = half * half;
        1.0 - h2 / 6.0 * (1.0 - h2 / 20.0)
    } else {
        lanemath::sin(half) / half
    };
    let mid = turn(heading, half);
    let p = position + mid.vector() * (twist.linear_mps * dt_s * sinc);
    (p, turn(mid, half))
}

/// Scales `t` by one factor so that |ν| ≤ `max_linear` and |ω| ≤ `max_angular` (keeps ω/ν);
/// returns whether it scaled.
fn limit_speeds(t: Twist, l: &Limits) -> (Twist, bool) {
    let k = (l.max_linear_mps / t.linear_mps.abs())
        .min(l.max_angular_radps / t.angular_radps.abs())
        .min(1.0);
    if k < 1.0 {
        (
            Twist {
                linear_mps: t.linear_mps * k,
                angular_radps: t.angular_radps * k,
            },
            true,
        )
    } else {
        (t, false)
    }
}

/// Moves from `last` towards `target` with |Δν| ≤ ν̇_max·dt and |Δω| ≤ ω̇_max·dt; returns
/// whether it slowed the change. Each rate is clamped on its own, as a base's firmware does;
/// each component then lies between its values in `last` and `target`, so the speed limits
/// hold. Only the wheel-speed limit can be broken that way (its allowed set is a diamond,
/// not a box): then the whole change is scaled by one factor instead, which stays on the
/// segment from `last` to `target` and so inside every limit.
fn limit_rates(
    last: Twist,
    target: Twist,
    l: &Limits,
    drive: &DiffDrive,
    dt_s: f64,
) -> (Twist, bool) {
    let dv = target.linear_mps - last.linear_mps;
    let dw = target.angular_radps - last.angular_radps;
    let (max_dv, max_dw) = (
        l.max_linear_accel_mps2 * dt_s,
        l.max_angular_accel_radps2 * dt_s,
    );
    if dv.abs() <= max_dv && dw.abs() <= max_dw {
        return (target, false);
    }
    let each = Twist {
        linear_mps: last.linear_mps + dv.clamp(-max_dv, max_dv),
        angular_radps: last.angular_radps + dw.clamp(-max_dw, max_dw),
    };
    if !drive.limit_twist(each).1 {
        return (each, true);
    }
    let k = (max_dv / dv.abs()).min(max_dw / dw.abs()).min(1.0);
    (
        Twist {
            linear_mps: last.linear_mps + dv * k,
            angular_radps: last.angular_radps + dw * k,
        },
        true,
    )
}

/// The parameters of the model: a scenario's `[realism]` table as it reads, and what it
/// resolves to with `robot_model` and `step_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RealismParams {
    /// The `[realism]` table (noise, slip and odometry settings are read from it).
    pub config: RealismConfig,
    /// Speed and acceleration limits (none when `limits` is off; ROSbot's for absent values).
    pub limits: Option<Limits>,
    /// The wheel model, with the wheel-speed limit of `robot_model` (∞ for none).
    pub drive: DiffDrive,
    /// Actuator delay, whole steps.
    pub delay_steps: usize,
}

impl RealismParams {
    /// The parameters of a validated scenario's `[realism]` table.
    pub fn new(config: &RealismConfig, drive: DiffDrive, step_s: f64) -> Self {
        RealismParams {
            config: *config,
            limits: config.command_limits(),
            drive,
            delay_steps: config.delay_steps(step_s),
        }
    }

    /// The parameters of a scenario, `None` when its `[realism]` is off.
    pub fn of(scenario: &robosync_scenario::Scenario) -> Option<Self> {
        scenario.realism.is_on().then(|| {
            RealismParams::new(
                &scenario.realism,
                scenario.robot_model.drive(),
                scenario.step_s,
            )
        })
    }
}

/// What one step did ([`RealismState::step`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RealismStep {
    /// The controller's command on the measured pose (before delay and limits).
    pub command: Command,
    /// The twist applied to the base during this step (delayed and limited).
    pub applied: Twist,
    /// The wheel speeds of `applied`, rad/s.
    pub wheels: WheelSpeeds,
    /// The true state at the end of the step (pose from the plant, ξ from the controller).
    pub state: TrackingState,
    /// The state the controller read at the start of the step (measured pose, its ξ).
    pub measured: TrackingState,
    /// The desired heading to hold through a later ‖ξ‖ ≈ 0.
    pub last_rd: Heading,
    /// The speed limits scaled the command down.
    pub speed_limited: bool,
    /// The wheel-speed limit scaled the command down.
    pub wheel_limited: bool,
    /// The acceleration limits slowed the change of the command.
    pub rate_limited: bool,
}

/// One robot's realism state: its odometry estimate, the actuator delay line and the last
/// applied command. Create it with [`RealismState::new`] at t = 0 and call
/// [`RealismState::step`] once per integration step, in step order.
#[derive(Clone, Debug)]
pub struct RealismState {
    params: RealismParams,
    seed: u64,
    robot: u64,
    /// The odometry estimate of the pose (the true start: the base is placed there).
    estimate: (Vec2, Heading),
    /// Commands waiting to be applied, a ring of `delay_steps` entries; `next` is the oldest.
    delay: Vec<Twist>,
    next: usize,
    last_applied: Twist,
    report: RealismReport,
}

impl RealismState {
    /// The state of robot number `robot_index` (its position in the scenario) starting at
    /// `initial`, at rest, with its draws keyed by `seed` (the scenario's `channel.seed`).
    pub fn new(
        params: RealismParams,
        initial: &TrackingState,
        robot_index: usize,
        seed: u64,
    ) -> Self {
        RealismState {
            params,
            seed,
            robot: robot_index as u64,
            estimate: (initial.position, initial.heading),
            delay: vec![Twist::default(); params.delay_steps],
            next: 0,
            last_applied: Twist::default(),
            report: RealismReport::default(),
        }
    }

    /// The state the controller reads at step `step` when the true state is `true_state`:
    /// the odometry estimate (or the true pose without `odometry`) plus this step's pose
    /// noise, with the controller's own ξ. A pure function of its arguments and of this
    /// state, so a broadcast at the start of step `step` sends what the controller reads.
    pub fn measured(&self, true_state: &TrackingState, step: u64) -> TrackingState {
        let p = &self.params;
        let (mut position, mut heading) = if p.config.odometry {
            self.estimate
        } else {
            (true_state.position, true_state.heading)
        };
        if p.config.pose_noise_std_m > 0.0 {
            let (nx, ny) = normal_pair(self.seed, self.robot, step, PAIR_POSITION);
            position += Vec2::new(nx, ny) * p.config.pose_noise_std_m;
        }
        if p.config.heading_noise_std_rad > 0.0 {
            let (nh, _) = normal_pair(self.seed, self.robot, step, PAIR_HEADING);
            heading = turn(heading, nh * p.config.heading_noise_std_rad);
        }
        TrackingState {
            position,
            heading,
            xi: true_state.xi,
        }
    }

    /// The odometry estimate of the pose (the true pose's start without `odometry`).
    pub fn estimate(&self) -> (Vec2, Heading) {
        self.estimate
    }

    /// The command applied during the last step (zero before the first).
    pub fn last_applied(&self) -> Twist {
        self.last_applied
    }

    /// Drift and limit counters so far.
    pub fn report(&self) -> RealismReport {
        self.report
    }

    /// One step of `dt_s` from the true state `state` at step number `step` (t = step·dt):
    /// measure, control against `reference` (held over the step), delay, limit, move the
    /// true pose and the odometry estimate. See the [module documentation](self) for the
    /// order and why it keeps every limit.
    pub fn step(
        &mut self,
        gains: &Gains,
        reference: &Reference,
        state: &TrackingState,
        last_rd: Heading,
        dt_s: f64,
        step: u64,
    ) -> RealismStep {
        let p = self.params;
        let measured = self.measured(state, step);
        let command = control(
            gains,
            measured.position,
            measured.heading.vector(),
            measured.xi,
            reference,
            last_rd,
        );
        let xi = state.xi + command.xi_dot * dt_s;

        let delayed = if self.delay.is_empty() {
            command.twist
        } else {
            let out = std::mem::replace(&mut self.delay[self.next], command.twist);
            self.next = (self.next + 1) % self.delay.len();
            out
        };
        let (target, speed_limited) = match &p.limits {
            Some(l) => limit_speeds(delayed, l),
            None => (delayed, false),
        };
        let (target, wheel_limited) = p.drive.limit_twist(target);
        let (applied, rate_limited) = match &p.limits {
            Some(l) => limit_rates(self.last_applied, target, l, &p.drive, dt_s),
            None => (target, false),
        };
        self.last_applied = applied;
        let wheels = p.drive.wheels_from_twist(applied);

        let (position, heading) = arc(state.position, state.heading, applied, dt_s);
        if p.config.odometry {
            // A draw whose standard deviation is zero is not made (it would add ±0).
            let c = &p.config;
            let mut read = WheelSpeeds {
                left_radps: wheels.left_radps * (1.0 + c.slip_bias[0]),
                right_radps: wheels.right_radps * (1.0 + c.slip_bias[1]),
            };
            if c.slip_std > 0.0 {
                let (s_l, s_r) = normal_pair(self.seed, self.robot, step, PAIR_SLIP);
                read = WheelSpeeds {
                    left_radps: wheels.left_radps * (1.0 + c.slip_bias[0] + c.slip_std * s_l),
                    right_radps: wheels.right_radps * (1.0 + c.slip_bias[1] + c.slip_std * s_r),
                };
            }
            if c.encoder_noise_std_radps > 0.0 {
                let (e_l, e_r) = normal_pair(self.seed, self.robot, step, PAIR_ENCODER);
                read.left_radps += c.encoder_noise_std_radps * e_l;
                read.right_radps += c.encoder_noise_std_radps * e_r;
            }
            let (ep, eh) = self.estimate;
            self.estimate = arc(ep, eh, p.drive.twist_from_wheels(read), dt_s);
            let drift = (position - self.estimate.0).norm();
            let r = &mut self.report;
            r.odometry_drift_final_m = drift;
            r.odometry_drift_max_m = r.odometry_drift_max_m.max(drift);
            r.odometry_heading_drift_final_rad = heading.sin_to(self.estimate.1).asin().abs();
        } else {
            self.estimate = (position, heading);
        }
        let r = &mut self.report;
        r.speed_limited_steps += u64::from(speed_limited);
        r.rate_limited_steps += u64::from(rate_limited);
        r.wheel_limited_steps += u64::from(wheel_limited);
        RealismStep {
            command,
            applied,
            wheels,
            state: TrackingState {
                position,
                heading,
                xi,
            },
            measured,
            last_rd: command.desired_heading,
            speed_limited,
            wheel_limited,
            rate_limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RealismParams {
        with(RealismConfig::default())
    }

    fn with(config: RealismConfig) -> RealismParams {
        RealismParams::new(&config, DiffDrive::ROSBOT_2_PRO, 0.001)
    }

    fn start() -> TrackingState {
        TrackingState {
            position: Vec2::new(0.3, -0.2),
            heading: Heading::from_angle(0.4),
            xi: Vec2::new(0.1, 0.1),
        }
    }

    #[test]
    fn the_generator_is_pinned_and_keyed() {
        // Golden values (also computed by an independent Python SplitMix64): a change of
        // the generator changes every seeded run.
        let u = uniform(0, 0, 0, 0);
        assert_eq!(u, uniform(0, 0, 0, 0));
        assert_eq!(format!("{u:.15}"), "0.113020216377850");
        assert_eq!(
            format!("{:.15}", uniform(7, 3, 1_000_000, 5)),
            "0.048348113329655"
        );
        // Each key component changes the value.
        let base = uniform(1, 2, 3, 4);
        for other in [
            uniform(0, 2, 3, 4),
            uniform(1, 0, 3, 4),
            uniform(1, 2, 0, 4),
            uniform(1, 2, 3, 0),
        ] {
            assert_ne!(base, other);
        }
    }

    #[test]
    fn normals_have_zero_mean_and_unit_variance() {
        let n = 200_000u64;
        let (mut s, mut s2, mut cross) = (0.0, 0.0, 0.0);
        for k in 0..n {
            let (a, b) = normal_pair(42, k % 7, k, 1);
            s += a + b;
            s2 += a * a + b * b;
            cross += a * b;
        }
        let m = 2.0 * n as f64;
        let mean = s / m;
        let var = s2 / m - mean * mean;
        // Standard errors: 1/√m ≈ 1.6e-3 for the mean, √2/√m ≈ 2.2e-3 for the variance.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        assert!(
            (cross / n as f64).abs() < 0.015,
            "correlation {}",
            cross / n as f64
        );
        for k in 0..10_000 {
            let u = uniform(9, 0, k, 0);
            assert!(u > 0.0 && u < 1.0);
        }
    }

    #[test]
    fn arc_is_the_exact_unicycle_flow() {
        let h0 = Heading::from_angle(0.3);
        let t = Twist {
            linear_mps: 0.5,
            angular_radps: 2.0,
        };
        // Closed form: p(t) = p0 + (ν/ω)(sin(θ0+ωt) − sin θ0, cos θ0 − cos(θ0+ωt)).
        let (p, h) = arc(Vec2::ZERO, h0, t, 0.7);
        let th: f64 = 0.3 + 1.4;
        let exact = Vec2::new(th.sin() - 0.3f64.sin(), 0.3f64.cos() - th.cos()) * 0.25;
        assert!((p - exact).norm() < 1e-14, "{p:?} vs {exact:?}");
        assert!((h.angle() - th).abs() < 1e-14);
        // Many small steps compose to one big one, and tiny ω tends to the straight line.
        let (mut q, mut g) = (Vec2::ZERO, h0);
        for _ in 0..7000 {
            (q, g) = arc(q, g, t, 1e-4);
        }
        assert!((q - exact).norm() < 1e-12 && (g.angle() - th).abs() < 1e-12);
        let straight = Twist {
            linear_mps: 1.0,
            angular_radps: 1e-12,
        };
        let (p, _) = arc(Vec2::ZERO, Heading::IDENTITY, straight, 2.0);
        assert!((p - Vec2::new(2.0, 0.0)).norm() < 1e-11);
    }

    #[test]
    fn limits_keep_every_applied_command_inside() {
        let l = Limits::ROSBOT;
        let drive = DiffDrive {
            max_wheel_speed_radps: 20.0,
            ..DiffDrive::ROSBOT_2_PRO
        };
        let p = RealismParams {
            limits: Some(l),
            drive,
            ..params()
        };
        let dt = 0.001;
        let mut st = RealismState::new(p, &start(), 0, 1);
        let mut state = start();
        let mut rd = Heading::IDENTITY;
        let mut last = Twist::default();
        // A far, fast-moving reference: the raw commands are far over every limit.
        let mut over = false;
        for k in 0..3000u64 {
            let t = k as f64 * dt;
            let reference = Reference {
                position: Vec2::new(5.0 * (3.0 * t).cos(), 5.0 * (3.0 * t).sin()),
                velocity: Vec2::new(-15.0 * (3.0 * t).sin(), 15.0 * (3.0 * t).cos()),
                acceleration: Vec2::ZERO,
            };
            let out = st.step(&Gains::PAPER, &reference, &state, rd, dt, k);
            over |= out.command.twist.linear_mps.abs() > 2.0 * l.max_linear_mps;
            let a = out.applied;
            let tol = 1e-9;
            assert!(a.linear_mps.abs() <= l.max_linear_mps + tol, "{k}: {a:?}");
            assert!(
                a.angular_radps.abs() <= l.max_angular_radps + tol,
                "{k}: {a:?}"
            );
            assert!(
                (a.linear_mps - last.linear_mps).abs() <= l.max_linear_accel_mps2 * dt + tol,
                "{k}: {a:?} after {last:?}"
            );
            assert!(
                (a.angular_radps - last.angular_radps).abs()
                    <= l.max_angular_accel_radps2 * dt + tol,
                "{k}: {a:?} after {last:?}"
            );
            let w = out.wheels;
            assert!(w.left_radps.abs().max(w.right_radps.abs()) <= 20.0 + tol);
            last = a;
            state = out.state;
            rd = out.last_rd;
        }
        assert!(over, "the test must drive the raw command over the limits");
        let r = st.report();
        assert!(r.speed_limited_steps > 0 && r.rate_limited_steps > 0);
    }

    #[test]
    fn rate_limits_fall_back_to_one_factor_at_the_wheel_limit() {
        let drive = DiffDrive {
            max_wheel_speed_radps: 20.0, // r·ω_max = 0.85 m/s
            ..DiffDrive::ROSBOT_2_PRO
        };
        let l = Limits::ROSBOT;
        let dt = 0.001;
        // Both on the edge ν + ωℓ/2 = 0.85 of the allowed diamond.
        let last = Twist {
            linear_mps: 0.80,
            angular_radps: 0.05 / 0.096,
        };
        let target = Twist {
            linear_mps: 0.85,
            angular_radps: 0.0,
        };
        assert!(!drive.limit_twist(last).1 && !drive.limit_twist(target).1);
        // Clamping each axis would leave the diamond: ν + 0.001, ω − 0.004.
        let each = Twist {
            linear_mps: 0.801,
            angular_radps: last.angular_radps - 0.004,
        };
        assert!(drive.limit_twist(each).1);
        let (a, slowed) = limit_rates(last, target, &l, &drive, dt);
        assert!(slowed);
        let w = drive.wheels_from_twist(a);
        assert!(w.left_radps.abs().max(w.right_radps.abs()) <= 20.0 * (1.0 + 1e-12));
        assert!((a.linear_mps - last.linear_mps).abs() <= l.max_linear_accel_mps2 * dt + 1e-15);
        assert!(
            (a.angular_radps - last.angular_radps).abs() <= l.max_angular_accel_radps2 * dt + 1e-15
        );
        // Away from the wheel limit each axis is clamped on its own.
        let (b, _) = limit_rates(Twist::default(), target, &l, &drive, dt);
        assert_eq!((b.linear_mps, b.angular_radps), (0.001, 0.0));
        let (c, _) = limit_rates(
            Twist::default(),
            Twist {
                linear_mps: 0.5,
                angular_radps: 2.0,
            },
            &l,
            &drive,
            dt,
        );
        assert_eq!((c.linear_mps, c.angular_radps), (0.001, 0.004));
    }

    #[test]
    fn the_delay_line_applies_the_command_of_d_steps_ago() {
        let p = RealismParams {
            delay_steps: 3,
            ..params()
        };
        let mut st = RealismState::new(p, &start(), 0, 0);
        let reference = Reference {
            position: Vec2::new(1.0, 1.0),
            ..Default::default()
        };
        let mut state = start();
        let mut rd = Heading::IDENTITY;
        let mut commands = Vec::new();
        for k in 0..10u64 {
            let out = st.step(&Gains::PAPER, &reference, &state, rd, 0.001, k);
            commands.push(out.command.twist);
            if k < 3 {
                assert_eq!(
                    out.applied,
                    Twist::default(),
                    "at rest before the first command"
                );
                assert_eq!(out.state.position, state.position);
            } else {
                assert_eq!(out.applied, commands[k as usize - 3]);
            }
            state = out.state;
            rd = out.last_rd;
        }
    }

    #[test]
    fn odometry_without_noise_is_the_true_pose_and_slip_makes_it_drift() {
        let run = |slip_bias: [f64; 2], noise: f64| {
            let p = with(RealismConfig {
                odometry: true,
                slip_bias,
                encoder_noise_std_radps: noise,
                ..RealismConfig::default()
            });
            let mut st = RealismState::new(p, &start(), 2, 5);
            let mut state = start();
            let mut rd = Heading::IDENTITY;
            let reference = Reference {
                position: Vec2::new(1.0, 0.5),
                velocity: Vec2::new(0.1, 0.0),
                acceleration: Vec2::ZERO,
            };
            for k in 0..2000u64 {
                let out = st.step(&Gains::PAPER, &reference, &state, rd, 0.001, k);
                state = out.state;
                rd = out.last_rd;
            }
            st.report()
        };
        let clean = run([0.0, 0.0], 0.0);
        assert!(clean.odometry_drift_max_m < 1e-12, "{clean:?}");
        let slip = run([0.0, 0.05], 0.0);
        assert!(slip.odometry_drift_final_m > 1e-3, "{slip:?}");
        let noisy = run([0.0, 0.0], 0.5);
        assert!(noisy.odometry_drift_final_m > 1e-5, "{noisy:?}");
    }

    #[test]
    fn measured_is_what_the_controller_reads() {
        let p = with(RealismConfig {
            pose_noise_std_m: 0.01,
            heading_noise_std_rad: 0.02,
            ..RealismConfig::default()
        });
        let st = RealismState::new(p, &start(), 1, 3);
        let mut copy = st.clone();
        let m = st.measured(&start(), 17);
        assert_eq!(m, st.measured(&start(), 17));
        assert_ne!(m.position, st.measured(&start(), 18).position);
        assert!((m.position - start().position).norm() < 0.1);
        let out = copy.step(
            &Gains::PAPER,
            &Reference::default(),
            &start(),
            Heading::IDENTITY,
            0.001,
            17,
        );
        assert_eq!(out.measured, m);
    }
}
