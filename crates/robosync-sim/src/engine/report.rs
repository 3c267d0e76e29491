//! What a run reports when its last step is done: every robot's metrics, the run output,
//! and the engine's report (the integration paths, non-finite states).

use super::*;

/// How a robot was integrated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Integrator {
    /// [`rk4_step`] on the scalar path, one step at a time (the leader without `[realism]`
    /// or `[safety]`: its reference moves within a step).
    ScalarRk4,
    /// [`rk4_step`] through the `[safety]` filter, on the scalar path, one step at a time.
    ScalarSafety,
    /// [`rk4_step`] through the `[safety]` filter over packs of [`LANES`] followers
    /// ([`crate::safety_pack`]: the filter's test of the nominal command over the lanes at
    /// once, the QP of a lane that needs it on the scalar path): in blocks of steps checked
    /// after them when [`EngineReport::safe_blocks`] is set, else one step at a time.
    VectorSafety {
        /// The build of the pack step that ran.
        instruction_set: InstructionSet,
    },
    /// The `[realism]` sampled-data model ([`crate::realism`]), on the scalar path.
    ScalarRealism,
    /// The `[realism]` sampled-data model over packs of [`LANES`] followers
    /// ([`crate::realism_pack`]): whole blocks of steps between frames and rows when nothing
    /// a follower uses changes inside them (as for [`Integrator::Vector`]), otherwise one step
    /// at a time.
    VectorRealism {
        /// The build of the pack step that ran.
        instruction_set: InstructionSet,
        /// Whole blocks of steps per pack; otherwise one step at a time.
        blocked: bool,
    },
    /// The follower kernel ([`crate::kernel`]) over packs of [`LANES`] robots.
    Vector {
        /// The build of the kernel that ran.
        instruction_set: InstructionSet,
        /// Whole blocks of steps per pack (ideal channel, fixed formation, a star);
        /// otherwise one step at a time.
        blocked: bool,
    },
}

impl Integrator {
    /// A short name: `scalar`, `scalar+safety`, `scalar+realism`, `vector-realism-<isa>` or
    /// `vector-<isa>`.
    pub fn name(&self) -> String {
        match self {
            Integrator::ScalarRk4 => "scalar".into(),
            Integrator::ScalarSafety => "scalar+safety".into(),
            Integrator::ScalarRealism => "scalar+realism".into(),
            Integrator::VectorSafety { instruction_set } => {
                format!("vector-safety-{}", instruction_set.name())
            }
            Integrator::VectorRealism {
                instruction_set, ..
            } => {
                format!("vector-realism-{}", instruction_set.name())
            }
            Integrator::Vector {
                instruction_set, ..
            } => format!("vector-{}", instruction_set.name()),
        }
    }

    /// Whether this is a pack path (the vector kernel or the realism packs).
    pub fn is_vector(&self) -> bool {
        matches!(
            self,
            Integrator::Vector { .. } | Integrator::VectorRealism { .. }
        )
    }
}

/// Robots that went through one [`Integrator`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PathUse {
    /// `leader` or `followers`.
    pub role: &'static str,
    /// Robots.
    pub robots: usize,
    /// How they were integrated.
    pub integrator: Integrator,
}

/// Robots whose state or metrics were not finite at the end of a run.
///
/// Checked once over the final states and the accumulated metrics: a non-finite value in
/// any step propagates into the state, the squared-error sum or the energy sum, so a state
/// that went non-finite at any time is caught without a check inside the step loop.
#[derive(Clone, Debug, PartialEq)]
pub struct NonFinite {
    /// Robots affected.
    pub robots: usize,
    /// The first of them in scenario order: its id.
    pub first_id: String,
    /// What of that robot is not finite: some of `x`, `y`, `heading`, `xi`, `error`,
    /// `energy`.
    pub quantities: Vec<&'static str>,
    /// The first recorded instant at which a recorded robot's row (pose, ξ, command or
    /// error) was not finite, s (none: every recorded row is finite).
    pub first_recorded_t_s: Option<f64>,
}

impl NonFinite {
    /// One sentence for a person.
    pub fn describe(&self) -> String {
        let when = self.first_recorded_t_s.map_or_else(
            || "after the last recorded instant or outside the recorded robots".to_string(),
            |t| format!("first seen in the recorded series at t = {t} s"),
        );
        format!(
            "{} robot(s) ended with non-finite values; the first, {}, has non-finite {} ({when})",
            self.robots,
            self.first_id,
            self.quantities.join(", ")
        )
    }
}

