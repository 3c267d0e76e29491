//! The pre-flight check: what a planned run would do to real robots, found in simulation
//! before anything moves.
//!
//! [`check`] simulates the scenario and inspects the recorded signals of every robot:
//!
//! * **Limits**: the commanded |ν|, |ω|, their rates |ν̇|, |ω̇| and, when `robot_model` has a
//!   `max_wheel_speed_radps`, the wheel speeds of the differential-drive model, against
//!   [`Limits`] (ROSbot defaults). Rates are finite differences of consecutive recorded
//!   commands over `output.record_period_s`, so they depend on the record period: a command
//!   that steps (a new frame arriving, a gain acting on a heading error) shows up as a rate of
//!   step/period. The step from rest to the first command at t = 0 is reported separately as a
//!   note: the base's own acceleration limiter ramps it.
//! * **Distances**: every pair of robots closer than the safety radius, with the times. The
//!   paper starts every robot at the origin and has followers converge onto the leader's
//!   position, so it is flagged at t = 0 and again once synchronised. For each such pair the
//!   check proposes a start position *and* a formation offset for the follower (offsets are
//!   relative to the leader) and re-simulates the proposal to verify that it keeps the
//!   distance before printing it.
//! * **Trajectory assumption**: the controller assumes the speed of what it tracks stays
//!   above α. Validation already refuses a desired trajectory slower than `alpha_mps`; this
//!   check also verifies the followers' references, which move at the speed |ν| their senders
//!   actually drive.
//!
//! A report [`violates`](Report::violates) when any of the three finds something.
//!
//! With `[realism]` on, the recorded commands are the ones the realism model *applies*
//! (delayed and, with `realism.limits`, limited), so the check sees what the base receives;
//! the report names the limits the model enforced ([`Report::enforced_limits`]).

mod text;

use robosync_core::trajectory::min_speed;
use robosync_core::DiffDrive;
use robosync_records::{RobotSeries, RunOutput};
use robosync_scenario::{Limits, Role, Scenario, ScenarioError};
use robosync_sim::run;
use serde::Serialize;

/// What the check compares against.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CheckOptions {
    /// Command limits.
    pub limits: Limits,
    /// Robots closer than this are flagged, m.
    pub safety_radius_m: f64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            limits: Limits::ROSBOT,
            safety_radius_m: 0.3,
        }
    }
}

/// A limited quantity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// |ν|, m/s.
    LinearSpeed,
    /// |ω|, rad/s.
    AngularSpeed,
    /// |ν̇|, m/s².
    LinearAcceleration,
    /// |ω̇|, rad/s².
    AngularAcceleration,
    /// max(|ω_L|, |ω_R|), rad/s.
    WheelSpeed,
}

impl Quantity {
    /// Symbol and unit for messages.
    pub fn describe(self) -> (&'static str, &'static str) {
        match self {
            Quantity::LinearSpeed => ("|ν|", "m/s"),
            Quantity::AngularSpeed => ("|ω|", "rad/s"),
            Quantity::LinearAcceleration => ("|ν̇|", "m/s²"),
            Quantity::AngularAcceleration => ("|ω̇|", "rad/s²"),
            Quantity::WheelSpeed => ("wheel speed", "rad/s"),
        }
    }
}

/// A closed time interval, s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    /// First flagged instant, s.
    pub start_s: f64,
    /// Last flagged instant, s.
    pub end_s: f64,
}

/// One robot exceeding one limit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LimitViolation {
    /// Robot id.
    pub robot: String,
    /// What is exceeded.
    pub quantity: Quantity,
    /// The limit.
    pub limit: f64,
    /// The largest value found.
    pub peak: f64,
    /// When it occurs, s.
    pub peak_t_s: f64,
    /// The intervals in which the limit is exceeded.
    pub intervals: Vec<Interval>,
    /// Recorded instants over the limit.
    pub samples: usize,
}

