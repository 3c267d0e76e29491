//! Sweeps and the pre-flight check on short paper runs (5 s, settling after 2 s).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

use robosync_report::preflight::{check, CheckOptions, Quantity};
use robosync_report::sweep::{
    by_parameter, figures, plan, run_sweep, write_csv, SweepError, SweepRange,
};
use robosync_scenario::{resolve, Source};
use std::collections::BTreeSet;

fn short() -> Vec<String> {
    ["duration_s=5", "metrics.settle_s=2"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

fn paper() -> Source {
    Source::Preset("paper".into())
}

#[test]
fn three_values_times_two_seeds_give_six_rows_with_distinct_seeds() {
    let mut sets = short();
    sets.push("channel.loss_probability=0.3".into());
    let ranges = [SweepRange::parse("gains.follower.lambda1=1:3:3").unwrap()];
    let p = plan(&paper(), &sets, &ranges, 2).unwrap();
    let rows = run_sweep(&p, Some(2), |_, _| {}).unwrap();
    assert_eq!(rows.len(), 6);
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r.index, k);
        assert_eq!(r.values, vec![[1.0, 2.0, 3.0][k / 2]]);
    }
    // Each grid value is run with both seeds, and the seeds reach the channel.
    for pair in rows.chunks(2) {
        assert_ne!(pair[0].seed, pair[1].seed);
        assert_ne!(
            pair[0].robots[1].error_rms_m, pair[1].robots[1].error_rms_m,
            "a lossy channel with another seed must give another run"
        );
    }
    let seeds: BTreeSet<u64> = rows.iter().map(|r| r.seed).collect();
    assert_eq!(seeds.len(), 2);
    // Same point, same seed: the same numbers, whatever the thread count.
    let again = run_sweep(&p, Some(1), |_, _| {}).unwrap();
    assert_eq!(rows, again);

    let mut csv = Vec::new();
    write_csv(&mut csv, &p, &rows).unwrap();
    let csv = String::from_utf8(csv).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "run,seed,gains.follower.lambda1,leader.error_rms_m,leader.error_max_after_settle_m,\
leader.error_final_m,leader.energy_rad2_per_s,follower.error_rms_m,\
follower.error_max_after_settle_m,follower.error_final_m,follower.energy_rad2_per_s"
    );
    assert_eq!(lines.count(), 6);

    let stats = by_parameter(&p, &rows, 0);
    assert_eq!(stats.len(), 3);
    assert!(stats.iter().all(|s| s.runs == 2));
    let f = &stats[0].robots[1].error_rms_m;
    assert!(f.min <= f.mean && f.mean <= f.max && f.min < f.max);
    let figs = figures(&p, &rows);
    assert_eq!(figs.len(), 1);
    assert_eq!(figs[0].0, "sweep_gains_follower_lambda1");
    assert_eq!(figs[0].1.panels.len(), 2);
}

#[test]
fn energy_grows_with_speed() {
    // A faster lemniscate needs faster wheels.
    let ranges = [SweepRange::parse("trajectory.w1_radps=0.1:0.2:2").unwrap()];
    let p = plan(&paper(), &short(), &ranges, 1).unwrap();
    let rows = run_sweep(&p, None, |_, _| {}).unwrap();
    assert!(rows[1].robots[0].energy_rad2_per_s > rows[0].robots[0].energy_rad2_per_s);
}

#[test]
fn an_invalid_grid_point_refuses_the_whole_sweep_and_names_it() {
    let ranges = [
        SweepRange::parse("gains.follower.lambda1=1:2:2").unwrap(),
        SweepRange::parse("link.period_s=0.01:0.0155:2").unwrap(),
    ];
    match plan(&paper(), &short(), &ranges, 1) {
        Err(SweepError::InvalidPoint {
            index,
            params,
            source,
        }) => {
            assert_eq!(index, 1);
            assert!(params.contains("link.period_s=0.0155"), "{params}");
            assert!(source.to_string().contains("link.period_s"), "{source}");
        }
        other => panic!("expected InvalidPoint, got {other:?}"),
    }
}

