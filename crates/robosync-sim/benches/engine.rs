//! Cost of the engine per robot-step: a star of followers for a few steps, chaos mask on;
//! and the follower kernel alone, portable against the instruction set chosen at run time.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use robosync_core::controller::{Reference, TrackingState};
use robosync_core::{DiffDrive, Gains, Heading, Vec2};
use robosync_scenario::Scenario;
use robosync_sim::engine::{run_with, RunOptions};
use robosync_sim::kernel::{self, Block, Pack, TrueReference, LANES};

fn bench_engine(c: &mut Criterion) {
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

fn bench_kernel(c: &mut Criterion) {
    const PACKS: usize = 256;
    const STEPS: usize = 20;
    let mut packs = vec![Pack::default(); PACKS];
    for (k, p) in packs.iter_mut().enumerate() {
        for l in 0..LANES {
            let x = -0.5 * (k * LANES + l) as f64;
            let s = TrackingState {
                position: Vec2::new(x, 0.0),
                heading: Heading::from_angle(0.1 * l as f64),
                xi: Vec2::new(0.1, 0.1),
            };
            p.set_robot(l, &s, Heading::from_angle(0.7), &Gains::PAPER);
            p.set_reference(
                l,
                &Reference {
                    position: Vec2::new(0.3, 0.2),
                    velocity: Vec2::new(0.1, 0.05),
                    acceleration: Vec2::ZERO,
                },
            );
            p.set_true(l, Vec2::new(x, 0.0));
        }
    }
    let drive = DiffDrive::ROSBOT_2_PRO;
    let path = vec![Vec2::new(0.3, 0.2); STEPS];
    let block = Block {
        steps: STEPS,
        first_step: 0,
        dt: 0.001,
        settle_s: 10.0,
        truth: TrueReference::LeaderPath {
            path: &path,
            leader_offset: Vec2::ZERO,
        },
        drive: None,
        energy_drive: &drive,
    };
    let mut g = c.benchmark_group("follower_kernel");
    g.throughput(Throughput::Elements((PACKS * LANES * STEPS) as u64));
    g.bench_function("portable_robot_steps", |b| {
        b.iter(|| {
            for p in packs.iter_mut() {
                kernel::advance_portable(p, &block);
            }
        })
    });
    g.bench_function("dispatched_robot_steps", |b| {
        b.iter(|| {
            for p in packs.iter_mut() {
                kernel::advance(p, &block);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench_engine, bench_kernel);
criterion_main!(benches);
