//! Scenarios: every parameter of an experiment, as TOML.
//!
//! A scenario is parsed into a [`toml::Value`], command-line overrides (`--set a.b=v`,
//! [`apply_set`]) are applied to that tree, and only then is it deserialised (unknown and
//! mistyped fields are reported with their dotted path) and [validated](Scenario::validate)
//! (every problem is reported with the field, the value and what is allowed). The built-in
//! `paper` preset ([`Scenario::paper`]) is identical to `scenarios/paper.toml`.

use robosync_chaos::{ChaosKey, KeyFields, MaskVariant};
use robosync_core::graph::Digraph;
use robosync_core::trajectory::{check_speed, TrajectoryKind};
use robosync_core::{ControlMode, Gains, Vec2};
use robosync_link::ChannelParams;
use serde::{Deserialize, Serialize};
use std::fmt;

/// The role of a robot in the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Tracks the desired trajectory and broadcasts its state.
    Leader,
    /// Tracks the robots it listens to.
    Follower,
}

/// One robot: identity, initial state and formation offset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Unique name, used in edges, outputs and metrics.
    pub id: String,
    /// Leader or follower (exactly one leader).
    pub role: Role,
    /// Initial x, m.
    pub x_m: f64,
    /// Initial y, m.
    pub y_m: f64,
    /// Initial heading θ from the world x axis, rad (0 is `R = I`).
    pub theta_rad: f64,
    /// Initial dynamic extension ξ(0), m/s; must not be zero.
    pub xi0_mps: [f64; 2],
    /// Formation offset δ relative to the leader, m (must be zero for the leader).
    #[serde(default)]
    pub offset_m: [f64; 2],
    /// Gains for this robot only (default: `gains.leader` or `gains.follower`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<Gains>,
    /// Give this follower a wrong chaos key: its x_a1(0) is multiplied by (1 + this). It
    /// then controls with what it decrypts, so a user sees what a wrong key receives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrong_key_relative: Option<f64>,
}

/// The differential-drive base shared by all robots.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotModel {
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Wheel separation ℓ, m.
    pub wheel_separation_m: f64,
    /// Largest wheel speed, rad/s; none when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_wheel_speed_radps: Option<f64>,
}

impl RobotModel {
    /// The differential-drive base of this model (no wheel limit when none is given).
    pub fn drive(&self) -> robosync_core::DiffDrive {
        robosync_core::DiffDrive {
            wheel_radius_m: self.wheel_radius_m,
            wheel_separation_m: self.wheel_separation_m,
            max_wheel_speed_radps: self.max_wheel_speed_radps.unwrap_or(f64::INFINITY),
        }
    }
}

/// Default gains by role.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainSet {
    /// Gains of the leader (Λ₂ℓ, Λ₃ℓ, λ₁ℓ).
    pub leader: Gains,
    /// Gains of every follower (Λ₂s, Λ₃s, λ₁s).
    pub follower: Gains,
}

/// How followers use what they receive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerConfig {
    /// `paper` (the seed's (28)) or `feedforward` (adds the sender's ξ̇, erratum E7).
    pub mode: ControlMode,
}

/// Communication topology.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TopologyKind {
    /// Every follower listens to the leader (the paper).
    Star,
    /// Robots in list order: each follower listens to the robot before it.
    Chain,
    /// The first follower listens to the leader; each next follower to the one before; the
    /// first follower also listens to the last one.
    Ring,
    /// Every follower listens to the leader and to every other follower.
    Complete,
    /// Every follower listens to the `k` robots (leader included) nearest to its start
    /// position; ties go to the robot earlier in `robots`.
    KNearest,
    /// Exactly the `edges` listed.
    Edges,
}

/// The coupling graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Topology {
    /// Builder or explicit edges.
    pub kind: TopologyKind,
    /// `[listener, sender]` robot ids, for `kind = "edges"`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub edges: Vec<[String; 2]>,
    /// Neighbours per follower, for `kind = "k_nearest"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k: Option<usize>,
    /// The pinning set: when given, exactly these followers listen to the leader (the
    /// builder's other edges stay); the leader's edges to every other follower are removed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pinned: Option<Vec<String>>,
}

/// How frames are protected (the channel mode of a link).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cipher {
    /// Values are sent as they are (`plain` frames).
    #[default]
    #[serde(alias = "plain")]
    None,
    /// The paper's additive hyperchaotic mask (DESIGN §2): `x̃ = x + A·s(k)`, k = sequence number.
    Chaos,
    /// ChaCha20-Poly1305 with per-link keys, header authenticated, replay window.
    Aead,
    /// The paper's mask inside ChaCha20-Poly1305.
    #[serde(rename = "chaos+aead")]
    ChaosAead,
    /// ChaCha20-Poly1305 under per-link Noise KK session keys (an identity per robot, a
    /// handshake per start): the mode for real use.
    Session,
    /// The paper's mask inside a per-link session.
    #[serde(rename = "chaos+session")]
    ChaosSession,
}

impl Cipher {
    /// True for the modes that use the chaotic key.
    pub fn uses_chaos(self) -> bool {
        matches!(
            self,
            Cipher::Chaos | Cipher::ChaosAead | Cipher::ChaosSession
        )
    }

    /// True for the modes whose keys come from a per-link handshake.
    pub fn is_session(self) -> bool {
        matches!(self, Cipher::Session | Cipher::ChaosSession)
    }

    /// The name used in scenarios.
    pub fn as_str(self) -> &'static str {
        match self {
            Cipher::None => "none",
            Cipher::Chaos => "chaos",
            Cipher::Aead => "aead",
            Cipher::ChaosAead => "chaos+aead",
            Cipher::Session => "session",
            Cipher::ChaosSession => "chaos+session",
        }
    }
}

/// A different channel mode for one link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkOverride {
    /// Sender id.
    pub from: String,
    /// Receiver id.
    pub to: String,
    /// The mode of this link.
    pub cipher: Cipher,
}

fn default_timeout_s() -> f64 {
    0.5
}

fn default_replay_window() -> usize {
    robosync_link::DEFAULT_REPLAY_WINDOW
}

fn default_wrong_key_relative() -> f64 {
    1e-6
}

fn paper_key_fields() -> KeyFields {
    KeyFields::from(&ChaosKey::paper())
}

/// A robot's process restarting during a simulated run (its links start anew: a sender in a
/// new stream or session, a receiver empty; the robot itself keeps its pose).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartEvent {
    /// The robot whose process restarts.
    pub robot: String,
    /// When, s.
    pub t_s: f64,
}

fn is_default_rekey(v: &f64) -> bool {
    *v == default_rekey_s()
}

fn default_rekey_s() -> f64 {
    robosync_link::handshake::REKEY_AFTER_NS as f64 * 1e-9
}

