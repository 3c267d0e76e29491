//! `robosync fleet`: a whole fleet of real nodes on this machine, one child process per
//! robot, and the run folder of `robosync run` from their records.

use crate::node_report::node_line;
use crate::nodes::load_scenario;
use crate::run::ScenarioArgs;
use crate::ui::usage;
use anyhow::Context;
use clap::Args;
use robosync_net::fleet::{nodes_json, STOP_GRACE};
use robosync_net::{FleetOptions, FleetPlan, FleetResults, WaitEnd};
use robosync_scenario::Role;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `robosync fleet`.
#[derive(Args, Debug)]
#[command(
    after_help = "Starts the leader and every follower as child processes of this program, each \
listening on its own loopback port (tcp/127.0.0.1, ephemeral), gathers their records and writes \
the same run folder as `robosync run` (summary.json, timeseries.csv, figures) plus nodes.json \
(per-node counters and latency). Exits non-zero if a node failed."
)]
pub struct FleetArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Scenario file (TOML), the same as the positional argument.
    #[arg(long = "scenario", value_name = "FILE")]
    pub scenario_file: Option<PathBuf>,
    /// Output folder (default: out/<scenario name>-fleet).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print summary.json on stdout instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Wall-clock time the nodes get to open their sessions and connect before t = 0, s.
    #[arg(long, default_value_t = 2.0)]
    pub startup_s: f64,
    /// Also write OUT/run.mcap (the recording of `robosync run --mcap`).
    #[arg(long)]
    pub mcap: bool,
    /// Run every node over mutual TLS (tls/127.0.0.1) with a development CA and one
    /// certificate per robot made for this run (`robosync certs --loopback`); every node
    /// enforces the fleet's access control unless --no-acl.
    #[arg(long)]
    pub tls: bool,
    /// With --tls every node enforces the fleet's access control (`robosync acl`); this flag
    /// is that default, kept for scripts that name it.
    #[arg(long, requires = "tls", conflicts_with = "no_acl", hide = true)]
    pub acl: bool,
    /// With --tls: the nodes do not enforce the fleet's access control (debugging only).
    #[arg(long, requires = "tls")]
    pub no_acl: bool,
    /// Stream every robot live to Foxglove through one Foxglove WebSocket server on ADDR
    /// (default 127.0.0.1:8765, loopback; give one as --live=HOST:PORT): the channels of the
    /// fleet's MCAP recording for the leader and every follower. Each node hands its rows to
    /// this process over a pipe; neither a node nor the server waits for a slow client.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = robosync_live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// aead modes: use this pre-shared key file (`robosync keygen --out FILE`) instead
    /// of a throwaway one made for the run.
    #[arg(long, value_name = "FILE")]
    pub psk: Option<PathBuf>,
    /// Session modes: use this roster (`robosync keygen --fleet NAME --nodes … --out DIR`
    /// writes DIR/roster.toml) and the robots' private keys in --identity-dir instead of
    /// throwaway ones; the fleet takes the roster's fleet name.
    #[arg(long, value_name = "FILE", requires = "identity_dir")]
    pub roster: Option<PathBuf>,
    /// Session modes, with --roster: the folder of the robots' key pairs (ID.key, 0600).
    #[arg(long, value_name = "DIR", requires = "roster")]
    pub identity_dir: Option<PathBuf>,
    /// Drive the fleet through a fault schedule (TOML: `[[fault]]` at_s, node, action =
    /// kill | restart | stop | cont | starve) and check its invariants; writes faults.json
    /// and faults.md into the run folder and exits 1 if one does not hold (docs/fleets.md).
    #[arg(long, value_name = "FILE.toml")]
    pub faults: Option<PathBuf>,
}

