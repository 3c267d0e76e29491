//! The sending part of a step: the state sealed for every out-link and published (with the
//! cipher trace of a `chaos` leader), and in ROS 2 mode the command to the robot.

use super::*;

impl<'a, E: FnMut(&NodeEvent)> NodeLoop<'a, E> {
    /// Every `link.period_s`: seals the state on each out-link and publishes it.
    pub(super) fn send(&mut self, t: f64, c: &Control) -> Result<(), NodeError> {
        let per_frame = self.plan.per_frame;
        if self.k % per_frame != 0 {
            return Ok(());
        }
        let sequence = self.k / per_frame;
        if let Some(nb) = &mut self.neighbours {
            let s = &self.state;
            let applied = self.driving.then_some(c.applied);
            let now = self.clock.unix_ns();
            let stats = &mut self.rec.stats;
            nb.send(
                s.position,
                s.heading.vector(),
                applied,
                sequence,
                now,
                stats,
            )?;
        }
        if self.outputs.is_empty() {
            return Ok(());
        }
        let out = self.sent_state(c);
        for link in self.outputs.iter_mut() {
            // A session counts its frames from 0 (and the chaos keystream index with it).
            if !link.tx.mode().is_session() && link.tx.next_sequence().is_some_and(|s| s < sequence)
            {
                link.tx.resume_at(sequence);
            }
            self.frame_buf.clear();
            // A state that cannot be sealed (non-finite) is not sent.
            let Ok(_) = link
                .tx
                .seal_into(&out, self.clock.unix_ns(), &mut self.frame_buf)
            else {
                continue;
            };
            let mut wrong_key_x_m = None;
            if let Some(ev) = &mut link.eavesdropper {
                let trace = sent_trace(ev, &self.frame_buf, sequence, t, out.position[0]);
                wrong_key_x_m = Some(trace.wrong_key_x_m);
                push_bounded(&mut self.rec.sent_trace, trace, TRACE_LEN);
            }
            // On an error the robot is stopped when `ros` is dropped.
            link.publisher.put(&self.frame_buf)?;
            self.rec.stats.frames_sent += 1;
            if let Some(o) = self.observer {
                let header = robosync_link::frame::decode(&self.frame_buf)
                    .ok()
                    .map(|f| f.header);
                let values = shows_values(link.cipher);
                let me = &self.ids[self.plan.me];
                o.frame(&FrameEvent {
                    t_s: t,
                    node: me,
                    from: me,
                    to: &self.ids[link.to],
                    cipher: link.cipher,
                    outcome: FrameOutcome::Sealed,
                    stream: header.map(|h| h.stream.0),
                    sequence: header.map(|h| h.sequence),
                    length_bytes: self.frame_buf.len(),
                    plain_x_m: values.then_some(out.position[0]),
                    wire_x_m: values.then(|| wire_x(&self.frame_buf)).flatten(),
                    decrypted_x_m: None,
                    wrong_key_x_m,
                });
            }
        }
        Ok(())
    }

    /// The state a frame carries (zero velocity and ξ̇ while stopped).
    pub(super) fn sent_state(&self, command: &Control) -> LeaderState {
        let (state, driving) = (&self.state, self.driving);
        let velocity = if driving {
            unicycle_velocity(state.heading, command.applied)
        } else {
            Vec2::ZERO
        };
        LeaderState {
            position: state.position.to_array(),
            velocity: velocity.to_array(),
            acceleration: self.plan.ff.then(|| {
                if driving {
                    command.command.xi_dot.to_array()
                } else {
                    [0.0; 2]
                }
            }),
        }
    }

    /// ROS 2 mode: the command to the robot (wheel limits applied; zero while stopped,
    /// and at once on stopping).
    pub(super) fn command_robot(&mut self, t: f64, c: &Control) -> Result<(), NodeError> {
        let Some(r) = &mut self.ros else {
            return Ok(());
        };
        if self.k % self.plan.per_command == 0 || c.was_driving != self.driving {
            let twist = match &self.plan.drive {
                Some(d) => d.limit_twist(c.applied).0,
                None => c.applied,
            };
            let (nu, om) = if self.driving {
                (twist.linear_mps, twist.angular_radps)
            } else {
                (0.0, 0.0)
            };
            match self.observer {
                Some(o) => r.command_tapped(t, nu, om, &mut |cdr| o.ros2_command(t, cdr))?,
                None => r.command(t, nu, om)?,
            }
        }
        Ok(())
    }
}

/// The x a frame's payload starts with (in clear on `none`, masked on `chaos`).
pub(super) fn wire_x(frame: &[u8]) -> Option<f64> {
    robosync_link::frame::decode(frame)
        .ok()
        .and_then(|f| f.payload.get(..8).and_then(|b| b.try_into().ok()))
        .map(f64::from_le_bytes)
}

/// The cipher trace of one frame: its x as sealed, on the wire and as `ev` opens it.
pub(super) fn sent_trace(
    ev: &mut Receiver,
    frame: &[u8],
    sequence: u64,
    t: f64,
    plain_x: f64,
) -> SentTrace {
    let wire_x = wire_x(frame).unwrap_or(f64::NAN);
    let wrong = ev
        .open(frame)
        .map(|a| a.state.position[0])
        .unwrap_or(f64::NAN);
    SentTrace {
        sequence,
        t_s: t,
        plain_x_m: plain_x,
        wire_x_m: wire_x,
        wrong_key_x_m: wrong,
    }
}
