//! `robosync attack …` (the attack lab) and `robosync attacker` (the network attacker).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Subcommand};
use robosync_attack::attacks::{
    differential, dos_row, filtering, forge_row, key_space, kpa_row, kpa_unknown_row,
    malleability_row, reorder_row, replay_row, Bench, ReplayKind, Row,
};
use robosync_attack::lifecycle::{
    compromised_follower_row, handshake_replay_row, nonce_reuse_row, other_fleet_row,
    replay_restarted_follower_row,
};
use robosync_attack::netattack::{run_attacker, Forgery, NetAttackConfig};
use robosync_attack::{run_report, LabConfig, Selection};
use robosync_chaos::ChaosKey;
use robosync_link::PresharedKey;
use robosync_net::{ZenohOptions, ZenohTransport};

use crate::run::ScenarioArgs;
use crate::ui::{usage, write_atomic};

/// The long help of `robosync attack`.
pub const ABOUT: &str = "\
The attack lab: runs the attacks a reviewer of chaos-based secure communication expects against
every channel mode (none, chaos, aead, chaos+aead, session, chaos+session) and reports what
each attacker achieves, on the paper preset unless told otherwise. Every attack drives the real robosync-link sender
and receiver of the mode; the active ones also close the loop with the robosync controller.

Passive (the eavesdropper sees every frame):
  filter     estimate the leader's path from ciphertext (moving average, Kalman smoother)
  diff       the per_sample differential leak: x̃ − ỹ = x − y exactly
  kpa        known plaintext → the full 4-D chaotic state → every later frame decrypted
  keyspace   distinct keystreams of 1-ulp key neighbours and the effective key bits
Active (the attacker can publish):
  steer      add δ to the ciphertext and move a follower by δ (closed loop)
  inject     forged frames (recovered and guessed key), replays, reordering, and the
             attacks on a link's life: two leader starts with the same clock (nonce reuse),
             replay to a restarted follower, another fleet's frames, a stolen follower
             posing as the leader, a replayed handshake
  dos        one forged frame a keystream seek budget (2^16 frames) ahead
All of them:
  report     the table (Markdown and JSON), one row per attack, one column per mode";

/// `robosync attack …`.
#[derive(Subcommand, Debug)]
pub enum AttackCommand {
    /// Run every attack and write report.md and report.json (one row per attack, one column
    /// per mode, each cell the outcome and its measured figure).
    #[command(after_help = "Examples:\n  robosync attack report\n  \
robosync attack report --out attack-report --json\n  \
robosync attack report --active-frames 100 --set duration_s=20   a quicker run")]
    Report(ReportArgs),
    /// Filtering: moving average and Kalman (RTS) smoother of the wire positions, RMSE against
    /// the truth, for the key's amplitude and for A = 1.
    Filter(LabArgs),
    /// The per_sample differential leak: value differences of one frame are plaintext
    /// differences, exactly.
    Diff(LabArgs),
    /// Known plaintext → state recovery: the frames needed and the decryption error of every
    /// later frame, with b, c, η known and (with --unknown-params) unknown.
    Kpa(KpaArgs),
    /// Key space: 1-ulp neighbours of the key and the effective key bits.
    Keyspace(LabArgs),
    /// Malleability: δ added to the ciphertext steers a follower by δ (closed loop).
    Steer(LabArgs),
    /// Injection with a recovered and a guessed key, replay (re-stamped, verbatim, to a
    /// restarted follower), reordering, two starts with one clock, another fleet, a stolen
    /// follower and a replayed handshake.
    Inject(LabArgs),
    /// Denial of service: one forged frame far ahead (keystream iterations, window slide).
    Dos(LabArgs),
}

