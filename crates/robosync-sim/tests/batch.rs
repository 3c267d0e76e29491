//! Batched runs: every point of a batch has the metrics, events and link counters of its own
//! run through the engine, bit for bit.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_records::RobotMetrics;
use robosync_scenario::{resolve, Scenario, Source};
use robosync_sim::batch::{
    can_share, groups, parts, run_batch, run_batch_here, BatchError, Group, Mismatch, PointOutput,
    Unbatched,
};
use robosync_sim::engine::RunOptions;
use robosync_sim::run;

fn scenario(source: &str, sets: &[String]) -> Scenario {
    let src = if source.ends_with(".toml") {
        let path: std::path::PathBuf =
            format!("{}/../../scenarios/{source}", env!("CARGO_MANIFEST_DIR")).into();
        Source::File {
            text: std::fs::read_to_string(&path).unwrap(),
            path,
        }
    } else {
        Source::Preset(source.into())
    };
    resolve(&src, sets).unwrap()
}

fn bits(m: &RobotMetrics) -> [u64; 5] {
    let e = &m.errors;
    [
        e.error_rms_m.to_bits(),
        e.error_max_m.to_bits(),
        e.error_final_m.to_bits(),
        e.error_max_after_settle_m.unwrap().to_bits(),
        m.energy_rad2_per_s.to_bits(),
    ]
}

/// Every point's batched output against its own engine run.
fn assert_like_single_runs(points: &[Scenario], outs: &[PointOutput]) {
    assert_eq!(points.len(), outs.len());
    for (k, (s, b)) in points.iter().zip(outs).enumerate() {
        let single = run(s, |_, _| {}).unwrap();
        assert_eq!(single.metrics.len(), b.metrics.len(), "point {k}");
        for (m, n) in single.metrics.iter().zip(&b.metrics) {
            assert_eq!((&m.id, m.role), (&n.id, n.role), "point {k}");
            assert_eq!(
                bits(m),
                bits(n),
                "point {k}, robot {}: {m:?} vs {n:?}",
                m.id
            );
        }
        assert_eq!(single.events, b.events, "point {k}");
        assert_eq!(single.link, b.link, "point {k}");
        assert_eq!(single.steps, b.steps, "point {k}");
        // The realism reports, to the bit (Debug prints every float exactly).
        assert_eq!(
            format!("{:?}", single.realism),
            format!("{:?}", b.realism),
            "point {k}"
        );
    }
}

/// The paper preset over a grid of gains, link periods, losses, seeds and modes, 2 s each.
fn paper_grid(ciphers: &[&str]) -> Vec<Scenario> {
    let mut v = Vec::new();
    for cipher in ciphers {
        for l1 in ["1", "3.5"] {
            for period in ["0.01", "0.03"] {
                for loss in ["0", "0.2"] {
                    for seed in 0..3 {
                        for mode in ["paper", "feedforward"] {
                            let sets = vec![
                                "duration_s=2".to_string(),
                                "metrics.settle_s=1".into(),
                                format!("link.cipher=\"{cipher}\""),
                                format!("gains.follower.lambda1={l1}"),
                                format!("link.period_s={period}"),
                                format!("channel.loss_probability={loss}"),
                                format!("channel.seed={seed}"),
                                format!("follower.mode=\"{mode}\""),
                            ];
                            v.push(scenario("paper", &sets));
                        }
                    }
                }
            }
        }
    }
    v
}

#[test]
fn a_grid_of_paper_runs_in_chaos_and_aead_mode_equals_its_single_runs() {
    let points = paper_grid(&["chaos", "aead"]);
    assert_eq!(points.len(), 96);
    let outs = run_batch(&points, &RunOptions::default()).unwrap();
    assert_like_single_runs(&points, &outs);
    // The lossy points lost frames and the seeds made them differ.
    assert!(outs.iter().any(|o| o.link.frames_lost > 0));
    assert_ne!(outs[6].metrics[1], outs[8].metrics[1]);
}

#[test]
fn the_thread_count_and_the_slices_do_not_change_a_bit() {
    let points = paper_grid(&["chaos"]);
    let one = run_batch(&points, &RunOptions { threads: Some(1) }).unwrap();
    let three = run_batch(&points, &RunOptions { threads: Some(3) }).unwrap();
    assert_eq!(one, three);
    let refs: Vec<&Scenario> = points.iter().collect();
    assert_eq!(run_batch_here(&refs, || {}).unwrap(), one);
    assert!(parts(&refs, 3).len() > 1);
}

