//! Cost of the engine per robot-step: a star of followers for a few steps, chaos mask on.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use robosync_sim::engine::{run_with, RunOptions};
use robosync_sim::Scenario;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("engine_step");
    g.sample_size(10);
    for followers in [100usize, 10_000] {
        let s = Scenario::star_fleet(followers, 0.02).unwrap();
        g.throughput(Throughput::Elements(
            (s.robots.len() * s.step_count()) as u64,
        ));
        g.bench_function(format!("star_{followers}_robot_steps"), |b| {
            b.iter(|| run_with(&s, &RunOptions { threads: Some(1) }, |_, _| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
