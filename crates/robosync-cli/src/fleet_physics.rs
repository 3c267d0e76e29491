//! `robosync fleet` with `[plant] kind = "mujoco"`: the physics process beside the nodes
//! (robosync_net::physics plans it), stopped by its pid, and its ground truth in the run.

use crate::ui::usage;
use robosync_net::physics::{PhysicsPlan, Truth, INSTALL, PHYSICS_ARGS_ENV, PHYSICS_ENV};
use robosync_net::{FleetPlan, NodeRecord};
use robosync_scenario::Scenario;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Real time the physics process gets to end after the last node, before it is killed.
const PHYSICS_END: Duration = Duration::from_secs(60);

/// The running physics process.
pub struct Physics {
    child: Option<Child>,
    plan: PhysicsPlan,
    report_path: std::path::PathBuf,
}

impl Physics {
    /// Starts the physics process of `plan`, if it has one (before the nodes: they connect
    /// to it). With `rows` it writes its ground-truth rows on a pipe of its standard output
    /// as it records them (for the live scene: [`Physics::take_rows`]) and its report to a
    /// file.
    pub fn start(
        plan: &FleetPlan,
        scenario: &Scenario,
        rows: bool,
    ) -> anyhow::Result<Option<Physics>> {
        let Some(p) = &plan.physics else {
            return Ok(None);
        };
        let program = std::env::var_os(PHYSICS_ENV).unwrap_or_else(|| "robosync-physics".into());
        let lead: Vec<String> = std::env::var(PHYSICS_ARGS_ENV)
            .map(|s| s.split_whitespace().map(String::from).collect())
            .unwrap_or_default();
        let report_path = p.truth_csv.with_file_name("physics.json");
        let mut cmd = Command::new(&program);
        cmd.args(&lead)
            .args(p.args(scenario, &plan.name))
            .stdin(Stdio::null())
            .stderr(Stdio::inherit());
        if rows {
            cmd.arg("--rows-stdout")
                .arg("--report")
                .arg(&report_path)
                .stdout(Stdio::piped());
        } else {
            cmd.stdout(Stdio::from(std::fs::File::create(&report_path)?));
        }
        let child = cmd.spawn().map_err(|e| {
            usage(format!(
                "plant.kind = \"mujoco\" needs the physics process {} ({e}): {INSTALL} puts \
                     robosync-physics on PATH (or name it with {PHYSICS_ENV}); \
                     --set plant.kind=\"kinematic\" runs without it",
                program.to_string_lossy()
            ))
        })?;
        eprintln!(
            "fleet: physics: robosync-physics (pid {}) on {}{}",
            child.id(),
            p.endpoint,
            if p.lockstep {
                ", lockstep: the nodes step on its time"
            } else {
                ", real time"
            }
        );
        Ok(Some(Physics {
            child: Some(child),
            plan: p.clone(),
            report_path,
        }))
    }

    /// The pipe of its ground-truth rows, once (started with `rows`).
    pub fn take_rows(&mut self) -> Option<std::process::ChildStdout> {
        self.child.as_mut().and_then(|c| c.stdout.take())
    }

    /// Waits for the process to end (it ends when every node has left), at most
    /// [`PHYSICS_END`]; then kills it by its pid. It writes its ground truth and report
    /// only when it ends, after the last node has left.
    fn wait_end(&mut self) -> anyhow::Result<()> {
        let Some(mut child) = self.child.take() else {
            return Ok(());
        };
        let since = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait()? {
                break Some(s);
            }
            if since.elapsed() > PHYSICS_END {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        match status {
            Some(s) if s.success() => Ok(()),
            Some(s) => anyhow::bail!("robosync-physics failed ({s}); its messages are above"),
            None => anyhow::bail!(
                "robosync-physics did not end within {PHYSICS_END:?} after the nodes; stopped it"
            ),
        }
    }

    /// The process's report (JSON), once it has ended, or an error.
    pub fn finish(mut self) -> anyhow::Result<serde_json::Value> {
        self.wait_end()?;
        let text = std::fs::read_to_string(&self.report_path)?;
        Ok(serde_json::from_str(&text)?)
    }

    /// The ground truth in place of the poses the nodes recorded; with it, the run's errors
    /// are the bodies' real ones. Waits for the process to end first (it writes the file
    /// then). Returns the truth (for the odometry beside it).
    pub fn ground_truth(&mut self, records: &mut [NodeRecord]) -> anyhow::Result<Truth> {
        self.wait_end()?;
        let truth = Truth::read(&self.plan.truth_csv)?;
        truth.apply(records)?;
        Ok(truth)
    }
}

/// `physics.mcap` of the run folder (with `--mcap`): the bodies and wheels of every robot as
/// the physics had them, one `foxglove.SceneUpdate` per row of the ground truth
/// (robosync_records::scene), for Foxglove's 3D panel beside `run.mcap`.
pub fn scene_mcap(truth: &Truth) -> anyhow::Result<Vec<u8>> {
    use robosync_records::scene::{write_scene_mcap, BodyPose, BodyShape};
    let mut frames: Vec<(u64, Vec<BodyPose>)> = Vec::new();
    let rows = truth.robots.values().map(Vec::len).min().unwrap_or(0);
    for k in 0..rows {
        let mut bodies = Vec::new();
        let mut t_ns = 0;
        for (id, r) in &truth.robots {
            let row = &r[k];
            t_ns = (row.t_s * 1e9).round() as u64;
            bodies.push(BodyPose {
                id: id.clone(),
                pose: row.pose,
                wheels_rad: row.wheels_rad.unwrap_or([0.0; 4]),
            });
        }
        frames.push((t_ns, bodies));
    }
    Ok(write_scene_mcap(&BodyShape::ROSBOT, &frames)?)
}

impl Drop for Physics {
    /// A fleet that ends early (a node failed, a signal) stops the physics by its pid.
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
