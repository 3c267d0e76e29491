//! The scenario schema: every section of a scenario file as a type, with its defaults.

use crate::error::{whole_multiple, ScenarioError};
use robosync_chaos::{ChaosKey, KeyFields, MaskVariant};
use robosync_core::trajectory::TrajectoryKind;
use robosync_core::{ControlMode, Gains};
use robosync_link::ChannelParams;
use serde::{Deserialize, Serialize};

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
    /// `paper` (the paper's (28)) or `feedforward` (adds the sender's ξ̇, erratum E7).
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

/// How frames are protected: the channel mode of a link (`none`, `chaos`, `aead`,
/// `chaos+aead`, `session`, `chaos+session`; `plain` is read as `none`), the one type of
/// `robosync-link`.
pub use robosync_link::Mode;

/// A different channel mode for one link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkOverride {
    /// Sender id.
    pub from: String,
    /// Receiver id.
    pub to: String,
    /// The mode of this link.
    pub cipher: Mode,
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

pub(crate) fn paper_key_fields() -> KeyFields {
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

pub(crate) fn default_rekey_s() -> f64 {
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
    pub cipher: Mode,
    /// Links with another mode than `cipher`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<LinkOverride>,
    /// `per_sample` (the paper's: one chaotic sample masks every value of a frame) or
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
    /// handshake's rekey age); simulated time, in the simulator and on real nodes alike.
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

/// The seeded channel model every link goes through (default: ideal): the seed and the link
/// crate's own [`ChannelParams`], in one `[channel]` table.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ChannelConfig {
    /// Seed of the channel model, of the simulation's pre-shared AEAD secret and of the
    /// `[realism]` noise (each its own stream).
    pub seed: u64,
    /// Loss, delay, jitter, duplication and reordering.
    #[serde(flatten)]
    pub model: ChannelParams,
}

impl<'de> Deserialize<'de> for ChannelConfig {
    /// `seed`, and every other key read by [`ChannelParams`] (which refuses unknown ones).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut table = toml::Table::deserialize(d)?;
        let seed = match table.remove("seed") {
            None => 0,
            Some(v) => u64::deserialize(v).map_err(|e| D::Error::custom(format!("seed: {e}")))?,
        };
        let model =
            ChannelParams::deserialize(toml::Value::Table(table)).map_err(D::Error::custom)?;
        Ok(ChannelConfig { seed, model })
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
    /// The followers' formation points: `layout` (default: each follower's offset is its
    /// start relative to the leader's, so the fleet keeps its shape), `none` (offset zero:
    /// every follower tracks the leader's own point, a collapsing formation) or `swap` (each
    /// follower's point is its start mirrored through the centre of the followers' starts:
    /// they exchange places through the centre; every follower then starts facing the
    /// centre, turned by `theta_rad`, with ξ(0) of the norm of `xi0_mps` along its heading).
    #[serde(default)]
    pub formation: FleetFormation,
}

/// Where generated followers' formation points are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FleetFormation {
    /// The layout itself.
    #[default]
    Layout,
    /// Offset zero for every follower.
    None,
    /// The start mirrored through the followers' centre.
    Swap,
}

fn default_true() -> bool {
    true
}

fn default_safety_radius_m() -> f64 {
    0.3
}

fn default_safety_gain_per_s() -> f64 {
    2.0
}

fn default_sensing_radius_m() -> f64 {
    1.5
}

fn default_look_ahead_m() -> f64 {
    0.05
}

fn default_tie_break_rad() -> f64 {
    0.2
}

/// A rectangle the robots must stay in, m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Boundary {
    /// Lower-left corner `[x, y]`, m.
    pub min_m: [f64; 2],
    /// Upper-right corner `[x, y]`, m.
    pub max_m: [f64; 2],
}