#[test]
fn the_check_flags_the_paper_start_and_suggests_a_verified_offset() {
    let s = resolve(&paper(), &short()).unwrap();
    let r = check(&s, &CheckOptions::default()).unwrap();
    assert!(r.violates());
    let p = &r.proximity[0];
    assert_eq!((p.a.as_str(), p.b.as_str()), ("leader", "follower"));
    assert_eq!(p.min_distance_m, 0.0);
    assert_eq!(p.intervals[0].start_s, 0.0);
    // The paper's gains also turn faster than ROSbot accelerates: |ω̇| > 4 rad/s² early on.
    assert!(r
        .limit_violations
        .iter()
        .all(|v| v.quantity == Quantity::AngularAcceleration && v.peak_t_s < 1.0));
    let fix = &r.suggestions[0];
    assert!(fix.passes_distance_check && fix.min_distance_m >= 0.3);
    assert_eq!(
        fix.sets,
        vec!["robots.1.x_m=-0.5", "robots.1.offset_m=[-0.5, 0.0]"]
    );
    // Applying the suggestion really does keep the distance.
    let mut sets = short();
    sets.extend(fix.sets.iter().cloned());
    let r2 = check(&resolve(&paper(), &sets).unwrap(), &CheckOptions::default()).unwrap();
    assert!(r2.proximity.is_empty(), "{:?}", r2.proximity);
}

#[test]
fn the_check_passes_with_an_offset_start_and_gentler_gains() {
    let mut sets = short();
    sets.extend(
        [
            "robots.1.x_m=-0.5",
            "robots.1.offset_m=[-0.5, 0.0]",
            "gains.leader.lambda1=2",
            "follower.mode=feedforward",
        ]
        .map(String::from),
    );
    let r = check(&resolve(&paper(), &sets).unwrap(), &CheckOptions::default()).unwrap();
    assert!(!r.violates(), "{r:#?}");
    // A tighter angular acceleration limit makes the same run fail, with times.
    let tight = CheckOptions {
        limits: robosync_scenario::Limits {
            max_angular_accel_radps2: 1.0,
            ..Default::default()
        },
        ..Default::default()
    };
    let r = check(&resolve(&paper(), &sets).unwrap(), &tight).unwrap();
    assert!(r.violates());
    assert!(r.limit_violations[0].peak > 1.0 && !r.limit_violations[0].intervals.is_empty());
}

#[test]
fn wheel_limits_are_checked_when_the_model_has_them() {
    let mut sets = short();
    sets.push("robot_model.max_wheel_speed_radps=2.0".into());
    let r = check(&resolve(&paper(), &sets).unwrap(), &CheckOptions::default()).unwrap();
    assert!(r.wheel_limited_steps > 0);
    assert!(r.violates());
}

#[test]
fn the_check_of_a_limited_realism_run_sees_the_applied_commands() {
    // A follower 2 m behind with no offset asks for ≈ 3 m/s: the limits saturate it.
    let sets: Vec<String> = [
        "duration_s=8",
        "metrics.settle_s=4",
        "output.record_period_s=0.001",
        "robots.1.x_m=-2.0",
        "realism.limits=true",
        "robot_model.max_wheel_speed_radps=20.0",
    ]
    .map(String::from)
    .to_vec();
    let s = resolve(&paper(), &sets).unwrap();
    let r = check(&s, &CheckOptions::default()).unwrap();
    assert!(r.commands_as_applied);
    assert_eq!(r.enforced_limits, Some(robosync_scenario::Limits::ROSBOT));
    assert!(r.limit_violations.is_empty(), "{:#?}", r.limit_violations);
    // Without the limits the same start exceeds them: the check can fail.
    let free = resolve(&paper(), &sets[..4]).unwrap();
    let rf = check(&free, &CheckOptions::default()).unwrap();
    assert!(!rf.commands_as_applied);
}