/// The link between robots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Time between frames, s; a whole multiple of `step_s`. Receivers hold the last frame.
    pub period_s: f64,
    /// The channel mode of every link: `none` (plain), `chaos` (the paper's mask), `aead`,
    /// `chaos+aead`, `session` (per-link Noise sessions: the mode for real use) or
    /// `chaos+session`.
    #[serde(default)]
    pub cipher: Cipher,
    /// Links with another mode than `cipher`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<LinkOverride>,
    /// `per_sample` (the seed's: one chaotic sample masks every value of a frame) or
    /// `per_value` (a fresh iterate for each value).
    #[serde(default)]
    pub masking: MaskVariant,
    /// A real-time follower that has accepted no frame for this long commands zero velocity
    /// (like ROSbot's 0.5 s `cmd_vel` timeout), s.
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
    /// Replay window of every receiver, frames (a multiple of 64; default 1024).
    #[serde(default = "default_replay_window")]
    pub replay_window: usize,
    /// Relative error of x_a1(0) for the "wrong key" trace of the cipher figure.
    #[serde(default = "default_wrong_key_relative")]
    pub wrong_key_relative: f64,
    /// The shared chaos key, in the layout of a key file (default: the paper key).
    #[serde(default = "paper_key_fields")]
    pub key: KeyFields,
    /// Session modes: every link runs a new handshake this often, s (default 120, the
    /// handshake's rekey age).
    #[serde(default = "default_rekey_s", skip_serializing_if = "is_default_rekey")]
    pub rekey_s: f64,
    /// Robots whose process restarts during the run, e.g.
    /// `restarts = [{ robot = "leader", t_s = 20.0 }]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarts: Vec<RestartEvent>,
}

impl LinkConfig {
    /// The chaos key of this link.
    pub fn chaos_key(&self) -> ChaosKey {
        ChaosKey::from(self.key)
    }
}

/// The seeded channel model every link goes through (default: ideal).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelConfig {
    /// Seed of the channel model, of the simulation's pre-shared AEAD secret and of the
    /// `[realism]` noise (each its own stream).
    pub seed: u64,
    /// Probability that a frame is lost, in [0, 1].
    pub loss_probability: f64,
    /// Delay of every frame, s.
    pub fixed_delay_s: f64,
    /// Width of a uniform random delay added to it, s.
    pub jitter_s: f64,
    /// Probability that a frame arrives twice, in [0, 1].
    pub duplicate_probability: f64,
    /// Probability that a frame is held back by `reorder_delay_s`, in [0, 1].
    pub reorder_probability: f64,
    /// Extra delay of a held-back frame, s.
    pub reorder_delay_s: f64,
}

impl ChannelConfig {
    /// The parameters of the channel model.
    pub fn params(&self) -> ChannelParams {
        ChannelParams {
            loss_probability: self.loss_probability,
            fixed_delay_s: self.fixed_delay_s,
            jitter_s: self.jitter_s,
            duplicate_probability: self.duplicate_probability,
            reorder_probability: self.reorder_probability,
            reorder_delay_s: self.reorder_delay_s,
        }
    }
}

/// Metric settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsConfig {
    /// Errors after this time count towards `error_max_after_settle_m`, s.
    pub settle_s: f64,
}

/// What a run writes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Time between rows of `timeseries.csv` and points of the figures, s; a multiple of `step_s`.
    pub record_period_s: f64,
    /// How many followers (the first ones in `robots` order) get time series; the leader
    /// always does, and every robot gets its metrics in `summary.json`. Bounds the memory of
    /// large fleets; raise it to record more.
    #[serde(default = "default_recorded_followers")]
    pub recorded_followers: usize,
}

/// Followers recorded by default: far more than a figure can show apart.
pub const DEFAULT_RECORDED_FOLLOWERS: usize = 64;

fn default_recorded_followers() -> usize {
    DEFAULT_RECORDED_FOLLOWERS
}

/// How generated followers are placed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// On a line behind the leader's start: follower k at (x₀ − k·spacing, y₀).
    #[default]
    Line,
    /// On a circle around the leader's start, `spacing` apart along the circle.
    Ring,
    /// On a square grid behind the leader's start.
    Grid,
}

fn default_spacing_m() -> f64 {
    0.5
}

fn default_xi0() -> [f64; 2] {
    [0.1, 0.1]
}

/// Generates followers instead of listing them one by one (`[fleet]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetGenerator {
    /// Number of followers to add after the listed robots.
    pub followers: usize,
    /// Placement.
    #[serde(default)]
    pub layout: Layout,
    /// Distance between neighbouring followers, m.
    #[serde(default = "default_spacing_m")]
    pub spacing_m: f64,
    /// Initial heading of every generated follower, rad.
    #[serde(default)]
    pub theta_rad: f64,
    /// ξ(0) of every generated follower, m/s.
    #[serde(default = "default_xi0")]
    pub xi0_mps: [f64; 2],
}

/// A formation that moves: every offset turns at `spin_radps` and scales by
/// `1 + growth_per_s·t` (`δ_i(t) = (1 + g t) R(Ω t) δ_i(0)`). Zero for a rigid formation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FormationMotion {
    /// Rotation rate Ω of the formation, rad/s.
    pub spin_radps: f64,
    /// Relative growth rate g of the formation, 1/s.
    pub growth_per_s: f64,
}

impl FormationMotion {
    /// True unless both rates are zero.
    pub fn is_moving(&self) -> bool {
        self.spin_radps != 0.0 || self.growth_per_s != 0.0
    }
}

/// Real-robot effects (`[realism]`), all off by default and in the `paper` preset.
///
/// When any of them is on, every robot runs as a sampled-data system at `step_s`
/// ([`crate::realism`]): its controller reads the pose it *measures* (wheel odometry and/or a
/// noisy pose), its command goes through an actuator delay and the base's limits, and the true
/// pose integrates the command actually applied. Metrics always use the true pose. Every
/// random draw is keyed by (`channel.seed`, robot index, step), so runs repeat exactly and
/// `robosync sweep --seeds` varies the noise too.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealismConfig {
    /// Enforce the base's speed and acceleration limits on the applied command (ROSbot
    /// defaults: |ν| ≤ 1.0 m/s, |ω| ≤ 3.14 rad/s, |ν̇| ≤ 1.0 m/s², |ω̇| ≤ 4 rad/s²).
    pub limits: bool,
    /// Largest |ν| with `limits`, m/s (default 1.0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_linear_mps: Option<f64>,
    /// Largest |ω| with `limits`, rad/s (default 3.14).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_angular_radps: Option<f64>,
    /// Largest |ν̇| with `limits`, m/s² (default 1.0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_linear_accel_mps2: Option<f64>,
    /// Largest |ω̇| with `limits`, rad/s² (default 4.0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_angular_accel_radps2: Option<f64>,
    /// The controller reads the pose integrated from its wheel encoders instead of the true
    /// pose.
    pub odometry: bool,
    /// Standard deviation of the relative wheel slip drawn for each wheel at every step:
    /// the encoders read `ω_applied·(1 + slip)`, dimensionless.
    pub slip_std: f64,
    /// Constant relative slip of the `[left, right]` wheel (a wheel-radius error), added to
    /// the random slip, dimensionless.
    pub slip_bias: [f64; 2],
    /// Standard deviation of the additive noise on each measured wheel speed, rad/s, drawn at
    /// every step.
    pub encoder_noise_std_radps: f64,
    /// Standard deviation of the noise on each measured position coordinate, m, drawn at
    /// every step (added to the odometry estimate, or to the true pose without odometry).
    pub pose_noise_std_m: f64,
    /// Standard deviation of the noise on the measured heading, rad, drawn at every step.
    pub heading_noise_std_rad: f64,
    /// Time between the controller's command and its application, s; a whole number of
    /// steps (0 for none). The base is at rest until the first command arrives.
    pub actuator_delay_s: f64,
}

