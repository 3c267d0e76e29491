//! The presets built into the binary and the fleets generated from them: the followers of a
//! `[fleet]` section ([`Scenario::expand_fleet`]), the line of [`Scenario::star_fleet`] and the
//! square rings of [`Scenario::grid_fleet`] (the fleets of `robosync bench sim`).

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
            plant: Default::default(),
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

/// Distance between neighbouring slots of [`Scenario::grid_fleet`], m.
pub const GRID_SPACING_M: f64 = 0.5;

/// How far each follower of [`Scenario::grid_fleet`] starts from its slot, m.
pub const START_DISPLACEMENT_M: f64 = 0.1;

/// The golden angle, rad: follower k starts displaced from its slot in direction k × this,
/// so neighbours start displaced in well-spread directions.
const GOLDEN_ANGLE_RAD: f64 = 2.399_963_229_728_653;

/// The grid slots of `n` followers around the leader at (0, 0), in units of the spacing:
/// square rings of growing size (Chebyshev distance 1, 2, …), each ring in row-major order,
/// so any `n` fills a square around the leader with at most its outer ring partly empty.
pub fn grid_slots(n: usize) -> Vec<[i64; 2]> {
    let mut slots = Vec::with_capacity(n);
    let mut ring = 1i64;
    while slots.len() < n {
        for row in -ring..=ring {
            let cols: Vec<i64> = if row.abs() == ring {
                (-ring..=ring).collect()
            } else {
                vec![-ring, ring]
            };
            for col in cols {
                if slots.len() < n {
                    slots.push([col, row]);
                }
            }
        }
        ring += 1;
    }
    slots
}

impl Scenario {
    /// The fleet of `robosync bench sim`: [`Scenario::grid_base`] with
    /// [`Scenario::place_grid_followers`], validated.
    pub fn grid_fleet(followers: usize, duration_s: f64) -> Result<Self, ScenarioError> {
        let mut s = Self::grid_base(followers, duration_s);
        s.place_grid_followers(followers);
        s.validate()?;
        Ok(s)
    }

    /// The grid fleet before its followers are placed: the paper preset named for the fleet,
    /// with `duration_s` (the metrics' settling time clipped to it, one recorded row at the
    /// start and one at the end). `robosync bench sim` applies its `--set` overrides to this.
    pub fn grid_base(followers: usize, duration_s: f64) -> Self {
        let mut base = Scenario::paper();
        base.name = format!("bench-grid-{followers}");
        base.description = format!(
            "robosync bench sim: {followers} followers on a {GRID_SPACING_M} m grid around the \
leader, each tracking its own slot"
        );
        base.duration_s = duration_s;
        base.metrics.settle_s = base.metrics.settle_s.min(duration_s);
        base.output.record_period_s = duration_s;
        base
    }

    /// Replaces the robots by the leader and `followers` followers on [`grid_slots`]
    /// [`GRID_SPACING_M`] apart around the leader's start, each follower's formation offset
    /// its slot and its start [`START_DISPLACEMENT_M`] from it, with the leader's heading and
    /// ξ(0); clears `fleet`.
    pub fn place_grid_followers(&mut self, followers: usize) {
        let leader = self.robots[self.leader_index()].clone();
        let mut robots = Vec::with_capacity(followers + 1);
        robots.push(leader.clone());
        for (k, [col, row]) in grid_slots(followers).into_iter().enumerate() {
            let slot = [GRID_SPACING_M * col as f64, GRID_SPACING_M * row as f64];
            let angle = (k + 1) as f64 * GOLDEN_ANGLE_RAD;
            robots.push(RobotConfig {
                id: format!("f{}", k + 1),
                role: Role::Follower,
                x_m: leader.x_m + slot[0] + START_DISPLACEMENT_M * angle.cos(),
                y_m: leader.y_m + slot[1] + START_DISPLACEMENT_M * angle.sin(),
                offset_m: [leader.offset_m[0] + slot[0], leader.offset_m[1] + slot[1]],
                gains: None,
                wrong_key_relative: None,
                ..leader.clone()
            });
        }
        self.robots = robots;
        self.fleet = None;
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    #[test]
    fn grid_slots_fill_square_rings_around_the_leader() {
        let s = grid_slots(24);
        let mut unique = s.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 24, "every slot once");
        // 24 = the 5 × 5 square without its centre, the inner ring first.
        assert!(s
            .iter()
            .all(|&[c, r]| c.abs() <= 2 && r.abs() <= 2 && [c, r] != [0, 0]));
        assert!(s[..8].iter().all(|&[c, r]| c.abs().max(r.abs()) == 1));
        assert_eq!(grid_slots(3), vec![[-1, -1], [0, -1], [1, -1]]);
        assert_eq!(grid_slots(1_000_000).len(), 1_000_000);
    }

    #[test]
    fn every_grid_follower_tracks_its_own_slot_from_near_it() {
        let s = Scenario::grid_fleet(30, 1.0).unwrap();
        assert_eq!(s.robots.len(), 31);
        let leader = &s.robots[s.leader_index()];
        assert_eq!(leader.offset_m, [0.0, 0.0]);
        let mut slots: Vec<[i64; 2]> = Vec::new();
        for r in s.robots.iter().filter(|r| r.id != leader.id) {
            let target = [leader.x_m + r.offset_m[0], leader.y_m + r.offset_m[1]];
            let d = (r.x_m - target[0]).hypot(r.y_m - target[1]);
            assert!((d - START_DISPLACEMENT_M).abs() < 1e-12, "{}: {d}", r.id);
            let slot = r.offset_m.map(|o| (o / GRID_SPACING_M).round() as i64);
            assert_eq!(slot.map(|k| k as f64 * GRID_SPACING_M), r.offset_m);
            slots.push(slot);
        }
        slots.sort_unstable();
        slots.dedup();
        assert_eq!(slots.len(), 30, "no two followers share a slot");
        // Starts 0.1 m off slots 0.5 m apart: no two robots closer than 0.3 m.
        for (i, a) in s.robots.iter().enumerate() {
            for b in &s.robots[i + 1..] {
                assert!((a.x_m - b.x_m).hypot(a.y_m - b.y_m) >= 0.3 - 1e-12);
            }
        }
    }
}
