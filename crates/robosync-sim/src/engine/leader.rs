//! The leader: one robot on the scalar path, its reference the desired trajectory (which
//! moves within a step), with or without `[realism]`.

use super::*;

/// The leader: one robot on the scalar path (its reference moves within a step).
pub(super) struct Leader {
    pub(super) state: TrackingState,
    pub(super) last_rd: Heading,
    pub(super) gains: Gains,
    pub(super) err: ErrorAccumulator,
    pub(super) energy: f64,
    pub(super) events: Events,
    /// The `[realism]` model of the leader, when it is on.
    pub(super) realism: Option<RealismState>,
    /// Steps the safety filter changed the leader's command / found no safe command.
    pub(super) filtered_steps: u64,
    pub(super) infeasible_steps: u64,
    /// The twist the plant received at the last step's first stage.
    pub(super) applied: Twist,
}

impl Leader {
    pub(super) fn new(plan: &Plan<'_>) -> Self {
        let r = &plan.scenario.robots[plan.leader_i];
        let xi = Vec2::from(r.xi0_mps);
        let state = TrackingState {
            position: Vec2::new(r.x_m, r.y_m),
            heading: Heading::from_angle(r.theta_rad),
            xi,
        };
        Leader {
            realism: plan.realism_state(plan.leader_i, &state),
            state,
            last_rd: Heading::from_vector(xi).unwrap_or_default(),
            gains: plan.scenario.gains_of(plan.leader_i),
            err: ErrorAccumulator::default(),
            energy: 0.0,
            events: Events::default(),
            filtered_steps: 0,
            infeasible_steps: 0,
            applied: Twist::default(),
        }
    }

    /// Step `k` at `ts`: the error at its start, then the plant through it (through the
    /// safety filter when there is one).
    #[allow(clippy::too_many_arguments)] // the step's inputs, as the followers' PackStep has them
    pub(super) fn step(
        &mut self,
        plan: &Plan<'_>,
        held: &[Broadcast],
        offsets: &[Offset],
        ts: f64,
        k: u64,
        safety: Option<&SafetyStep<'_>>,
        scratch: &mut Vec<Neighbour>,
    ) {
        let (dt, leader_i) = (plan.dt, plan.leader_i);
        let e2 = (self.state.position - plan.traj.sample(ts).position).norm_sq();
        self.err.push_sq(e2, ts >= plan.settle);
        if let Some(rs) = self.realism.as_mut() {
            let reference = plan.held_reference(leader_i, held, offsets, ts);
            let out = rs.step(&self.gains, &reference, &self.state, self.last_rd, dt, k);
            self.energy += wheel_energy(&plan.energy_drive, out.applied, dt);
            self.events.singular_steps += u64::from(out.command.singular);
            self.events.wheel_limited_steps += u64::from(out.wheel_limited);
            self.state = out.state;
            self.last_rd = out.last_rd;
            return;
        }
        let reference_at = |tau| plan.held_reference(leader_i, held, offsets, ts + tau);
        let closed_loop = ClosedLoop {
            gains: &self.gains,
            drive: plan.drive.as_ref(),
            dt_s: dt,
        };
        let out = match safety {
            Some(sf) => {
                let (out, f) = sf.step(
                    leader_i,
                    &closed_loop,
                    &self.state,
                    reference_at,
                    self.last_rd,
                    scratch,
                );
                let (fs, inf) = filter_counts(f);
                self.filtered_steps += u64::from(fs);
                self.infeasible_steps += u64::from(inf);
                out
            }
            None => closed_loop.rk4_step(&self.state, reference_at, self.last_rd, |_, _, t| t),
        };
        self.energy += wheel_energy(&plan.energy_drive, out.command.twist, dt);
        self.applied = out.command.twist;
        self.events.singular_steps += u64::from(out.singular);
        self.events.wheel_limited_steps += u64::from(out.wheel_limited);
        self.state = out.state;
        self.last_rd = out.last_rd;
    }
}
