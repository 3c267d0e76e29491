//! A fleet's physics process (`[plant] kind = "mujoco"`, docs/physics.md): the arguments of
//! `robosync-physics` for a planned fleet, and its ground truth read back into the nodes'
//! records, so the run folder's poses are where the bodies really were and the odometry the
//! nodes drove on is reported beside them.
//!
//! The process itself is Python (the `mujoco` package); this module only plans it and reads
//! its output, so nothing here needs MuJoCo.

use crate::node::NodeRecord;
use robosync_scenario::Scenario;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The program started for the physics (found on `PATH`), unless [`PHYSICS_ENV`] names one.
pub const PHYSICS_PROGRAM: &str = "robosync-physics";
/// The environment variable that names the physics program instead (a path; it may also be
/// a Python with `-m robosync.physics` given through [`PHYSICS_ARGS_ENV`]).
pub const PHYSICS_ENV: &str = "ROBOSYNC_PHYSICS";
/// Extra leading arguments of the physics program, separated by spaces (e.g.
/// `-m robosync.physics` when [`PHYSICS_ENV`] is a Python).
pub const PHYSICS_ARGS_ENV: &str = "ROBOSYNC_PHYSICS_ARGS";
/// The command that installs the physics program.
pub const INSTALL: &str = "pip install './python[physics]'";

/// Why the physics output cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PhysicsError {
    /// The ground-truth file could not be read.
    #[error("physics ground truth {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line of the ground truth is malformed.
    #[error("physics ground truth {path}, line {line}: {problem}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A node recorded an instant the physics did not.
    #[error("physics ground truth has no row for robot {robot} at t = {t_s} s")]
    Missing {
        /// The robot.
        robot: String,
        /// The instant.
        t_s: f64,
    },
}

/// The physics process of a fleet: where it listens and what it writes.
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicsPlan {
    /// Its Zenoh endpoint (every node connects to it).
    pub endpoint: String,
    /// Its ground truth and odometry, every `output.record_period_s`.
    pub truth_csv: PathBuf,
    /// The nodes step on its time.
    pub lockstep: bool,
}

impl PhysicsPlan {
    /// The arguments of `robosync-physics` for `scenario`: every robot (scenario order), and
    /// in lockstep the followers' turns before the leader's.
    pub fn args(&self, scenario: &Scenario, fleet: &str) -> Vec<OsString> {
        let mut a: Vec<OsString> = Vec::new();
        let mut push = |s: &dyn AsRef<std::ffi::OsStr>| a.push(s.as_ref().to_os_string());
        push(&"--listen");
        push(&self.endpoint);
        push(&"--fleet");
        push(&fleet);
        for r in &scenario.robots {
            push(&"--robot");
            push(&format!(
                "name={},ns={},x={:?},y={:?},yaw={:?}",
                r.id,
                scenario.ros2.namespace_of(&r.id),
                r.x_m,
                r.y_m,
                r.theta_rad
            ));
        }
        if self.lockstep {
            // The followers take their turn at a time before the leader does: a frame the
            // leader seals in its turn is used from the next time on, after several turns
            // in which it reaches its followers (the frames go node to node, not through the
            // physics, so in its own time's turn a follower might or might not have it).
            let leader = scenario.leader_index();
            let mut order: Vec<String> = scenario
                .robots
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != leader)
                .map(|(_, r)| r.id.clone())
                .collect();
            order.push(scenario.robots[leader].id.clone());
            push(&"--lockstep");
            push(&order.join(","));
        }
        let p = &scenario.plant;
        if !p.model.is_empty() {
            push(&"--model");
            push(&p.model);
        }
        push(&"--odometry");
        push(&match p.odometry {
            robosync_scenario::PlantOdometry::Imu => "imu",
            robosync_scenario::PlantOdometry::Wheels => "wheels",
        });
        push(&"--friction");
        push(&format!("{:?}", p.friction));
        push(&"--duration-s");
        // A little beyond the nodes' end: they leave first, and the process ends with them.
        push(&format!("{:?}", scenario.duration_s + 1.0));
        push(&"--record-period-s");
        push(&format!("{:?}", scenario.output.record_period_s));
        push(&"--truth-csv");
        push(&self.truth_csv);
        a
    }
}

/// One row of the ground truth: the body's pose and the wheel odometry at an instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthRow {
    /// Simulated time, s.
    pub t_s: f64,
    /// True pose (x m, y m, yaw rad).
    pub pose: [f64; 3],
    /// Wheel odometry (x m, y m, yaw rad).
    pub odometry: [f64; 3],
    /// The wheels' hinge angles (front left, front right, rear left, rear right), rad;
    /// `None` in a file without them.
    pub wheels_rad: Option<[f64; 4]>,
}

/// One line of `robosync-physics --truth-csv` (or of its `--rows-stdout`): the robot's id
/// and its row, or what is wrong with the line.
pub fn parse_truth_line(line: &str) -> Result<(String, TruthRow), String> {
    let f: Vec<&str> = line.split(',').collect();
    if f.len() != 8 && f.len() != 12 {
        return Err(format!(
            "{} fields, 8 expected (12 with the wheel angles)",
            f.len()
        ));
    }
    let num = |k: usize| {
        f[k].parse::<f64>()
            .map_err(|e| format!("field {}: {e}", k + 1))
    };
    let row = TruthRow {
        t_s: num(0)?,
        pose: [num(2)?, num(3)?, num(4)?],
        odometry: [num(5)?, num(6)?, num(7)?],
        wheels_rad: match f.len() {
            12 => Some([num(8)?, num(9)?, num(10)?, num(11)?]),
            _ => None,
        },
    };
    Ok((f[1].to_string(), row))
}

