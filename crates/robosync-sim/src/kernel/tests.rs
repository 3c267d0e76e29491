//! The pack against the scalar RK4 step, bit for bit, on every build.

use super::*;
use robosync_core::controller::rk4_step;
use robosync_core::Mat2;

struct Case {
    states: Vec<TrackingState>,
    rds: Vec<Heading>,
    gains: Vec<Gains>,
    refs: Vec<Reference>,
}

fn case(seed: u64) -> Case {
    let mut g = Lcg(seed);
    let mut c = Case {
        states: vec![],
        rds: vec![],
        gains: vec![],
        refs: vec![],
    };
    for l in 0..LANES {
        // Lane 0 starts exactly singular (ξ = 0), lane 1 nearly so.
        let xi = match l {
            0 => Vec2::ZERO,
            1 => Vec2::new(1e-12, -1e-12),
            _ => Vec2::new(g.next() * 2.0, g.next() * 2.0),
        };
        c.states.push(TrackingState {
            position: Vec2::new(g.next() * 3.0, g.next() * 3.0),
            heading: Heading::from_angle(g.next() * 3.1),
            xi,
        });
        c.rds.push(Heading::from_angle(g.next() * 3.0));
        c.gains.push(Gains {
            lambda1: 1.0 + g.next().abs() * 3.0,
            lambda2: Mat2([[2.0 + g.next(), 0.3 * g.next()], [0.1 * g.next(), 2.0]]),
            lambda3: Mat2([[3.0, 0.2 * g.next()], [0.0, 3.0 + g.next()]]),
        });
        c.refs.push(Reference {
            position: Vec2::new(g.next(), g.next()),
            velocity: Vec2::new(g.next() * 0.3, g.next() * 0.3),
            acceleration: Vec2::new(g.next() * 0.1, g.next() * 0.1),
        });
    }
    c
}

fn pack_of(c: &Case) -> Pack {
    let mut p = Pack::default();
    for l in 0..LANES {
        p.set_robot(l, &c.states[l], c.rds[l], &c.gains[l]);
        p.set_reference(l, &c.refs[l]);
        p.set_true(l, c.refs[l].position);
    }
    p
}

fn block<'a>(steps: usize, drive: Option<&'a DiffDrive>, ed: &'a DiffDrive) -> Block<'a> {
    Block {
        steps,
        first_step: 0,
        dt: 0.001,
        settle_s: 0.002,
        truth: TrueReference::PerLane,
        drive,
        energy_drive: ed,
    }
}

#[test]
fn a_pack_steps_exactly_like_rk4_step_lane_by_lane() {
    let limited = DiffDrive {
        max_wheel_speed_radps: 20.0,
        ..DiffDrive::ROSBOT_2_PRO
    };
    for seed in 1..40u64 {
        for drive in [None, Some(&limited)] {
            let c = case(seed);
            let mut p = pack_of(&c);
            let steps = 25;
            advance(&mut p, &block(steps, drive, &DiffDrive::ROSBOT_2_PRO));
            for l in 0..LANES {
                let (mut s, mut rd) = (c.states[l], c.rds[l]);
                let mut energy = 0.0;
                let mut limited_steps = 0;
                for _ in 0..steps {
                    let out = rk4_step(&c.gains[l], &s, 0.001, |_| c.refs[l], rd, drive);
                    energy += robosync_records::wheel_energy(
                        &DiffDrive::ROSBOT_2_PRO,
                        out.command.twist,
                        0.001,
                    );
                    limited_steps += u32::from(out.wheel_limited);
                    s = out.state;
                    rd = out.last_rd;
                }
                let q = p.state(l);
                let ctx = format!("seed {seed}, lane {l}, limited {}", drive.is_some());
                assert_eq!(q.position.x.to_bits(), s.position.x.to_bits(), "{ctx}");
                assert_eq!(q.position.y.to_bits(), s.position.y.to_bits(), "{ctx}");
                assert_eq!(p.rx[l].to_bits(), s.heading.vector().x.to_bits(), "{ctx}");
                assert_eq!(p.ry[l].to_bits(), s.heading.vector().y.to_bits(), "{ctx}");
                assert_eq!(q.xi.x.to_bits(), s.xi.x.to_bits(), "{ctx}");
                assert_eq!(q.xi.y.to_bits(), s.xi.y.to_bits(), "{ctx}");
                assert_eq!(p.rdx[l].to_bits(), rd.vector().x.to_bits(), "{ctx}");
                assert_eq!(p.energy[l].to_bits(), energy.to_bits(), "{ctx}");
                assert_eq!(p.limited_steps[l], limited_steps, "{ctx}");
            }
            // The singular lane was flagged on its first step.
            assert!(p.singular_steps[0] >= 1);
            if drive.is_some() {
                assert!(p.limited_steps.iter().any(|&k| k > 0), "seed {seed}");
            }
        }
    }
}

#[test]
fn long_steps_that_leave_the_unit_circle_are_normalised_exactly_like_rk4_step() {
    // dt = 0.4 s with these gains turns the heading by radians per step: |r|² after the
    // RK4 combination is far from 1 and the exact normalisation takes over.
    let c = case(3);
    let mut p = pack_of(&c);
    let mut bl = block(5, None, &DiffDrive::ROSBOT_2_PRO);
    bl.dt = 0.4;
    advance(&mut p, &bl);
    let mut far_seen = false;
    for l in 0..LANES {
        let (mut s, mut rd) = (c.states[l], c.rds[l]);
        for _ in 0..5 {
            let out = rk4_step(&c.gains[l], &s, 0.4, |_| c.refs[l], rd, None);
            s = out.state;
            rd = out.last_rd;
        }
        assert_eq!(
            p.rx[l].to_bits(),
            s.heading.vector().x.to_bits(),
            "lane {l}"
        );
        assert_eq!(p.py[l].to_bits(), s.position.y.to_bits(), "lane {l}");
        far_seen |= p.rx[l].abs() > 0.0;
    }
    assert!(far_seen);
}

#[test]
fn every_instruction_set_gives_the_same_bits() {
    for seed in 100..120u64 {
        let c = case(seed);
        let (mut a, mut b) = (pack_of(&c), pack_of(&c));
        let bl = block(30, None, &DiffDrive::ROSBOT_2_PRO);
        advance(&mut a, &bl);
        advance_portable(&mut b, &bl);
        for (x, y) in [
            (a.px, b.px),
            (a.py, b.py),
            (a.rx, b.rx),
            (a.xix, b.xix),
            (a.sum_sq, b.sum_sq),
            (a.max_settled_sq, b.max_settled_sq),
            (a.energy, b.energy),
        ] {
            assert_eq!(x.map(f64::to_bits), y.map(f64::to_bits), "seed {seed}");
        }
    }
}

#[test]
fn metrics_accumulate_squared_errors_from_the_start_of_each_step() {
    let c = case(7);
    let mut p = pack_of(&c);
    advance(&mut p, &block(3, None, &DiffDrive::ROSBOT_2_PRO));
    // Step 0 measures the initial state against its reference point.
    let e0 = (c.states[3].position - c.refs[3].position).norm_sq();
    assert!(p.sum_sq[3] > e0 && p.max_sq[3] >= e0);
    // settle_s = 2 ms: steps at t = 2 ms only count after settling.
    assert!(p.max_settled_sq[3] <= p.max_sq[3] && p.max_settled_sq[3] > 0.0);
}
