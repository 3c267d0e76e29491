//! The receiving part of a step: the session handshakes, then every frame in the inbox
//! opened by its link's receiver, and an accepted frame held (if it is newer than the held one).

use super::*;

impl<'a, E: FnMut(&NodeEvent)> NodeLoop<'a, E> {
    /// Session modes: the handshakes (before the frames, so that a session that comes up
    /// now opens this step's frames).
    pub(super) fn handshake(&mut self, t: f64, now: i128) -> Result<(), NodeError> {
        let (timeout_s, time_scale) = (self.plan.timeout_s, self.plan.time_scale);
        let now_hs = now.max(0) as u64;
        for link in self.inputs.iter_mut() {
            if let Some(hs) = &mut link.session {
                let silent_since = |from: Option<f64>| from.is_none_or(|ta| t - ta > timeout_s);
                let session_s = hs
                    .established_at_ns()
                    .map(|e| now_hs.saturating_sub(e) as f64 * 1e-9 * time_scale);
                let silent =
                    session_s.is_some_and(|s| s > timeout_s) && silent_since(link.last_accept_t);
                hs.step(&mut link.rx, now_hs, silent, &mut self.handshakes)?;
            }
        }
        for link in self.outputs.iter_mut() {
            if let Some(hs) = &mut link.session {
                hs.step(&mut link.tx, now_hs, &mut self.handshakes)?;
            }
        }
        Ok(())
    }

    /// Opens what has arrived (a bounded number per link); the control update uses the
    /// newest.
    pub(super) fn receive(&mut self, t: f64) {
        for n in 0..self.inputs.len() {
            for _ in 0..FRAMES_PER_STEP {
                let Some(bytes) = self.inputs[n].inbox.try_recv() else {
                    break;
                };
                self.rec.stats.frames_received += 1;
                let opened = self.inputs[n].rx.open(&bytes);
                if let Some(o) = self.observer {
                    o.frame(&self.opened_event(n, t, &bytes, &opened));
                }
                match opened {
                    Ok(a) => self.accept(n, t, &a),
                    Err(r) => {
                        *self
                            .rec
                            .stats
                            .frames_refused
                            .entry(r.reason().as_str().to_string())
                            .or_default() += 1;
                    }
                }
            }
        }
        if let Some(nb) = &mut self.neighbours {
            nb.receive(t, &mut self.rec.stats);
        }
    }

    /// What an observer is told of a frame opened on in-link `n`.
    pub(super) fn opened_event<'s>(
        &'s self,
        n: usize,
        t: f64,
        bytes: &[u8],
        opened: &Result<Accepted, robosync_link::Refusal>,
    ) -> FrameEvent<'s> {
        let link = &self.inputs[n];
        let me = &self.ids[self.plan.me];
        let header = match opened {
            Ok(a) => Some(a.header),
            Err(_) => robosync_link::frame::decode(bytes).ok().map(|f| f.header),
        };
        let values = shows_values(link.cipher);
        let (outcome, decrypted) = match opened {
            Ok(a) => (FrameOutcome::Accepted, Some(a.state.position[0])),
            Err(r) => (FrameOutcome::Refused(r.reason().as_str()), None),
        };
        FrameEvent {
            t_s: t,
            node: me,
            from: &self.ids[link.from],
            to: me,
            cipher: link.cipher,
            outcome,
            stream: header.map(|h| h.stream.0),
            sequence: header.map(|h| h.sequence),
            length_bytes: bytes.len(),
            plain_x_m: None,
            wire_x_m: values.then(|| wire_x(bytes)).flatten(),
            decrypted_x_m: decrypted.filter(|_| values),
            wrong_key_x_m: None,
        }
    }

    /// Counts and traces a frame accepted on in-link `n`; holds it when it is the newest.
    pub(super) fn accept(&mut self, n: usize, t: f64, a: &Accepted) {
        let used_at = self.clock.unix_ns();
        let (link, rec) = (&mut self.inputs[n], &mut self.rec);
        let (stream, sequence) = (a.header.stream.0, a.header.sequence);
        rec.stats.frames_accepted += 1;
        if !link.accepted.insert((stream, sequence)) {
            rec.stats.frames_accepted_twice += 1;
        }
        if link.accepted.len() > ACCEPTED_MEMORY {
            link.accepted.pop_first();
        }
        let from = HeldFrom::of(a);
        let held = replaces_held(from, link.held_from);
        rec.latency.push(LatencySample {
            from: link.from,
            sequence,
            latency_ns: used_at.saturating_sub(a.header.timestamp_ns),
            t_s: t,
            sent_unix_ns: a.header.timestamp_ns,
            held,
        });
        if Some(n) == self.first_from_leader {
            push_bounded(
                &mut rec.received_x,
                ReceivedSample {
                    sequence,
                    t_s: t,
                    x_m: a.state.position[0],
                },
                TRACE_LEN,
            );
        }
        if !held {
            rec.stats.frames_late += 1;
            return;
        }
        link.held_from = Some(from);
        link.held = Reference {
            position: Vec2::from(a.state.position),
            velocity: Vec2::from(a.state.velocity),
            acceleration: a.state.acceleration.map(Vec2::from).unwrap_or(Vec2::ZERO),
        };
        self.last_accept_t = Some(t);
        link.last_accept_t = Some(t);
        if let Some(hs) = &mut link.session {
            hs.frame_accepted();
        }
    }
}