#[test]
fn the_rosbot_scenario_is_valid_and_passes_the_check() {
    let text = include_str!("../../../scenarios/rosbot.toml");
    let s = resolve(&Source::Toml { text: text.into() }, &[]).unwrap();
    let r = check(&s, &CheckOptions::default()).unwrap();
    assert!(!r.violates(), "{r:#?}");
    assert!(r.commands_as_applied);
    // The start from rest is a note, not a violation.
    assert!(r.slow_references.is_empty());
}

#[test]
fn merged_shards_equal_the_unsharded_sweep_to_the_byte() {
    use robosync_report::sweep::{
        merge_shards, write_shard, Shard, ShardManifest, SweepDefinition, SweepSource,
    };
    let mut sets = short();
    sets.push("channel.loss_probability=0.3".into());
    let definition = SweepDefinition {
        scenario: SweepSource::of(&paper()),
        sets,
        ranges: vec![
            SweepRange::parse("gains.follower.lambda1=1:3:3").unwrap(),
            SweepRange::parse("link.period_s=0.01:0.03:2").unwrap(),
        ],
        seeds: 2,
    };
    let whole = definition.plan(None).unwrap();
    let rows = run_sweep(&whole, Some(2), |_, _| {}).unwrap();
    let mut want = Vec::new();
    write_csv(&mut want, &whole, &rows).unwrap();

    let tmp = tempfile::tempdir().unwrap();
    let mut dirs = Vec::new();
    // 12 runs in 5 shards: slices of 2 and 3 runs; written in reverse to test the order.
    for index in (0..5).rev() {
        let shard = Shard { index, count: 5 };
        let plan = definition.plan(Some(shard)).unwrap();
        assert_eq!(plan.points.len(), shard.runs(12).len());
        let part = run_sweep(&plan, Some(1), |_, _| {}).unwrap();
        let dir = tmp.path().join(format!("s{index}"));
        let manifest = ShardManifest::new(definition.clone(), shard).unwrap();
        write_shard(&dir, &manifest, &plan, &part).unwrap();
        dirs.push(dir);
    }
    let (merged_plan, merged) = merge_shards(&dirs).unwrap();
    assert_eq!(merged, rows);
    let mut got = Vec::new();
    write_csv(&mut got, &merged_plan, &merged).unwrap();
    assert_eq!(
        String::from_utf8(got).unwrap(),
        String::from_utf8(want).unwrap()
    );

    // A missing shard and a shard of another sweep are refused, naming the folder.
    let e = merge_shards(&dirs[1..]).unwrap_err().to_string();
    assert!(e.contains("missing: 4/5"), "{e}");
    let other = SweepDefinition {
        seeds: 1,
        ..definition.clone()
    };
    let odir = tmp.path().join("other");
    let oplan = other.plan(Some(Shard { index: 0, count: 5 })).unwrap();
    let orows = run_sweep(&oplan, Some(1), |_, _| {}).unwrap();
    let om = ShardManifest::new(other, Shard { index: 0, count: 5 }).unwrap();
    write_shard(&odir, &om, &oplan, &orows).unwrap();
    let mut mixed = dirs[..4].to_vec();
    mixed.push(odir);
    let e = merge_shards(&mixed).unwrap_err().to_string();
    assert!(e.contains("another sweep"), "{e}");
    // A shard whose CSV lost a row (it did not finish) is refused.
    let csv = dirs[0].join("sweep.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let cut: Vec<&str> = text.lines().collect();
    std::fs::write(&csv, cut[..cut.len() - 1].join("\n") + "\n").unwrap();
    let e = merge_shards(&dirs).unwrap_err().to_string();
    assert!(e.contains("did not finish"), "{e}");
}