/// Two robots closer than the safety radius.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Proximity {
    /// One robot's id.
    pub a: String,
    /// The other's.
    pub b: String,
    /// Smallest distance, m.
    pub min_distance_m: f64,
    /// When, s.
    pub min_t_s: f64,
    /// When they are closer than the radius.
    pub intervals: Vec<Interval>,
}

/// A follower whose reference moves slower than α.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SlowReference {
    /// Follower id.
    pub robot: String,
    /// Slowest reference speed, m/s.
    pub min_speed_mps: f64,
    /// When, s.
    pub t_s: f64,
    /// When the reference is slower than α.
    pub intervals: Vec<Interval>,
}

/// The jump of a robot's command from rest at t = 0.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StartStep {
    /// Robot id.
    pub robot: String,
    /// ν(0), m/s.
    pub nu_mps: f64,
    /// ω(0), rad/s.
    pub omega_radps: f64,
    /// How long the acceleration limits need to ramp from rest to it, s.
    pub ramp_s: f64,
}

/// Proposed start and formation offset for a follower, verified in simulation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Suggestion {
    /// The follower.
    pub robot: String,
    /// `--set` overrides that apply it.
    pub sets: Vec<String>,
    /// Smallest distance to any other robot over the run with them applied, m.
    pub min_distance_m: f64,
    /// When, s.
    pub min_t_s: f64,
    /// Whether it keeps every pair at least at the safety radius.
    pub passes_distance_check: bool,
    /// Whether the run with the suggestion applied stays within every limit too.
    pub passes_limits: bool,
}

/// The result of [`check`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// Simulated time, s.
    pub duration_s: f64,
    /// The period of the finite differences, s.
    pub record_period_s: f64,
    /// The limits used.
    pub limits: Limits,
    /// The wheel-speed limit of `robot_model`, rad/s, when there is one.
    pub max_wheel_speed_radps: Option<f64>,
    /// True when `[realism]` is on: the checked commands are the ones applied to the base.
    pub commands_as_applied: bool,
    /// The limits `realism.limits` enforced on the applied commands, when on.
    pub enforced_limits: Option<Limits>,
    /// The safety radius used, m.
    pub safety_radius_m: f64,
    /// α of the scenario, m/s.
    pub alpha_mps: f64,
    /// The slowest point of the desired trajectory (validation guarantees it is above α).
    pub desired_min_speed_mps: f64,
    /// When, s.
    pub desired_min_speed_t_s: f64,
    /// Limit violations, by robot then quantity.
    pub limit_violations: Vec<LimitViolation>,
    /// Integration steps in which the engine scaled a command down to the wheel limit.
    pub wheel_limited_steps: u64,
    /// Robot pairs closer than the safety radius.
    pub proximity: Vec<Proximity>,
    /// Followers whose reference is slower than α.
    pub slow_references: Vec<SlowReference>,
    /// With `[realism]`: references slower than α only at the start, while the senders'
    /// bases wait for the actuator delay and accelerate from rest (notes, not violations).
    pub slow_at_rest_start: Vec<SlowReference>,
    /// Steps from rest at t = 0 (notes, not violations).
    pub start_steps: Vec<StartStep>,
    /// Verified fixes for the proximity findings.
    pub suggestions: Vec<Suggestion>,
    /// Robots that share a formation point (the same offset): they would drive into each
    /// other without `[safety]` (warnings, not violations).
    pub shared_formation_points: Vec<SharedPoint>,
    /// With `[safety]`: closest approach, time below the radius and the filter's counters.
    pub safety: Option<robosync_records::SafetyReport>,
}

/// Robots with the same formation offset.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SharedPoint {
    /// The offset they share, m.
    pub offset_m: [f64; 2],
    /// How many robots share it.
    pub count: usize,
    /// The first few of them, in scenario order.
    pub robots: Vec<String>,
}

/// Robots listed per shared point.
const SHARED_LISTED: usize = 8;

