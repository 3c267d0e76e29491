//! Leaders as lanes: the kernel of [`crate::kernel`] for robots whose reference moves within
//! a step — the desired trajectory, sampled at the three stage times of classical RK4 — and
//! is the same for every lane.
//!
//! The batched engine ([`crate::batch`]) runs the leaders of many sweep points in one pack:
//! each lane has its own gains and start state, the trajectory is sampled once per stage time
//! for all of them ([`StageReferences`]), and every lane's step is
//! [`robosync_core::controller::rk4_step`]'s arithmetic, operation for operation (a test pins
//! it bit for bit, as the follower kernel's does). Each step's start state is kept
//! ([`PackState`]): what the followers' metrics and the leader's frames read.

use crate::kernel::{
    step_lane, FarLanes, InstructionSet, LaneParams, Lanes, Pack, StepConsts, LANES,
};
use robosync_core::controller::Reference;
use robosync_core::trajectory::Trajectory;
use robosync_core::{DiffDrive, Vec2};

/// The reference at the stage times of one RK4 step from `t`: `t`, `t + dt/2`, `t + dt`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageReferences {
    /// At the step's start (also what the leader's error is measured against).
    pub start: Reference,
    /// At the midpoint (stages 2 and 3).
    pub mid: Reference,
    /// At the step's end (stage 4).
    pub end: Reference,
}

impl StageReferences {
    /// `trajectory` sampled at the stage times of the step from `t_s` of length `dt_s`, as
    /// `rk4_step` asks for them (`t + 0`, `t + dt/2`, `t + dt`).
    pub fn of(trajectory: &impl Trajectory, t_s: f64, dt_s: f64) -> Self {
        let h = dt_s / 2.0;
        let at = |tau: f64| Reference::from(trajectory.sample(t_s + tau));
        StageReferences {
            start: at(0.0),
            mid: at(h),
            end: at(dt_s),
        }
    }
}

/// Every lane's integrated state at the start of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PackState {
    /// Position, x.
    pub px: Lanes,
    /// Position, y.
    pub py: Lanes,
    /// Heading vector, x.
    pub rx: Lanes,
    /// Heading vector, y.
    pub ry: Lanes,
    /// ξ, x.
    pub xix: Lanes,
    /// ξ, y.
    pub xiy: Lanes,
}

impl PackState {
    /// The position of lane `l`.
    pub fn position(&self, l: usize) -> Vec2 {
        Vec2::new(self.px[l], self.py[l])
    }
}

/// A block of steps of a staged pack.
#[derive(Clone, Copy, Debug)]
pub struct StagedBlock<'a> {
    /// The references of each step of the block, in order (the block has this many steps).
    pub references: &'a [StageReferences],
    /// The step index of the first step (times are `(first_step + s)·dt`).
    pub first_step: usize,
    /// Step, s.
    pub dt: f64,
    /// Metrics count `max_after_settle` from this time on, s.
    pub settle_s: f64,
    /// The wheel-speed limit, when the model has one.
    pub drive: Option<&'a DiffDrive>,
    /// The model whose wheel speeds the energy is measured on.
    pub energy_drive: &'a DiffDrive,
}

/// Integrates `block.references.len()` steps of every lane of `p` against the shared stage
/// references, with the error against `start.position` accumulated at each step's start
/// (as the engine does for its leader), and writes each step's start state into
/// `states[s]` (`states` must be at least as long as the block). Dispatches on
/// [`InstructionSet::detected`] like [`crate::kernel::advance`]; every build gives the same
/// bits.
pub fn advance_staged(p: &mut Pack, block: &StagedBlock<'_>, states: &mut [PackState]) {
    assert!(
        states.len() >= block.references.len(),
        "one start state per step"
    );
    match InstructionSet::detected() {
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx512f => {
            // SAFETY: the CPU has been checked to support AVX-512F.
            #[allow(unsafe_code)]
            unsafe {
                staged_avx512(p, block, states);
            }
        }
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx2 => {
            // SAFETY: the CPU has been checked to support AVX2.
            #[allow(unsafe_code)]
            unsafe {
                staged_avx2(p, block, states);
            }
        }
        _ => advance_staged_portable(p, block, states),
    }
}