impl RealismConfig {
    /// True when any effect is on (the robots then run through [`crate::realism`]).
    pub fn is_on(&self) -> bool {
        self.limits
            || self.odometry
            || self.pose_noise_std_m != 0.0
            || self.heading_noise_std_rad != 0.0
            || self.actuator_delay_s != 0.0
    }

    fn is_default(&self) -> bool {
        *self == RealismConfig::default()
    }

    /// The speed and acceleration limits when `limits` is on (ROSbot's for absent values).
    pub fn command_limits(&self) -> Option<crate::realism::Limits> {
        let d = crate::realism::Limits::ROSBOT;
        self.limits.then(|| crate::realism::Limits {
            max_linear_mps: self.max_linear_mps.unwrap_or(d.max_linear_mps),
            max_angular_radps: self.max_angular_radps.unwrap_or(d.max_angular_radps),
            max_linear_accel_mps2: self
                .max_linear_accel_mps2
                .unwrap_or(d.max_linear_accel_mps2),
            max_angular_accel_radps2: self
                .max_angular_accel_radps2
                .unwrap_or(d.max_angular_accel_radps2),
        })
    }

    /// Problems with these values, as `(field, value, allowed)` (`step_s` and `duration_s`
    /// of the scenario for the delay).
    fn problems(&self, step_s: f64, duration_s: f64) -> Vec<(String, String, String)> {
        let mut v = Vec::new();
        let mut push = |f: &str, value: String, allowed: &str| {
            v.push((format!("realism.{f}"), value, allowed.to_string()))
        };
        for (f, x) in [
            ("max_linear_mps", self.max_linear_mps),
            ("max_angular_radps", self.max_angular_radps),
            ("max_linear_accel_mps2", self.max_linear_accel_mps2),
            ("max_angular_accel_radps2", self.max_angular_accel_radps2),
        ] {
            let Some(x) = x else { continue };
            if !self.limits {
                push(
                    f,
                    fmt_f(x),
                    "no value while realism.limits = false: set realism.limits = true to enforce it, or remove it",
                );
            } else if !(x.is_finite() && x > 0.0) {
                push(
                    f,
                    fmt_f(x),
                    "a finite limit > 0 (or remove it for ROSbot's)",
                );
            }
        }
        let odometry_fields = [
            ("slip_std", self.slip_std),
            (
                "slip_bias",
                self.slip_bias[0].abs() + self.slip_bias[1].abs(),
            ),
            ("encoder_noise_std_radps", self.encoder_noise_std_radps),
        ];
        for (f, x) in odometry_fields {
            if !self.odometry && x != 0.0 {
                let value = if f == "slip_bias" {
                    format!("{:?}", self.slip_bias)
                } else {
                    fmt_f(x)
                };
                push(
                    f,
                    value,
                    "zero while realism.odometry = false (encoders only matter when the controller reads odometry): set realism.odometry = true, or remove it",
                );
            }
        }
        if !(self.slip_std.is_finite() && (0.0..=1.0).contains(&self.slip_std)) {
            push(
                "slip_std",
                fmt_f(self.slip_std),
                "a relative standard deviation in [0, 1], e.g. 0.02",
            );
        }
        if !self
            .slip_bias
            .iter()
            .all(|b| b.is_finite() && b.abs() < 1.0)
        {
            push(
                "slip_bias",
                format!("{:?}", self.slip_bias),
                "[left, right] relative slips in (−1, 1), e.g. [0.0, 0.01]",
            );
        }
        for (f, x, e) in [
            (
                "encoder_noise_std_radps",
                self.encoder_noise_std_radps,
                "0.1",
            ),
            ("pose_noise_std_m", self.pose_noise_std_m, "0.005"),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                push(
                    f,
                    fmt_f(x),
                    &format!("a finite standard deviation ≥ 0, e.g. {e}"),
                );
            }
        }
        let h = self.heading_noise_std_rad;
        if !(h.is_finite() && (0.0..=std::f64::consts::PI).contains(&h)) {
            push(
                "heading_noise_std_rad",
                fmt_f(h),
                "a standard deviation in [0, π] rad, e.g. 0.01",
            );
        }
        let d = self.actuator_delay_s;
        let whole = d == 0.0 || whole_multiple(d, step_s).is_some();
        if !(d.is_finite() && d >= 0.0 && d <= duration_s && whole) {
            push(
                "actuator_delay_s",
                fmt_f(d),
                &format!(
                    "0 or a whole multiple of step_s = {step_s} up to duration_s, e.g. {}",
                    step_s * 20.0
                ),
            );
        }
        v
    }

    /// The delay in whole steps (validated scenarios).
    pub fn delay_steps(&self, step_s: f64) -> usize {
        if self.actuator_delay_s == 0.0 {
            0
        } else {
            whole_multiple(self.actuator_delay_s, step_s).unwrap_or(0)
        }
    }
}

fn default_command_period_s() -> f64 {
    0.05
}

/// ROS 2 mode of the follower nodes (`[ros2]`, off by default and in the `paper` preset).
///
/// When enabled, `robosync follower` drives a ROS 2 robot instead of its built-in plant: it
/// takes its pose from `nav_msgs/msg/Odometry` on `<namespace>/odometry/filtered` and
/// publishes `geometry_msgs/msg/Twist` on `<namespace>/cmd_vel`, in CDR, on the key
/// expressions of `zenoh-bridge-ros2dds`. The simulator (`robosync run`) ignores it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Config {
    /// Drive ROS 2 robots from the follower nodes.
    #[serde(default)]
    pub enabled: bool,
    /// ROS namespace of each follower's robot; `{id}` stands for the robot id
    /// (`"/{id}"` gives `/follower/cmd_vel`). Empty: the topics `/cmd_vel` and
    /// `/odometry/filtered` of a robot without a namespace.
    #[serde(default)]
    pub namespace: String,
    /// Time between two published commands, s (the ROSbot stops after 0.5 s without one).
    #[serde(default = "default_command_period_s")]
    pub command_period_s: f64,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            enabled: false,
            namespace: String::new(),
            command_period_s: default_command_period_s(),
        }
    }
}

impl Ros2Config {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The namespace of robot `id` (`{id}` replaced).
    pub fn namespace_of(&self, id: &str) -> String {
        self.namespace.replace("{id}", id)
    }
}

/// Every parameter of an experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name; the default output folder is `out/<name>`.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// Simulated time, s.
    pub duration_s: f64,
    /// RK4 integration step, s.
    pub step_s: f64,
    /// Lower bound α on the desired speed ‖ṗ_d‖ that the controller assumes, m/s.
    pub alpha_mps: f64,
    /// The leader's desired trajectory.
    pub trajectory: TrajectoryKind,
    /// Wheel geometry and limits.
    pub robot_model: RobotModel,
    /// Controller gains by role.
    pub gains: GainSet,
    /// Follower control mode.
    pub follower: FollowerConfig,
    /// Who listens to whom.
    pub topology: Topology,
    /// Link timing and channel modes.
    pub link: LinkConfig,
    /// The channel model between robots (default: ideal).
    #[serde(default)]
    pub channel: ChannelConfig,
    /// Metric settings.
    pub metrics: MetricsConfig,
    /// Output settings.
    pub output: OutputConfig,
    /// Time-varying formation (default: rigid).
    #[serde(default)]
    pub formation: FormationMotion,
    /// Real-robot effects: limits, odometry, noise, actuator delay (default: all off).
    #[serde(default, skip_serializing_if = "RealismConfig::is_default")]
    pub realism: RealismConfig,
    /// Followers to generate (expanded into `robots` when the scenario is resolved).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet: Option<FleetGenerator>,
    /// ROS 2 mode of the follower nodes (default: off).
    #[serde(default, skip_serializing_if = "Ros2Config::is_default")]
    pub ros2: Ros2Config,
    /// The robots, leader included.
    pub robots: Vec<RobotConfig>,
}