/// Groups of two or more robots whose formation offsets are equal, in order of first robot.
fn shared_formation_points(s: &Scenario) -> Vec<SharedPoint> {
    let mut order: Vec<usize> = (0..s.robots.len()).collect();
    let bits = |i: &usize| s.robots[*i].offset_m.map(|v| (v + 0.0).to_bits());
    order.sort_by_key(|i| (bits(i), *i));
    let mut groups: Vec<(usize, SharedPoint)> = Vec::new();
    for run in order.chunk_by(|a, b| bits(a) == bits(b)) {
        if run.len() < 2 {
            continue;
        }
        groups.push((
            run[0],
            SharedPoint {
                offset_m: s.robots[run[0]].offset_m,
                count: run.len(),
                robots: run
                    .iter()
                    .take(SHARED_LISTED)
                    .map(|&i| s.robots[i].id.clone())
                    .collect(),
            },
        ));
    }
    groups.sort_by_key(|g| g.0);
    groups.into_iter().map(|g| g.1).collect()
}

impl Report {
    /// True when the run would violate a limit, the safety radius or the speed assumption.
    pub fn violates(&self) -> bool {
        !self.limit_violations.is_empty()
            || self.wheel_limited_steps > 0
            || !self.proximity.is_empty()
            || !self.slow_references.is_empty()
    }
}