/// What the engine did besides the output: the integration paths, and whether every state
/// stayed finite.
#[derive(Clone, Debug, PartialEq)]
pub struct EngineReport {
    /// The leader's path, then the followers' (absent without followers).
    pub paths: Vec<PathUse>,
    /// Follower packs of [`LANES`] lanes (the last one may be partly padding).
    pub packs: usize,
    /// Robots with non-finite values at the end (none: every state and metric is finite).
    pub non_finite: Option<NonFinite>,
    /// Where the wall time went.
    pub phases: Phases,
    /// `[safety]` in blocks of steps checked after them (the engine's `safe_block`), when
    /// the run could take them.
    pub safe_blocks: Option<SafeBlockCounts>,
}

/// How the blocks of steps with `[safety]` went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafeBlockCounts {
    /// Blocks whose check held.
    pub held: u64,
    /// The steps in them.
    pub steps_held: u64,
    /// Blocks run again step by step (a constraint nearly active, a lane that needed the QP).
    pub replayed: u64,
}

/// The wall time of a run's three phases, s (measured with the monotonic clock; they vary
/// from run to run with the machine's load, and nothing in the results depends on them).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Phases {
    /// Validating the scenario, building the graph, the network, the packs and the series.
    pub setup_s: f64,
    /// The step loop: every robot through every step, frames and recorded rows.
    pub steps_s: f64,
    /// The final error, every robot's metrics, the report and the output.
    pub finish_s: f64,
}

