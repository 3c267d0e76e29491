//! The roofline of the follower kernel: how fast the engine's step loop runs next to a
//! minimal kernel of the same controller, and where the difference goes.
//!
//! The minimal kernel is the least code that integrates the closed loop of
//! `docs/design.md §1`: a structure of arrays per pack of [`LANES`] followers (position,
//! heading, ξ, held desired heading, a reference held fixed), the gains shared, the kernel's
//! own controller and plant ([`crate::kernel`]'s lane arithmetic, no fused multiply-add), the
//! RK4 combination and the heading's Newton step; no frames, no mask, no metrics, one thread.
//! [`measure`] runs it and then, in the same process and on one thread, the rungs between it
//! and the engine, each adding one thing:
//!
//! | rung | what it adds |
//! |------|--------------|
//! | `minimal` | the minimal kernel, each pack through the whole run in cache |
//! | `minimal+metrics` | the error sum and maxima and the energy of every step |
//! | `kernel, whole run` | the engine's kernel ([`crate::kernel::advance`]): per-lane gains and references, the metrics' reference from the leader's path, the step counters, the exact normalisation of far headings |
//! | `kernel, blocks of a frame` | the same, every pack through one frame period at a time, as the engine runs it between frames (the packs leave the cache: memory traffic) |
//! | `engine, no mask, one frame` | the engine's step loop with `link.cipher = none` and a single frame at the start: the leader's scalar path, blocks, the references |
//! | `engine, no mask` | frames every `link.period_s` (sealed, sent, opened, held), the references set on every frame |
//! | `engine, one frame` | the chaotic mask on, a single frame |
//! | `engine` | the engine's step loop as `robosync bench sim` times it |
//!
//! Each figure is robot-steps per second of the step loop alone (the engine's
//! [`crate::engine::Phases::steps_s`]), the fastest of `rounds` runs: on a shared machine
//! compare ratios, not figures.

use crate::engine::{run_reported, RunOptions};
use crate::kernel::{
    self, lane_derivative, Block, InstructionSet, Lane, LaneParams, Lanes, Pack, StepConsts,
    TrueReference, LANES,
};
use robosync_core::controller::{Reference, TrackingState};
use robosync_core::trajectory::Trajectory;
use robosync_core::{Gains, Heading, Vec2};
use robosync_scenario::{Scenario, ScenarioError};
use std::time::Instant;

/// One rung of the roofline.
#[derive(Clone, Debug, PartialEq)]
pub struct Rung {
    /// Its name (the table of the module's documentation).
    pub name: &'static str,
    /// Robot-steps per second on one thread, the fastest round.
    pub robot_steps_per_s: f64,
}

/// What [`measure`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Roofline {
    /// Robots (followers and the leader; the kernel rungs integrate the followers).
    pub robots: usize,
    /// RK4 steps of every run.
    pub steps: usize,
    /// The build the kernels ran with.
    pub instruction_set: InstructionSet,
    /// The rungs in the order of the module's table.
    pub rungs: Vec<Rung>,
}

impl Roofline {
    /// The rate of rung `name`.
    pub fn rate(&self, name: &str) -> Option<f64> {
        self.rungs
            .iter()
            .find(|r| r.name == name)
            .map(|r| r.robot_steps_per_s)
    }

    /// The engine's step loop over the minimal kernel.
    pub fn ratio(&self) -> f64 {
        match (self.rate("engine"), self.rate("minimal")) {
            (Some(e), Some(m)) => e / m,
            _ => f64::NAN,
        }
    }
}

/// The minimal kernel's pack: state and a held reference, nothing else (plus the metrics'
/// sums, touched only with `METRICS`).
#[derive(Clone)]
struct MiniPack {
    px: Lanes,
    py: Lanes,
    rx: Lanes,
    ry: Lanes,
    xx: Lanes,
    xy: Lanes,
    rdx: Lanes,
    rdy: Lanes,
    ref_px: Lanes,
    ref_py: Lanes,
    ref_vx: Lanes,
    ref_vy: Lanes,
    sum_sq: Lanes,
    max_sq: Lanes,
    energy: Lanes,
}