/// The presets built into the binary.
pub const PRESETS: &[&str] = &["paper"];

impl Scenario {
    /// The seed's experiment (DESIGN §1): lemniscate a = 0.8 m, w₁ = 2π/50, w₂ = 2π/25,
    /// 50 s, both robots at the origin heading +x with ξ(0) = (0.1, 0.1), Λ₂ = 2I, Λ₃ = 3I,
    /// λ₁ = 2.5, ROSbot 2.0 PRO wheels, RK4 at 1 ms, frames every 20 ms.
    pub fn paper() -> Self {
        let robot = |id: &str, role| RobotConfig {
            id: id.into(),
            role,
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 0.0,
            xi0_mps: [0.1, 0.1],
            offset_m: [0.0, 0.0],
            gains: None,
            wrong_key_relative: None,
        };
        Scenario {
            name: "paper".into(),
            description:
                "Villalobos-Aranda et al.: leader on a lemniscate, one follower through a star"
                    .into(),
            duration_s: 50.0,
            step_s: 0.001,
            alpha_mps: 0.01,
            trajectory: TrajectoryKind::paper_lemniscate(),
            robot_model: RobotModel {
                wheel_radius_m: 0.0425,
                wheel_separation_m: 0.192,
                max_wheel_speed_radps: None,
            },
            gains: GainSet {
                leader: Gains::PAPER,
                follower: Gains::PAPER,
            },
            follower: FollowerConfig {
                mode: ControlMode::Paper,
            },
            topology: Topology {
                kind: TopologyKind::Star,
                edges: vec![],
                k: None,
                pinned: None,
            },
            link: LinkConfig {
                period_s: 0.02,
                cipher: Cipher::Chaos,
                overrides: vec![],
                masking: MaskVariant::PerSample,
                timeout_s: 0.5,
                replay_window: 1024,
                wrong_key_relative: 1e-6,
                key: paper_key_fields(),
                rekey_s: default_rekey_s(),
                restarts: vec![],
            },
            channel: ChannelConfig::default(),
            metrics: MetricsConfig { settle_s: 10.0 },
            output: OutputConfig {
                record_period_s: 0.01,
                recorded_followers: DEFAULT_RECORDED_FOLLOWERS,
            },
            formation: FormationMotion::default(),
            realism: RealismConfig::default(),
            fleet: None,
            ros2: Ros2Config::default(),
            robots: vec![
                robot("leader", Role::Leader),
                robot("follower", Role::Follower),
            ],
        }
    }

    /// The paper experiment with `followers` followers on a line 0.5 m apart behind the leader
    /// (a star, paper gains, the chaotic mask): the fleet of `robosync bench sim`.
    pub fn star_fleet(followers: usize, duration_s: f64) -> Result<Self, ScenarioError> {
        let mut s = Scenario::paper();
        s.name = format!("star-{followers}");
        s.duration_s = duration_s;
        s.metrics.settle_s = s.metrics.settle_s.min(duration_s);
        s.output.record_period_s = duration_s;
        s.robots.truncate(1);
        s.fleet = Some(FleetGenerator {
            followers,
            layout: Layout::Line,
            spacing_m: 0.5,
            theta_rad: 0.0,
            xi0_mps: [0.1, 0.1],
        });
        s.expand_fleet()?;
        Ok(s)
    }

    /// Appends the followers of `fleet` to `robots` (ids `f1`, `f2`, …) and clears it.
    pub fn expand_fleet(&mut self) -> Result<(), ScenarioError> {
        let Some(g) = self.fleet.take() else {
            return Ok(());
        };
        let bad = |field: &str, value: String, allowed: &str| {
            ScenarioError::Invalid(vec![FieldError {
                field: field.into(),
                value,
                allowed: allowed.into(),
            }])
        };
        if g.followers == 0 || g.followers > 10_000_000 {
            return Err(bad(
                "fleet.followers",
                g.followers.to_string(),
                "between 1 and 10000000",
            ));
        }
        if !(g.spacing_m.is_finite() && g.spacing_m > 0.0) {
            return Err(bad(
                "fleet.spacing_m",
                fmt_f(g.spacing_m),
                "a distance > 0 in metres, e.g. 0.5",
            ));
        }
        let origin = self
            .robots
            .iter()
            .find(|r| r.role == Role::Leader)
            .map(|r| Vec2::new(r.x_m, r.y_m))
            .unwrap_or(Vec2::ZERO);
        let n = g.followers;
        let columns = (n as f64).sqrt().ceil().max(1.0) as usize;
        let rows = n.div_ceil(columns);
        let radius = (g.spacing_m * n as f64 / std::f64::consts::TAU).max(g.spacing_m);
        self.robots.reserve(n);
        for k in 1..=n {
            let p = match g.layout {
                Layout::Line => origin - Vec2::new(g.spacing_m * k as f64, 0.0),
                Layout::Ring => {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    origin + Vec2::new(a.cos(), a.sin()) * radius
                }
                Layout::Grid => {
                    let (row, col) = ((k - 1) / columns, (k - 1) % columns);
                    let y = g.spacing_m * (row as f64 - (rows as f64 - 1.0) / 2.0);
                    origin - Vec2::new(g.spacing_m * (col + 1) as f64, y)
                }
            };
            self.robots.push(RobotConfig {
                id: format!("f{k}"),
                role: Role::Follower,
                x_m: p.x,
                y_m: p.y,
                theta_rad: g.theta_rad,
                xi0_mps: g.xi0_mps,
                offset_m: [0.0, 0.0],
                gains: None,
                wrong_key_relative: None,
            });
        }
        Ok(())
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Result<Self, ScenarioError> {
        match name {
            "paper" => Ok(Self::paper()),
            other => Err(ScenarioError::UnknownPreset(other.to_string())),
        }
    }

    /// Parses TOML text (no overrides, no validation).
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        Self::from_value(parse_toml(text)?)
    }

    /// Deserialises a TOML tree; errors carry the dotted path of the field.
    pub fn from_value(value: toml::Value) -> Result<Self, ScenarioError> {
        serde_path_to_error::deserialize(value).map_err(|e| ScenarioError::Field {
            path: e.path().to_string(),
            message: e.inner().to_string(),
        })
    }

    /// This scenario as a TOML tree (to apply overrides to a preset).
    pub fn to_value(&self) -> Result<toml::Value, ScenarioError> {
        toml::Value::try_from(self).map_err(|e| ScenarioError::Serialize(e.to_string()))
    }

    /// This scenario as TOML text.
    pub fn to_toml(&self) -> Result<String, ScenarioError> {
        toml::to_string_pretty(self).map_err(|e| ScenarioError::Serialize(e.to_string()))
    }

    /// Index of the leader in `robots` (validated scenarios have exactly one).
    pub fn leader_index(&self) -> usize {
        self.robots
            .iter()
            .position(|r| r.role == Role::Leader)
            .unwrap_or(0)
    }