/// The physics ground truth of every robot, by robot id, in time order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    /// Rows by robot id.
    pub robots: BTreeMap<String, Vec<TruthRow>>,
}

/// What wheel odometry did against the ground truth, for one robot.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct OdometryDrift {
    /// Position error at the end, m.
    pub final_m: f64,
    /// Largest position error, m.
    pub max_m: f64,
    /// Heading error at the end, rad in (−π, π].
    pub heading_final_rad: f64,
}

impl Truth {
    /// Reads `robosync-physics --truth-csv` output.
    pub fn read(path: &Path) -> Result<Self, PhysicsError> {
        let text = std::fs::read_to_string(path).map_err(|source| PhysicsError::Io {
            path: path.into(),
            source,
        })?;
        let mut robots: BTreeMap<String, Vec<TruthRow>> = BTreeMap::new();
        for (i, line) in text.lines().enumerate().skip(1) {
            let (id, row) = parse_truth_line(line).map_err(|problem| PhysicsError::Malformed {
                path: path.into(),
                line: i + 1,
                problem,
            })?;
            robots.entry(id).or_default().push(row);
        }
        Ok(Self { robots })
    }

    /// The row of `robot` at `t_s` (to within half a millisecond).
    pub fn at(&self, robot: &str, t_s: f64) -> Option<&TruthRow> {
        let rows = self.robots.get(robot)?;
        let i = rows.partition_point(|r| r.t_s < t_s - 5e-4);
        rows.get(i).filter(|r| (r.t_s - t_s).abs() <= 5e-4)
    }

    /// Wheel odometry against the ground truth, per robot.
    pub fn odometry_drift(&self) -> BTreeMap<String, OdometryDrift> {
        self.robots
            .iter()
            .filter_map(|(id, rows)| {
                let last = rows.last()?;
                let err =
                    |r: &TruthRow| (r.pose[0] - r.odometry[0]).hypot(r.pose[1] - r.odometry[1]);
                let d = last.odometry[2] - last.pose[2];
                Some((
                    id.clone(),
                    OdometryDrift {
                        final_m: err(last),
                        max_m: rows.iter().map(err).fold(0.0, f64::max),
                        heading_final_rad: d.sin().atan2(d.cos()),
                    },
                ))
            })
            .collect()
    }

    /// Replaces the pose of every recorded row of `records` with the ground truth at its
    /// instant (the nodes recorded the pose their odometry gave them).
    pub fn apply(&self, records: &mut [NodeRecord]) -> Result<(), PhysicsError> {
        for rec in records.iter_mut() {
            let s = &mut rec.series;
            for (k, &t) in s.t_s.iter().enumerate() {
                let row = self.at(&rec.id, t).ok_or_else(|| PhysicsError::Missing {
                    robot: rec.id.clone(),
                    t_s: t,
                })?;
                s.robot.x_m[k] = row.pose[0];
                s.robot.y_m[k] = row.pose[1];
                s.robot.theta_rad[k] = row.pose[2];
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ground_truth_reads_back_and_finds_rows_by_instant() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("truth.csv");
        std::fs::write(
            &p,
            "t_s,robot,x_m,y_m,yaw_rad,odom_x_m,odom_y_m,odom_yaw_rad\n\
             0.000000,leader,0.0,0.0,0.0,0.0,0.0,0.0\n\
             0.010000,leader,0.1,0.0,0.5,0.1,0.2,0.7\n",
        )
        .unwrap();
        let t = Truth::read(&p).unwrap();
        assert_eq!(t.at("leader", 0.01).unwrap().pose, [0.1, 0.0, 0.5]);
        assert!(t.at("leader", 0.02).is_none() && t.at("ghost", 0.0).is_none());
        let d = t.odometry_drift()["leader"];
        assert!((d.final_m - 0.2).abs() < 1e-12 && (d.heading_final_rad - 0.2).abs() < 1e-12);
        std::fs::write(&p, "header\n0.0,leader,1\n").unwrap();
        let e = Truth::read(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("8 expected"), "{e}");
        std::fs::write(&p, "header\n0.0,leader,1,2,3,4,5,6,0.5,-0.5,0.25,-0.25\n").unwrap();
        let t = Truth::read(&p).unwrap();
        assert_eq!(
            t.robots["leader"][0].wheels_rad,
            Some([0.5, -0.5, 0.25, -0.25])
        );
    }

    #[test]
    fn the_physics_gets_every_robot_and_the_leader_last_in_the_lockstep() {
        let mut s = robosync_scenario::resolve(
            &robosync_scenario::Source::Preset("paper".into()),
            &["ros2.namespace=\"/{id}\"".to_string()],
        )
        .unwrap();
        s.robots.swap(0, 1);
        let plan = PhysicsPlan {
            endpoint: "tcp/127.0.0.1:7450".into(),
            truth_csv: "t.csv".into(),
            lockstep: true,
        };
        let args: Vec<String> = plan
            .args(&s, "lab")
            .into_iter()
            .map(|a| a.into_string().unwrap())
            .collect();
        let at = |flag: &str| args[args.iter().position(|a| a == flag).unwrap() + 1].clone();
        assert_eq!(at("--lockstep"), "follower,leader");
        assert_eq!(at("--fleet"), "lab");
        assert!(args.contains(&"name=leader,ns=/leader,x=0.0,y=0.0,yaw=0.0".to_string()));
    }
}