/// `steps` RK4 steps of every lane of `p` with the shared gains `g`.
#[inline(always)]
fn mini_steps<const METRICS: bool>(p: &mut MiniPack, g: &Gains, steps: usize, c: &StepConsts) {
    let (dt, h, w) = (c.dt, c.h, c.w);
    let l2 = [
        g.lambda2.0[0][0],
        g.lambda2.0[0][1],
        g.lambda2.0[1][0],
        g.lambda2.0[1][1],
    ];
    let l3 = [
        g.lambda3.0[0][0],
        g.lambda3.0[0][1],
        g.lambda3.0[1][0],
        g.lambda3.0[1][1],
    ];
    for _ in 0..steps {
        for l in 0..LANES {
            let k = LaneParams {
                l1: g.lambda1,
                l2,
                l3,
                rpx: p.ref_px[l],
                rpy: p.ref_py[l],
                rvx: p.ref_vx[l],
                rvy: p.ref_vy[l],
                rax: 0.0,
                ray: 0.0,
            };
            let s = Lane {
                px: p.px[l],
                py: p.py[l],
                rx: p.rx[l],
                ry: p.ry[l],
                xx: p.xx[l],
                xy: p.xy[l],
            };
            if METRICS {
                let (dx, dy) = (s.px - k.rpx, s.py - k.rpy);
                let e2 = dx * dx + dy * dy;
                p.sum_sq[l] += e2;
                p.max_sq[l] = p.max_sq[l].max(e2);
            }
            let k1 = lane_derivative::<false>(&k, &s, p.rdx[l], p.rdy[l], c.wheels);
            let k2 = lane_derivative::<false>(&k, &s.plus(&k1.d, h), k1.hx, k1.hy, c.wheels);
            let k3 = lane_derivative::<false>(&k, &s.plus(&k2.d, h), k2.hx, k2.hy, c.wheels);
            let k4 = lane_derivative::<false>(&k, &s.plus(&k3.d, dt), k3.hx, k3.hy, c.wheels);
            let comb = |a: f64, b: f64, c: f64, d: f64| (a + (b + c) * 2.0 + d) * w;
            let nrx = s.rx + comb(k1.d.rx, k2.d.rx, k3.d.rx, k4.d.rx);
            let nry = s.ry + comb(k1.d.ry, k2.d.ry, k3.d.ry, k4.d.ry);
            let newton = 1.5 - 0.5 * (nrx * nrx + nry * nry);
            p.px[l] = s.px + comb(k1.d.px, k2.d.px, k3.d.px, k4.d.px);
            p.py[l] = s.py + comb(k1.d.py, k2.d.py, k3.d.py, k4.d.py);
            p.rx[l] = nrx * newton;
            p.ry[l] = nry * newton;
            p.xx[l] = s.xx + comb(k1.d.xx, k2.d.xx, k3.d.xx, k4.d.xx);
            p.xy[l] = s.xy + comb(k1.d.xy, k2.d.xy, k3.d.xy, k4.d.xy);
            p.rdx[l] = k4.hx;
            p.rdy[l] = k4.hy;
            if METRICS {
                let half_turn = k1.omega * 0.096;
                p.energy[l] += (k1.nu * k1.nu + half_turn * half_turn) * 1e-3;
            }
        }
    }
}

