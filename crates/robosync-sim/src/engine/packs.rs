//! One pack of followers through a block of steps: the kernel's RK4 step or the `[realism]`
//! model a pack at a time, and the safety filter's pass over the pack.

use super::*;

/// The safety filter's view of a step (with `[safety]`): the grid over the points ahead.
pub(super) fn safety_view<'s>(
    sp: Option<SafetyPlan>,
    grid: &'s NeighbourGrid,
    ahead: &'s [Vec2],
    leader: usize,
    leader_velocity: Vec2,
) -> Option<SafetyStep<'s>> {
    sp.map(|sp| SafetyStep {
        params: sp.params,
        active: sp.active,
        sensing_m: sp.sensing_m,
        grid,
        ahead,
        leader,
        leader_velocity,
    })
}

/// Whether the filter intervened and whether it found no safe command, at a step's first
/// stage.
pub(super) fn filter_counts(f: Option<Filtered>) -> (bool, bool) {
    f.map_or((false, false), |f| (f.intervened, f.infeasible))
}

/// What every follower pack reads in one block: the held frames, the offsets and true
/// positions at the block's start, and the safety filter's view of the step.
pub(super) struct PackStep<'s, 'a> {
    pub(super) plan: &'s Plan<'a>,
    pub(super) held: &'s [Broadcast],
    pub(super) offsets: &'s [Offset],
    pub(super) pos: &'s [Vec2],
    pub(super) t: f64,
    pub(super) step: usize,
    pub(super) block: Block<'s>,
    pub(super) safety: Option<SafetyStep<'s>>,
}

