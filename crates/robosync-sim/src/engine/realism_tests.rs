//! The followers' realism packs against the scalar model lane by lane, on whole runs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use super::{run_reported_in, FollowerPath, Integrator};
use crate::kernel::InstructionSet;
use robosync_records::RunOutput;
use robosync_scenario::{resolve, Scenario, Source};

/// Every option on, then each alone (the wheel limit is on in every case).
const CASES: &[(&str, &[&str])] = &[
    (
        "all",
        &[
            "realism.limits=true",
            "realism.odometry=true",
            "realism.slip_std=0.05",
            "realism.slip_bias=[0.0, 0.005]",
            "realism.encoder_noise_std_radps=0.05",
            "realism.pose_noise_std_m=0.01",
            "realism.heading_noise_std_rad=0.02",
            "realism.actuator_delay_s=0.003",
        ],
    ),
    (
        "limits",
        &["realism.limits=true", "realism.max_linear_accel_mps2=0.5"],
    ),
    ("odometry", &["realism.odometry=true"]),
    ("slip", &["realism.odometry=true", "realism.slip_std=0.1"]),
    (
        "encoder",
        &[
            "realism.odometry=true",
            "realism.encoder_noise_std_radps=0.2",
        ],
    ),
    ("pose", &["realism.pose_noise_std_m=0.02"]),
    ("heading", &["realism.heading_noise_std_rad=0.05"]),
    ("delay", &["realism.actuator_delay_s=0.005"]),
];

fn scenario(followers: usize, extra: &[&str], case: &[&str]) -> Scenario {
    let mut sets: Vec<String> = vec![
        format!("fleet.followers={followers}"),
        "duration_s=0.3".into(),
        "metrics.settle_s=0.1".into(),
        "channel.seed=11".into(),
        "robot_model.max_wheel_speed_radps=6.0".into(),
        "output.recorded_followers=3".into(),
    ];
    sets.extend(extra.iter().chain(case).map(|s| s.to_string()));
    resolve(&Source::Preset("paper".into()), &sets).unwrap()
}

fn run(s: &Scenario, threads: usize, path: FollowerPath) -> (RunOutput, Integrator) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let graph = s.validate_graph().unwrap();
    let started = std::time::Instant::now();
    let (out, report) = run_reported_in(s, graph, &pool, started, path, |_, _| {}).unwrap();
    assert_eq!(report.non_finite, None);
    (out, report.paths[1].integrator)
}

/// Everything a run produces that the integration path could change, exactly: `Debug`
/// prints every f64 so that it reads back to the same bits.
fn fingerprint(out: &RunOutput) -> [String; 5] {
    [
        format!("{:?}", out.metrics),
        format!("{:?}", out.realism),
        format!("{:?}", out.timeseries),
        format!("{:?}", out.events),
        format!("{:?}", out.link),
    ]
}

fn assert_same(a: &RunOutput, b: &RunOutput, ctx: &str) {
    let names = ["metrics", "realism", "timeseries", "events", "link"];
    for ((x, y), what) in fingerprint(a).iter().zip(&fingerprint(b)).zip(names) {
        assert!(x == y, "{ctx}: {what} differ");
    }
}

#[test]
fn realism_packs_give_the_scalar_models_bits_on_every_option() {
    // 19 followers: three packs, the last with padding; a chain makes followers broadcast
    // what they measure, a lossy channel holds frames.
    for topology in [
        &["topology.kind=star"][..],
        &[
            "topology.kind=chain",
            "channel.loss_probability=0.2",
            "follower.mode=feedforward",
        ][..],
    ] {
        for (name, case) in CASES {
            let s = scenario(19, topology, case);
            let (scalar, path) = run(&s, 1, FollowerPath::Lanes);
            assert_eq!(path, Integrator::ScalarRealism);
            let (packed, path) = run(&s, 1, FollowerPath::Packs);
            // In the star on an ideal channel the packs run whole blocks of steps.
            assert_eq!(
                path,
                Integrator::VectorRealism {
                    instruction_set: InstructionSet::detected(),
                    blocked: topology[0] == "topology.kind=star",
                }
            );
            assert_same(&scalar, &packed, &format!("{name}, {topology:?}"));
            assert_eq!(scalar.realism.len(), 20);
            if *name == "all" {
                let r = &scalar.realism[5];
                assert!(
                    r.rate_limited_steps > 0 && r.odometry_drift_max_m > 0.0,
                    "{r:?}"
                );
                assert!(scalar.realism.iter().any(|r| r.wheel_limited_steps > 0));
                assert!(scalar.events.wheel_limited_steps > 0);
            }
        }
    }
}

#[test]
fn realism_packs_give_the_same_bits_on_1_2_and_3_threads() {
    // Enough followers for the packs to run on the pool; in the star on an ideal channel the
    // packs integrate whole blocks of steps between frames and rows, in the chain one step.
    for topology in ["topology.kind=chain", "topology.kind=star"] {
        let s = scenario(
            super::PARALLEL_MIN_ROBOTS + 9,
            &["duration_s=0.05", "metrics.settle_s=0.02", topology],
            CASES[0].1,
        );
        let (scalar, _) = run(&s, 1, FollowerPath::Lanes);
        for threads in [1, 2, 3] {
            let (packed, _) = run(&s, threads, FollowerPath::Packs);
            assert_same(&scalar, &packed, &format!("{topology}, {threads} threads"));
        }
    }
}
