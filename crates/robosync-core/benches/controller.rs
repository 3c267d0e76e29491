//! Cost of one controller evaluation and of one RK4 step of one robot.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use robosync_core::controller::{control, rk4_step, Reference, TrackingState};
use robosync_core::{Gains, Heading, Vec2};

fn bench(c: &mut Criterion) {
    let reference = Reference {
        position: Vec2::new(0.3, -0.2),
        velocity: Vec2::new(0.1, 0.05),
        acceleration: Vec2::new(-0.01, 0.02),
    };
    let s = TrackingState {
        position: Vec2::new(0.1, 0.2),
        heading: Heading::from_angle(0.4),
        xi: Vec2::new(0.1, 0.1),
    };
    let rd = Heading::from_angle(0.7);
    c.bench_function("controller_evaluation", |b| {
        b.iter(|| {
            control(
                &Gains::PAPER,
                black_box(s.position),
                black_box(s.heading.vector()),
                black_box(s.xi),
                &reference,
                rd,
            )
        })
    });
    c.bench_function("rk4_step_held_reference", |b| {
        b.iter(|| rk4_step(&Gains::PAPER, black_box(&s), 0.001, |_| reference, rd, None))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