/// Options shared by the lab commands.
#[derive(Args, Debug, Clone)]
pub struct LabArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Frames each active attack sends (forgeries, replays, frames after the DoS frame).
    #[arg(long, default_value_t = 500, value_name = "N")]
    pub active_frames: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `robosync attack report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    #[command(flatten)]
    pub lab: LabArgs,
    /// Folder for report.md and report.json (created; files replaced atomically).
    #[arg(long, value_name = "DIR", default_value = "attack-report")]
    pub out: PathBuf,
    /// Leave out the b, c, η search (the slowest row).
    #[arg(long)]
    pub skip_unknown_params: bool,
}

/// Arguments of `robosync attack kpa`.
#[derive(Args, Debug)]
pub struct KpaArgs {
    #[command(flatten)]
    pub lab: LabArgs,
    /// Also estimate b, c and η.
    #[arg(long)]
    pub unknown_params: bool,
}

fn lab_config(a: &LabArgs) -> anyhow::Result<LabConfig> {
    let scenario = a.scenario.load()?;
    let mut cfg = LabConfig::from_scenario(&scenario);
    cfg.active_frames = a.active_frames;
    cfg.validate().map_err(usage)?;
    Ok(cfg)
}

fn print_rows(rows: &[Row], json: bool) -> anyhow::Result<ExitCode> {
    if json {
        outln!("{}", serde_json::to_string_pretty(rows)?)?;
    } else {
        for r in rows {
            outln!("{}  ({})", r.attack, r.id)?;
            for c in &r.cells {
                let v = if !c.applicable {
                    "n/a   "
                } else if c.attacker_succeeds {
                    "broken"
                } else {
                    "holds "
                };
                outln!("  {:<11} {v}  {}", c.mode, c.summary)?;
            }
            outln!("  how: {}\n", r.how)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `robosync attack …`.
pub fn attack(c: AttackCommand) -> anyhow::Result<ExitCode> {
    let lab = match &c {
        AttackCommand::Report(a) => &a.lab,
        AttackCommand::Kpa(a) => &a.lab,
        AttackCommand::Filter(a)
        | AttackCommand::Diff(a)
        | AttackCommand::Keyspace(a)
        | AttackCommand::Steer(a)
        | AttackCommand::Inject(a)
        | AttackCommand::Dos(a) => a,
    };
    let json = lab.json;
    let cfg = lab_config(lab)?;
    if let AttackCommand::Report(a) = &c {
        let report = run_report(
            cfg,
            &Selection {
                skip_unknown_params: a.skip_unknown_params,
            },
        )?;
        std::fs::create_dir_all(&a.out)
            .with_context(|| format!("creating the report folder {}", a.out.display()))?;
        let md = report.markdown();
        let js = serde_json::to_string_pretty(&report)?;
        write_atomic(&a.out.join("report.md"), md.as_bytes())?;
        write_atomic(&a.out.join("report.json"), js.as_bytes())?;
        if json {
            outln!("{js}")?;
        } else {
            outln!("{md}")?;
            eprintln!(
                "wrote {} and {}",
                a.out.join("report.md").display(),
                a.out.join("report.json").display()
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    let bench = Bench::new(cfg)?;
    let rows = match &c {
        AttackCommand::Filter(_) => vec![
            filtering(&bench, bench.cfg.key.amplitude)?,
            filtering(&bench, 1.0)?,
        ],
        AttackCommand::Diff(_) => vec![differential(&bench)?],
        AttackCommand::Kpa(a) => {
            let (row, o) = kpa_row(&bench);
            let mut rows = vec![row];
            if a.unknown_params {
                rows.push(kpa_unknown_row(&bench, o.frames_known));
            }
            rows
        }
        AttackCommand::Keyspace(_) => {
            let (_, o) = kpa_row(&bench);
            vec![key_space(&bench, &o)]
        }
        AttackCommand::Steer(_) => vec![malleability_row(&bench)?],
        AttackCommand::Inject(_) => {
            let (_, o) = kpa_row(&bench);
            vec![
                forge_row(&bench, &o, false)?,
                forge_row(&bench, &o, true)?,
                replay_row(&bench, ReplayKind::Restamped)?,
                replay_row(&bench, ReplayKind::Verbatim)?,
                replay_restarted_follower_row(&bench)?,
                reorder_row(&bench)?,
                nonce_reuse_row(&bench)?,
                other_fleet_row(&bench)?,
                compromised_follower_row(&bench)?,
                handshake_replay_row(&bench)?,
                robosync_attack::node_lab::relay_previous_stream_node_row()?,
            ]
        }
        AttackCommand::Dos(_) => vec![
            dos_row(&bench)?,
            robosync_attack::node_lab::far_ahead_node_row()?,
        ],
        AttackCommand::Report(_) => Vec::new(),
    };
    print_rows(&rows, json)
}

/// The long help of `robosync attacker`.
pub const ATTACKER_ABOUT: &str = "\
A network attacker for a live fleet. It connects to the fleet's Zenoh peers (explicit
endpoints, scouting off), subscribes to every link's key expression
robosync/<fleet>/<sender>/state/<receiver> of the scenario's graph and reports what it sees:
frames, sequence numbers, the mode, and what leaks without any key (none: the position;
chaos: p_x − v_x).

With --inject it answers every frame numbered q with a forged frame numbered q + 1 that claims
the sender is at --target: clear in none, masked with --chaos-key (default: the paper's
published key, which is also the preset's) in chaos, sealed with a guessed secret in the AEAD
modes and with a guessed session key in the session modes, always in the stream (start or
session) it observes. A none or chaos follower accepts the forgery and then refuses the
leader's real frame as a duplicate; an authenticated follower refuses the forgery.";

/// Arguments of `robosync attacker`.
#[derive(Args, Debug)]
#[command(
    after_help = "Example (a leader listening on 7447, a follower on 7448):\n  \
robosync attacker --connect tcp/127.0.0.1:7447 --connect tcp/127.0.0.1:7448 --fleet paper --duration-s 10 --inject --json"
)]
pub struct AttackerArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT", required = true)]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Fleet name, the second chunk of the key expressions (default: the scenario name).
    #[arg(long)]
    pub fleet: Option<String>,
    /// How long to listen, wall-clock seconds.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub duration_s: f64,
    /// Inject forged frames (without it the attacker only eavesdrops).
    #[arg(long)]
    pub inject: bool,
    /// The position the forged frames claim, m.
    #[arg(long, num_args = 2, value_names = ["X", "Y"], default_values_t = [3.0, -2.0], allow_negative_numbers = true)]
    pub target: Vec<f64>,
    /// The attacker's chaos key file (TOML, as `robosync chaos` reads); default: the paper key.
    #[arg(long, value_name = "FILE")]
    pub chaos_key: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// TLS: the attacker with a certificate (a stolen one, or one of another CA).
    #[command(flatten)]
    pub tls: crate::certs::TlsArgs,
}

/// `robosync attacker`.
pub fn attacker(a: AttackerArgs) -> anyhow::Result<ExitCode> {
    if !(a.duration_s.is_finite() && a.duration_s > 0.0 && a.duration_s <= 86_400.0) {
        return Err(usage(format!(
            "--duration-s {} is not usable; give a positive number of seconds (at most 86400)",
            a.duration_s
        )));
    }
    let scenario = a.scenario.load()?;
    let chaos_key = match &a.chaos_key {
        None => ChaosKey::paper(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the attacker's chaos key {}", p.display()))?;
            robosync_chaos::load_key_toml(&text)
                .with_context(|| format!("parsing the attacker's chaos key {}", p.display()))?
        }
    };
    let stop = crate::ui::stop_flag()?;
    let transport = ZenohTransport::open(&ZenohOptions {
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        config_file: None,
        security: a.tls.security(),
        ..Default::default()
    })?;
    let fleet = a.fleet.clone().unwrap_or_else(|| scenario.name.clone());
    let config = NetAttackConfig {
        fleet,
        duration: Duration::from_secs_f64(a.duration_s),
        forgery: a.inject.then(|| Forgery {
            target: [a.target[0], a.target[1]],
            chaos_key,
            masking: scenario.link.masking,
            psk_guess: PresharedKey::from_bytes([0x42; 32]),
        }),
    };
    eprintln!(
        "attacker: {} on fleet {:?} for {} s via {}",
        if a.inject {
            "eavesdropping and injecting"
        } else {
            "eavesdropping"
        },
        config.fleet,
        a.duration_s,
        a.connect.join(", ")
    );
    let report = run_attacker(&scenario, &config, &transport, stop)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        for l in &report.links {
            outln!(
                "{}: mode {}, {} frames seen{}, {} injected{}",
                l.key,
                l.mode.as_deref().unwrap_or("?"),
                l.frames_seen,
                l.sequences
                    .map(|[lo, hi]| format!(" (sequence {lo}..={hi})"))
                    .unwrap_or_default(),
                l.injected,
                match (l.last_plain_position_m, l.last_px_minus_vx) {
                    (Some(p), _) => format!("; last position read: ({:.3}, {:.3}) m", p[0], p[1]),
                    (_, Some(d)) => format!("; p_x − v_x leaked: {d:.6}"),
                    _ => String::new(),
                }
            )?;
        }
    }
    let _ = transport.close();
    Ok(ExitCode::SUCCESS)
}