/// The safety filter (`[safety]`; absent, and so off, in the `paper` preset).
///
/// Between every robot's controller and its plant, a barrier-certificate filter
/// (`robosync_core::safety`) keeps the points `look_ahead_m` in front of any two robots at
/// least `radius_m` apart, each robot solving its own QP with the robots within
/// `sensing_radius_m`, and keeps every robot inside `boundary` when one is given.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Filter the commands (default). `false` only measures how close the robots come, for
    /// a run to compare against.
    #[serde(default = "default_true")]
    pub filter: bool,
    /// Safety radius R between two robots' points ahead, m.
    #[serde(default = "default_safety_radius_m")]
    pub radius_m: f64,
    /// Class-K gain γ of the barrier `ḣ ≥ −γ h`, 1/s (larger: robots brake later).
    #[serde(default = "default_safety_gain_per_s")]
    pub gain_per_s: f64,
    /// Robots closer than this (points ahead) are the neighbours a robot's QP sees, m
    /// (> radius_m + 2·look_ahead_m).
    #[serde(default = "default_sensing_radius_m")]
    pub sensing_radius_m: f64,
    /// Distance l of the steered point in front of the axle, m.
    #[serde(default = "default_look_ahead_m")]
    pub look_ahead_m: f64,
    /// Largest forward speed, m/s (none when absent): the controller's ν saturates here
    /// before the filter, its turn rate kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed_mps: Option<f64>,
    /// Clockwise turn of the nominal velocity of a robot that pushes into a neighbour
    /// ("keep right", resolves symmetric deadlocks), rad, growing to a quarter turn when the
    /// robot is blocked (the right-hand rule); 0 turns it off.
    #[serde(default = "default_tie_break_rad")]
    pub tie_break_rad: f64,
    /// The arena, when the robots must stay in one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boundary: Option<Boundary>,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            filter: true,
            radius_m: default_safety_radius_m(),
            gain_per_s: default_safety_gain_per_s(),
            sensing_radius_m: default_sensing_radius_m(),
            look_ahead_m: default_look_ahead_m(),
            max_speed_mps: None,
            tie_break_rad: default_tie_break_rad(),
            boundary: None,
        }
    }
}

impl SafetyConfig {
    /// The filter's parameters.
    pub fn params(&self) -> robosync_core::safety::SafetyParams {
        robosync_core::safety::SafetyParams {
            radius_m: self.radius_m,
            gain_per_s: self.gain_per_s,
            look_ahead_m: self.look_ahead_m,
            max_speed_mps: self.max_speed_mps.unwrap_or(f64::INFINITY),
            arena: self.boundary.map(|b| robosync_core::safety::Arena {
                min: b.min_m.into(),
                max: b.max_m.into(),
            }),
            tie_break_rad: self.tie_break_rad,
        }
    }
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
/// (the simulator's realism model): its controller reads the pose it *measures* (wheel odometry and/or a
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
    /// True when any effect is on (the robots then run through the simulator's realism model).
    pub fn is_on(&self) -> bool {
        self.limits
            || self.odometry
            || self.pose_noise_std_m != 0.0
            || self.heading_noise_std_rad != 0.0
            || self.actuator_delay_s != 0.0
    }

    pub(crate) fn is_default(&self) -> bool {
        *self == RealismConfig::default()
    }