/// [`advance_staged`] compiled for the baseline instruction set only.
pub fn advance_staged_portable(p: &mut Pack, block: &StagedBlock<'_>, states: &mut [PackState]) {
    staged_any(p, block, states)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn staged_avx2(p: &mut Pack, block: &StagedBlock<'_>, states: &mut [PackState]) {
    staged_any(p, block, states)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn staged_avx512(p: &mut Pack, block: &StagedBlock<'_>, states: &mut [PackState]) {
    staged_any(p, block, states)
}

#[inline(always)]
fn staged_any(p: &mut Pack, block: &StagedBlock<'_>, states: &mut [PackState]) {
    match block.drive {
        Some(d) if d.max_wheel_speed_radps.is_finite() => staged_with::<true>(p, block, d, states),
        _ => staged_with::<false>(p, block, block.energy_drive, states),
    }
}

/// Lane `l`'s gains with reference `r`.
#[inline(always)]
fn params(p: &Pack, l: usize, r: &Reference) -> LaneParams {
    LaneParams {
        l1: p.l1[l],
        l2: [p.l2[0][l], p.l2[1][l], p.l2[2][l], p.l2[3][l]],
        l3: [p.l3[0][l], p.l3[1][l], p.l3[2][l], p.l3[3][l]],
        rpx: r.position.x,
        rpy: r.position.y,
        rvx: r.velocity.x,
        rvy: r.velocity.y,
        rax: r.acceleration.x,
        ray: r.acceleration.y,
    }
}

#[inline(always)]
fn staged_with<const LIMIT: bool>(
    p: &mut Pack,
    block: &StagedBlock<'_>,
    d: &DiffDrive,
    states: &mut [PackState],
) {
    let dt = block.dt;
    let c = StepConsts::new(dt, d, block.energy_drive);
    let mut far = FarLanes::new();
    for (step, refs) in block.references.iter().enumerate() {
        let t = (block.first_step + step) as f64 * dt;
        let settled = t >= block.settle_s;
        states[step] = PackState {
            px: p.px,
            py: p.py,
            rx: p.rx,
            ry: p.ry,
            xix: p.xix,
            xiy: p.xiy,
        };
        let target = (refs.start.position.x, refs.start.position.y);
        for l in 0..LANES {
            let k_start = params(p, l, &refs.start);
            let k_mid = params(p, l, &refs.mid);
            let k_end = params(p, l, &refs.end);
            step_lane::<LIMIT>(
                p,
                l,
                target,
                settled,
                [&k_start, &k_mid, &k_end],
                &c,
                &mut far,
            );
        }
        far.normalise(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robosync_core::controller::{rk4_step, TrackingState};
    use robosync_core::trajectory::TrajectoryKind;
    use robosync_core::{Gains, Heading, Mat2};

    use crate::kernel::Lcg;

    fn lanes(seed: u64) -> Vec<(TrackingState, Heading, Gains)> {
        let mut g = Lcg(seed);
        (0..LANES)
            .map(|l| {
                let xi = match l {
                    0 => Vec2::ZERO,
                    1 => Vec2::new(1e-12, -1e-12),
                    _ => Vec2::new(g.next() * 2.0, g.next() * 2.0),
                };
                let s = TrackingState {
                    position: Vec2::new(g.next() * 3.0, g.next() * 3.0),
                    heading: Heading::from_angle(g.next() * 3.1),
                    xi,
                };
                let gains = Gains {
                    lambda1: 1.0 + g.next().abs() * 3.0,
                    lambda2: Mat2([[2.0 + g.next(), 0.3 * g.next()], [0.1 * g.next(), 2.0]]),
                    lambda3: Mat2([[3.0, 0.2 * g.next()], [0.0, 3.0 + g.next()]]),
                };
                (s, Heading::from_angle(g.next() * 3.0), gains)
            })
            .collect()
    }

    fn run_both(seed: u64, dt: f64, steps: usize, first: usize, drive: Option<&DiffDrive>) {
        let traj = TrajectoryKind::paper_lemniscate();
        let c = lanes(seed);
        let mut p = Pack::default();
        for (l, (s, rd, g)) in c.iter().enumerate() {
            p.set_robot(l, s, *rd, g);
        }
        let refs: Vec<StageReferences> = (0..steps)
            .map(|k| StageReferences::of(&traj, (first + k) as f64 * dt, dt))
            .collect();
        let ed = DiffDrive::ROSBOT_2_PRO;
        let block = StagedBlock {
            references: &refs,
            first_step: first,
            dt,
            settle_s: (first + steps / 2) as f64 * dt,
            drive,
            energy_drive: &ed,
        };
        let mut states = vec![PackState::default(); steps];
        let mut q = p.clone();
        advance_staged(&mut p, &block, &mut states);
        advance_staged_portable(&mut q, &block, &mut vec![PackState::default(); steps]);
        for (l, (s0, rd0, g)) in c.iter().enumerate() {
            let (mut s, mut rd) = (*s0, *rd0);
            let mut acc = robosync_records::ErrorAccumulator::default();
            let (mut energy, mut sing, mut lim) = (0.0, 0u32, 0u32);
            for (k, st) in states.iter().enumerate() {
                let ts = (first + k) as f64 * dt;
                let ctx = format!("seed {seed}, lane {l}, step {k}");
                assert_eq!(st.px[l].to_bits(), s.position.x.to_bits(), "{ctx}");
                assert_eq!(st.ry[l].to_bits(), s.heading.vector().y.to_bits(), "{ctx}");
                assert_eq!(st.xiy[l].to_bits(), s.xi.y.to_bits(), "{ctx}");
                acc.push_sq(
                    (s.position - traj.sample(ts).position).norm_sq(),
                    ts >= block.settle_s,
                );
                let out = rk4_step(
                    g,
                    &s,
                    dt,
                    |tau| Reference::from(traj.sample(ts + tau)),
                    rd,
                    drive,
                );
                energy += robosync_records::wheel_energy(&ed, out.command.twist, dt);
                sing += u32::from(out.singular);
                lim += u32::from(out.wheel_limited);
                s = out.state;
                rd = out.last_rd;
            }
            let ctx = format!("seed {seed}, lane {l}, end");
            for (a, b) in [
                (p.px[l], s.position.x),
                (p.py[l], s.position.y),
                (p.rx[l], s.heading.vector().x),
                (p.ry[l], s.heading.vector().y),
                (p.xix[l], s.xi.x),
                (p.xiy[l], s.xi.y),
                (p.rdx[l], rd.vector().x),
                (p.rdy[l], rd.vector().y),
                (p.energy[l], energy),
            ] {
                assert_eq!(a.to_bits(), b.to_bits(), "{ctx}");
            }
            let mine = robosync_records::ErrorAccumulator::from_parts(
                p.sum_sq[l],
                steps as u64,
                p.max_sq[l],
                Some(p.max_settled_sq[l]), // settle_s lies inside the block
                p.last_sq[l],
            )
            .finish();
            assert_eq!(mine, acc.finish(), "{ctx}");
            assert_eq!(
                (p.singular_steps[l], p.limited_steps[l]),
                (sing, lim),
                "{ctx}"
            );
            // Every build gives the same bits.
            assert_eq!(p.px[l].to_bits(), q.px[l].to_bits(), "{ctx}");
            assert_eq!(p.energy[l].to_bits(), q.energy[l].to_bits(), "{ctx}");
        }
    }

    #[test]
    fn a_staged_pack_steps_exactly_like_rk4_step_against_the_trajectory() {
        let limited = DiffDrive {
            max_wheel_speed_radps: 20.0,
            ..DiffDrive::ROSBOT_2_PRO
        };
        for seed in 1..30u64 {
            run_both(seed, 0.001, 40, 0, None);
            run_both(seed, 0.001, 40, 12_345, Some(&limited));
        }
    }

    #[test]
    fn long_staged_steps_are_normalised_exactly_like_rk4_step() {
        // 0.4 s steps turn the heading far off the unit circle: the exact path is taken.
        for seed in 3..8u64 {
            run_both(seed, 0.4, 6, 0, None);
        }
    }
}
