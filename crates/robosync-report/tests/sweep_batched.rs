//! Batched sweeps give the rows and the CSV of one run per point, to the byte, and keep the
//! grid order, the progress count, the error naming a point and Ctrl-C.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

use robosync_report::sweep::{
    plan, run_sweep_with, write_csv, Batching, SweepPlan, SweepRange, SweepRow,
};
use robosync_scenario::Source;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The sweep of docs/sweep-check.md (5 λ₁ × 5 link periods × 5 seeds, 20 % loss), 2 s per run.
fn readme_sweep(extra: &[&str]) -> SweepPlan {
    let mut sets: Vec<String> = [
        "channel.loss_probability=0.2",
        "duration_s=2",
        "metrics.settle_s=1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    sets.extend(extra.iter().map(|s| s.to_string()));
    let ranges = [
        SweepRange::parse("gains.follower.lambda1=1:5:5").unwrap(),
        SweepRange::parse("link.period_s=0.01:0.05:5").unwrap(),
    ];
    plan(&Source::Preset("paper".into()), &sets, &ranges, 5).unwrap()
}

fn csv(p: &SweepPlan, rows: &[SweepRow]) -> Vec<u8> {
    let mut v = Vec::new();
    write_csv(&mut v, p, rows).unwrap();
    v
}

fn both(p: &SweepPlan, threads: Option<usize>) -> (Vec<SweepRow>, Vec<SweepRow>) {
    let one = run_sweep_with(p, threads, Batching::Unbatched, |_, _| {}, || {}).unwrap();
    let many = run_sweep_with(p, threads, Batching::Batched, |_, _| {}, || {}).unwrap();
    (one, many)
}

#[test]
fn the_readme_sweep_csv_is_byte_identical_batched_and_unbatched() {
    let p = readme_sweep(&[]);
    assert_eq!(p.points.len(), 125);
    let (one, many) = both(&p, Some(2));
    assert_eq!(one, many);
    assert_eq!(csv(&p, &one), csv(&p, &many));
    for (k, r) in many.iter().enumerate() {
        assert_eq!(r.index, k);
    }
}

#[test]
fn aead_feedforward_and_one_thread_are_identical_too() {
    let p = readme_sweep(&["link.cipher=\"aead\"", "follower.mode=\"feedforward\""]);
    let (one, many) = both(&p, Some(1));
    assert_eq!(csv(&p, &one), csv(&p, &many));
}

#[test]
fn points_that_cannot_be_batched_run_alone_in_grid_order() {
    // Sweeping the step splits the grid into one batch per step, with and without realism.
    let ranges = [SweepRange::parse("step_s=0.001:0.002:2").unwrap()];
    let sets: Vec<String> = [
        "duration_s=1",
        "metrics.settle_s=0.5",
        "channel.loss_probability=0.1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let p = plan(&Source::Preset("paper".into()), &sets, &ranges, 3).unwrap();
    let (one, many) = both(&p, Some(2));
    assert_eq!(csv(&p, &one), csv(&p, &many));
    let mut sets = sets;
    sets.push("realism.odometry=true".into());
    let p = plan(&Source::Preset("paper".into()), &sets, &ranges, 2).unwrap();
    let (one, many) = both(&p, Some(2));
    assert_eq!(csv(&p, &one), csv(&p, &many));
}

#[test]
fn a_realism_noise_sweep_over_seeds_is_byte_identical_batched_and_unbatched() {
    // Odometry with slip and encoder noise and noisy poses: each seed draws its own noise.
    let p = readme_sweep(&[
        "duration_s=1",
        "metrics.settle_s=0.5",
        "realism.odometry=true",
        "realism.slip_std=0.05",
        "realism.encoder_noise_std_radps=0.05",
        "realism.pose_noise_std_m=0.01",
    ]);
    let (one, many) = both(&p, Some(2));
    assert_eq!(csv(&p, &one), csv(&p, &many));
    let other_seed = one
        .iter()
        .find(|r| r.values == one[0].values && r.seed != one[0].seed)
        .unwrap();
    assert_ne!(
        other_seed.robots, one[0].robots,
        "the seeds drew the same noise"
    );
}

#[test]
fn progress_counts_every_run_and_a_watch_can_stop_a_batch() {
    let p = readme_sweep(&["duration_s=0.5", "metrics.settle_s=0.2"]);
    let seen = AtomicUsize::new(0);
    let last = AtomicUsize::new(0);
    run_sweep_with(
        &p,
        Some(2),
        Batching::Batched,
        |done, total| {
            assert_eq!(total, 125);
            seen.fetch_add(1, Ordering::Relaxed);
            last.fetch_max(done, Ordering::Relaxed);
        },
        || {},
    )
    .unwrap();
    assert_eq!(seen.load(Ordering::Relaxed), 125);
    assert_eq!(last.load(Ordering::Relaxed), 125);
    // A watch that unwinds ends the batched sweep (as Ctrl-C does from Python).
    let calls = AtomicUsize::new(0);
    let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_sweep_with(
            &p,
            Some(2),
            Batching::Batched,
            |_, _| {},
            || {
                if calls.fetch_add(1, Ordering::Relaxed) > 3 {
                    std::panic::resume_unwind(Box::new("stop"));
                }
            },
        )
    }));
    assert!(stopped.is_err());
}
