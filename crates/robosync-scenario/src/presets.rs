//! The presets built into the binary and fleets generated from a `[fleet]` section.

use crate::error::{fmt_f, FieldError, ScenarioError};
use crate::schema::*;
use robosync_chaos::MaskVariant;
use robosync_core::trajectory::TrajectoryKind;
use robosync_core::{ControlMode, Gains, Vec2};

/// The presets built into the binary.
pub const PRESETS: &[&str] = &["paper"];

impl Scenario {
    /// The paper's experiment (docs/design.md §1): lemniscate a = 0.8 m, w₁ = 2π/50, w₂ = 2π/25,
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
                cipher: Mode::Chaos,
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
            safety: None,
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
            formation: FleetFormation::None,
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
        let starts: Vec<Vec2> = (1..=n)
            .map(|k| match g.layout {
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
            })
            .collect();
        let centre = starts.iter().fold(Vec2::ZERO, |a, &p| a + p) * (1.0 / n as f64);
        self.robots.reserve(n);
        for (k, p) in starts.into_iter().enumerate() {
            let point = match g.formation {
                FleetFormation::Layout => p,
                FleetFormation::None => origin,
                FleetFormation::Swap => centre * 2.0 - p,
            };
            // A swap starts every follower facing its formation point, ξ(0) along its heading.
            let (theta_rad, xi0_mps) = match g.formation {
                FleetFormation::Swap => {
                    let to = centre - p;
                    let theta = to.y.atan2(to.x) + g.theta_rad;
                    let speed = Vec2::from(g.xi0_mps).norm();
                    (theta, [speed * theta.cos(), speed * theta.sin()])
                }
                _ => (g.theta_rad, g.xi0_mps),
            };
            self.robots.push(RobotConfig {
                id: format!("f{}", k + 1),
                role: Role::Follower,
                x_m: p.x,
                y_m: p.y,
                theta_rad,
                xi0_mps,
                offset_m: (point - origin).to_array(),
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
            other => Err(ScenarioError::UnknownPreset(other.to_string(), PRESETS)),
        }
    }
}
