//! The control part of a step: the reference from the held frames (or the trajectory, for the
//! leader), the controller's command, and the watches on links, neighbours and odometry.

use super::*;

impl<'a, E: FnMut(&NodeEvent)> NodeLoop<'a, E> {
    /// The follower timeout and the ROS 2 odometry decide whether the robot moves;
    /// the controller's command for the reference.
    pub(super) fn control(&mut self, t: f64) -> Control {
        self.watch_frames(t);
        self.watch_odometry(t);
        let was_driving = self.driving;
        let blind = self.watch_neighbours(t);
        self.driving = self.active && self.odom_ok && !blind;
        let reference = self.reference_at(t, 0.0);
        let state = &self.state;
        let (p, r) = (state.position, state.heading.vector());
        let command =
            controller::control(&self.plan.gains, p, r, state.xi, &reference, self.last_rd);
        let mut applied = command.twist;
        if let Some(nb) = self.neighbours.as_ref().filter(|nb| nb.acting()) {
            // The first RK4 stage's filter: counted as the simulator counts it.
            let f = nb.filter(p, r, command.twist);
            applied = f.twist;
            if self.driving {
                let stats = &mut self.rec.stats;
                stats.filter_interventions += u64::from(f.intervened);
                stats.infeasible_steps += u64::from(f.infeasible);
            }
        }
        Control {
            reference,
            command,
            applied,
            was_driving,
        }
    }

    /// `[safety]`: the neighbours this step and whether the robot must stop for a stale one
    /// within the sensing radius.
    pub(super) fn watch_neighbours(&mut self, t: f64) -> bool {
        let Some(nb) = &mut self.neighbours else {
            return false;
        };
        let s = &self.state;
        let me = point_ahead(s.position, s.heading.vector(), nb.look_ahead_m());
        let blind = nb.look(t, me, &mut self.rec.stats);
        self.rec.stats.blind_steps += u64::from(blind);
        blind
    }

    /// Follower timeout.
    pub(super) fn watch_frames(&mut self, t: f64) {
        if self.plan.is_leader {
            return;
        }
        let timeout_s = self.plan.timeout_s;
        match self.last_accept_t {
            Some(ta) if t - ta <= timeout_s => {
                if !self.active {
                    self.active = true;
                    (self.on_event)(&NodeEvent::Receiving { t_s: t });
                }
            }
            None => {
                // No frame yet: say so every WAIT_REPORT_S of wall-clock time, naming what
                // is missing (a session needs its handshake first).
                let waited_wall_s = (t - self.start_t) / self.plan.time_scale;
                if waited_wall_s >= (self.wait_reports + 1) as f64 * WAIT_REPORT_S {
                    self.wait_reports += 1;
                    let handshake = self.inputs.iter().any(|l| l.session.is_some())
                        && self.handshakes.completed == 0;
                    (self.on_event)(&NodeEvent::Waiting {
                        t_s: t,
                        waited_s: waited_wall_s,
                        reports: self.wait_reports,
                        handshake,
                    });
                }
            }
            Some(ta) => {
                let silent_s = t - ta;
                if self.active && silent_s > timeout_s {
                    self.active = false;
                    self.rec.stats.timeouts += 1;
                    (self.on_event)(&NodeEvent::TimedOut { t_s: t, silent_s });
                }
            }
        }
    }

    /// ROS 2 mode: the pose comes from the robot's odometry.
    pub(super) fn watch_odometry(&mut self, t: f64) {
        let Some(r) = &mut self.ros else {
            return;
        };
        let pose = match self.observer {
            Some(o) => r.poll_pose_tapped(t, &mut |cdr| o.ros2_odometry(t, cdr)),
            None => r.poll_pose(t),
        };
        if let Some((x, y, yaw)) = pose {
            self.state.position = Vec2::new(x, y);
            self.state.heading = Heading::from_angle(yaw);
        }
        let fresh = r.pose_fresh(t, self.plan.timeout_s);
        if fresh != self.odom_ok {
            self.odom_ok = fresh;
            (self.on_event)(&NodeEvent::Odometry {
                t_s: t,
                receiving: fresh,
            });
        }
    }

    /// The reference at `t + tau` (held copies for a follower: constant over the step).
    pub(super) fn reference_at(&self, t: f64, tau: f64) -> Reference {
        let plan = &self.plan;
        if plan.is_leader {
            return Reference::from(plan.traj.sample(t + tau));
        }
        let r = neighbor_reference(
            &plan.graph,
            plan.me,
            |n, _| self.inputs[n].held,
            |j| Offset {
                position: plan.offsets[j],
                ..Default::default()
            },
        )
        .unwrap_or_default();
        Reference {
            acceleration: if plan.ff { r.acceleration } else { Vec2::ZERO },
            ..r
        }
    }
}