    /// Gains of robot `i`.
    pub fn gains_of(&self, i: usize) -> Gains {
        let r = &self.robots[i];
        r.gains.unwrap_or(match r.role {
            Role::Leader => self.gains.leader,
            Role::Follower => self.gains.follower,
        })
    }

    /// The channel mode of the link from robot `from` to robot `to`.
    pub fn cipher_of(&self, from: usize, to: usize) -> Cipher {
        let (f, t) = (&self.robots[from].id, &self.robots[to].id);
        self.link
            .overrides
            .iter()
            .rev()
            .find(|o| &o.from == f && &o.to == t)
            .map(|o| o.cipher)
            .unwrap_or(self.link.cipher)
    }

    /// Integration steps per link frame (validated scenarios: a whole number ≥ 1).
    pub fn steps_per_frame(&self) -> usize {
        whole_multiple(self.link.period_s, self.step_s).unwrap_or(1)
    }

    /// Integration steps per recorded row.
    pub fn steps_per_record(&self) -> usize {
        whole_multiple(self.output.record_period_s, self.step_s).unwrap_or(1)
    }

    /// Number of integration steps.
    pub fn step_count(&self) -> usize {
        (self.duration_s / self.step_s).round() as usize
    }

    /// The coupling graph over `robots` (index = position in the list). Call on a validated
    /// scenario; otherwise the first problem is returned as a field error.
    pub fn graph(&self) -> Result<Digraph, FieldError> {
        let leader = self.leader_index();
        let n = self.robots.len();
        let followers: Vec<usize> = (0..n).filter(|&i| i != leader).collect();
        let mut edges: Vec<(usize, usize)> = Vec::new();
        match self.topology.kind {
            TopologyKind::Star => edges.extend(followers.iter().map(|&i| (i, leader))),
            TopologyKind::Chain | TopologyKind::Ring => {
                let mut prev = leader;
                for &i in &followers {
                    edges.push((i, prev));
                    prev = i;
                }
                if self.topology.kind == TopologyKind::Ring && followers.len() > 1 {
                    edges.push((followers[0], prev));
                }
            }
            TopologyKind::Complete => {
                for &i in &followers {
                    edges.push((i, leader));
                    edges.extend(followers.iter().filter(|&&j| j != i).map(|&j| (i, j)));
                }
            }
            TopologyKind::KNearest => {
                let k = self.topology.k.unwrap_or(0);
                let start = |i: usize| Vec2::new(self.robots[i].x_m, self.robots[i].y_m);
                for &i in &followers {
                    let mut others: Vec<usize> = (0..n).filter(|&j| j != i).collect();
                    // Stable sort: equal distances keep list order.
                    others.sort_by(|&a, &b| {
                        (start(a) - start(i))
                            .norm_sq()
                            .total_cmp(&(start(b) - start(i)).norm_sq())
                    });
                    edges.extend(others.into_iter().take(k).map(|j| (i, j)));
                }
            }
            TopologyKind::Edges => {
                for (e, [listener, sender]) in self.topology.edges.iter().enumerate() {
                    let find = |id: &String, side: usize| {
                        self.robots
                            .iter()
                            .position(|r| &r.id == id)
                            .ok_or_else(|| FieldError {
                                field: format!("topology.edges[{e}][{side}]"),
                                value: format!("{id:?}"),
                                allowed: format!(
                                    "the id of a robot in `robots`: {}",
                                    self.robots
                                        .iter()
                                        .map(|r| r.id.as_str())
                                        .collect::<Vec<_>>()
                                        .join(", ")
                                ),
                            })
                    };
                    let (i, j) = (find(listener, 0)?, find(sender, 1)?);
                    if i == leader {
                        return Err(FieldError {
                            field: format!("topology.edges[{e}]"),
                            value: format!("[{listener:?}, {sender:?}]"),
                            allowed: "edges into the leader: the leader tracks the desired trajectory and listens to nobody; remove this edge".into(),
                        });
                    }
                    edges.push((i, j));
                }
            }
        }
        if let Some(pinned) = &self.topology.pinned {
            let mut pin = vec![false; n];
            for (k, id) in pinned.iter().enumerate() {
                match self.robots.iter().position(|r| &r.id == id) {
                    Some(i) if i != leader => pin[i] = true,
                    _ => return Err(FieldError {
                        field: format!("topology.pinned[{k}]"),
                        value: format!("{id:?}"),
                        allowed:
                            "the id of a follower in `robots` (the leader is not pinned to itself)"
                                .into(),
                    }),
                }
            }
            edges.retain(|&(i, j)| j != leader || pin[i]);
            for (i, &p) in pin.iter().enumerate() {
                if p && !edges.contains(&(i, leader)) {
                    edges.push((i, leader));
                }
            }
        }
        Digraph::from_edges(n, &edges).map_err(|e| FieldError {
            field: "topology.edges".into(),
            value: format!("{:?}", self.topology.edges),
            allowed: format!("a simple directed graph: {e}"),
        })
    }

