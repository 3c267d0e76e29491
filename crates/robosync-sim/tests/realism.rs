//! The `[realism]` options end to end: odometry drift, command limits, determinism, and the
//! paper run left untouched when they are off.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

use robosync_core::DiffDrive;
use robosync_records::recorded_energy;
use robosync_records::RunOutput;
use robosync_scenario::Limits;
use robosync_scenario::Scenario;
use robosync_scenario::{resolve, Source};
use robosync_sim::engine::{run_with, RunOptions};
use robosync_sim::run;

fn paper_with(sets: &[&str]) -> Scenario {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Preset("paper".into()), &sets).unwrap()
}

fn go(s: &Scenario) -> RunOutput {
    run(s, |_, _| {}).unwrap()
}

/// Short runs, the follower starting behind the leader with a matching offset.
const SHORT: [&str; 4] = [
    "duration_s=20",
    "metrics.settle_s=10",
    "robots.1.x_m=-0.5",
    "robots.1.offset_m=[-0.5, 0.0]",
];

#[test]
fn drift_and_sync_error_grow_with_the_odometry_noise() {
    // Three noise levels, three seeds each; the same seeds draw the same normals at every
    // level, so each level scales the same noise.
    let levels = [0.0, 0.02, 0.08, 0.3];
    let mut drift = Vec::new();
    let mut sync = Vec::new();
    let mut leader = Vec::new();
    for slip in levels {
        let (mut d, mut e, mut l) = (0.0, 0.0, 0.0);
        for seed in 0..3 {
            let mut sets = SHORT.to_vec();
            let slip_s = format!("realism.slip_std={slip}");
            let enc_s = format!("realism.encoder_noise_std_radps={}", slip * 5.0);
            let seed_s = format!("channel.seed={seed}");
            sets.extend(["realism.odometry=true", &slip_s, &enc_s, &seed_s]);
            let out = go(&paper_with(&sets));
            assert_eq!(out.realism.len(), 2);
            d += out
                .realism
                .iter()
                .map(|r| r.odometry_drift_final_m)
                .sum::<f64>()
                / 3.0;
            e += out.metrics[1].errors.error_rms_m / 3.0;
            l += out.metrics[0].errors.error_rms_m / 3.0;
        }
        drift.push(d);
        sync.push(e);
        leader.push(l);
    }
    eprintln!("slip {levels:?}: drift {drift:?}, follower rms {sync:?}, leader rms {leader:?}");
    // Without noise the encoders integrate exactly what the base does.
    assert!(drift[0] < 1e-9, "{drift:?}");
    for k in 1..levels.len() {
        assert!(drift[k] > 1.5 * drift[k - 1].max(1e-6), "drift {drift:?}");
        assert!(leader[k] > leader[k - 1], "leader rms {leader:?}");
    }
    // The follower's true sync error: the two robots' estimates drift apart.
    assert!(
        sync[3] > sync[2] && sync[2] > sync[0] && sync[3] > 2.0 * sync[0],
        "follower rms {sync:?}"
    );
}

/// Every-step records of ν, ω with the limits they must keep.
fn largest(out: &RunOutput, drive: &DiffDrive, dt: f64) -> [f64; 5] {
    let mut m = [0.0f64; 5];
    for r in &out.timeseries.robots {
        let (mut nu0, mut om0) = (0.0, 0.0); // the base starts at rest
        for (k, w) in r.wheel_speeds(drive).enumerate() {
            let (nu, om) = (r.nu_mps[k], r.omega_radps[k]);
            m[0] = m[0].max(nu.abs());
            m[1] = m[1].max(om.abs());
            if k > 0 {
                m[2] = m[2].max((nu - nu0).abs() / dt);
                m[3] = m[3].max((om - om0).abs() / dt);
            }
            m[4] = m[4].max(w.left_radps.abs().max(w.right_radps.abs()));
            (nu0, om0) = (nu, om);
        }
    }
    m
}