#[inline(always)]
fn mini_any<const METRICS: bool>(packs: &mut [MiniPack], g: &Gains, steps: usize, c: &StepConsts) {
    for p in packs {
        mini_steps::<METRICS>(p, g, steps, c);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn mini_avx2<const METRICS: bool>(packs: &mut [MiniPack], g: &Gains, steps: usize, c: &StepConsts) {
    mini_any::<METRICS>(packs, g, steps, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn mini_avx512<const METRICS: bool>(
    packs: &mut [MiniPack],
    g: &Gains,
    steps: usize,
    c: &StepConsts,
) {
    mini_any::<METRICS>(packs, g, steps, c)
}

/// The minimal kernel over `packs` with the build [`InstructionSet::detected`] names.
fn mini<const METRICS: bool>(packs: &mut [MiniPack], g: &Gains, steps: usize, c: &StepConsts) {
    match InstructionSet::detected() {
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx512f => {
            // SAFETY: the CPU has been checked to support AVX-512F.
            #[allow(unsafe_code)]
            unsafe {
                mini_avx512::<METRICS>(packs, g, steps, c)
            }
        }
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx2 => {
            // SAFETY: the CPU has been checked to support AVX2.
            #[allow(unsafe_code)]
            unsafe {
                mini_avx2::<METRICS>(packs, g, steps, c)
            }
        }
        _ => mini_any::<METRICS>(packs, g, steps, c),
    }
}

/// The followers of `s` as the kernels' packs: their start states, the follower gains, the
/// reference point of each one's slot at the start with the leader's velocity.
fn follower_packs(s: &Scenario) -> (Vec<Pack>, Vec<MiniPack>, Gains) {
    let shared = s.gains_of(usize::from(s.leader_index() == 0));
    let leader = s.leader_index();
    let start = s.trajectory.sample(0.0);
    let lead = &s.robots[leader];
    let mut packs: Vec<Pack> = Vec::new();
    let followers = s.robots.iter().enumerate().filter(|(i, _)| *i != leader);
    for (k, (_, r)) in followers.enumerate() {
        if k % LANES == 0 {
            packs.push(Pack::default());
        }
        let gains = s.gains_of(k + usize::from(k >= leader));
        let state = TrackingState {
            position: Vec2::new(r.x_m, r.y_m),
            heading: Heading::from_angle(r.theta_rad),
            xi: Vec2::from(r.xi0_mps),
        };
        let slot = Vec2::new(lead.x_m, lead.y_m)
            + Vec2::new(
                r.offset_m[0] - lead.offset_m[0],
                r.offset_m[1] - lead.offset_m[1],
            );
        let p = packs
            .last_mut()
            .unwrap_or_else(|| unreachable!("a pack was pushed"));
        let l = k % LANES;
        p.set_robot(
            l,
            &state,
            Heading::from_vector(state.xi).unwrap_or_default(),
            &gains,
        );
        p.set_reference(
            l,
            &Reference {
                position: slot,
                velocity: start.velocity,
                acceleration: Vec2::ZERO,
            },
        );
        p.set_true(l, Vec2::from(r.offset_m));
    }
    let mini = packs
        .iter()
        .map(|p| MiniPack {
            px: p.px,
            py: p.py,
            rx: p.rx,
            ry: p.ry,
            xx: p.xix,
            xy: p.xiy,
            rdx: p.rdx,
            rdy: p.rdy,
            ref_px: p.ref_px,
            ref_py: p.ref_py,
            ref_vx: p.ref_vx,
            ref_vy: p.ref_vy,
            sum_sq: [0.0; LANES],
            max_sq: [0.0; LANES],
            energy: [0.0; LANES],
        })
        .collect();
    (packs, mini, shared)
}

/// Seconds of `f`'s run.
fn timed(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

/// One rung's run: its seconds (the step loop's, for the engine).
type RungRun<'a> = Box<dyn FnMut() -> Result<f64, ScenarioError> + 'a>;

/// Measures the roofline on the fleet of `robosync bench sim` ([`Scenario::grid_fleet`] of
/// `followers` followers, `duration_s` of simulated time), on one thread. The rungs run in
/// turn, `rounds` times over (a change of the machine's load hits them alike), and each
/// counts its fastest round.
pub fn measure(followers: usize, duration_s: f64, rounds: u32) -> Result<Roofline, ScenarioError> {
    let base = Scenario::grid_fleet(followers, duration_s)?;
    let steps = base.step_count();
    let robots = base.robots.len();
    let (packs, minis, gains) = follower_packs(&base);
    let drive = base.robot_model.drive();
    let c = StepConsts::new(base.step_s, &drive, &drive);
    let per_frame = base.steps_per_frame();
    let follower_steps = (robots - 1) as f64 * steps as f64;
    let leader = &base.robots[base.leader_index()];
    let leader_path = vec![Vec2::new(leader.x_m, leader.y_m); steps];
    let leader_offset = Vec2::from(leader.offset_m);
    let kernel_run = |block_steps: usize| {
        let mut ps = packs.clone();
        timed(|| {
            let mut first = 0;
            while first < steps {
                let len = block_steps.min(steps - first);
                let block = Block {
                    steps: len,
                    first_step: first,
                    dt: base.step_s,
                    settle_s: base.metrics.settle_s,
                    truth: TrueReference::LeaderPath {
                        path: &leader_path[first..first + len],
                        leader_offset,
                    },
                    drive: None,
                    energy_drive: &drive,
                };
                for p in ps.iter_mut() {
                    kernel::advance(p, &block);
                }
                first += len;
            }
        })
    };
    let engine_run = |mask: bool, frames: bool| {
        let mut s = base.clone();
        if !mask {
            s.link.cipher = robosync_link::Mode::None;
        }
        if !frames {
            s.link.period_s = s.duration_s;
            s.link.timeout_s = s.link.timeout_s.max(2.0 * s.duration_s);
        }
        move || -> Result<f64, ScenarioError> {
            let (_, report) = run_reported(&s, &RunOptions { threads: Some(1) }, |_, _| {})?;
            Ok(report.phases.steps_s)
        }
    };
    let engine_steps = robots as f64 * steps as f64;
    let mut runs: Vec<(&'static str, f64, RungRun<'_>)> = vec![
        (
            "minimal",
            follower_steps,
            Box::new(|| {
                let mut m = minis.clone();
                Ok(timed(|| mini::<false>(&mut m, &gains, steps, &c)))
            }),
        ),
        (
            "minimal+metrics",
            follower_steps,
            Box::new(|| {
                let mut m = minis.clone();
                Ok(timed(|| mini::<true>(&mut m, &gains, steps, &c)))
            }),
        ),
        (
            "kernel, whole run",
            follower_steps,
            Box::new(|| Ok(kernel_run(steps))),
        ),
        (
            "kernel, blocks of a frame",
            follower_steps,
            Box::new(|| Ok(kernel_run(per_frame))),
        ),
        (
            "engine, no mask, one frame",
            engine_steps,
            Box::new(engine_run(false, false)),
        ),
        (
            "engine, no mask",
            engine_steps,
            Box::new(engine_run(false, true)),
        ),
        (
            "engine, one frame",
            engine_steps,
            Box::new(engine_run(true, false)),
        ),
        ("engine", engine_steps, Box::new(engine_run(true, true))),
    ];
    let mut best = vec![f64::INFINITY; runs.len()];
    for _ in 0..rounds.max(1) {
        for (b, (_, _, run)) in best.iter_mut().zip(runs.iter_mut()) {
            *b = b.min(run()?);
        }
    }
    let rungs = runs
        .iter()
        .zip(best)
        .map(|((name, work, _), s)| Rung {
            name,
            robot_steps_per_s: work / s,
        })
        .collect();
    Ok(Roofline {
        robots,
        steps,
        instruction_set: InstructionSet::detected(),
        rungs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_minimal_kernel_integrates_the_same_closed_loop_as_the_engines_kernel() {
        // Same start, same reference, the same arithmetic per lane: the same bits (the
        // kernel's exact normalisation of far headings never acts here).
        let s = Scenario::grid_fleet(20, 0.05).unwrap_or_else(|e| panic!("{e}"));
        let (mut packs, mut minis, gains) = follower_packs(&s);
        let drive = s.robot_model.drive();
        let c = StepConsts::new(s.step_s, &drive, &drive);
        let steps = s.step_count();
        let path = vec![Vec2::ZERO; steps];
        for p in packs.iter_mut() {
            let block = Block {
                steps,
                first_step: 0,
                dt: s.step_s,
                settle_s: 0.0,
                truth: TrueReference::LeaderPath {
                    path: &path,
                    leader_offset: Vec2::ZERO,
                },
                drive: None,
                energy_drive: &drive,
            };
            kernel::advance(p, &block);
        }
        mini::<true>(&mut minis, &gains, steps, &c);
        // 20 followers: the last pack's last four lanes are padding.
        for (k, (p, m)) in packs.iter().zip(&minis).enumerate() {
            for l in 0..if k == 2 { 4 } else { LANES } {
                assert_eq!(p.px[l].to_bits(), m.px[l].to_bits(), "pack {k}, lane {l}");
                assert_eq!(p.rx[l].to_bits(), m.rx[l].to_bits(), "pack {k}, lane {l}");
                assert_eq!(p.xiy[l].to_bits(), m.xy[l].to_bits(), "pack {k}, lane {l}");
            }
        }
    }

    #[test]
    fn every_rung_is_measured() {
        let r = measure(16, 0.02, 1).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.rungs.len(), 8);
        assert!(r.rungs.iter().all(|g| g.robot_steps_per_s > 0.0));
        assert!(r.ratio() > 0.0);
    }
}