impl Simulation<'_> {
    /// The error at the final instant, then every robot's metrics in scenario order and the
    /// events summed over the robots.
    pub(super) fn final_metrics(
        &mut self,
        pool: &rayon::ThreadPool,
    ) -> (Vec<RobotMetrics>, Events) {
        let t_end = self.plan.n_steps as f64 * self.plan.dt;
        formation_offsets(
            &self.plan.base_offsets,
            &self.plan.motion,
            t_end,
            &mut self.offsets,
        );
        self.follower_positions(None);
        let heading = self.leader.state.heading.vector();
        self.look_around(t_end, false, None, true, heading);
        let plan = &self.plan;
        let settled_end = t_end >= plan.settle;
        self.leader.err.push_sq(
            (self.pos[plan.leader_i] - plan.traj.sample(t_end).position).norm_sq(),
            settled_end,
        );
        let count = plan.n_steps as u64 + 1;
        // Every follower's final squared error reads only the final positions: on the pool
        // for large fleets.
        let (pos, offsets) = (&self.pos, &self.offsets);
        let final_sq = |i: usize| match plan.slot_of[i] {
            Some(_) => (pos[i] - plan.true_reference(i, pos, offsets, t_end)).norm_sq(),
            None => 0.0,
        };
        let e2_of: Vec<f64> = if plan.parallel {
            pool.install(|| (0..plan.n).into_par_iter().map(final_sq).collect())
        } else {
            (0..plan.n).map(final_sq).collect()
        };
        let mut events = self.leader.events;
        let mut metrics = Vec::with_capacity(plan.n);
        for (i, cfg) in plan.scenario.robots.iter().enumerate() {
            let (err, energy) = match plan.slot_of[i] {
                None => (self.leader.err.finish(), self.leader.energy),
                Some(s) => {
                    let e2 = e2_of[i];
                    let p = &mut self.packs[s.pack];
                    lane_metrics(p, s.lane, e2, settled_end, count, &mut events)
                }
            };
            metrics.push(RobotMetrics {
                id: cfg.id.clone(),
                role: cfg.role,
                errors: err,
                energy_rad2_per_s: energy,
            });
        }
        (metrics, events)
    }

    /// The integration paths and the non-finite check over the final states and `metrics`.
    pub(super) fn report(&self, metrics: &[RobotMetrics]) -> EngineReport {
        let plan = &self.plan;
        let scalar = if plan.realism.is_some() {
            Integrator::ScalarRealism
        } else if plan.safety.is_some() {
            Integrator::ScalarSafety
        } else {
            Integrator::ScalarRk4
        };
        let mut paths = vec![PathUse {
            role: "leader",
            robots: 1,
            integrator: scalar,
        }];
        if !plan.followers.is_empty() {
            paths.push(PathUse {
                role: "followers",
                robots: plan.followers.len(),
                integrator: if scalar == Integrator::ScalarRk4 {
                    Integrator::Vector {
                        instruction_set: InstructionSet::detected(),
                        blocked: plan.blocked,
                    }
                } else if scalar == Integrator::ScalarSafety && plan.path == FollowerPath::Packs {
                    Integrator::VectorSafety {
                        instruction_set: InstructionSet::detected(),
                    }
                } else if self.realism_packs.iter().any(Option::is_some) {
                    Integrator::VectorRealism {
                        instruction_set: InstructionSet::detected(),
                        blocked: plan.blocked,
                    }
                } else {
                    scalar
                },
            });
        }
        EngineReport {
            paths,
            packs: self.packs.len(),
            non_finite: self.non_finite(metrics),
            phases: Phases::default(),
            safe_blocks: plan.safe_blocks.then_some(SafeBlockCounts {
                held: self.blocks.held,
                steps_held: self.blocks.steps_held,
                replayed: self.blocks.replayed,
            }),
        }
    }

    /// The robots whose final state or metrics are not finite.
    pub(super) fn non_finite(&self, metrics: &[RobotMetrics]) -> Option<NonFinite> {
        let plan = &self.plan;
        let quantities = |i: usize| {
            let (px, py, rx, ry, xx, xy) = match plan.slot_of[i] {
                Some(s) => {
                    let p = &self.packs[s.pack];
                    let l = s.lane;
                    (p.px[l], p.py[l], p.rx[l], p.ry[l], p.xix[l], p.xiy[l])
                }
                None => {
                    let st = &self.leader.state;
                    let r = st.heading.vector();
                    (st.position.x, st.position.y, r.x, r.y, st.xi.x, st.xi.y)
                }
            };
            let m = &metrics[i];
            let e = &m.errors;
            let errors = [
                e.error_rms_m,
                e.error_max_m,
                e.error_final_m,
                e.error_max_after_settle_m.unwrap_or(0.0),
            ];
            let mut bad: Vec<&'static str> = Vec::new();
            for (name, ok) in [
                ("x", px.is_finite()),
                ("y", py.is_finite()),
                ("heading", rx.is_finite() && ry.is_finite()),
                ("xi", xx.is_finite() && xy.is_finite()),
                ("error", errors.iter().all(|v| v.is_finite())),
                ("energy", m.energy_rad2_per_s.is_finite()),
            ] {
                if !ok {
                    bad.push(name);
                }
            }
            bad
        };
        let mut robots = 0usize;
        let mut first: Option<(usize, Vec<&'static str>)> = None;
        for i in 0..plan.n {
            let bad = quantities(i);
            if !bad.is_empty() {
                robots += 1;
                first.get_or_insert((i, bad));
            }
        }
        let (i, bad) = first?;
        Some(NonFinite {
            robots,
            first_id: plan.scenario.robots[i].id.clone(),
            quantities: bad,
            first_recorded_t_s: self.first_non_finite_row(),
        })
    }

    /// The first recorded instant at which some recorded robot's row is not finite.
    pub(super) fn first_non_finite_row(&self) -> Option<f64> {
        let finite_at = |r: &RobotSeries, k: usize| {
            [
                &r.x_m,
                &r.y_m,
                &r.theta_rad,
                &r.nu_mps,
                &r.omega_radps,
                &r.xi_x_mps,
                &r.xi_y_mps,
                &r.error_m,
            ]
            .iter()
            .all(|v| v.get(k).is_none_or(|x| x.is_finite()))
        };
        (0..self.t_rec.len())
            .find(|&k| {
                self.plan
                    .recorded
                    .iter()
                    .any(|&i| !finite_at(&self.series[i], k))
            })
            .map(|k| self.t_rec[k])
    }

    /// The run's output, with `metrics` and `events` from [`Self::final_metrics`].
    pub(super) fn finish(mut self, metrics: Vec<RobotMetrics>, events: Events) -> RunOutput {
        self.net.finish();
        let memory = self.memory();
        let realism = self.realism_reports();
        let safety = self.safety_report();
        RunOutput {
            metrics,
            timeseries: Timeseries {
                t_s: self.t_rec,
                robots: self.series,
            },
            events,
            link: self.net.stats,
            cipher_trace: self.net.trace,
            realism,
            steps: self.plan.n_steps as u64,
            memory,
            safety,
        }
    }

    /// The collision meter's report with the filter's counters (with `[safety]`).
    pub(super) fn safety_report(&self) -> Option<crate::safety::SafetyReport> {
        let (sp, meter) = (self.plan.safety?, self.meter?);
        let (mut filtered, mut infeasible) =
            (self.leader.filtered_steps, self.leader.infeasible_steps);
        for p in &self.packs {
            filtered += p.filtered_steps.iter().map(|&k| u64::from(k)).sum::<u64>();
            infeasible += p
                .infeasible_steps
                .iter()
                .map(|&k| u64::from(k))
                .sum::<u64>();
        }
        Some(meter.report(sp.active, self.plan.dt, filtered, infeasible))
    }

    /// The integration state and the time series' heap, bytes.
    pub(super) fn memory(&self) -> MemoryUse {
        let plan = &self.plan;
        let counts = StateCounts {
            robots: plan.n,
            packs: self.packs.len(),
            in_edges: plan.held_link.len(),
            links: self.held.len(),
            realism: self.realism_lanes.iter().map(Vec::len).sum(),
            realism_packs: self.realism_packs.iter().flatten().count(),
            delay_steps: plan.realism.map_or(0, |r| r.delay_steps),
            safety: !self.ahead.is_empty(),
        };
        MemoryUse {
            state_bytes: (counts.bytes() + self.net.state_bytes()) as u64,
            series_bytes: self
                .series
                .iter()
                .map(RobotSeries::heap_bytes)
                .sum::<usize>() as u64,
            robots: plan.n as u64,
        }
    }

    /// Every robot's realism report in scenario order (none when it is off).
    pub(super) fn realism_reports(&self) -> Vec<RealismReport> {
        if self.plan.realism.is_none() {
            return Vec::new();
        }
        (0..self.plan.n)
            .filter_map(|i| self.realism_of(i).map(|m| m.report()))
            .collect()
    }

    /// The realism model of robot `i`, when it has one.
    pub(super) fn realism_of(&self, i: usize) -> Option<RealismOf<'_>> {
        let params = self.plan.realism.as_ref()?;
        let Some(s) = self.plan.slot_of[i] else {
            return self.leader.realism.as_ref().map(RealismOf::Scalar);
        };
        match &self.realism_packs[s.pack] {
            Some(pack) => Some(RealismOf::Lane {
                pack,
                lane: s.lane,
                params,
            }),
            None => self.realism_lanes[s.pack]
                .get(s.lane)
                .map(RealismOf::Scalar),
        }
    }
}

