//! Fleets through the one engine: thread-count independence, the plain two-robot loop, chains
//! and moving formations.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_core::controller::{control, rk4_step, Reference, TrackingState};
use robosync_core::trajectory::Trajectory;
use robosync_core::{Gains, Heading, Vec2};
use robosync_scenario::Scenario;
use robosync_scenario::{Mode, RobotConfig, Role, TopologyKind};
use robosync_sim::engine::{run_with, RunOptions};
use robosync_sim::run;

fn follower_ring(n: usize) -> Scenario {
    let mut s = Scenario::paper();
    s.name = "ring-formation".into();
    s.follower.mode = robosync_core::ControlMode::Feedforward;
    s.duration_s = 40.0;
    s.robots.truncate(1);
    for k in 0..n {
        let a = std::f64::consts::TAU * k as f64 / n as f64;
        let off = [0.6 * a.cos(), 0.6 * a.sin()];
        s.robots.push(RobotConfig {
            id: format!("f{}", k + 1),
            role: Role::Follower,
            x_m: off[0] * 1.5,
            y_m: off[1] * 1.5,
            theta_rad: a,
            xi0_mps: [0.1, 0.1],
            offset_m: off,
            gains: None,
            wrong_key_relative: None,
        });
    }
    s
}

#[test]
fn results_are_bit_identical_whatever_the_thread_count() {
    let s = Scenario::star_fleet(700, 0.5).unwrap();
    let one = run_with(&s, &RunOptions { threads: Some(1) }, |_, _| {}).unwrap();
    let two = run_with(&s, &RunOptions { threads: Some(2) }, |_, _| {}).unwrap();
    let three = run_with(&s, &RunOptions { threads: Some(3) }, |_, _| {}).unwrap();
    for other in [&two, &three] {
        assert_eq!(one.metrics, other.metrics);
        for (a, b) in one.timeseries.robots.iter().zip(&other.timeseries.robots) {
            assert_eq!(
                a.x_m.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                b.x_m.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }
    assert_eq!(one.metrics.len(), 701);
}

/// The two-robot paper loop written out by hand with the core controller, no engine.
#[test]
fn the_paper_run_through_the_engine_equals_the_plain_loop() {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::None;
    s.duration_s = 20.0;
    let out = run(&s, |_, _| {}).unwrap();

    let traj = s.trajectory;
    let dt = s.step_s;
    let g = Gains::PAPER;
    let start = |r: &RobotConfig| TrackingState {
        position: Vec2::new(r.x_m, r.y_m),
        heading: Heading::from_angle(r.theta_rad),
        xi: Vec2::from(r.xi0_mps),
    };
    let (mut l, mut f) = (start(&s.robots[0]), start(&s.robots[1]));
    let (mut l_rd, mut f_rd) = (
        Heading::from_vector(l.xi).unwrap(),
        Heading::from_vector(f.xi).unwrap(),
    );
    let mut held = Reference::default();
    for step in 0..s.step_count() {
        let t = step as f64 * dt;
        let desired = |tau: f64| {
            let d = traj.sample(t + tau);
            Reference {
                position: d.position,
                velocity: d.velocity,
                acceleration: d.acceleration,
            }
        };
        if step % 20 == 0 {
            let c = control(
                &g,
                l.position,
                l.heading.vector(),
                l.xi,
                &desired(0.0),
                l_rd,
            );
            held = Reference {
                position: l.position,
                velocity: l.heading.vector() * c.twist.linear_mps,
                acceleration: Vec2::ZERO,
            };
        }
        let lo = rk4_step(&g, &l, dt, desired, l_rd, None);
        let fo = rk4_step(&g, &f, dt, |_| held, f_rd, None);
        (l, l_rd, f, f_rd) = (lo.state, lo.last_rd, fo.state, fo.last_rd);
    }
    let e_leader = (l.position - traj.sample(s.duration_s).position).norm();
    let e_follower = (f.position - l.position).norm();
    let m = |id: &str| {
        out.metrics
            .iter()
            .find(|m| m.id == id)
            .unwrap()
            .errors
            .error_final_m
    };
    assert_eq!(m("leader").to_bits(), e_leader.to_bits());
    assert_eq!(m("follower").to_bits(), e_follower.to_bits());
}

#[test]
fn a_chain_of_ten_followers_converges_in_formation() {
    let mut s = follower_ring(10);
    s.name = "chain".into();
    s.topology.kind = TopologyKind::Chain;
    s.duration_s = 60.0;
    s.validate().unwrap();
    let out = run(&s, |_, _| {}).unwrap();
    for m in &out.metrics {
        assert!(m.errors.error_final_m < 0.02, "{} {:?}", m.id, m.errors);
    }
    // Each follower is measured against the robot it listens to; against the leader itself
    // the whole chain holds the formation too (at the last recorded instant).
    let ts = &out.timeseries;
    let at_end = |i: usize| {
        Vec2::new(
            *ts.robots[i].x_m.last().unwrap(),
            *ts.robots[i].y_m.last().unwrap(),
        )
    };
    for (i, r) in s.robots.iter().enumerate().skip(1) {
        let want = at_end(0) + Vec2::from(r.offset_m);
        assert!(
            (at_end(i) - want).norm() < 0.05,
            "{}: {:?} vs {:?}",
            r.id,
            at_end(i),
            want
        );
    }
}

#[test]
fn a_rotating_and_growing_formation_of_ten_converges() {
    let mut s = follower_ring(10);
    s.formation.spin_radps = 0.2;
    s.formation.growth_per_s = 0.01;
    s.validate().unwrap();
    let out = run(&s, |_, _| {}).unwrap();
    for m in out.metrics.iter().skip(1) {
        assert!(
            m.errors.error_max_after_settle_m.unwrap() < 0.02,
            "{} {:?}",
            m.id,
            m.errors
        );
    }
    // And the formation really turned: follower 1 ends far from where a rigid ring puts it.
    let rigid = run(&follower_ring(10), |_, _| {}).unwrap();
    let last = |o: &robosync_records::RunOutput| {
        let r = &o.timeseries.robots[1];
        Vec2::new(*r.x_m.last().unwrap(), *r.y_m.last().unwrap())
    };
    assert!((last(&out) - last(&rigid)).norm() > 0.3);
}

#[test]
fn a_generated_fleet_expands_into_robots() {
    let s = Scenario::star_fleet(25, 1.0).unwrap();
    assert_eq!(s.robots.len(), 26);
    assert_eq!(s.robots[25].id, "f25");
    assert!((s.robots[3].x_m + 1.5).abs() < 1e-12);
}

#[test]
fn a_large_fleet_records_a_bounded_number_of_followers_but_measures_all() {
    let mut s = Scenario::star_fleet(100, 0.5).unwrap();
    s.output.record_period_s = 0.1;
    let out = run(&s, |_, _| {}).unwrap();
    assert_eq!(out.metrics.len(), 101);
    let recorded = out
        .timeseries
        .robots
        .iter()
        .filter(|r| !r.is_empty())
        .count();
    assert_eq!(recorded, 1 + robosync_scenario::DEFAULT_RECORDED_FOLLOWERS);
    // Metrics and energy exist for the unrecorded robots too.
    let last = out.metrics.last().unwrap();
    assert!(last.errors.error_max_m > 0.0 && last.energy_rad2_per_s > 0.0);
    // Raising the bound records everyone, with the same metrics.
    s.output.recorded_followers = 100;
    let all = run(&s, |_, _| {}).unwrap();
    assert!(all.timeseries.robots.iter().all(|r| !r.is_empty()));
    assert_eq!(all.metrics, out.metrics);
}

#[test]
fn blocked_and_step_by_step_integration_agree_bit_for_bit() {
    // A star on an ideal channel integrates whole frames per pack; a chain is integrated one
    // step at a time (its followers' metrics need each other's current positions). The
    // chain's first follower listens to the leader only, exactly like a star follower with
    // the same start, so the two paths must give it the same bits.
    let star = Scenario::star_fleet(20, 2.0).unwrap();
    let mut chain = star.clone();
    chain.topology.kind = TopologyKind::Chain;
    let (rs, rc) = (
        run(&star, |_, _| {}).unwrap(),
        run(&chain, |_, _| {}).unwrap(),
    );
    assert_eq!(rc.metrics[0], rs.metrics[0]);
    assert_eq!(rc.metrics[1], rs.metrics[1]);
    assert_ne!(rc.metrics[5], rs.metrics[5]);
}

#[test]
fn k_nearest_and_a_pinning_set_build_the_graph_they_describe() {
    // Leader at the origin, followers on a line 0.5 m apart behind it.
    let mut s = Scenario::star_fleet(6, 30.0).unwrap();
    s.follower.mode = robosync_core::ControlMode::Feedforward;
    s.topology.kind = TopologyKind::KNearest;
    s.topology.k = Some(2);
    s.validate().unwrap();
    let g = s.graph().unwrap();
    // f1 (at −0.5) hears the leader (0) and f2 (−1.0); f3 (−1.5) hears f2 and f4.
    assert_eq!(g.in_neighbors(1), [0, 2]);
    assert_eq!(g.in_neighbors(3), [2, 4]);
    // Pin f1 and f4 only: f4 now also listens to the leader, f1 keeps its edge.
    s.topology.pinned = Some(vec!["f1".into(), "f4".into()]);
    let g = s.graph().unwrap();
    assert!(g.in_neighbors(4).contains(&0) && g.in_neighbors(1).contains(&0));
    assert!((2..=6)
        .filter(|&i| i != 4)
        .all(|i| !g.in_neighbors(i).contains(&0)));
    let out = run(&s, |_, _| {}).unwrap();
    for m in &out.metrics[1..] {
        assert!(m.errors.error_final_m < 0.02, "{} {:?}", m.id, m.errors);
    }
    // Mistakes name the field.
    s.topology.k = None;
    assert!(s.validate().unwrap_err().to_string().contains("topology.k"));
    s.topology.k = Some(2);
    s.topology.pinned = Some(vec!["nobody".into()]);
    assert!(s
        .validate()
        .unwrap_err()
        .to_string()
        .contains("topology.pinned[0]"));
    s.topology.pinned = Some(vec![]);
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("not reachable"), "{e}");
}