#[test]
fn leaders_with_their_own_gains_and_start_run_as_lanes() {
    // Eleven distinct leaders: two staged packs, and points sharing a leader.
    let mut points = Vec::new();
    for k in 0..11 {
        for seed in 0..2 {
            let sets = vec![
                "duration_s=1.5".to_string(),
                "metrics.settle_s=0.5".into(),
                format!("gains.leader.lambda1={}", 1.0 + k as f64 * 0.5),
                format!("robots.0.theta_rad={}", 0.1 * (k % 3) as f64),
                "channel.loss_probability=0.1".into(),
                format!("channel.seed={seed}"),
            ];
            points.push(scenario("paper", &sets));
        }
    }
    let outs = run_batch(&points, &RunOptions { threads: Some(1) }).unwrap();
    assert_like_single_runs(&points, &outs);
    assert_ne!(outs[0].metrics[0], outs[2].metrics[0]);
}

#[test]
fn fleets_with_followers_that_send_equal_their_single_runs() {
    // chain10: each follower listens to the one ahead (followers send); ring-pinned: a ring
    // with two pinned followers. Mixed in one batch with wheel limits and lossy links.
    let mut points = Vec::new();
    for file in ["chain10.toml", "ring-pinned.toml"] {
        for (loss, seed) in [("0", 0), ("0.25", 1), ("0.25", 2)] {
            let sets = vec![
                "duration_s=1".to_string(),
                "metrics.settle_s=0.5".into(),
                format!("channel.loss_probability={loss}"),
                format!("channel.seed={seed}"),
            ];
            points.push(scenario(file, &sets));
        }
    }
    let refs: Vec<&Scenario> = points.iter().collect();
    for g in groups(&refs) {
        let Group::Batch(ix) = g else { panic!("{g:?}") };
        let pts: Vec<Scenario> = ix.iter().map(|&i| points[i].clone()).collect();
        let outs = run_batch(&pts, &RunOptions::default()).unwrap();
        assert_like_single_runs(&pts, &outs);
    }
}

/// Every `[realism]` option on (the ROSbot scenario's table plus pose and heading noise).
const REALISM_ALL: [&str; 8] = [
    "realism.limits=true",
    "realism.actuator_delay_s=0.005",
    "realism.odometry=true",
    "realism.slip_std=0.05",
    "realism.slip_bias=[0.0, 0.005]",
    "realism.encoder_noise_std_radps=0.05",
    "realism.pose_noise_std_m=0.01",
    "realism.heading_noise_std_rad=0.02",
];

#[test]
fn realism_points_over_seeds_gains_and_links_equal_their_single_runs() {
    // The paper pair with every option on: noise seeds (leaders differ per seed), follower
    // gains (points share a leader), link periods and losses; then one option at a time.
    let mut points = Vec::new();
    for seed in 0..3 {
        for l1 in ["1", "3.5"] {
            for (period, loss) in [("0.02", "0"), ("0.03", "0.2")] {
                let mut sets = vec![
                    "duration_s=1.5".to_string(),
                    "metrics.settle_s=0.5".into(),
                    format!("channel.seed={seed}"),
                    format!("gains.follower.lambda1={l1}"),
                    format!("link.period_s={period}"),
                    format!("channel.loss_probability={loss}"),
                ];
                sets.extend(REALISM_ALL.iter().map(|s| s.to_string()));
                points.push(scenario("paper", &sets));
            }
        }
    }
    let outs = run_batch(&points, &RunOptions { threads: Some(2) }).unwrap();
    assert_like_single_runs(&points, &outs);
    // The seeds drew different noise for the leader, and limits and odometry were exercised.
    assert_ne!(outs[0].metrics[0], outs[4].metrics[0]);
    assert_eq!(outs[0].metrics[0], outs[1].metrics[0]);
    assert!(outs.iter().all(|o| o.realism.len() == 2));
    assert!(outs.iter().any(|o| o.realism[1].rate_limited_steps > 0));
    assert!(outs.iter().all(|o| o.realism[0].odometry_drift_max_m > 0.0));
    for option in REALISM_ALL {
        // The encoders' options need the odometry that reads them.
        let odometry = ["slip", "encoder"].iter().any(|o| option.contains(o));
        let pts: Vec<Scenario> = (0..2)
            .map(|seed| {
                let mut sets = vec![
                    "duration_s=1".to_string(),
                    "metrics.settle_s=0.5".into(),
                    format!("channel.seed={seed}"),
                    option.to_string(),
                ];
                if odometry {
                    sets.push("realism.odometry=true".into());
                }
                scenario("paper", &sets)
            })
            .collect();
        let outs = run_batch(&pts, &RunOptions { threads: Some(1) }).unwrap();
        assert_like_single_runs(&pts, &outs);
    }
}

