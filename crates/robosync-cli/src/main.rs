//! `robosync`: leader–follower synchronisation of wheeled mobile robots with secure
//! transmission of the leader's state. A thin layer over the libraries: it parses, calls,
//! prints.

// First, so that its `out!` and `outln!` macros are in scope in every module below.
#[macro_use]
mod ui;
mod attack;
mod bench;
mod certs;
mod chaos;
mod check;
mod estimate;
mod fleet;
mod fleet_faults;
mod fleet_physics;
mod gallery;
mod graph;
mod keygen;
mod node_report;
mod nodes;
mod progress;
mod replay;
mod ros2;
mod router;
mod run;
mod sweep;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

pub use ui::EXIT_USAGE;

#[derive(Parser)]
#[command(
    name = "robosync",
    version,
    about = "Leader–follower synchronisation of wheeled mobile robots with secure transmission",
    long_about = "Leader–follower synchronisation of wheeled mobile robots with secure transmission.\n\n\
robosync reproduces the experiment of Villalobos-Aranda et al. (a leader tracking a lemniscate, a \
follower synchronising to it through a star graph, the leader's state masked by a hyperchaotic map) \
and generalises it: any number of robots, directed graphs, formations, and honest measurements of \
how secure each way of sending the leader's state is.\n\n\
Start with `robosync run`: it runs the paper experiment and writes out/paper/.",
    after_help = "Examples:\n  robosync run                                  the paper experiment → out/paper/\n  \
robosync run --set follower.mode=feedforward  the same with acceleration feed-forward\n  \
robosync run scenarios/paper.toml --json      print summary.json instead of the table\n  \
robosync scenario show --preset paper         print the preset as TOML, to copy and edit"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario in simulation and write summary.json, timeseries.csv and figures.
    Run(run::RunArgs),
    /// Run every scenario of scenarios/, draw a small paths figure of each into docs/gallery/
    /// and write the README's gallery table from them.
    Gallery(gallery::GalleryArgs),
    /// Inspect scenarios: print a preset as TOML, or check a file.
    #[command(subcommand)]
    Scenario(run::ScenarioCommand),
    /// Analyse the paper's hyperchaotic map: Lyapunov spectrum, bifurcation diagram, keystream,
    /// key sensitivity.
    #[command(subcommand)]
    Chaos(chaos::ChaosCommand),
    /// Write a new pre-shared secret (mode 0600) for the aead modes, or robots' key pairs and
    /// the fleet's roster for the session modes.
    #[command(long_about = keygen::LONG_ABOUT)]
    Keygen(keygen::KeygenArgs),
    /// Make a development CA and one TLS certificate per node (for --tls-ca/--tls-cert/--tls-key).
    #[command(long_about = certs::LONG_ABOUT)]
    Certs(certs::CertsArgs),
    /// Print the Zenoh access-control configuration of a fleet (each robot may put only on its
    /// own keys; subjects are TLS certificate common names).
    #[command(long_about = certs::ACL_ABOUT)]
    Acl(certs::AclArgs),
    /// Diagnose a scenario's communication graph: reachability from the leader, degrees,
    /// Laplacian and leader-pinned spectrum, and a drawing (graph.png/svg).
    Graph(graph::GraphArgs),
    /// Run the leader as a real-time node over Zenoh (its controller against a simulated robot).
    #[command(after_help = nodes::NODE_HELP)]
    Leader(nodes::NodeArgs),
    /// Run one follower as a real-time node over Zenoh.
    #[command(after_help = nodes::NODE_HELP)]
    Follower(nodes::FollowerArgs),
    /// Run a Zenoh router for a fleet whose nodes connect to it in client mode, enforcing the
    /// fleet's access control at the router.
    #[command(long_about = router::LONG_ABOUT)]
    Router(router::RouterArgs),
    /// Run the leader and every follower as separate processes on loopback and write the run
    /// folder of `robosync run` from their records.
    Fleet(fleet::FleetArgs),
    /// Benchmarks: `bench sim` (simulation robot-steps per second), `bench sweep` (a sweep
    /// batched against unbatched), `bench seal` (the leader's seal cost per period) and `bench
    /// link` (latency and delivery over Zenoh on loopback).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Run a grid of parameter values × seeds in parallel; write a CSV of every run's metrics
    /// and plots of sync error and energy against each swept parameter.
    Sweep(sweep::SweepCommand),
    /// Pre-flight check: simulate the planned run and report limit violations, robots closer
    /// than a safety radius and speed-assumption violations (exit 1 when there is one).
    Check(check::CheckArgs),
    /// The attack lab: run the attacks on every channel mode and report what each achieves
    /// (`attack report` writes the table).
    #[command(subcommand, long_about = attack::ABOUT)]
    Attack(attack::AttackCommand),
    /// Eavesdrop on (and with --inject, forge frames into) a live fleet over Zenoh.
    #[command(long_about = attack::ATTACKER_ABOUT)]
    Attacker(attack::AttackerArgs),
    /// Summarise an MCAP recording (channels, counts, metrics) and draw its figures again.
    Replay(replay::ReplayArgs),
    /// ROS 2 messages in CDR: encode and decode Twist and Odometry, and a stand-in robot.
    #[command(subcommand)]
    Ros2(ros2::Ros2Command),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => run::run(a),
        Command::Scenario(c) => run::scenario(c),
        Command::Gallery(a) => gallery::gallery(a),
        Command::Chaos(c) => chaos::chaos(c),
        Command::Keygen(a) => keygen::keygen(a),
        Command::Certs(a) => certs::certs(a),
        Command::Acl(a) => certs::acl(a),
        Command::Graph(a) => graph::graph(a),
        Command::Leader(a) => nodes::leader(a),
        Command::Follower(a) => nodes::follower(a),
        Command::Fleet(a) => fleet::fleet(a),
        Command::Router(a) => router::router(a),
        Command::Bench(c) => bench::bench(c),
        Command::Sweep(a) => sweep::sweep(a),
        Command::Check(a) => check::check(a),
        Command::Attack(c) => attack::attack(c),
        Command::Attacker(a) => attack::attacker(a),
        Command::Replay(a) => replay::replay(a),
        Command::Ros2(c) => ros2::ros2(c),
    };
    ui::exit_status(result)
}
