//! The followers' filtered packs against the scalar filtered step lane by lane, on whole
//! runs of the shipped `[safety]` scenarios.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use super::{run_reported_in, FollowerPath, Integrator, SafeBlockCounts};
use crate::kernel::InstructionSet;
use robosync_records::RunOutput;
use robosync_scenario::{resolve, Scenario, Source};

fn scenario(file: &str, sets: &[&str]) -> Scenario {
    let text = std::fs::read_to_string(format!(
        "{}/../../scenarios/{file}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Toml { text }, &sets).unwrap()
}

fn run(s: &Scenario, threads: usize, path: FollowerPath) -> (RunOutput, Integrator) {
    let (out, path, _) = run_counted(s, threads, path);
    (out, path)
}

/// [`run`], with how the blocks with `[safety]` went.
fn run_counted(
    s: &Scenario,
    threads: usize,
    path: FollowerPath,
) -> (RunOutput, Integrator, Option<SafeBlockCounts>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let graph = s.validate_graph().unwrap();
    let started = std::time::Instant::now();
    let (out, report) = run_reported_in(s, graph, &pool, started, path, |_, _| {}).unwrap();
    assert_eq!(report.non_finite, None);
    (out, report.paths[1].integrator, report.safe_blocks)
}

/// Everything a run produces that the integration path could change, exactly: `Debug`
/// prints every f64 so that it reads back to the same bits.
fn assert_same(a: &RunOutput, b: &RunOutput, ctx: &str) {
    let parts = |o: &RunOutput| {
        [
            format!("{:?}", o.metrics),
            format!("{:?}", o.safety),
            format!("{:?}", o.timeseries),
            format!("{:?}", o.events),
            format!("{:?}", o.link),
        ]
    };
    let names = ["metrics", "safety", "timeseries", "events", "link"];
    for ((x, y), what) in parts(a).iter().zip(&parts(b)).zip(names) {
        assert!(
            x == y,
            "{ctx}: {what} differ:\n{}\n{}",
            &x[..x.len().min(600)],
            &y[..y.len().min(600)]
        );
    }
}

/// The scalar and the packed path of `s` on one thread: the same bits; the scalar report
/// and how the packs' blocks went.
fn compare(s: &Scenario, ctx: &str) -> (RunOutput, SafeBlockCounts) {
    let (scalar, path) = run(s, 1, FollowerPath::Lanes);
    assert_eq!(path, Integrator::ScalarSafety);
    let (packed, path, blocks) = run_counted(s, 1, FollowerPath::Packs);
    assert_eq!(
        path,
        Integrator::VectorSafety {
            instruction_set: InstructionSet::detected()
        }
    );
    assert_same(&scalar, &packed, ctx);
    (scalar, blocks.unwrap_or_default())
}

#[test]
fn the_swap_on_packs_gives_the_scalar_filters_bits() {
    // 10 followers (two packs, the second half empty) and 21 (three), through the crowd
    // in the centre: interventions, turns to the right, blocked robots.
    for followers in ["fleet.followers=10", "fleet.followers=21"] {
        let s = scenario(
            "swap.toml",
            &[followers, "duration_s=12", "metrics.settle_s=6"],
        );
        let (out, blocks) = compare(&s, followers);
        let r = out.safety.unwrap();
        assert!(r.filter_interventions > 100, "{r:?}");
        // Blocks held while the robots were apart, and were run again step by step in the
        // crowd.
        assert!(blocks.held > 0 && blocks.replayed > 0, "{blocks:?}");
    }
    // Measured only: the same bits without the filter.
    let s = scenario(
        "swap.toml",
        &["safety.filter=false", "duration_s=8", "metrics.settle_s=4"],
    );
    let (out, blocks) = compare(&s, "filter off");
    assert_eq!(out.safety.unwrap().filter_interventions, 0);
    assert!(blocks.held > 0 && blocks.replayed == 0, "{blocks:?}");
}

#[test]
fn the_bench_line_in_blocks_gives_the_scalar_filters_bits() {
    // `bench sim --safety`'s fleet: a line 0.5 m apart kept as the formation, frames every
    // 20 steps; every block holds. Then the formation squeezed to 0.45 m: moving along the
    // line, a robot's constraint with the one ahead binds (`γ (d² − R²)/2 < 2 d |u|`), the
    // filter intervenes, and the blocks are run again step by step.
    let line = |spacing: f64, duration: f64| {
        let mut s = Scenario::star_fleet(40, duration).unwrap();
        let leader = s.leader_index();
        let origin = [s.robots[leader].x_m, s.robots[leader].y_m];
        for r in s.robots.iter_mut() {
            r.offset_m = [r.x_m - origin[0], r.y_m - origin[1]];
            r.offset_m[0] *= spacing / 0.5;
        }
        s.safety = Some(robosync_scenario::SafetyConfig::default());
        s
    };
    let (_, blocks) = compare(&line(0.5, 0.5), "line 0.5 m");
    assert!(blocks.held >= 20 && blocks.replayed == 0, "{blocks:?}");
    assert!(blocks.steps_held >= 15 * blocks.held, "{blocks:?}");
    let (out, blocks) = compare(&line(0.45, 0.5), "line 0.45 m");
    assert!(out.safety.unwrap().filter_interventions > 0);
    assert!(blocks.replayed > 0, "{blocks:?}");
}

#[test]
fn the_arena_and_the_collapsing_line_on_packs_give_the_scalar_filters_bits() {
    // The arena's walls bind; the collapsing line drives robots into each other.
    let (out, _) = compare(&scenario("arena.toml", &[]), "arena");
    assert!(out.safety.unwrap().filter_interventions > 0);
    let (out, _) = compare(&scenario("collapsing-line.toml", &[]), "collapsing line");
    assert!(out.safety.unwrap().filter_interventions > 0);
}

#[test]
fn filtered_packs_give_the_same_bits_on_1_2_and_3_threads() {
    // Enough followers for the packs to run on the pool.
    let s = scenario(
        "swap.toml",
        &[
            &format!("fleet.followers={}", super::PARALLEL_MIN_ROBOTS + 9),
            "duration_s=0.5",
            "metrics.settle_s=0.2",
        ],
    );
    let (scalar, _) = run(&s, 1, FollowerPath::Lanes);
    for threads in [1, 2, 3] {
        let (packed, _, blocks) = run_counted(&s, threads, FollowerPath::Packs);
        assert_same(&scalar, &packed, &format!("{threads} threads"));
        // Blocks of several tasks, checked across the tasks' borders.
        let blocks = blocks.unwrap();
        assert!(blocks.held > 0, "{blocks:?}");
    }
}