    /// The speed and acceleration limits when `limits` is on (ROSbot's for absent values).
    pub fn command_limits(&self) -> Option<Limits> {
        let d = Limits::ROSBOT;
        self.limits.then(|| Limits {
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

/// What a physics robot's `odometry/filtered` turns with (`plant.odometry`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantOdometry {
    /// The wheels' turn rate: drifts whenever the skid-steer wheels scrub.
    #[default]
    Wheels,
    /// The IMU's (the body's true yaw rate), as the ROSbot's EKF fuses it into
    /// `odometry/filtered`; the position still comes from the wheels.
    Imu,
}

/// What the robots' bodies are (`[plant]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The kinematic unicycle of the engine and the nodes (with `[realism]` on top).
    #[default]
    Kinematic,
    /// Husarion ROSbots as MuJoCo bodies in a physics process (`robosync-physics`, docs/physics.md)
    /// that every node drives over the ROS 2 interface; run by `robosync fleet`.
    Mujoco,
}

fn default_friction() -> f64 {
    1.0
}

/// The robots' bodies (`[plant]`, default: the kinematic unicycle).
///
/// With `kind = "mujoco"`, `robosync fleet` starts `robosync-physics` beside the nodes: every
/// robot, the leader too, is a ROSbot body that its node drives through `cmd_vel` and reads
/// through `odometry/filtered` (the `[ros2]` namespaces, `/{id}` by default), and the run
/// folder's poses are the physics ground truth. `robosync run` runs the kinematic engine only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// `"kinematic"` or `"mujoco"`.
    #[serde(default)]
    pub kind: PlantKind,
    /// MJCF file of one robot (names starting `rosbot`, as the shipped `rosbot.xml`); empty:
    /// the model shipped with the physics package.
    #[serde(default)]
    pub model: String,
    /// Sliding friction coefficient of wheels and floor.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// The physics process owns time and the nodes take turns with it (`--use-sim-time`);
    /// false: everything in real time.
    #[serde(default = "default_true")]
    pub lockstep: bool,
    /// `"wheels"` or `"imu"`: where the odometry's turn rate comes from.
    #[serde(default)]
    pub odometry: PlantOdometry,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            kind: PlantKind::Kinematic,
            model: String::new(),
            friction: default_friction(),
            lockstep: true,
            odometry: PlantOdometry::Wheels,
        }
    }
}

impl PlantConfig {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Whether the robots are physics bodies.
    pub fn is_physics(&self) -> bool {
        self.kind == PlantKind::Mujoco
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
    /// The robots' bodies (default: kinematic).
    #[serde(default, skip_serializing_if = "PlantConfig::is_default")]
    pub plant: PlantConfig,
    /// The safety filter between controller and plant (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetyConfig>,
    /// The robots, leader included.
    pub robots: Vec<RobotConfig>,
}

/// Command limits of the real base.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Limits {
    /// Largest |ν|, m/s.
    pub max_linear_mps: f64,
    /// Largest |ω|, rad/s.
    pub max_angular_radps: f64,
    /// Largest |ν̇|, m/s².
    pub max_linear_accel_mps2: f64,
    /// Largest |ω̇|, rad/s².
    pub max_angular_accel_radps2: f64,
}

impl Limits {
    /// ROSbot 2.0 defaults: 1.0 m/s, 3.14 rad/s, 1.0 m/s², 4 rad/s².
    pub const ROSBOT: Limits = Limits {
        max_linear_mps: 1.0,
        // ROSbot's documented limit is 3.14 rad/s, not π.
        #[allow(clippy::approx_constant)]
        max_angular_radps: 3.14,
        max_linear_accel_mps2: 1.0,
        max_angular_accel_radps2: 4.0,
    };
}

impl Default for Limits {
    fn default() -> Self {
        Self::ROSBOT
    }
}

/// Parses TOML text into a tree.
pub fn parse_toml(text: &str) -> Result<toml::Value, ScenarioError> {
    text.parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| ScenarioError::Toml(e.to_string()))
}

impl Scenario {
    /// Parses TOML text (no overrides, no validation).
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        Self::from_value(parse_toml(text)?)
    }

    /// Deserialises a TOML tree; errors carry the dotted path of the field.
    pub fn from_value(value: toml::Value) -> Result<Self, ScenarioError> {
        serde_path_to_error::deserialize(value).map_err(|e| ScenarioError::Field {
            path: e.path().to_string(),
            message: crate::error::user_message(&e.inner().to_string()),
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
    pub fn cipher_of(&self, from: usize, to: usize) -> Mode {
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
}