impl PackStep<'_, '_> {
    /// Sets each lane's references, then steps the pack: the kernel over the block, the
    /// realism pack over one step, or each lane's scalar realism model over one step.
    pub(super) fn advance(
        &self,
        p: &mut Pack,
        lanes: &LaneRobots,
        models: &mut [RealismState],
        realism: Option<&mut RealismPack>,
        scratch: &mut Vec<Neighbour>,
    ) {
        let plan = self.plan;
        if let (Some(rp), Some(params)) = (realism, plan.realism.as_ref()) {
            let held_fixed = plan.held_fixed(self.step);
            for (l, i) in lanes.iter().enumerate() {
                let Some(i) = *i else { continue };
                if !held_fixed {
                    p.set_reference(l, &plan.held_reference(i, self.held, self.offsets, self.t));
                }
                if !plan.blocked {
                    p.set_true(l, plan.true_reference(i, self.pos, self.offsets, self.t));
                }
            }
            let mut block = RealismBlock {
                params,
                dt: plan.dt,
                step: self.step as u64,
                settled: self.t >= plan.settle,
                energy_drive: &plan.energy_drive,
            };
            let TrueReference::LeaderPath {
                path,
                leader_offset,
            } = self.block.truth
            else {
                realism_pack::step(p, rp, &block);
                return;
            };
            // A block of steps: `true_{x,y}` hold the lanes' offsets; each step's reference
            // point is the leader's position at its start plus the offset, with the kernel's
            // arithmetic (TrueReference::LeaderPath), and the offsets are put back after.
            let (off_x, off_y) = (p.true_x, p.true_y);
            for (s, lp) in path.iter().enumerate().take(self.block.steps) {
                let k = self.step + s;
                let (bx, by) = (lp.x - leader_offset.x, lp.y - leader_offset.y);
                for l in 0..LANES {
                    p.true_x[l] = bx * 1.0 + off_x[l];
                    p.true_y[l] = by * 1.0 + off_y[l];
                }
                block.step = k as u64;
                block.settled = k as f64 * plan.dt >= plan.settle;
                realism_pack::step(p, rp, &block);
            }
            (p.true_x, p.true_y) = (off_x, off_y);
            return;
        }
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            let reference = plan.held_reference(i, self.held, self.offsets, self.t);
            p.set_reference(l, &reference);
            if !plan.blocked {
                p.set_true(l, plan.true_reference(i, self.pos, self.offsets, self.t));
            }
            if let Some(rs) = models.get_mut(l) {
                self.step_realism(p, l, rs, &reference);
            } else if let Some(sf) = &self.safety {
                self.step_safe(p, l, i, sf, &reference, scratch);
            }
        }
        if models.is_empty() && self.safety.is_none() {
            kernel::advance(p, &self.block);
        }
    }

    /// The pack through one step with the safety filter, all lanes at once
    /// ([`safety_pack::step`], the bits of [`PackStep::step_safe`] lane by lane; never
    /// blocked), `nb` the storage of the lanes' neighbours.
    pub(super) fn advance_safe(
        &self,
        p: &mut Pack,
        lanes: &LaneRobots,
        sf: &SafetyStep<'_>,
        nb: &mut PackNeighbours,
    ) {
        let plan = self.plan;
        let held_fixed = plan.held_fixed(self.step);
        let star = plan.star.then(|| plan.star_base(self.pos, self.offsets));
        for (l, i) in lanes.iter().enumerate() {
            let Some(i) = *i else { continue };
            if !held_fixed {
                p.set_reference(l, &plan.held_reference(i, self.held, self.offsets, self.t));
            }
            let truth = match star {
                Some(a) => a * 1.0 + self.offsets[i].position,
                None => plan.true_reference(i, self.pos, self.offsets, self.t),
            };
            p.set_true(l, truth);
        }
        nb.gather(sf, lanes, self.pos);
        let step = SafeStep {
            params: sf.active.then_some(&sf.params),
            dt: plan.dt,
            settled: self.t >= plan.settle,
            drive: plan.drive.as_ref(),
            energy_drive: &plan.energy_drive,
        };
        safety_pack::step(p, nb, &step);
    }

    /// Lane `l` (robot `i`) through one scalar RK4 step with the safety filter (never
    /// blocked).
    pub(super) fn step_safe(
        &self,
        p: &mut Pack,
        l: usize,
        i: usize,
        sf: &SafetyStep<'_>,
        reference: &Reference,
        scratch: &mut Vec<Neighbour>,
    ) {
        let (dt, t) = (self.plan.dt, self.t);
        let e2 = (p.position(l) - Vec2::new(p.true_x[l], p.true_y[l])).norm_sq();
        p.push_error(l, e2, t >= self.plan.settle);
        let gains = p.gains(l);
        let closed_loop = ClosedLoop {
            gains: &gains,
            drive: self.plan.drive.as_ref(),
            dt_s: dt,
        };
        let (out, f) = sf.step(
            i,
            &closed_loop,
            &p.state(l),
            |_| *reference,
            p.last_rd(l),
            scratch,
        );
        p.set_state(l, &out.state, out.last_rd);
        p.energy[l] += wheel_energy(&self.plan.energy_drive, out.command.twist, dt);
        p.singular_steps[l] += u32::from(out.singular);
        p.limited_steps[l] += u32::from(out.wheel_limited);
        let (fs, inf) = filter_counts(f);
        p.filtered_steps[l] += u32::from(fs);
        p.infeasible_steps[l] += u32::from(inf);
    }

    /// Lane `l` through the sampled-data model instead of the kernel (never blocked: one
    /// step).
    pub(super) fn step_realism(
        &self,
        p: &mut Pack,
        l: usize,
        rs: &mut RealismState,
        reference: &Reference,
    ) {
        let (dt, t) = (self.plan.dt, self.t);
        let e2 = (p.position(l) - Vec2::new(p.true_x[l], p.true_y[l])).norm_sq();
        p.push_error(l, e2, t >= self.plan.settle);
        let out = rs.step(
            &p.gains(l),
            reference,
            &p.state(l),
            p.last_rd(l),
            dt,
            self.step as u64,
        );
        p.set_state(l, &out.state, out.last_rd);
        p.energy[l] += wheel_energy(&self.plan.energy_drive, out.applied, dt);
        p.singular_steps[l] += u32::from(out.command.singular);
        p.limited_steps[l] += u32::from(out.wheel_limited);
    }
}
