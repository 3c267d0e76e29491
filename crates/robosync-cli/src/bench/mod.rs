//! `robosync bench`: the benchmarks, one file each — `bench sim` (sim.rs: simulation
//! throughput), `bench sweep` (sweep.rs: a sweep batched against unbatched), `bench seal`
//! (seal.rs: the leader's seal cost per period), `bench link` (link.rs: latency over Zenoh) and
//! `bench roofline` (roofline.rs: the step loop against a minimal kernel).

use clap::Subcommand;
use std::process::ExitCode;

mod link;
mod roofline;
mod seal;
mod sim;
mod sim_report;
mod sweep;

/// `robosync bench ...`.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Latency and delivery of the leader's frames over Zenoh on loopback.
    Link(link::BenchLinkArgs),
    /// Simulation throughput in robot-steps per second on a star fleet.
    Sim(sim::BenchSimArgs),
    /// A sweep's wall time batched against unbatched (default: the 125-run sweep of docs/sweep-check.md).
    Sweep(sweep::BenchSweepArgs),
    /// The leader's seal cost per control period for fleets of 1, 100 and 10 000 followers.
    Seal(seal::BenchSealArgs),
    /// The engine's step loop against a minimal kernel of the same controller, one thread.
    Roofline(roofline::BenchRooflineArgs),
}

/// `robosync bench`.
pub fn bench(c: BenchCommand) -> anyhow::Result<ExitCode> {
    match c {
        BenchCommand::Link(a) => link::bench_link(a),
        BenchCommand::Sim(a) => sim::bench_sim(a),
        BenchCommand::Sweep(a) => sweep::bench_sweep(a),
        BenchCommand::Seal(a) => seal::bench_seal(a),
        BenchCommand::Roofline(a) => roofline::bench_roofline(a),
    }
}
