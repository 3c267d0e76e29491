//! Validation, one section of the scenario at a time: every problem is collected with the
//! field's dotted path, the value found and what is allowed (the fix).
//!
//! About 700 production lines, one `check_*` method per section of the schema in the
//! schema's order, so that every rule of a section sits in one place beside its siblings.

use crate::error::{fmt_f, fmt_toml, whole_multiple, FieldError, ScenarioError};
use crate::schema::{RealismConfig, Role, Scenario, TopologyKind};
use robosync_chaos::{KeyError, KeyFields};
use robosync_core::trajectory::check_speed;
use robosync_core::{Digraph, Gains, GainsError, Vec2};

/// The problems found so far.
#[derive(Default)]
struct Problems(Vec<FieldError>);

impl Problems {
    fn push(&mut self, field: &str, value: String, allowed: &str) {
        self.0.push(FieldError {
            field: field.into(),
            value,
            allowed: allowed.into(),
        });
    }

    fn add(&mut self, e: FieldError) {
        self.0.push(e);
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Samples of the desired speed the validator checks at most.
const MAX_SPEED_SAMPLES: f64 = 2e5;

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl Scenario {
    /// Checks every field; returns all problems found (empty: the scenario can run).
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.validate_graph().map(|_| ())
    }

    /// [`Scenario::validate`], returning the coupling graph it built to check that every
    /// follower is reachable (what [`Scenario::graph`] gives), so that a run builds it once.
    pub fn validate_graph(&self) -> Result<Digraph, ScenarioError> {
        self.validate_skipping(false, false)
    }

    /// A warning when the window t ≥ `metrics.settle_s` holds no sample of a run whose last
    /// sample is at `last_sample_s` (a simulation samples its final instant, `duration_s`; a
    /// fleet's records end one `output.record_period_s` before it): its
    /// `error_max_after_settle_m` is then null. The text names the field and a value that
    /// leaves samples.
    pub fn settle_window_warning(&self, last_sample_s: f64) -> Option<String> {
        let settle_s = self.metrics.settle_s;
        (settle_s > last_sample_s).then(|| {
            format!(
                "metrics.settle_s = {} s leaves no sample at t ≥ {} s (the last is at {} s of \
                 duration_s = {} s), so error_max_after_settle_m will be null; set \
                 metrics.settle_s below {} s (e.g. --set metrics.settle_s={})",
                fmt_f(settle_s),
                fmt_f(settle_s),
                fmt_f(last_sample_s),
                fmt_f(self.duration_s),
                fmt_f(last_sample_s),
                fmt_f((last_sample_s / 2.0).floor().max(0.0))
            )
        })
    }

    /// The last instant a fleet of real nodes records: one `output.record_period_s` before
    /// `duration_s` (what [`Scenario::settle_window_warning`] takes for a fleet).
    pub fn last_recorded_s(&self) -> f64 {
        self.duration_s - self.output.record_period_s
    }

    /// [`Scenario::validate`] for a scenario known to share inputs with `checked`, a
    /// scenario that passed [`Scenario::validate`] (a sweep's points and their base): the
    /// two checks that simulate — the desired speed over the whole run, and the chaos key's
    /// warm-up iterations — are skipped when their inputs are those of `checked` to the bit
    /// (same trajectory, `duration_s`, `step_s` and `alpha_mps`; same `link.key`, which
    /// `checked` used). The result is what [`Scenario::validate`] returns.
    pub fn validate_like(&self, checked: &Scenario) -> Result<(), ScenarioError> {
        let same =
            |a: &dyn std::fmt::Debug, b: &dyn std::fmt::Debug| format!("{a:?}") == format!("{b:?}");
        let speed_known = same(&self.trajectory, &checked.trajectory)
            && self.duration_s.to_bits() == checked.duration_s.to_bits()
            && self.step_s.to_bits() == checked.step_s.to_bits()
            && self.alpha_mps.to_bits() == checked.alpha_mps.to_bits();
        let key_known = checked.any_chaos() && same(&self.link.key, &checked.link.key);
        self.validate_skipping(speed_known, key_known).map(|_| ())
    }

    /// [`Scenario::validate_graph`], without the speed check or the key's warm-up when they
    /// are known to pass.
    fn validate_skipping(
        &self,
        speed_known: bool,
        key_known: bool,
    ) -> Result<Digraph, ScenarioError> {
        let mut p = Problems::default();
        self.check_run(&mut p);
        let any_chaos = self.any_chaos();
        self.check_link(&mut p, any_chaos && !key_known);
        self.check_channel(&mut p);
        self.check_formation(&mut p);
        self.check_realism(&mut p);
        self.check_robot_model(&mut p);
        self.check_gains(&mut p);
        let trajectory_finite = self.check_trajectory(&mut p);
        let leaders = self.check_robots(&mut p, any_chaos);
        self.check_topology(&mut p);
        self.check_ros2(&mut p);
        self.check_plant(&mut p);
        self.check_safety(&mut p);
        // Only a scenario whose fields are all valid is checked as a whole.
        let graph = if leaders.len() == 1 && p.is_empty() {
            self.check_reachable(&mut p, leaders[0])
        } else {
            None
        };
        if trajectory_finite && p.is_empty() && !speed_known {
            self.check_trajectory_speed(&mut p);
        }
        match graph {
            Some(g) if p.is_empty() => Ok(g),
            _ => Err(ScenarioError::Invalid(p.0)),
        }
    }

    /// True when any link uses the chaotic mask.
    fn any_chaos(&self) -> bool {
        self.link.cipher.is_masked() || self.link.overrides.iter().any(|o| o.cipher.is_masked())
    }

    /// `name`, `duration_s`, `step_s`, `alpha_mps`, the periods as multiples of the step, `metrics.settle_s`.
    fn check_run(&self, p: &mut Problems) {
        if self.name.trim().is_empty() || self.name.contains(['/', '\\']) {
            p.push(
                "name",
                fmt_toml(&self.name),
                "a non-empty name without slashes (it names the output folder)",
            );
        }
        if !positive(self.duration_s) {
            p.push(
                "duration_s",
                fmt_f(self.duration_s),
                "a finite number of seconds > 0, e.g. 50.0",
            );
        }
        if !positive(self.step_s) || self.step_s > self.duration_s {
            p.push(
                "step_s",
                fmt_f(self.step_s),
                "a finite step > 0 and ≤ duration_s, e.g. 0.001",
            );
        }
        if !positive(self.alpha_mps) {
            p.push(
                "alpha_mps",
                fmt_f(self.alpha_mps),
                "a speed bound > 0 in m/s, e.g. 0.01",
            );
        }
        if positive(self.step_s) {
            if whole_multiple(self.link.period_s, self.step_s).is_none() {
                p.push(
                    "link.period_s",
                    fmt_f(self.link.period_s),
                    &format!(
                        "a whole multiple (≥ 1) of step_s = {}, e.g. {}",
                        self.step_s,
                        self.step_s * 20.0
                    ),
                );
            }
            if whole_multiple(self.output.record_period_s, self.step_s).is_none() {
                p.push(
                    "output.record_period_s",
                    fmt_f(self.output.record_period_s),
                    &format!(
                        "a whole multiple (≥ 1) of step_s = {}, e.g. {}",
                        self.step_s,
                        self.step_s * 10.0
                    ),
                );
            }
        }
        if !(self.metrics.settle_s.is_finite()
            && self.metrics.settle_s >= 0.0
            && self.metrics.settle_s <= self.duration_s)
        {
            p.push(
                "metrics.settle_s",
                fmt_f(self.metrics.settle_s),
                &format!(
                    "a time in [0, duration_s = {}] seconds",
                    fmt_f(self.duration_s)
                ),
            );
        }
    }

    /// `[link]`: the chaos key, timeout, replay window, rekey age, restarts, overrides, the wrong-key error.
    /// `check_key`: some link uses the chaos mask and the key is not known to be valid.
    fn check_link(&self, p: &mut Problems, check_key: bool) {
        if check_key {
            if let Err(e) = self.link.chaos_key().validate() {
                p.add(key_problem("link.key", &self.link.key, &e));
            }
        }
        if !(self.link.timeout_s.is_finite() && self.link.timeout_s > self.link.period_s) {
            p.push(
                "link.timeout_s",
                fmt_f(self.link.timeout_s),
                "a time in seconds longer than link.period_s (default 0.5, ROSbot's cmd_vel timeout)",
            );
        }
        let w = self.link.replay_window;
        if w == 0 || w % 64 != 0 || w > 1 << 20 {
            p.push(
                "link.replay_window",
                w.to_string(),
                "a multiple of 64 between 64 and 1048576 frames (default 1024)",
            );
        }
        if !(self.link.rekey_s.is_finite() && self.link.rekey_s > self.link.period_s) {
            p.push(
                "link.rekey_s",
                fmt_f(self.link.rekey_s),
                "a time in seconds longer than link.period_s (default 120, the session rekey age)",
            );
        }
        for (k, r) in self.link.restarts.iter().enumerate() {
            if !self.robots.iter().any(|x| x.id == r.robot) {
                p.push(
                    &format!("link.restarts[{k}].robot"),
                    fmt_toml(&r.robot),
                    "the id of a robot in `robots`",
                );
            }
            if !(r.t_s.is_finite() && r.t_s >= 0.0) {
                p.push(
                    &format!("link.restarts[{k}].t_s"),
                    fmt_f(r.t_s),
                    "a time in seconds ≥ 0 within the run",
                );
            }
        }
        for (k, o) in self.link.overrides.iter().enumerate() {
            for (side, id) in [("from", &o.from), ("to", &o.to)] {
                if !self.robots.iter().any(|r| &r.id == id) {
                    p.push(
                        &format!("link.overrides[{k}].{side}"),
                        fmt_toml(id),
                        "the id of a robot in `robots`",
                    );
                }
            }
        }
        let wk = self.link.wrong_key_relative;
        if !(wk.is_finite() && wk != 0.0) {
            p.push(
                "link.wrong_key_relative",
                fmt_f(wk),
                "a finite, non-zero relative error, e.g. 1e-6",
            );
        }
    }

    /// `[channel]`: the channel model's own checks.
    fn check_channel(&self, p: &mut Problems) {
        if let Err(e) = self.channel.model.validate() {
            p.push(&format!("channel.{}", e.field), fmt_f(e.value), e.expected);
        }
    }

    /// `[formation]`: finite rates that never shrink the formation through zero.
    fn check_formation(&self, p: &mut Problems) {
        let fm = self.formation;
        for (f, v) in [
            ("formation.spin_radps", fm.spin_radps),
            ("formation.growth_per_s", fm.growth_per_s),
        ] {
            if !v.is_finite() {
                p.push(f, fmt_f(v), "a finite rate (0 for a rigid formation)");
            }
        }
        if fm.growth_per_s.is_finite() && 1.0 + fm.growth_per_s * self.duration_s <= 0.0 {
            p.push(
                "formation.growth_per_s",
                fmt_f(fm.growth_per_s),
                "a rate with 1 + growth_per_s·duration_s > 0 (the formation must not shrink through zero)",
            );
        }
    }

    /// `[safety]`: positive radius, gain and look-ahead, a sensing radius beyond the safety
    /// radius, an arena that holds every robot's start, and no `[realism]` beside it.
    fn check_safety(&self, p: &mut Problems) {
        let Some(c) = &self.safety else { return };
        for (f, v, what) in [
            (
                "safety.radius_m",
                c.radius_m,
                "a distance > 0 in metres, e.g. 0.3",
            ),
            (
                "safety.gain_per_s",
                c.gain_per_s,
                "a gain > 0 in 1/s, e.g. 2.0",
            ),
            (
                "safety.look_ahead_m",
                c.look_ahead_m,
                "a distance > 0 in metres, e.g. 0.05 (the filter steers a point ahead of the axle)",
            ),
        ] {
            if !positive(v) {
                p.push(f, fmt_f(v), what);
            }
        }
        let reach = c.radius_m + 2.0 * c.look_ahead_m;
        if !(c.sensing_radius_m.is_finite() && c.sensing_radius_m > reach) {
            p.push(
                "safety.sensing_radius_m",
                fmt_f(c.sensing_radius_m),
                &format!(
                    "a finite distance > safety.radius_m + 2·safety.look_ahead_m = {} m (robots must see a neighbour before it is too close), e.g. {}",
                    fmt_f(reach),
                    fmt_f(5.0 * c.radius_m)
                ),
            );
        }
        if let Some(v) = c.max_speed_mps {
            if !positive(v) {
                p.push(
                    "safety.max_speed_mps",
                    fmt_f(v),
                    "a speed > 0 in m/s, or remove it for no limit",
                );
            }
        }
        if !(c.tie_break_rad.is_finite()
            && (0.0..std::f64::consts::FRAC_PI_2).contains(&c.tie_break_rad))
        {
            p.push(
                "safety.tie_break_rad",
                fmt_f(c.tie_break_rad),
                "an angle in [0, π/2) rad, e.g. 0.2 (0 turns the tie-break off)",
            );
        }
        if self.realism.is_on() {
            p.push(
                "safety",
                "a [safety] table beside [realism]".into(),
                "one of the two: the filter runs on the ideal plant only; remove [safety] or turn the [realism] effects off",
            );
        }
        let Some(b) = c.boundary else { return };
        let margin = c.radius_m / 2.0;
        for axis in 0..2 {
            let (lo, hi) = (b.min_m[axis], b.max_m[axis]);
            if !(lo.is_finite() && hi.is_finite() && hi - lo > c.radius_m) {
                p.push(
                    "safety.boundary",
                    format!("min_m = {:?}, max_m = {:?}", b.min_m, b.max_m),
                    "finite corners with max_m − min_m > safety.radius_m on both axes",
                );
                return;
            }
        }
        for (i, r) in self.robots.iter().enumerate() {
            let ahead = Vec2::new(
                r.x_m + c.look_ahead_m * r.theta_rad.cos(),
                r.y_m + c.look_ahead_m * r.theta_rad.sin(),
            );
            let inside =
                |v: f64, axis: usize| v >= b.min_m[axis] + margin && v <= b.max_m[axis] - margin;
            if !(inside(ahead.x, 0) && inside(ahead.y, 1)) {
                p.push(
                    &format!("robots[{i}] ({})", r.id),
                    format!("start ({}, {})", fmt_f(r.x_m), fmt_f(r.y_m)),
                    &format!(
                        "a start whose point ahead is inside safety.boundary by safety.radius_m/2 = {} m: move the robot or enlarge the boundary",
                        fmt_f(margin)
                    ),
                );
            }
        }
    }

    /// `[realism]`.
    fn check_realism(&self, p: &mut Problems) {
        for (f, value, allowed) in self.realism.problems(self.step_s, self.duration_s) {
            p.push(&f, value, &allowed);
        }
    }

    /// `[robot_model]`: wheel radius, separation, speed limit.
    fn check_robot_model(&self, p: &mut Problems) {
        let m = &self.robot_model;
        if !positive(m.wheel_radius_m) {
            p.push(
                "robot_model.wheel_radius_m",
                fmt_f(m.wheel_radius_m),
                "a radius > 0 in metres, e.g. 0.0425",
            );
        }
        if !positive(m.wheel_separation_m) {
            p.push(
                "robot_model.wheel_separation_m",
                fmt_f(m.wheel_separation_m),
                "a distance > 0 in metres, e.g. 0.192",
            );
        }
        if let Some(w) = m.max_wheel_speed_radps {
            if !positive(w) {
                p.push(
                    "robot_model.max_wheel_speed_radps",
                    fmt_f(w),
                    "a speed > 0 in rad/s, or remove the field for no limit",
                );
            }
        }
    }

    /// `[gains]`: the controller's own gain checks per role.
    fn check_gains(&self, p: &mut Problems) {
        for (role, g) in [
            ("leader", &self.gains.leader),
            ("follower", &self.gains.follower),
        ] {
            if let Err(e) = g.validate() {
                p.add(gains_problem(&format!("gains.{role}"), &e));
            }
        }
    }

    /// `[trajectory]`: finite parameters (true when they are).
    fn check_trajectory(&self, p: &mut Problems) -> bool {
        let mut traj_ok = true;
        for (f, v) in self.trajectory.fields() {
            if !v.is_finite() {
                traj_ok = false;
                p.push(&format!("trajectory.{f}"), fmt_f(v), "a finite number");
            }
        }
        traj_ok
    }

    /// `[[robots]]`: one leader, unique ids, finite poses, ξ(0) ≠ 0, offsets, per-robot gains and key errors. Returns the leaders' indices.
    fn check_robots(&self, p: &mut Problems, any_chaos: bool) -> Vec<usize> {
        let leaders: Vec<usize> = (0..self.robots.len())
            .filter(|&i| self.robots[i].role == Role::Leader)
            .collect();
        match leaders.as_slice() {
            [] => p.push(
                "robots",
                "no robot with role = \"leader\"".into(),
                "exactly one robot with role = \"leader\"",
            ),
            [_] => {}
            [first, more @ ..] => {
                for j in more {
                    p.push(
                        &format!("robots[{j}].role"),
                        fmt_toml("leader"),
                        &format!("\"follower\": there is exactly one leader, and robots[{first}] is it ({} leaders)", leaders.len()),
                    );
                }
            }
        }
        if self.robots.len() < 2 {
            p.push(
                "robots",
                format!("{} robots", self.robots.len()),
                "a leader and at least one follower",
            );
        }
        // One look-up per robot: the first robot with each id, in list order.
        let mut first_with_id: std::collections::HashMap<&str, usize> =
            std::collections::HashMap::with_capacity(self.robots.len());
        for (i, r) in self.robots.iter().enumerate() {
            let at = |f: &str| format!("robots[{i}].{f}");
            if r.id.trim().is_empty() {
                p.push(&at("id"), fmt_toml(&r.id), "a non-empty name");
            }
            let j = *first_with_id.entry(r.id.as_str()).or_insert(i);
            if j != i {
                p.push(
                    &at("id"),
                    fmt_toml(&r.id),
                    &format!("a unique id (robots[{j}] has it too)"),
                );
            }
            for (f, v) in [("x_m", r.x_m), ("y_m", r.y_m), ("theta_rad", r.theta_rad)] {
                if !v.is_finite() {
                    p.push(&at(f), fmt_f(v), "a finite number");
                }
            }
            let xi = Vec2::from(r.xi0_mps);
            if !xi.is_finite() || xi.norm() == 0.0 {
                p.push(
                    &at("xi0_mps"),
                    fmt_toml(&r.xi0_mps),
                    "a finite vector with ‖ξ(0)‖ ≠ 0 (r_d = ξ/‖ξ‖ is undefined at zero), e.g. [0.1, 0.1]",
                );
            }
            if !Vec2::from(r.offset_m).is_finite()
                || (r.role == Role::Leader && r.offset_m != [0.0, 0.0])
            {
                p.push(
                    &at("offset_m"),
                    fmt_toml(&r.offset_m),
                    if r.role == Role::Leader {
                        "[0.0, 0.0] for the leader: offsets are relative to the leader"
                    } else {
                        "a finite offset in metres"
                    },
                );
            }
            if let Some(g) = &r.gains {
                if let Err(e) = g.validate() {
                    p.add(gains_problem(&at("gains"), &e));
                }
            }
            if let Some(w) = r.wrong_key_relative {
                if !(w.is_finite() && w != 0.0) || r.role == Role::Leader || !any_chaos {
                    p.push(
                        &at("wrong_key_relative"),
                        fmt_f(w),
                        "a finite, non-zero relative error on a follower, with a chaos link mode; remove it otherwise",
                    );
                }
            }
        }
        leaders
    }

    /// `[topology]`: `k` only and always with `k_nearest`, `edges` only with `edges`.
    fn check_topology(&self, p: &mut Problems) {
        match (self.topology.kind, self.topology.k) {
            (TopologyKind::KNearest, None) => p.push(
                "topology.k",
                "missing".into(),
                "the number of neighbours each follower listens to, e.g. k = 3",
            ),
            (TopologyKind::KNearest, Some(k)) if k == 0 || k >= self.robots.len() => p.push(
                "topology.k",
                k.to_string(),
                &format!("1 ≤ k < the number of robots ({})", self.robots.len()),
            ),
            (TopologyKind::KNearest, _) | (_, None) => {}
            (_, Some(k)) => p.push(
                "topology.k",
                k.to_string(),
                "k only with kind = \"k_nearest\"; remove it or set topology.kind = \"k_nearest\"",
            ),
        }
        if self.topology.kind != TopologyKind::Edges && !self.topology.edges.is_empty() {
            p.push(
                "topology.edges",
                format!("{} edges", self.topology.edges.len()),
                "edges only with kind = \"edges\"; remove them or set topology.kind = \"edges\"",
            );
        }
    }

    /// `[ros2]`: the command period and the namespace of every follower.
    fn check_ros2(&self, p: &mut Problems) {
        let r2 = &self.ros2;
        if !(r2.command_period_s.is_finite()
            && r2.command_period_s >= self.step_s
            && r2.command_period_s < 0.5)
        {
            p.push(
                "ros2.command_period_s",
                fmt_f(r2.command_period_s),
                "a time in seconds ≥ step_s and < 0.5 (the ROSbot stops after 0.5 s without a command), e.g. 0.05",
            );
        }
        for r in self.robots.iter().filter(|r| r.role == Role::Follower) {
            if let Err(e) = robosync_ros::names::check_namespace(&r2.namespace_of(&r.id)) {
                p.push(
                    "ros2.namespace",
                    format!(
                        "{} (for robot {})",
                        fmt_toml(&r2.namespace),
                        fmt_toml(&r.id)
                    ),
                    &format!("{e}; {{id}} stands for the robot id"),
                );
                break;
            }
        }
    }

    /// `[plant]`: the friction, and with physics bodies a namespace per robot and a ROS 2
    /// command period.
    fn check_plant(&self, p: &mut Problems) {
        let pl = &self.plant;
        if !(pl.friction.is_finite() && pl.friction > 0.0 && pl.friction <= 10.0) {
            p.push(
                "plant.friction",
                fmt_f(pl.friction),
                "a positive sliding friction coefficient (rubber on a floor ≈ 0.5–1.0), e.g. 1.0",
            );
        }
        if !pl.is_physics() {
            return;
        }
        let namespaces: std::collections::BTreeSet<String> = self
            .robots
            .iter()
            .map(|r| self.ros2.namespace_of(&r.id))
            .collect();
        if namespaces.len() < self.robots.len() {
            p.push(
                "ros2.namespace",
                fmt_toml(&self.ros2.namespace),
                "with plant.kind = \"mujoco\" every robot is a body with its own topics: use a namespace with {id}, e.g. \"/{id}\"",
            );
        }
        for r in &self.robots {
            if let Err(e) = robosync_ros::names::check_namespace(&self.ros2.namespace_of(&r.id)) {
                p.push(
                    "ros2.namespace",
                    format!(
                        "{} (for robot {})",
                        fmt_toml(&self.ros2.namespace),
                        fmt_toml(&r.id)
                    ),
                    &format!("{e}; {{id}} stands for the robot id"),
                );
                break;
            }
        }
    }

    /// The coupling graph: well formed, every follower reachable from `leader`; the graph
    /// when it could be built.
    fn check_reachable(&self, p: &mut Problems, leader: usize) -> Option<Digraph> {
        match self.graph() {
            Err(e) => {
                p.add(e);
                None
            }
            Ok(g) => {
                let lost = g.unreachable_from(leader);
                if !lost.is_empty() {
                    let ids: Vec<&str> = lost.iter().map(|&i| self.robots[i].id.as_str()).collect();
                    p.add(FieldError {
                        field: "topology.kind".into(),
                        value: fmt_toml(&self.topology.kind),
                        allowed: format!(
                            "a graph in which every follower is reachable from the leader; not reachable: {} (add an edge from a reachable robot to each)",
                            ids.join(", ")
                        ),
                    });
                }
                Some(g)
            }
        }
    }

    /// The leader's desired speed stays above `alpha_mps` over the run.
    fn check_trajectory_speed(&self, p: &mut Problems) {
        // At most MAX_SPEED_SAMPLES samples, so that validating an absurdly long run is quick
        // (runs up to 200 s at 1 ms are checked at every step).
        let every = self.step_s.max(self.duration_s / MAX_SPEED_SAMPLES);
        if let Err(m) = check_speed(&self.trajectory, self.duration_s, every, self.alpha_mps) {
            p.add(FieldError {
                field: "trajectory".into(),
                value: format!("‖ṗ_d‖ = {:.6} m/s at t = {:.3} s", m.speed_mps, m.t_s),
                allowed: format!(
                    "a trajectory whose speed stays above alpha_mps = {} over the run (the controller assumes ‖ṗ_d(t)‖ > α > 0)",
                    self.alpha_mps
                ),
            });
        }
    }
}

impl RealismConfig {
    /// Problems with these values, as `(field, value, allowed)` (`step_s` and `duration_s`
    /// of the scenario for the delay).
    pub(crate) fn problems(&self, step_s: f64, duration_s: f64) -> Vec<(String, String, String)> {
        let mut v = Vec::new();
        let mut push = |f: &str, value: String, allowed: &str| {
            v.push((format!("realism.{f}"), value, allowed.to_string()))
        };
        for (f, x) in [
            ("max_linear_mps", self.max_linear_mps),
            ("max_angular_radps", self.max_angular_radps),
            ("max_linear_accel_mps2", self.max_linear_accel_mps2),
            ("max_angular_accel_radps2", self.max_angular_accel_radps2),
        ] {
            let Some(x) = x else { continue };
            if !self.limits {
                push(
                    f,
                    fmt_f(x),
                    "no value while realism.limits = false: set realism.limits = true to enforce it, or remove it",
                );
            } else if !(x.is_finite() && x > 0.0) {
                push(
                    f,
                    fmt_f(x),
                    "a finite limit > 0 (or remove it for ROSbot's)",
                );
            }
        }
        let odometry_fields = [
            ("slip_std", self.slip_std),
            (
                "slip_bias",
                self.slip_bias[0].abs() + self.slip_bias[1].abs(),
            ),
            ("encoder_noise_std_radps", self.encoder_noise_std_radps),
        ];
        for (f, x) in odometry_fields {
            if !self.odometry && x != 0.0 {
                let value = if f == "slip_bias" {
                    fmt_toml(&self.slip_bias)
                } else {
                    fmt_f(x)
                };
                push(
                    f,
                    value,
                    "zero while realism.odometry = false (encoders only matter when the controller reads odometry): set realism.odometry = true, or remove it",
                );
            }
        }
        if !(self.slip_std.is_finite() && (0.0..=1.0).contains(&self.slip_std)) {
            push(
                "slip_std",
                fmt_f(self.slip_std),
                "a relative standard deviation in [0, 1], e.g. 0.02",
            );
        }
        if !self
            .slip_bias
            .iter()
            .all(|b| b.is_finite() && b.abs() < 1.0)
        {
            push(
                "slip_bias",
                fmt_toml(&self.slip_bias),
                "[left, right] relative slips in (−1, 1), e.g. [0.0, 0.01]",
            );
        }
        for (f, x, e) in [
            (
                "encoder_noise_std_radps",
                self.encoder_noise_std_radps,
                "0.1",
            ),
            ("pose_noise_std_m", self.pose_noise_std_m, "0.005"),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                push(
                    f,
                    fmt_f(x),
                    &format!("a finite standard deviation ≥ 0, e.g. {e}"),
                );
            }
        }
        let h = self.heading_noise_std_rad;
        if !(h.is_finite() && (0.0..=std::f64::consts::PI).contains(&h)) {
            push(
                "heading_noise_std_rad",
                fmt_f(h),
                "a standard deviation in [0, π] rad, e.g. 0.01",
            );
        }
        let d = self.actuator_delay_s;
        let whole = d == 0.0 || whole_multiple(d, step_s).is_some();
        if !(d.is_finite() && d >= 0.0 && d <= duration_s && whole) {
            push(
                "actuator_delay_s",
                fmt_f(d),
                &format!(
                    "0 or a whole multiple of step_s = {step_s} up to duration_s, e.g. {}",
                    step_s * 20.0
                ),
            );
        }
        v
    }
}