    /// Checks every field; returns all problems found (empty: the scenario can run).
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let mut errs = Vec::new();
        let mut push = |field: &str, value: String, allowed: &str| {
            errs.push(FieldError {
                field: field.into(),
                value,
                allowed: allowed.into(),
            });
        };
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if self.name.trim().is_empty() || self.name.contains(['/', '\\']) {
            push(
                "name",
                format!("{:?}", self.name),
                "a non-empty name without slashes (it names the output folder)",
            );
        }
        if !positive(self.duration_s) {
            push(
                "duration_s",
                fmt_f(self.duration_s),
                "a finite number of seconds > 0, e.g. 50.0",
            );
        }
        if !positive(self.step_s) || self.step_s > self.duration_s {
            push(
                "step_s",
                fmt_f(self.step_s),
                "a finite step > 0 and ≤ duration_s, e.g. 0.001",
            );
        }
        if !positive(self.alpha_mps) {
            push(
                "alpha_mps",
                fmt_f(self.alpha_mps),
                "a speed bound > 0 in m/s, e.g. 0.01",
            );
        }
        if positive(self.step_s) {
            if whole_multiple(self.link.period_s, self.step_s).is_none() {
                push(
                    "link.period_s",
                    fmt_f(self.link.period_s),
                    &format!(
                        "a whole multiple (≥ 1) of step_s = {}, e.g. {}",
                        self.step_s,
                        self.step_s * 20.0
                    ),
                );
            }
            if whole_multiple(self.output.record_period_s, self.step_s).is_none() {
                push(
                    "output.record_period_s",
                    fmt_f(self.output.record_period_s),
                    &format!(
                        "a whole multiple (≥ 1) of step_s = {}, e.g. {}",
                        self.step_s,
                        self.step_s * 10.0
                    ),
                );
            }
        }
        if !(self.metrics.settle_s.is_finite()
            && self.metrics.settle_s >= 0.0
            && self.metrics.settle_s <= self.duration_s)
        {
            push(
                "metrics.settle_s",
                fmt_f(self.metrics.settle_s),
                "a time in [0, duration_s] seconds",
            );
        }
        let any_chaos = self.link.cipher.uses_chaos()
            || self.link.overrides.iter().any(|o| o.cipher.uses_chaos());
        if any_chaos {
            if let Err(e) = self.link.chaos_key().validate() {
                push("link.key", format!("{:?}", self.link.key), &e.to_string());
            }
        }
        if !(self.link.timeout_s.is_finite() && self.link.timeout_s > self.link.period_s) {
            push(
                "link.timeout_s",
                fmt_f(self.link.timeout_s),
                "a time in seconds longer than link.period_s (default 0.5, ROSbot's cmd_vel timeout)",
            );
        }
        let w = self.link.replay_window;
        if w == 0 || w % 64 != 0 || w > 1 << 20 {
            push(
                "link.replay_window",
                w.to_string(),
                "a multiple of 64 between 64 and 1048576 frames (default 1024)",
            );
        }
        if !(self.link.rekey_s.is_finite() && self.link.rekey_s > self.link.period_s) {
            push(
                "link.rekey_s",
                fmt_f(self.link.rekey_s),
                "a time in seconds longer than link.period_s (default 120, the session rekey age)",
            );
        }
        for (k, r) in self.link.restarts.iter().enumerate() {
            if !self.robots.iter().any(|x| x.id == r.robot) {
                push(
                    &format!("link.restarts[{k}].robot"),
                    format!("{:?}", r.robot),
                    "the id of a robot in `robots`",
                );
            }
            if !(r.t_s.is_finite() && r.t_s >= 0.0) {
                push(
                    &format!("link.restarts[{k}].t_s"),
                    fmt_f(r.t_s),
                    "a time in seconds ≥ 0 within the run",
                );
            }
        }
        for (k, o) in self.link.overrides.iter().enumerate() {
            for (side, id) in [("from", &o.from), ("to", &o.to)] {
                if !self.robots.iter().any(|r| &r.id == id) {
                    push(
                        &format!("link.overrides[{k}].{side}"),
                        format!("{id:?}"),
                        "the id of a robot in `robots`",
                    );
                }
            }
        }
        if let Err(e) = self.channel.params().validate() {
            push(&format!("channel.{}", e.field), fmt_f(e.value), e.expected);
        }
        let wk = self.link.wrong_key_relative;
        if !(wk.is_finite() && wk != 0.0) {
            push(
                "link.wrong_key_relative",
                fmt_f(wk),
                "a finite, non-zero relative error, e.g. 1e-6",
            );
        }
        let fm = self.formation;
        for (f, v) in [
            ("formation.spin_radps", fm.spin_radps),
            ("formation.growth_per_s", fm.growth_per_s),
        ] {
            if !v.is_finite() {
                push(f, fmt_f(v), "a finite rate (0 for a rigid formation)");
            }
        }
        if fm.growth_per_s.is_finite() && 1.0 + fm.growth_per_s * self.duration_s <= 0.0 {
            push(
                "formation.growth_per_s",
                fmt_f(fm.growth_per_s),
                "a rate with 1 + growth_per_s·duration_s > 0 (the formation must not shrink through zero)",
            );
        }
        for (f, value, allowed) in self.realism.problems(self.step_s, self.duration_s) {
            push(&f, value, &allowed);
        }
        let m = &self.robot_model;
        if !positive(m.wheel_radius_m) {
            push(
                "robot_model.wheel_radius_m",
                fmt_f(m.wheel_radius_m),
                "a radius > 0 in metres, e.g. 0.0425",
            );
        }
        if !positive(m.wheel_separation_m) {
            push(
                "robot_model.wheel_separation_m",
                fmt_f(m.wheel_separation_m),
                "a distance > 0 in metres, e.g. 0.192",
            );
        }
        if let Some(w) = m.max_wheel_speed_radps {
            if !positive(w) {
                push(
                    "robot_model.max_wheel_speed_radps",
                    fmt_f(w),
                    "a speed > 0 in rad/s, or remove the field for no limit",
                );
            }
        }
        for (role, g) in [
            ("leader", &self.gains.leader),
            ("follower", &self.gains.follower),
        ] {
            if let Err(e) = g.validate() {
                push(&format!("gains.{role}"), format!("{g:?}"), &e.to_string());
            }
        }
        let mut traj_ok = true;
        for (f, v) in self.trajectory.fields() {
            if !v.is_finite() {
                traj_ok = false;
                push(&format!("trajectory.{f}"), fmt_f(v), "a finite number");
            }
        }
        let leaders: Vec<usize> = (0..self.robots.len())
            .filter(|&i| self.robots[i].role == Role::Leader)
            .collect();
        if leaders.len() != 1 {
            push(
                "robots",
                format!("{} leaders", leaders.len()),
                "exactly one robot with role = \"leader\"",
            );
        }
        if self.robots.len() < 2 {
            push(
                "robots",
                format!("{} robots", self.robots.len()),
                "a leader and at least one follower",
            );
        }
        let mut first_with_id: std::collections::HashMap<&str, usize> =
            std::collections::HashMap::new();
        for (i, r) in self.robots.iter().enumerate() {
            first_with_id.entry(r.id.as_str()).or_insert(i);
        }
        for (i, r) in self.robots.iter().enumerate() {
            let at = |f: &str| format!("robots[{i}].{f}");
            if r.id.trim().is_empty() {
                push(&at("id"), format!("{:?}", r.id), "a non-empty name");
            }
            if let Some(&j) = first_with_id.get(r.id.as_str()).filter(|&&j| j != i) {
                push(
                    &at("id"),
                    format!("{:?}", r.id),
                    &format!("a unique id (robots[{j}] has it too)"),
                );
            }
            for (f, v) in [("x_m", r.x_m), ("y_m", r.y_m), ("theta_rad", r.theta_rad)] {
                if !v.is_finite() {
                    push(&at(f), fmt_f(v), "a finite number");
                }
            }
            let xi = Vec2::from(r.xi0_mps);
            if !xi.is_finite() || xi.norm() == 0.0 {
                push(
                    &at("xi0_mps"),
                    format!("{:?}", r.xi0_mps),
                    "a finite vector with ‖ξ(0)‖ ≠ 0 (r_d = ξ/‖ξ‖ is undefined at zero), e.g. [0.1, 0.1]",
                );
            }
            if !Vec2::from(r.offset_m).is_finite()
                || (r.role == Role::Leader && r.offset_m != [0.0, 0.0])
            {
                push(
                    &at("offset_m"),
                    format!("{:?}", r.offset_m),
                    if r.role == Role::Leader {
                        "[0.0, 0.0] for the leader: offsets are relative to the leader"
                    } else {
                        "a finite offset in metres"
                    },
                );
            }
            if let Some(g) = &r.gains {
                if let Err(e) = g.validate() {
                    push(&at("gains"), format!("{g:?}"), &e.to_string());
                }
            }
            if let Some(w) = r.wrong_key_relative {
                if !(w.is_finite() && w != 0.0) || r.role == Role::Leader || !any_chaos {
                    push(
                        &at("wrong_key_relative"),
                        fmt_f(w),
                        "a finite, non-zero relative error on a follower, with a chaos link mode; remove it otherwise",
                    );
                }
            }
        }
        match (self.topology.kind, self.topology.k) {
            (TopologyKind::KNearest, None) => push(
                "topology.k",
                "missing".into(),
                "the number of neighbours each follower listens to, e.g. k = 3",
            ),
            (TopologyKind::KNearest, Some(k)) if k == 0 || k >= self.robots.len() => push(
                "topology.k",
                k.to_string(),
                &format!("1 ≤ k < the number of robots ({})", self.robots.len()),
            ),
            (TopologyKind::KNearest, _) | (_, None) => {}
            (_, Some(k)) => push(
                "topology.k",
                k.to_string(),
                "k only with kind = \"k_nearest\"; remove it or set topology.kind = \"k_nearest\"",
            ),
        }
        let r2 = &self.ros2;
        if !(r2.command_period_s.is_finite()
            && r2.command_period_s >= self.step_s
            && r2.command_period_s < 0.5)
        {
            push(
                "ros2.command_period_s",
                fmt_f(r2.command_period_s),
                "a time in seconds ≥ step_s and < 0.5 (the ROSbot stops after 0.5 s without a command), e.g. 0.05",
            );
        }
        for r in self.robots.iter().filter(|r| r.role == Role::Follower) {
            if let Err(e) = robosync_ros::names::check_namespace(&r2.namespace_of(&r.id)) {
                push(
                    "ros2.namespace",
                    format!("{:?} (for robot {:?})", r2.namespace, r.id),
                    &format!("{e}; {{id}} stands for the robot id"),
                );
                break;
            }
        }
        if self.topology.kind != TopologyKind::Edges && !self.topology.edges.is_empty() {
            push(
                "topology.edges",
                format!("{} edges", self.topology.edges.len()),
                "edges only with kind = \"edges\"; remove them or set topology.kind = \"edges\"",
            );
        }
        if leaders.len() == 1 && errs.is_empty() {
            match self.graph() {
                Err(e) => errs.push(e),
                Ok(g) => {
                    let lost = g.unreachable_from(leaders[0]);
                    if !lost.is_empty() {
                        let ids: Vec<&str> =
                            lost.iter().map(|&i| self.robots[i].id.as_str()).collect();
                        errs.push(FieldError {
                            field: "topology".into(),
                            value: format!("{:?}", self.topology.kind),
                            allowed: format!(
                                "a graph in which every follower is reachable from the leader; not reachable: {} (add an edge from a reachable robot to each)",
                                ids.join(", ")
                            ),
                        });
                    }
                }
            }
        }
        if traj_ok && errs.is_empty() {
            if let Err(m) = check_speed(
                &self.trajectory,
                self.duration_s,
                self.step_s,
                self.alpha_mps,
            ) {
                errs.push(FieldError {
                    field: "trajectory".into(),
                    value: format!("‖ṗ_d‖ = {:.6} m/s at t = {:.3} s", m.speed_mps, m.t_s),
                    allowed: format!(
                        "a trajectory whose speed stays above alpha_mps = {} over the run (the controller assumes ‖ṗ_d(t)‖ > α > 0)",
                        self.alpha_mps
                    ),
                });
            }
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(ScenarioError::Invalid(errs))
        }
    }
}