/// `robosync fleet`: parse → plan → run the nodes → gather → write and print.
pub fn fleet(a: FleetArgs) -> anyhow::Result<ExitCode> {
    let stop = crate::ui::stop_flag()?;
    let scenario = load_scenario(&a.scenario, &a.scenario_file)?;
    if let Some(w) = scenario.settle_window_warning(scenario.last_recorded_s()) {
        eprintln!("fleet: warning: {w}");
    }
    check_flags(&a, &scenario)?;
    let schedule = match &a.faults {
        Some(p) => Some(crate::fleet_faults::load(p, &scenario, a.live.is_some())?),
        None => None,
    };
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-fleet", scenario.name)));
    // The shared files, keys among them, in a private temporary folder (0700, removed with it).
    let tmp = tempfile::Builder::new()
        .prefix("robosync-fleet-")
        .tempdir()?;
    let plan = prepare(&a, &scenario, tmp.path())?;
    let exe = std::env::current_exe().context("finding the robosync executable")?;
    let mut live = match &a.live {
        Some(addr) => {
            let addr = robosync_live::parse_addr(addr).map_err(usage)?;
            let live = robosync_net::live::FleetLive::start(addr, &plan.robot_ids(), &scenario)?;
            eprintln!(
                "fleet: live: Foxglove WebSocket server on ws://{} ({} robots)",
                live.local_addr(),
                plan.robot_ids().len()
            );
            Some(live)
        }
        None => None,
    };
    // The physics first: the nodes connect to it (and it stops by its pid when dropped).
    let mut physics = crate::fleet_physics::Physics::start(&plan, &scenario, live.is_some())?;
    let mut nodes = match &live {
        Some(_) => plan.spawn_feeding(&exe)?,
        None => plan.spawn(&exe)?,
    };
    if let Some(l) = &mut live {
        let rows = physics.as_mut().and_then(|p| p.take_rows());
        let served = l.serve(nodes.take_feeds()).and_then(|()| match rows {
            Some(r) => l.serve_physics(r, nodes.origin_unix_ns()),
            None => Ok(()),
        });
        if let Err(e) = served {
            nodes.stop(STOP_GRACE);
            return Err(e.into());
        }
    }
    // Wait for every node (through the faults); stop them all if one fails, on a signal, or
    // at the deadline.
    let (end, fault_log) = match &schedule {
        Some(s) => {
            let (end, log) = crate::fleet_faults::wait(&mut nodes, &plan, &exe, s, stop)?;
            (end, Some(log))
        }
        None => (nodes.wait(stop), None),
    };
    if end == WaitEnd::TimedOut {
        eprintln!(
            "fleet: the nodes did not finish within {:.0} s; stopping them",
            nodes.deadline().as_secs_f64()
        );
    }
    if end != WaitEnd::Exited {
        nodes.stop(STOP_GRACE);
    }
    let wall = nodes.elapsed_s();
    let failed = nodes.failed().to_vec();
    if !failed.is_empty() {
        eprintln!("fleet: node(s) failed: {}", failed.join(", "));
    }
    // What every node left: its record, or for a node that died its flight recording.
    let mut fault_report = None;
    let gathered = match (&schedule, &fault_log) {
        (Some(s), Some(log)) => {
            let clock = (nodes.origin_unix_ns(), a.time_scale);
            crate::fleet_faults::gather(&nodes, &scenario, s, log, clock).map(|(r, rep)| {
                fault_report = Some(rep);
                r
            })
        }
        _ => nodes.results(&scenario).map_err(anyhow::Error::from),
    };
    let results = match gathered {
        Ok(r) => r,
        Err(e) if !failed.is_empty() => {
            eprintln!("fleet: no run folder: {e}");
            return Ok(ExitCode::FAILURE);
        }
        Err(e) => return Err(e),
    };
    let FleetResults {
        records: mut recs,
        mut output,
        died,
    } = results;
    for d in &died {
        eprintln!(
            "fleet: {} died{}: it left no record; its rows and counters come from its flight \
             recording, and the run folder covers the instants every node recorded",
            d.id,
            d.last_row_s
                .map(|t| format!(" at about t = {t:.2} s (its last recorded row)"))
                .unwrap_or_default()
        );
    }
    // A physics run: its report, and the ground truth as the robots' poses (the odometry the
    // nodes drove on goes beside it, in truth.csv and the summary's "plant").
    let mut plant_files: Vec<(&str, Vec<u8>)> = match &fault_report {
        Some(r) => crate::fleet_faults::files(r)?,
        None => Vec::new(),
    };
    let plant = match physics {
        Some(mut ph) => {
            let truth = ph.ground_truth(&mut recs)?;
            let report = ph.finish()?;
            output = robosync_net::merge_records(&scenario, &recs)?;
            let truth_csv = std::fs::read(
                plan.physics
                    .as_ref()
                    .map(|p| &p.truth_csv)
                    .context("physics plan")?,
            )?;
            plant_files.push(("truth.csv", truth_csv));
            plant_files.push(("physics.json", serde_json::to_vec_pretty(&report)?));
            if a.mcap {
                plant_files.push(("physics.mcap", crate::fleet_physics::scene_mcap(&truth)?));
            }
            Some(serde_json::json!({
                "kind": "mujoco",
                "lockstep": scenario.plant.lockstep,
                "friction": scenario.plant.friction,
                "odometry_drift": truth.odometry_drift(),
                "physics": report,
            }))
        }
        None => None,
    };
    let live = live.map(|l| l.finish(&recs));
    for p in live.iter().flat_map(|l| &l.problems) {
        eprintln!("fleet: live: {p}");
    }
    let nodes = nodes_json(&recs);
    let nodes_text = serde_json::to_string_pretty(&nodes)? + "\n";
    // nodes.json goes into the run folder before it is moved into place: all or nothing.
    let dir = robosync_report::run_folder::write_run_with_files(
        &out_dir,
        &scenario,
        &output,
        wall,
        robosync_report::run_folder::RecordOptions { mcap: a.mcap },
        &[("nodes.json", nodes_text.as_bytes())]
            .into_iter()
            .chain(plant_files.iter().map(|(n, b)| (*n, b.as_slice())))
            .collect::<Vec<_>>(),
    )?;
    let run = Gathered {
        output: &output,
        wall,
        recs: &recs,
        nodes,
        plant: plant.as_ref(),
        live: live.as_ref(),
    };
    print_run(&a, &scenario, &run, &dir)?;
    if let Some(r) = &fault_report {
        if !a.json {
            out!("{}", crate::fleet_faults::text(r))?;
        }
    }
    let held = fault_report.as_ref().is_none_or(|r| r.passed());
    Ok(if failed.is_empty() && held {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The flags' values the fleet cannot run with, as errors that name the fix (exit status 2).
fn check_flags(a: &FleetArgs, scenario: &robosync_scenario::Scenario) -> anyhow::Result<()> {
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        return Err(usage(format!(
            "--time-scale is {}; use a positive number (1 = real time)",
            a.time_scale
        )));
    }
    if !(a.startup_s.is_finite() && a.startup_s >= 0.0) {
        return Err(usage(format!(
            "--startup-s is {}; use a non-negative number of seconds",
            a.startup_s
        )));
    }
    if scenario.plant.is_physics() && scenario.plant.lockstep && a.time_scale != 1.0 {
        return Err(usage(format!(
            "--time-scale {} with plant.lockstep = true: the physics owns time; drop \
             --time-scale, or --set plant.lockstep=false for a real-time physics run",
            a.time_scale
        )));
    }
    Ok(())
}

/// The fleet's plan in `work` (ports, keys, certificates); the user's own key files that do
/// not load are theirs to fix (exit status 2).
fn prepare(
    a: &FleetArgs,
    scenario: &robosync_scenario::Scenario,
    work: &std::path::Path,
) -> anyhow::Result<FleetPlan> {
    let options = FleetOptions {
        time_scale: a.time_scale,
        startup_s: a.startup_s,
        tls: a.tls,
        acl: a.tls && !a.no_acl,
    };
    let keys = robosync_net::fleet::FleetKeys {
        psk: a.psk.clone(),
        identities: a.roster.clone().zip(a.identity_dir.clone()),
    };
    FleetPlan::prepare_with(scenario, work, options, std::process::id(), &keys).map_err(|e| match e
    {
        robosync_net::fleet::FleetError::Identity(_)
        | robosync_net::fleet::FleetError::KeyFile(_)
            if keys != robosync_net::fleet::FleetKeys::default() =>
        {
            usage(e)
        }
        e => e.into(),
    })
}

/// What a finished fleet gathered, for [`print_run`].
struct Gathered<'a> {
    output: &'a robosync_records::RunOutput,
    wall: f64,
    recs: &'a [robosync_net::NodeRecord],
    nodes: serde_json::Value,
    plant: Option<&'a serde_json::Value>,
    live: Option<&'a robosync_net::live::FleetLiveReport>,
}

/// summary.json with the nodes (and the plant and the live server) on stdout with `--json`,
/// else the human summary, a line per node and where the folder is.
fn print_run(
    a: &FleetArgs,
    scenario: &robosync_scenario::Scenario,
    run: &Gathered<'_>,
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    let (output, wall) = (run.output, run.wall);
    if a.json {
        let mut s = robosync_report::run_folder::summary(scenario, output, wall);
        if let Some(o) = s.as_object_mut() {
            o.insert("nodes".into(), run.nodes.clone());
            if let Some(p) = run.plant {
                o.insert("plant".into(), p.clone());
            }
            if let Some(l) = run.live {
                o.insert("live".into(), serde_json::to_value(l)?);
            }
        }
        outln!("{}", serde_json::to_string_pretty(&s)?)?;
        return Ok(());
    }
    out!(
        "{}",
        robosync_report::run_folder::human_summary(scenario, output, wall)
    )?;
    for r in run.recs {
        let follower = scenario.robots[r.index].role == Role::Follower;
        outln!(
            "  {}",
            node_line(r, follower, scenario.link.cipher.is_session())
        )?;
    }
    if let Some(l) = run.live {
        outln!("{}", l.line())?;
    }
    if let Some(p) = run.plant {
        outln!(
            "  plant: MuJoCo ROSbots, poses from the physics ground truth; wheel odometry vs \
             truth: {}",
            drift_line(p)
        )?;
    }
    outln!(
        "wrote {}/ (the files of `robosync run`, and nodes.json)",
        dir.display()
    )?;
    Ok(())
}

/// `leader 0.12 m (max 0.30 m), follower …` from the summary's `plant.odometry_drift`.
fn drift_line(plant: &serde_json::Value) -> String {
    let Some(d) = plant["odometry_drift"].as_object() else {
        return String::new();
    };
    d.iter()
        .map(|(id, v)| {
            format!(
                "{id} {:.3} m at the end (max {:.3} m)",
                v["final_m"].as_f64().unwrap_or(f64::NAN),
                v["max_m"].as_f64().unwrap_or(f64::NAN)
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}
