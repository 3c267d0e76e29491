//! The pre-flight report as `robosync check` prints it.

use super::{Interval, Report};

fn fmt_intervals(iv: &[Interval]) -> String {
    const SHOWN: usize = 4;
    let mut parts: Vec<String> = iv
        .iter()
        .take(SHOWN)
        .map(|i| {
            if i.start_s == i.end_s {
                format!("{:.2} s", i.start_s)
            } else {
                format!("{:.2}–{:.2} s", i.start_s, i.end_s)
            }
        })
        .collect();
    if iv.len() > SHOWN {
        parts.push(format!("and {} more", iv.len() - SHOWN));
    }
    parts.join(", ")
}

impl Report {
    /// The report for a terminal: the limits, every violation with its times, the notes,
    /// and the result line.
    pub fn human(&self) -> String {
        let r = self;
        let l = &r.limits;
        let mut s = format!(
            "pre-flight check of scenario {} ({:.1} s simulated; rates are finite differences over the record period {} s)\n",
            r.scenario, r.duration_s, r.record_period_s
        );
        s.push_str(&format!(
            "  limits: |ν| ≤ {} m/s, |ω| ≤ {} rad/s, |ν̇| ≤ {} m/s², |ω̇| ≤ {} rad/s², wheel speed {}; safety radius {} m\n",
            l.max_linear_mps,
            l.max_angular_radps,
            l.max_linear_accel_mps2,
            l.max_angular_accel_radps2,
            r.max_wheel_speed_radps
                .map(|w| format!("≤ {w} rad/s"))
                .unwrap_or_else(|| "not limited (robot_model has no max_wheel_speed_radps)".into()),
            r.safety_radius_m
        ));
        if r.commands_as_applied {
            s.push_str(
                "  commands as applied: [realism] is on, so the commands checked are the ones the base receives (after the actuator delay and the model's limits)\n",
            );
        }
        if let Some(e) = &r.enforced_limits {
            s.push_str(&format!(
                "  realism.limits enforces |ν| ≤ {} m/s, |ω| ≤ {} rad/s, |ν̇| ≤ {} m/s², |ω̇| ≤ {} rad/s² on every applied command\n",
                e.max_linear_mps, e.max_angular_radps, e.max_linear_accel_mps2, e.max_angular_accel_radps2
            ));
        }
        for v in &r.limit_violations {
            let (sym, unit) = v.quantity.describe();
            s.push_str(&format!(
                "LIMIT     {}: {sym} reaches {:.3} {unit} at t = {:.2} s (limit {}); over it at {} recorded instants: {}\n",
                v.robot,
                v.peak,
                v.peak_t_s,
                v.limit,
                v.samples,
                fmt_intervals(&v.intervals)
            ));
        }
        if r.wheel_limited_steps > 0 {
            s.push_str(&format!(
                "LIMIT     the engine scaled commands down to the wheel-speed limit in {} integration steps\n",
                r.wheel_limited_steps
            ));
        }
        for g in &r.shared_formation_points {
            let more = if g.count > g.robots.len() {
                format!(" and {} more", g.count - g.robots.len())
            } else {
                String::new()
            };
            s.push_str(&format!(
                "FORMATION {}{more} share the formation point (offset [{}, {}] m): they would drive into each other without [safety]; give them distinct offset_m, or generate the fleet with fleet.formation = \"layout\"\n",
                g.robots.join(", "),
                g.offset_m[0],
                g.offset_m[1]
            ));
        }
        if let Some(sr) = &r.safety {
            s.push_str(&format!("SAFETY    {}\n", sr.describe()));
        }
        for p in &r.proximity {
            s.push_str(&format!(
                "DISTANCE  {} and {} come within {:.3} m at t = {:.2} s (safety radius {} m); closer than it during {}\n",
                p.a,
                p.b,
                p.min_distance_m,
                p.min_t_s,
                r.safety_radius_m,
                fmt_intervals(&p.intervals)
            ));
            if p.intervals.first().is_some_and(|i| i.start_s == 0.0) {
                s.push_str(
                    "          they start closer than the safety radius (the paper starts every robot at the origin)\n",
                );
            }
            if p.intervals
                .last()
                .is_some_and(|i| i.end_s >= r.duration_s - 2.0 * r.record_period_s)
            {
                s.push_str(
                    "          and are still that close at the end: with a zero formation offset a follower converges onto its leader's position\n",
                );
            }
        }
        if !r.suggestions.is_empty() {
            let first = &r.suggestions[0];
            let sets: Vec<String> = r
                .suggestions
                .iter()
                .flat_map(|g| g.sets.iter().map(|x| format!("--set '{x}'")))
                .collect();
            if first.passes_distance_check {
                s.push_str(&format!(
                    "  fix:    start the followers behind the leader with a matching formation offset:\n            {}\n          verified in simulation: closest approach {:.3} m at t = {:.2} s (≥ {} m); with it the limits are {}\n",
                    sets.join(" "),
                    first.min_distance_m,
                    first.min_t_s,
                    r.safety_radius_m,
                    if first.passes_limits { "all kept" } else { "still exceeded (see the rates above; gentler gains or a smoother start help)" }
                ));
            } else {
                s.push_str(&format!(
                    "  no tried spacing kept the safety radius; the best, {}, still comes within {:.3} m at t = {:.2} s\n",
                    sets.join(" "),
                    first.min_distance_m,
                    first.min_t_s
                ));
            }
        }
        for v in &r.slow_references {
            s.push_str(&format!(
                "SPEED     {}'s reference moves at {:.4} m/s at t = {:.2} s, not above alpha_mps = {} (the controller assumes ‖ṗ_ref‖ > α); during {}\n",
                v.robot,
                v.min_speed_mps,
                v.t_s,
                r.alpha_mps,
                fmt_intervals(&v.intervals)
            ));
        }
        s.push_str(&format!(
            "  desired trajectory: slowest ‖ṗ_d‖ = {:.4} m/s at t = {:.2} s (α = {} m/s)\n",
            r.desired_min_speed_mps, r.desired_min_speed_t_s, r.alpha_mps
        ));
        for v in &r.slow_at_rest_start {
            s.push_str(&format!(
                "  note: {}'s reference moves slower than alpha_mps = {} m/s only at the start (down to {:.4} m/s, until t = {:.2} s), while the bases leave rest\n",
                v.robot,
                r.alpha_mps,
                v.min_speed_mps,
                v.intervals.last().map_or(0.0, |i| i.end_s)
            ));
        }
        for n in &r.start_steps {
            s.push_str(&format!(
                "  note: {}'s first command steps from rest to ν = {:.3} m/s, ω = {:.3} rad/s; at the acceleration limits the base needs {:.2} s to get there\n",
                n.robot, n.nu_mps, n.omega_radps, n.ramp_s
            ));
        }
        if r.violates() {
            s.push_str("result: the run would violate the limits above; exit status 1\n");
        } else {
            s.push_str(
                "result: clean; every command, distance and reference speed is within bounds\n",
            );
        }
        s
    }
}
