//! The recording part of a step: a bounded row of the run, then the plant integrated over the
//! step (or held still).

use super::*;

impl<'a, E: FnMut(&NodeEvent)> NodeLoop<'a, E> {
    /// Every `output.record_period_s`: one row (the oldest eighth dropped when
    /// [`RECORD_ROWS`] are kept).
    pub(super) fn record(&mut self, t: f64, c: &Control) {
        if self.k % self.plan.per_record != 0 {
            return;
        }
        let rec = &mut self.rec;
        if rec.series.t_s.len() >= RECORD_ROWS {
            let n = RECORD_ROWS / 8;
            rec.series.drop_oldest(n);
            rec.first_row += n as u64;
            rec.stats.rows_dropped += n as u64;
        }
        let (state, driving) = (&self.state, self.driving);
        let (command, reference) = (&c.command, &c.reference);
        let s = &mut rec.series;
        let (nu, omega) = if driving {
            (command.twist.linear_mps, command.twist.angular_radps)
        } else {
            (0.0, 0.0)
        };
        s.t_s.push(t);
        let error = (state.position - reference.position).norm();
        s.robot.push(state, nu, omega, error, reference.position);
        s.stopped.push(!driving);
        if let Some(o) = self.observer {
            o.row(t, &s.robot, s.t_s.len() - 1);
        }
    }

    /// Integrates the plant over the step (or holds it still), then moves to the next.
    pub(super) fn step_robot(&mut self, t: f64) {
        if self.driving {
            let plan = &self.plan;
            let reference_at = |tau| self.reference_at(t, tau);
            // Neighbours held over the step, the filter at every stage; without an acting
            // filter the identity, which is `rk4_step` bit for bit.
            let acting = self.neighbours.as_ref().filter(|nb| nb.acting());
            let closed_loop = ClosedLoop {
                gains: &plan.gains,
                drive: plan.drive.as_ref(),
                dt_s: plan.dt,
            };
            let out =
                closed_loop.rk4_step(&self.state, reference_at, self.last_rd, |p, r, twist| {
                    acting.map_or(twist, |nb| nb.filter(p, r, twist).twist)
                });
            self.rec.stats.singular_steps += u64::from(out.singular);
            self.rec.stats.wheel_limited_steps += u64::from(out.wheel_limited);
            self.state = out.state;
            self.last_rd = out.last_rd;
        } else {
            self.rec.stats.stopped_steps += 1;
        }
        self.rec.stats.steps += 1;
        self.k += 1;
    }
}
