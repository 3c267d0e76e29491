//! Keystream throughput and per-frame masking cost (criterion). Run with
//! `cargo bench -p robosync-chaos`; nothing here asserts on time.

#![allow(missing_docs)] // criterion_group! generates an undocumented `pub fn benches`
use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use robosync_chaos::{ChaosKey, Keystream, MaskVariant, Masker, DEFAULT_CACHE_FRAMES};

fn keystream(c: &mut Criterion) {
    let key = ChaosKey::paper();
    let mut g = c.benchmark_group("keystream");
    const N: u64 = 10_000;
    g.throughput(Throughput::Elements(N));
    g.bench_function("sequential_10k_samples", |b| {
        b.iter_batched(
            || Keystream::new(&key, 64),
            |mut ks| {
                for k in 0..N {
                    black_box(ks.sample(k).unwrap_or(f64::NAN));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("seek_10k_then_read", |b| {
        b.iter_batched(
            || Keystream::new(&key, 64),
            |mut ks| black_box(ks.sample(N - 1).unwrap_or(f64::NAN)),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

fn mask_frame(c: &mut Criterion) {
    let key = ChaosKey::paper();
    let mut g = c.benchmark_group("mask_frame");
    // A leader frame in feed-forward mode: position, velocity, acceleration (6 values).
    g.throughput(Throughput::Elements(1));
    for variant in [MaskVariant::PerSample, MaskVariant::PerValue] {
        g.bench_function(format!("{variant:?}_6_values"), |b| {
            let mut m = Masker::new(&key, variant, 6, DEFAULT_CACHE_FRAMES);
            let mut frame = 0u64;
            let mut values = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
            b.iter(|| {
                frame += 1;
                let _ = m.mask(frame, black_box(&mut values));
            })
        });
    }
    g.finish();
}

criterion_group!(benches, keystream, mask_frame);
criterion_main!(benches);