fn fmt_f(v: f64) -> String {
    format!("{v}")
}

/// `Some(n)` when `x = n·step` for a whole n ≥ 1 (to 1e-9 relative).
fn whole_multiple(x: f64, step: f64) -> Option<usize> {
    if !(x.is_finite() && step.is_finite() && step > 0.0 && x > 0.0) {
        return None;
    }
    let q = x / step;
    let n = q.round();
    (n >= 1.0 && (q - n).abs() <= 1e-9 * n.max(1.0)).then_some(n as usize)
}

/// One invalid field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    /// Dotted path, e.g. `robots[1].xi0_mps`.
    pub field: String,
    /// The value found.
    pub value: String,
    /// What is allowed instead, and how to fix it.
    pub allowed: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}` = {}: allowed is {}",
            self.field, self.value, self.allowed
        )
    }
}

/// Why a scenario cannot run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The TOML text does not parse.
    #[error("the scenario is not valid TOML: {0}")]
    Toml(String),
    /// A field is unknown, missing or of the wrong type.
    #[error("scenario field `{path}`: {message}")]
    Field {
        /// Dotted path of the field (`.` for the top level).
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Values out of range or inconsistent.
    #[error("the scenario is invalid:\n{}", .0.iter().map(|e| format!("  - {e}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<FieldError>),
    /// No preset of this name.
    #[error("unknown preset {0:?}; the presets are: {list}", list = PRESETS.join(", "))]
    UnknownPreset(String),
    /// A `--set` argument that cannot be applied.
    #[error("--set {arg}: {reason}")]
    BadSet {
        /// The argument as given.
        arg: String,
        /// Why it cannot be applied.
        reason: String,
    },
    /// The scenario could not be written as TOML.
    #[error("cannot write the scenario as TOML: {0}")]
    Serialize(String),
}

/// Parses TOML text into a tree.
pub fn parse_toml(text: &str) -> Result<toml::Value, ScenarioError> {
    text.parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| ScenarioError::Toml(e.to_string()))
}

/// Applies one `dotted.key=value` override to a scenario tree. Path segments are table keys
/// or array indices (`robots.1.theta_rad`); the value is read as TOML (`0.5`, `"chain"`,
/// `[0.1, 0.2]`, `true`) and, failing that, as a string (`--set topology.kind=chain`).
pub fn apply_set(tree: &mut toml::Value, arg: &str) -> Result<(), ScenarioError> {
    let bad = |reason: String| ScenarioError::BadSet {
        arg: arg.to_string(),
        reason,
    };
    let (path, raw) = arg
        .split_once('=')
        .ok_or_else(|| bad("expected dotted.key=value, e.g. --set link.period_s=0.05".into()))?;
    let path = path.trim();
    if path.is_empty() {
        return Err(bad("the key is empty".into()));
    }
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.trim().to_string()),
    };
    let segments: Vec<&str> = path.split('.').collect();
    let mut node = tree;
    let mut walked = String::new();
    for (k, seg) in segments.iter().enumerate() {
        let last = k + 1 == segments.len();
        let here = if walked.is_empty() {
            seg.to_string()
        } else {
            format!("{walked}.{seg}")
        };
        node = match node {
            toml::Value::Table(t) => {
                if last {
                    t.insert(seg.to_string(), value);
                    return Ok(());
                }
                t.entry(seg.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            }
            toml::Value::Array(a) => {
                let idx: usize = seg.parse().map_err(|_| {
                    bad(format!(
                        "`{walked}` is a list; use a number to index it, e.g. {walked}.0"
                    ))
                })?;
                let len = a.len();
                let slot = a.get_mut(idx).ok_or_else(|| {
                    bad(format!(
                        "`{walked}` has {len} entries (0..{len}); index {idx} does not exist"
                    ))
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(bad(format!(
                    "`{walked}` is a value, not a table; `{here}` cannot be set"
                )))
            }
        };
        walked = here;
    }
    Ok(())
}

/// Where a scenario comes from.
#[derive(Clone, Debug)]
pub enum Source {
    /// A built-in preset by name.
    Preset(String),
    /// TOML text (with a label for messages, usually the path).
    Toml {
        /// The text.
        text: String,
    },
}

/// Builds a validated scenario from a source and `--set` overrides.
pub fn resolve(source: &Source, sets: &[String]) -> Result<Scenario, ScenarioError> {
    let mut tree = match source {
        Source::Preset(name) => Scenario::preset(name)?.to_value()?,
        Source::Toml { text } => parse_toml(text)?,
    };
    for s in sets {
        apply_set(&mut tree, s)?;
    }
    let mut sc = Scenario::from_value(tree)?;
    sc.expand_fleet()?;
    sc.validate()?;
    Ok(sc)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn invalid_fields(r: Result<Scenario, ScenarioError>) -> Vec<FieldError> {
        match r {
            Err(ScenarioError::Invalid(v)) => v,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    fn with(sets: &[&str]) -> Result<Scenario, ScenarioError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        resolve(&Source::Preset("paper".into()), &sets)
    }

    #[test]
    fn paper_preset_is_valid_and_round_trips_through_toml() {
        let p = Scenario::paper();
        p.validate().unwrap();
        assert_eq!(Scenario::from_toml(&p.to_toml().unwrap()).unwrap(), p);
    }

    #[test]
    fn paper_preset_equals_the_shipped_file() {
        let text = include_str!("../../../scenarios/paper.toml");
        assert_eq!(Scenario::from_toml(text).unwrap(), Scenario::paper());
    }

    #[test]
    fn set_overrides_nested_fields_and_list_entries() {
        let s = with(&[
            "link.period_s=0.05",
            "robots.1.theta_rad=3.0",
            "follower.mode=feedforward",
            "gains.follower.lambda1=4",
        ])
        .unwrap();
        assert_eq!(s.link.period_s, 0.05);
        assert_eq!(s.robots[1].theta_rad, 3.0);
        assert_eq!(s.follower.mode, ControlMode::Feedforward);
        assert_eq!(s.gains.follower.lambda1, 4.0);
    }

    #[test]
    fn set_errors_say_what_is_wrong() {
        let e = with(&["robots.7.x_m=1"]).unwrap_err().to_string();
        assert!(e.contains("2 entries"), "{e}");
        let e = with(&["duration_s.x=1"]).unwrap_err().to_string();
        assert!(e.contains("not a table"), "{e}");
        let e = with(&["no_equals"]).unwrap_err().to_string();
        assert!(e.contains("dotted.key=value"), "{e}");
        let e = with(&["link.perod_s=0.1"]).unwrap_err().to_string();
        assert!(e.contains("link") && e.contains("perod_s"), "{e}");
        let e = with(&["duration_s=\"long\""]).unwrap_err().to_string();
        assert!(e.contains("duration_s"), "{e}");
    }

    #[test]
    fn zero_xi_is_refused() {
        let f = invalid_fields(with(&["robots.1.xi0_mps=[0.0, 0.0]"]));
        assert_eq!(f[0].field, "robots[1].xi0_mps");
        assert!(f[0].allowed.contains("‖ξ(0)‖ ≠ 0"));
    }

    #[test]
    fn gains_not_positive_definite_are_refused() {
        let f = invalid_fields(with(&["gains.leader.lambda2=[[1.0, 0.0], [0.0, -2.0]]"]));
        assert_eq!(f[0].field, "gains.leader");
        assert!(f[0].allowed.contains("lambda2") && f[0].allowed.contains("positive definite"));
        let f = invalid_fields(with(&["gains.follower.lambda1=-1"]));
        assert_eq!(f[0].field, "gains.follower");
    }

    #[test]
    fn period_must_be_a_multiple_of_the_step() {
        let f = invalid_fields(with(&["link.period_s=0.0155"]));
        assert_eq!(f[0].field, "link.period_s");
        assert!(f[0].allowed.contains("multiple"));
        assert!(with(&["link.period_s=0.001"]).is_ok());
    }

    #[test]
    fn unknown_robot_in_an_edge_is_named() {
        let f = invalid_fields(with(&[
            "topology.kind=edges",
            "topology.edges=[[\"follower\", \"ghost\"]]",
        ]));
        assert_eq!(f[0].field, "topology.edges[0][1]");
        assert!(f[0].value.contains("ghost") && f[0].allowed.contains("leader, follower"));
    }

    #[test]
    fn unreachable_follower_is_refused() {
        let f = invalid_fields(with(&["topology.kind=edges", "topology.edges=[]"]));
        assert_eq!(f[0].field, "topology");
        assert!(f[0].allowed.contains("not reachable: follower"));
    }

    #[test]
    fn slow_trajectory_is_refused() {
        let f = invalid_fields(with(&["alpha_mps=0.5"]));
        assert_eq!(f[0].field, "trajectory");
        assert!(f[0].value.contains("m/s at t ="));
    }

    #[test]
    fn non_finite_numbers_are_refused() {
        let f = invalid_fields(with(&["robots.0.x_m=nan"]));
        assert_eq!(f[0].field, "robots[0].x_m");
        let f = invalid_fields(with(&["trajectory.amplitude_m=inf"]));
        assert_eq!(f[0].field, "trajectory.amplitude_m");
        let f = invalid_fields(with(&["duration_s=-inf"]));
        assert!(f.iter().any(|e| e.field == "duration_s"));
    }

    #[test]
    fn leader_count_and_ids_are_checked() {
        let f = invalid_fields(with(&["robots.1.role=leader"]));
        assert!(f
            .iter()
            .any(|e| e.field == "robots" && e.value == "2 leaders"));
        let f = invalid_fields(with(&["robots.1.id=leader"]));
        assert!(f.iter().any(|e| e.field == "robots[1].id"));
    }

    #[test]
    fn realism_values_are_checked_and_named() {
        assert!(!Scenario::paper().realism.is_on());
        let f = invalid_fields(with(&["realism.actuator_delay_s=0.0155"]));
        assert_eq!(f[0].field, "realism.actuator_delay_s");
        assert!(f[0].allowed.contains("whole multiple"), "{}", f[0].allowed);
        let f = invalid_fields(with(&["realism.slip_std=0.1"]));
        assert_eq!(f[0].field, "realism.slip_std");
        assert!(f[0].allowed.contains("realism.odometry = true"));
        let f = invalid_fields(with(&["realism.max_linear_mps=0.5"]));
        assert_eq!(f[0].field, "realism.max_linear_mps");
        assert!(f[0].allowed.contains("realism.limits = true"));
        let f = invalid_fields(with(&[
            "realism.limits=true",
            "realism.max_angular_radps=-1",
        ]));
        assert_eq!(f[0].field, "realism.max_angular_radps");
        let f = invalid_fields(with(&["realism.pose_noise_std_m=-0.1"]));
        assert_eq!(f[0].field, "realism.pose_noise_std_m");
        let f = invalid_fields(with(&[
            "realism.odometry=true",
            "realism.slip_bias=[0.0, 1.5]",
        ]));
        assert_eq!(f[0].field, "realism.slip_bias");
        let e = with(&["realism.slip=0.1"]).unwrap_err().to_string();
        assert!(e.contains("realism") && e.contains("slip"), "{e}");
        let s = with(&[
            "realism.limits=true",
            "realism.max_linear_mps=0.5",
            "realism.actuator_delay_s=0.02",
        ])
        .unwrap();
        assert!(s.realism.is_on());
        assert_eq!(s.realism.delay_steps(s.step_s), 20);
        let l = s.realism.command_limits().unwrap();
        assert_eq!(l.max_linear_mps, 0.5);
        assert_eq!(
            l.max_angular_radps,
            crate::realism::Limits::ROSBOT.max_angular_radps
        );
        // The table survives the TOML round trip.
        assert_eq!(Scenario::from_toml(&s.to_toml().unwrap()).unwrap(), s);
    }

    #[test]
    fn missing_field_is_named() {
        let mut tree = Scenario::paper().to_value().unwrap();
        tree.as_table_mut().unwrap().remove("step_s");
        let e = Scenario::from_value(tree).unwrap_err().to_string();
        assert!(e.contains("step_s"), "{e}");
    }
}