#[test]
fn saturation_keeps_every_applied_command_inside_its_limits() {
    // A follower 2 m behind with no offset asks for ≈ 3 m/s to catch up.
    let base = [
        "duration_s=8",
        "metrics.settle_s=4",
        "output.record_period_s=0.001",
        "robots.1.x_m=-2.0",
    ];
    let l = Limits::ROSBOT;
    let wheel_max = 20.0; // 0.85 m/s on ROSbot wheels: tighter than |ν| ≤ 1 m/s
    let free = go(&paper_with(&base));
    let mut sets = base.to_vec();
    sets.extend([
        "realism.limits=true",
        "robot_model.max_wheel_speed_radps=20.0",
    ]);
    let limited_s = paper_with(&sets);
    let limited = go(&limited_s);
    let drive = limited_s.robot_model.drive();
    let dt = 0.001;
    let f = largest(&free, &drive, dt);
    let g = largest(&limited, &drive, dt);
    eprintln!("free |ν|, |ω|, |ν̇|, |ω̇|, wheel: {f:?}\nlimited: {g:?}");
    let bounds = [
        l.max_linear_mps,
        l.max_angular_radps,
        l.max_linear_accel_mps2,
        l.max_angular_accel_radps2,
        wheel_max,
    ];
    for (q, (&v, &b)) in g.iter().zip(&bounds).enumerate() {
        assert!(v <= b * (1.0 + 1e-9), "quantity {q}: {v} > {b}");
    }
    // The same scenario without the limits exceeds them: the test can fail.
    for q in [0, 2, 3, 4] {
        assert!(f[q] > bounds[q], "quantity {q}: {} ≤ {}", f[q], bounds[q]);
    }
    // The first applied command is one step of acceleration away from rest.
    let r0 = &limited.timeseries.robots[1];
    assert!(r0.nu_mps[0].abs() <= l.max_linear_accel_mps2 * dt * (1.0 + 1e-9));
    let rep = &limited.realism[1];
    assert!(
        rep.rate_limited_steps > 0 && rep.wheel_limited_steps > 0,
        "{rep:?}"
    );
}

#[test]
fn realism_off_leaves_the_paper_run_unchanged() {
    let paper = go(&Scenario::paper());
    // An explicit table with everything off is the same scenario and the same run.
    let off = paper_with(&[
        "realism.limits=false",
        "realism.odometry=false",
        "realism.actuator_delay_s=0.0",
        "realism.pose_noise_std_m=0.0",
    ]);
    assert_eq!(off, Scenario::paper());
    let again = go(&off);
    assert_eq!(paper.metrics, again.metrics);
    assert!(paper.realism.is_empty());
    // The paper's numbers (the leader converges, the follower keeps the lag of law (28)).
    let (l, f) = (&paper.metrics[0].errors, &paper.metrics[1].errors);
    assert!(
        l.error_final_m < 1e-9 && l.error_max_after_settle_m.unwrap() < 1e-4,
        "{l:?}"
    );
    assert!(
        (0.005..0.03).contains(&f.error_max_after_settle_m.unwrap()),
        "{f:?}"
    );
    // The per-step energy proxy agrees with the rectangle rule over every-step records.
    let every = go(&paper_with(&["output.record_period_s=0.001"]));
    for (m, series) in every.metrics.iter().zip(&every.timeseries.robots) {
        let e = recorded_energy(series, &Scenario::paper().robot_model, 0.001);
        assert!(
            (m.energy_rad2_per_s - e).abs() < 1e-9 * e,
            "{} vs {e}",
            m.energy_rad2_per_s
        );
        assert!(m.energy_rad2_per_s > 1000.0);
    }
}