/// The problem of a chaos key at `at` (`link.key`), named by its leaf field.
fn key_problem(at: &str, key: &KeyFields, e: &KeyError) -> FieldError {
    let leaf = |f: &str| format!("{at}.{f}");
    match e {
        KeyError::NonFinite { field, value } => FieldError {
            field: leaf(field),
            value: fmt_f(*value),
            allowed: "a finite number".into(),
        },
        KeyError::Invalid { field, value, fix } => FieldError {
            field: leaf(field),
            value: fmt_f(*value),
            allowed: (*fix).into(),
        },
        KeyError::Diverges {
            field,
            fix,
            component,
            iteration,
            ..
        } => FieldError {
            field: leaf(field),
            value: match *field {
                "b" => fmt_f(key.b),
                "c" => fmt_f(key.c),
                "eta" => fmt_f(key.eta),
                "coupling" => fmt_toml(&key.coupling),
                other => other.to_string(),
            },
            allowed: format!(
                "a key whose orbit stays bounded (|{component}| passed 1e6 after {iteration} iterations): {fix}"
            ),
        },
        other => FieldError {
            field: at.into(),
            value: "this key".into(),
            allowed: other.to_string(),
        },
    }
}

/// The problem of gains at `at` (`gains.leader`, `robots[2].gains`), named by its leaf field.
fn gains_problem(at: &str, e: &GainsError) -> FieldError {
    let paper = Gains::PAPER;
    match e {
        GainsError::Lambda1NotPositive(v) => FieldError {
            field: format!("{at}.lambda1"),
            value: fmt_f(*v),
            allowed: format!("a finite number > 0 (the paper uses {})", paper.lambda1),
        },
        GainsError::NotPositiveDefinite { name, matrix } => {
            let example = if *name == "lambda2" {
                paper.lambda2
            } else {
                paper.lambda3
            };
            FieldError {
                field: format!("{at}.{name}"),
                value: fmt_toml(matrix),
                allowed: format!(
                    "a finite, positive definite matrix (its symmetric part has positive eigenvalues; the paper uses {})",
                    fmt_toml(&example.0)
                ),
            }
        }
        other => FieldError {
            field: at.into(),
            value: "these gains".into(),
            allowed: other.to_string(),
        },
    }
}