/// Lane `l`'s final error `e2` pushed, its events added to `events`, and its error metrics
/// and energy.
pub(crate) fn lane_metrics(
    p: &mut Pack,
    l: usize,
    e2: f64,
    settled: bool,
    count: u64,
    events: &mut Events,
) -> (ErrorMetrics, f64) {
    p.push_error(l, e2, settled);
    events.singular_steps += u64::from(p.singular_steps[l]);
    events.wheel_limited_steps += u64::from(p.limited_steps[l]);
    let acc = ErrorAccumulator::from_parts(
        p.sum_sq[l],
        count,
        p.max_sq[l],
        // The run's last instant is its latest sample: the window is empty unless it settled.
        settled.then_some(p.max_settled_sq[l]),
        p.last_sq[l],
    );
    (acc.finish(), p.energy[l])
}

/// One robot's realism model: a scalar one, or a lane of a realism pack.
pub(super) enum RealismOf<'a> {
    Scalar(&'a RealismState),
    Lane {
        pack: &'a RealismPack,
        lane: usize,
        params: &'a RealismParams,
    },
}

impl RealismOf<'_> {
    /// What the controller reads at `step` from `true_state`: (position, heading vector, ξ).
    pub(super) fn measured(&self, true_state: &TrackingState, step: u64) -> (Vec2, Vec2, Vec2) {
        match self {
            RealismOf::Scalar(rs) => {
                let m = rs.measured(true_state, step);
                (m.position, m.heading.vector(), m.xi)
            }
            RealismOf::Lane { pack, lane, params } => {
                pack.measured(params, *lane, true_state, step)
            }
        }
    }

    pub(super) fn last_applied(&self) -> Twist {
        match self {
            RealismOf::Scalar(rs) => rs.last_applied(),
            RealismOf::Lane { pack, lane, .. } => pack.last_applied(*lane),
        }
    }

    pub(super) fn report(&self) -> RealismReport {
        match self {
            RealismOf::Scalar(rs) => rs.report(),
            RealismOf::Lane { pack, lane, .. } => pack.report(*lane),
        }
    }
}