/// Intervals of consecutive flagged instants.
fn intervals(t: &[f64], flagged: &[bool]) -> Vec<Interval> {
    let mut out: Vec<Interval> = Vec::new();
    let mut open: Option<usize> = None;
    for (k, &f) in flagged.iter().enumerate() {
        match (f, open) {
            (true, None) => open = Some(k),
            (false, Some(s)) => {
                out.push(Interval {
                    start_s: t[s],
                    end_s: t[k - 1],
                });
                open = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(&last)) = (open, t.last()) {
        out.push(Interval {
            start_s: t[s],
            end_s: last,
        });
    }
    out
}

/// `(t, |value|)` samples checked against `limit`; `None` when all are within it.
fn exceed(
    robot: &str,
    quantity: Quantity,
    limit: f64,
    t: &[f64],
    values: &[f64],
) -> Option<LimitViolation> {
    // A relative tolerance: the realism model and the engine's wheel limit put commands
    // exactly at their limits, and finite differences of them round.
    let flagged: Vec<bool> = values
        .iter()
        .map(|v| v.abs() > limit * (1.0 + 1e-9))
        .collect();
    let samples = flagged.iter().filter(|&&f| f).count();
    if samples == 0 {
        return None;
    }
    let (k, peak) =
        values
            .iter()
            .map(|v| v.abs())
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |b, (k, v)| if v > b.1 { (k, v) } else { b },
            );
    Some(LimitViolation {
        robot: robot.to_string(),
        quantity,
        limit,
        peak,
        peak_t_s: t[k],
        intervals: intervals(t, &flagged),
        samples,
    })
}

/// Forward differences `(v[k+1] − v[k]) / dt`, stamped at `t[k+1]`.
fn rate(t: &[f64], v: &[f64], dt: f64) -> (Vec<f64>, Vec<f64>) {
    let d = v.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
    (t.iter().skip(1).copied().collect(), d)
}

fn limit_violations(s: &Scenario, out: &RunOutput, limits: &Limits) -> Vec<LimitViolation> {
    let t = &out.timeseries.t_s;
    let dt = s.output.record_period_s;
    let drive = s
        .robot_model
        .max_wheel_speed_radps
        .map(|w| (s.robot_model.drive(), w));
    let mut v = Vec::new();
    for (cfg, series) in s.robots.iter().zip(&out.timeseries.robots) {
        let id = cfg.id.as_str();
        let (tr, nu_dot) = rate(t, &series.nu_mps, dt);
        let (_, omega_dot) = rate(t, &series.omega_radps, dt);
        v.extend(exceed(
            id,
            Quantity::LinearSpeed,
            limits.max_linear_mps,
            t,
            &series.nu_mps,
        ));
        v.extend(exceed(
            id,
            Quantity::AngularSpeed,
            limits.max_angular_radps,
            t,
            &series.omega_radps,
        ));
        v.extend(exceed(
            id,
            Quantity::LinearAcceleration,
            limits.max_linear_accel_mps2,
            &tr,
            &nu_dot,
        ));
        v.extend(exceed(
            id,
            Quantity::AngularAcceleration,
            limits.max_angular_accel_radps2,
            &tr,
            &omega_dot,
        ));
        if let Some((drive, max)) = drive {
            let wheels: Vec<f64> = wheel_peaks(&drive, series);
            v.extend(exceed(id, Quantity::WheelSpeed, max, t, &wheels));
        }
    }
    v
}

fn wheel_peaks(drive: &DiffDrive, series: &RobotSeries) -> Vec<f64> {
    series
        .wheel_speeds(drive)
        .map(|w| w.left_radps.abs().max(w.right_radps.abs()))
        .collect()
}

/// Index and value of the smallest entry (`(0, ∞)` for an empty slice).
fn argmin(values: &[f64]) -> (usize, f64) {
    values.iter().copied().enumerate().fold(
        (0, f64::INFINITY),
        |b, (k, v)| if v < b.1 { (k, v) } else { b },
    )
}

fn proximity(s: &Scenario, out: &RunOutput, radius_m: f64) -> Vec<Proximity> {
    let t = &out.timeseries.t_s;
    let r = &out.timeseries.robots;
    let mut v = Vec::new();
    for i in 0..r.len() {
        for j in i + 1..r.len() {
            let d: Vec<f64> = (0..t.len())
                .map(|k| (r[i].x_m[k] - r[j].x_m[k]).hypot(r[i].y_m[k] - r[j].y_m[k]))
                .collect();
            let flagged: Vec<bool> = d.iter().map(|&d| d < radius_m).collect();
            if !flagged.iter().any(|&f| f) {
                continue;
            }
            let (k, min) = argmin(&d);
            v.push(Proximity {
                a: s.robots[i].id.clone(),
                b: s.robots[j].id.clone(),
                min_distance_m: min,
                min_t_s: t[k],
                intervals: intervals(t, &flagged),
            });
        }
    }
    v
}

/// Smallest distance over all pairs and when.
fn closest(out: &RunOutput) -> (f64, f64) {
    let t = &out.timeseries.t_s;
    let r = &out.timeseries.robots;
    let mut best = (f64::INFINITY, 0.0);
    for i in 0..r.len() {
        for j in i + 1..r.len() {
            for (k, &tk) in t.iter().enumerate() {
                let d = (r[i].x_m[k] - r[j].x_m[k]).hypot(r[i].y_m[k] - r[j].y_m[k]);
                if d < best.0 {
                    best = (d, tk);
                }
            }
        }
    }
    best
}

/// Followers whose reference is slower than α, and (with `[realism]`, whose bases start at
/// rest) those that are slower only at the start, before the senders can have reached α:
/// the actuator delay, α over the linear acceleration limit, and two record periods.
fn slow_references(s: &Scenario, out: &RunOutput) -> (Vec<SlowReference>, Vec<SlowReference>) {
    let Ok(graph) = s.graph() else {
        return (Vec::new(), Vec::new());
    };
    let rest_start_s = s.realism.is_on().then(|| {
        s.realism.actuator_delay_s
            + s.realism
                .command_limits()
                .map_or(0.0, |l| s.alpha_mps / l.max_linear_accel_mps2)
            + 2.0 * s.output.record_period_s
    });
    let mut at_rest = Vec::new();
    let t = &out.timeseries.t_s;
    let series = &out.timeseries.robots;
    let mut v = Vec::new();
    for (i, cfg) in s.robots.iter().enumerate() {
        if cfg.role == Role::Leader || graph.in_neighbors(i).is_empty() {
            continue;
        }
        // The reference velocity is the average of the senders' velocities ν_j r_j.
        let nbrs = graph.in_neighbors(i);
        let speed: Vec<f64> = (0..t.len())
            .map(|k| {
                let (mut vx, mut vy) = (0.0, 0.0);
                for &j in nbrs {
                    let (nu, th) = (series[j].nu_mps[k], series[j].theta_rad[k]);
                    vx += nu * th.cos();
                    vy += nu * th.sin();
                }
                let n = nbrs.len() as f64;
                (vx / n).hypot(vy / n)
            })
            .collect();
        let flagged: Vec<bool> = speed.iter().map(|&v| v <= s.alpha_mps).collect();
        if !flagged.iter().any(|&f| f) {
            continue;
        }
        let (k, min) = argmin(&speed);
        let found = SlowReference {
            robot: cfg.id.clone(),
            min_speed_mps: min,
            t_s: t[k],
            intervals: intervals(t, &flagged),
        };
        let only_at_start = matches!(
            (found.intervals.as_slice(), rest_start_s),
            ([only], Some(rest)) if only.start_s == 0.0 && only.end_s <= rest
        );
        if only_at_start {
            at_rest.push(found);
        } else {
            v.push(found);
        }
    }
    (v, at_rest)
}

fn start_steps(s: &Scenario, out: &RunOutput, limits: &Limits) -> Vec<StartStep> {
    s.robots
        .iter()
        .zip(&out.timeseries.robots)
        .filter_map(|(cfg, r)| {
            let (nu, om) = (*r.nu_mps.first()?, *r.omega_radps.first()?);
            let ramp_s = (nu.abs() / limits.max_linear_accel_mps2)
                .max(om.abs() / limits.max_angular_accel_radps2);
            (ramp_s > s.output.record_period_s).then(|| StartStep {
                robot: cfg.id.clone(),
                nu_mps: nu,
                omega_radps: om,
                ramp_s,
            })
        })
        .collect()
}

/// The report of an already simulated run (no suggestions).
pub fn analyse(s: &Scenario, out: &RunOutput, opts: &CheckOptions) -> Report {
    let m = min_speed(&s.trajectory, s.duration_s, s.step_s);
    let (slow_references, slow_at_rest_start) = slow_references(s, out);
    Report {
        scenario: s.name.clone(),
        duration_s: s.duration_s,
        record_period_s: s.output.record_period_s,
        limits: opts.limits,
        max_wheel_speed_radps: s.robot_model.max_wheel_speed_radps,
        commands_as_applied: s.realism.is_on(),
        enforced_limits: s.realism.command_limits(),
        safety_radius_m: opts.safety_radius_m,
        alpha_mps: s.alpha_mps,
        desired_min_speed_mps: m.speed_mps,
        desired_min_speed_t_s: m.t_s,
        limit_violations: limit_violations(s, out, &opts.limits),
        wheel_limited_steps: out.events.wheel_limited_steps,
        proximity: proximity(s, out, opts.safety_radius_m),
        slow_references,
        slow_at_rest_start,
        start_steps: start_steps(s, out, &opts.limits),
        suggestions: Vec::new(),
        shared_formation_points: shared_formation_points(s),
        safety: out.safety,
    }
}

/// Candidate spacings for a suggestion, m: at least 0.5 m and 1.5 safety radii.
fn spacings(radius_m: f64) -> Vec<f64> {
    let first = (1.5 * radius_m).max(0.5);
    [1.0, 1.5, 2.0, 3.0].iter().map(|k| first * k).collect()
}

/// Places follower number `k` (1, 2, …) `k·d` behind the leader's start, against its heading,
/// with the same formation offset, and returns the `--set` overrides.
fn arrangement(s: &Scenario, d: f64) -> (Scenario, Vec<(usize, Vec<String>)>) {
    let leader = s.leader_index();
    let l = &s.robots[leader];
    let (c, sn) = (l.theta_rad.cos(), l.theta_rad.sin());
    let mut t = s.clone();
    let mut sets = Vec::new();
    let mut k = 0.0;
    for (i, r) in t.robots.iter_mut().enumerate() {
        if i == leader {
            continue;
        }
        k += 1.0;
        let off = [tidy_m(-k * d * c), tidy_m(-k * d * sn)];
        r.x_m = tidy_m(l.x_m + off[0]);
        r.y_m = tidy_m(l.y_m + off[1]);
        r.offset_m = off;
        let mut v = vec![format!("robots.{i}.x_m={}", r.x_m)];
        if r.y_m != 0.0 || l.y_m != 0.0 {
            v.push(format!("robots.{i}.y_m={}", r.y_m));
        }
        v.push(format!("robots.{i}.offset_m=[{:?}, {:?}]", off[0], off[1]));
        sets.push((i, v));
    }
    (t, sets)
}

fn tidy_m(v: f64) -> f64 {
    let r = (v * 1e6).round() / 1e6;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// Simulates `scenario` and reports limit, distance and assumption violations. When robots
/// come closer than the safety radius, followers are moved behind the leader with a matching
/// formation offset, at increasing spacings, and each proposal is simulated; the first one
/// that keeps the distance (or, failing all, the best tried) is reported.
pub fn check(scenario: &Scenario, opts: &CheckOptions) -> Result<Report, ScenarioError> {
    // Every robot's limits and distances are checked: record them all.
    let mut all = scenario.clone();
    all.output.recorded_followers = all.robots.len();
    let scenario = &all;
    let out = run(scenario, |_, _| {})?;
    let mut report = analyse(scenario, &out, opts);
    if report.proximity.is_empty() {
        return Ok(report);
    }
    let mut best: Option<Vec<Suggestion>> = None;
    for d in spacings(opts.safety_radius_m) {
        let (candidate, sets) = arrangement(scenario, d);
        if candidate.validate().is_err() {
            continue;
        }
        let out = run(&candidate, |_, _| {})?;
        let (min_d, min_t) = closest(&out);
        let passes_distance_check = min_d >= opts.safety_radius_m;
        let r = analyse(&candidate, &out, opts);
        let passes_limits = r.limit_violations.is_empty() && r.wheel_limited_steps == 0;
        let suggestion: Vec<Suggestion> = sets
            .into_iter()
            .map(|(i, sets)| Suggestion {
                robot: scenario.robots[i].id.clone(),
                sets,
                min_distance_m: min_d,
                min_t_s: min_t,
                passes_distance_check,
                passes_limits,
            })
            .collect();
        let better = best
            .as_ref()
            .and_then(|b| b.first())
            .is_none_or(|b| min_d > b.min_distance_m);
        if passes_distance_check || better {
            best = Some(suggestion);
        }
        if passes_distance_check {
            break;
        }
    }
    report.suggestions = best.unwrap_or_default();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_join_consecutive_instants() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        let f = [true, true, false, true, false, true];
        let iv = intervals(&t, &f);
        assert_eq!(iv.len(), 3);
        assert_eq!((iv[0].start_s, iv[0].end_s), (0.0, 0.1));
        assert_eq!((iv[1].start_s, iv[1].end_s), (0.3, 0.3));
        assert_eq!((iv[2].start_s, iv[2].end_s), (0.5, 0.5));
    }

    #[test]
    fn finite_differences_over_the_period() {
        let (t, d) = rate(&[0.0, 0.5, 1.0], &[0.0, 1.0, 1.5], 0.5);
        assert_eq!(t, vec![0.5, 1.0]);
        assert_eq!(d, vec![2.0, 1.0]);
        let v = exceed("r", Quantity::LinearAcceleration, 1.5, &t, &d).unwrap();
        assert_eq!((v.peak, v.peak_t_s, v.samples), (2.0, 0.5, 1));
        assert!(exceed("r", Quantity::LinearAcceleration, 2.0, &t, &d).is_none());
    }
}