#[test]
fn the_sampled_data_model_without_noise_agrees_with_rk4() {
    // Odometry on, nothing noisy: the controller sees the true pose, held over 1 ms steps.
    let rk4 = go(&Scenario::paper());
    let sd = go(&paper_with(&["realism.odometry=true"]));
    for (a, b) in rk4.metrics.iter().zip(&sd.metrics) {
        let (x, y) = (a.errors.error_rms_m, b.errors.error_rms_m);
        assert!((x - y).abs() < 0.01 * x, "{}: rms {x} vs {y}", a.id);
        let (x, y) = (a.energy_rad2_per_s, b.energy_rad2_per_s);
        assert!((x - y).abs() < 0.001 * x, "{}: energy {x} vs {y}", a.id);
    }
    assert!(sd.metrics[0].errors.error_max_after_settle_m.unwrap() < 1e-4);
}

#[test]
fn the_same_seed_repeats_and_another_seed_differs() {
    let noisy = |seed: u64| {
        let seed_s = format!("channel.seed={seed}");
        let mut sets = SHORT.to_vec();
        sets.extend([
            "realism.odometry=true",
            "realism.slip_std=0.05",
            "realism.encoder_noise_std_radps=0.2",
            "realism.pose_noise_std_m=0.002",
            "realism.heading_noise_std_rad=0.005",
            "realism.actuator_delay_s=0.02",
            "realism.limits=true",
            &seed_s,
        ]);
        go(&paper_with(&sets))
    };
    let (a, b, c) = (noisy(3), noisy(3), noisy(4));
    assert_eq!(a.metrics, b.metrics);
    assert_eq!(a.realism, b.realism);
    assert_eq!(a.timeseries.robots[1].x_m, b.timeseries.robots[1].x_m);
    assert_ne!(a.metrics[0].errors, c.metrics[0].errors);
    assert_ne!(a.metrics[1].errors, c.metrics[1].errors);
    assert_ne!(a.realism, c.realism);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    // Enough robots for the engine's parallel robot loop.
    let mut s = Scenario::star_fleet(600, 0.4).unwrap();
    s.realism.odometry = true;
    s.realism.slip_std = 0.05;
    s.realism.pose_noise_std_m = 0.003;
    s.realism.limits = true;
    s.realism.actuator_delay_s = 0.005;
    s.validate().unwrap();
    let one = run_with(&s, &RunOptions { threads: Some(1) }, |_, _| {}).unwrap();
    let two = run_with(&s, &RunOptions { threads: Some(2) }, |_, _| {}).unwrap();
    assert_eq!(one.metrics, two.metrics);
    assert_eq!(one.realism, two.realism);
    // The robots really are noisy (and differently so).
    assert_ne!(one.realism[1], one.realism[2]);
}

#[test]
fn an_actuator_delay_costs_tracking_accuracy() {
    let with = |d: &str| {
        let mut sets = SHORT.to_vec();
        let ds = format!("realism.actuator_delay_s={d}");
        sets.push(&ds);
        go(&paper_with(&sets))
    };
    let (none, short, long) = (with("0.001"), with("0.02"), with("0.1"));
    let late = |o: &RunOutput| o.metrics[0].errors.error_max_after_settle_m.unwrap();
    assert!(late(&none) < late(&short) && late(&short) < late(&long));
}

#[test]
fn the_rosbot_scenario_drifts_far_more_than_the_ideal_run() {
    let text = include_str!("../../../scenarios/rosbot.toml");
    let s = resolve(&Source::Toml { text: text.into() }, &[]).unwrap();
    assert!(s.realism.limits && s.realism.odometry && s.realism.delay_steps(s.step_s) == 10);
    // Odometry drift makes the leader's true error far larger than in the ideal run.
    let out = go(&s);
    let ideal = go(&Scenario::paper());
    assert!(
        out.realism[0].odometry_drift_max_m > 0.05,
        "{:?}",
        out.realism[0]
    );
    assert!(out.metrics[0].errors.error_rms_m > 5.0 * ideal.metrics[0].errors.error_rms_m);
}