#[test]
fn realism_fleets_whose_followers_send_equal_their_single_runs() {
    // chain10 (followers send the pose they measure) and the ROSbot scenario, with noise.
    let mut points = Vec::new();
    for (file, extra) in [
        ("chain10.toml", &REALISM_ALL[..]),
        ("rosbot.toml", &["realism.pose_noise_std_m=0.01"][..]),
    ] {
        for seed in 0..2 {
            let mut sets = vec![
                "duration_s=1".to_string(),
                "metrics.settle_s=0.5".into(),
                "channel.loss_probability=0.1".into(),
                format!("channel.seed={seed}"),
            ];
            sets.extend(extra.iter().map(|s| s.to_string()));
            points.push(scenario(file, &sets));
        }
    }
    let refs: Vec<&Scenario> = points.iter().collect();
    let gs = groups(&refs);
    assert_eq!(gs.len(), 2, "{gs:?}");
    for g in gs {
        let Group::Batch(ix) = g else { panic!("{g:?}") };
        let pts: Vec<Scenario> = ix.iter().map(|&i| points[i].clone()).collect();
        let outs = run_batch(&pts, &RunOptions::default()).unwrap();
        assert_like_single_runs(&pts, &outs);
    }
}

#[test]
fn moving_formations_share_a_batch_with_fixed_ones_and_equal_their_single_runs() {
    // The spinning, growing ring over spin rates (0: a fixed ring in the same batch), loss
    // and seeds, with and without [realism].
    for realism in [false, true] {
        let mut points = Vec::new();
        for spin in ["0.2", "-0.5", "0"] {
            for (loss, seed) in [("0", 0), ("0.2", 1)] {
                let mut sets = vec![
                    "duration_s=1.5".to_string(),
                    "metrics.settle_s=0.5".into(),
                    format!("formation.spin_radps={spin}"),
                    format!("channel.loss_probability={loss}"),
                    format!("channel.seed={seed}"),
                ];
                if spin == "0" {
                    sets.push("formation.growth_per_s=0".into());
                }
                if realism {
                    sets.extend(
                        ["realism.odometry=true", "realism.slip_std=0.05"].map(String::from),
                    );
                }
                points.push(scenario("spinning-formation.toml", &sets));
            }
        }
        assert!(points[0].formation.is_moving() && !points[4].formation.is_moving());
        let refs: Vec<&Scenario> = points.iter().collect();
        assert_eq!(groups(&refs), vec![Group::Batch((0..6).collect())]);
        let outs = run_batch(&points, &RunOptions { threads: Some(2) }).unwrap();
        assert_like_single_runs(&points, &outs);
        assert_ne!(
            outs[0].metrics[1], outs[2].metrics[1],
            "the spin rate changed nothing"
        );
    }
}

#[test]
fn scenarios_that_cannot_share_a_batch_are_named_with_the_reason() {
    let base = |extra: &[&str]| {
        let mut sets = vec!["duration_s=0.2".to_string(), "metrics.settle_s=0.1".into()];
        sets.extend(extra.iter().map(|s| s.to_string()));
        scenario("paper", &sets)
    };
    let a = base(&[]);
    let b = base(&["step_s=0.002"]);
    let c = base(&["duration_s=0.3"]);
    let real = base(&["realism.odometry=true"]);
    let safe = scenario(
        "swap.toml",
        &["duration_s=0.2".to_string(), "metrics.settle_s=0.1".into()],
    );
    match can_share(&[&a, &a, &b]) {
        Err(BatchError::Mismatch { index, mismatch }) => {
            assert_eq!((index, mismatch), (2, Mismatch::Step))
        }
        other => panic!("{other:?}"),
    }
    let e = run_batch(&[a.clone(), c.clone()], &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("scenario 1") && e.to_string().contains("duration_s"));
    assert!(matches!(
        can_share(&[&a, &real]),
        Err(BatchError::Mismatch {
            index: 1,
            mismatch: Mismatch::Realism
        })
    ));
    assert!(matches!(
        can_share(&[&a, &safe]),
        Err(BatchError::Unbatched {
            index: 1,
            reason: Unbatched::Safety
        })
    ));
    assert_eq!(
        groups(&[&a, &b, &real, &a, &safe, &c, &b, &real]),
        vec![
            Group::Batch(vec![0, 3]),
            Group::Batch(vec![1, 6]),
            Group::Batch(vec![2, 7]),
            Group::Alone {
                index: 4,
                reason: Unbatched::Safety
            },
            Group::Batch(vec![5]),
        ]
    );
}
