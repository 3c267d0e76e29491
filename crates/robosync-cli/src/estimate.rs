//! The size of a run, estimated from its scenario before it runs: steps, robot-steps, the
//! memory of the recorded time series and of the engine's state (counted by the engine from
//! the scenario: robots, packs, links, realism, safety), and (for big runs) the wall time,
//! measured by running a few steps of the same scenario. A run that would not fit in the
//! machine's free memory is refused with the fields that bound it.

use robosync_scenario::{Role, Scenario};
use std::time::Instant;

/// Above this many robot-steps a run prints its estimate before it starts (the paper run is
/// 1e5; a fleet of 1000 for 50 s at 1 ms is 5e7).
pub const ROBOT_STEPS_TO_REPORT: f64 = 5e7;
/// Above this memory a run prints its estimate too, bytes.
pub const BYTES_TO_REPORT: f64 = 1e9;
/// Vectors of f64 a recorded robot keeps per row (`RobotSeries`: x, y, θ, ν, ω, ξx, ξy,
/// error, reference x, reference y).
pub const SERIES_PER_ROBOT: f64 = 10.0;
/// Vectors of f64 of the cipher trace per frame of a chaos run (t, plain, encrypted,
/// decrypted, wrong key).
pub const CIPHER_SERIES: f64 = 5.0;
/// Robot-steps the wall-time probe runs at most.
const PROBE_ROBOT_STEPS: f64 = 2e5;

/// What a run will cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Integration steps.
    pub steps: f64,
    /// Robots in the run.
    pub robots: usize,
    /// Steps × robots.
    pub robot_steps: f64,
    /// Rows of the time series.
    pub rows: f64,
    /// Robots with time series.
    pub recorded: usize,
    /// Bytes of the recorded series (and of the cipher trace).
    pub series_bytes: f64,
    /// Bytes of the engine's state at the end of the run.
    pub state_bytes: f64,
    /// The part of the state that does not grow with the duration (every link keeps one bit
    /// per frame it accepted, the rest is per robot, pack and link).
    pub fixed_state_bytes: f64,
    /// Both.
    pub memory_bytes: f64,
}

impl Estimate {
    /// The estimate of a (validated) scenario.
    pub fn of(s: &Scenario) -> Self {
        let steps = (s.duration_s / s.step_s).round();
        let rows = (steps / s.steps_per_record() as f64).floor() + 1.0;
        let followers = s.robots.iter().filter(|r| r.role == Role::Follower).count();
        let recorded = 1 + followers.min(s.output.recorded_followers);
        let frames = (steps / s.steps_per_frame() as f64).floor() + 1.0;
        let cipher = if s.link.cipher.is_masked() {
            frames * CIPHER_SERIES * 8.0
        } else {
            0.0
        };
        let series_bytes = rows * (1.0 + SERIES_PER_ROBOT * recorded as f64) * 8.0 + cipher;
        // A validated scenario has a graph; a scenario without one would be refused by the
        // run itself, with its own message.
        let state = robosync_sim::engine::planned_state(s).ok();
        let state_bytes = state.map_or(0.0, |p| p.at_end as f64);
        let fixed_state_bytes = state.map_or(0.0, |p| p.first_step as f64);
        Estimate {
            steps,
            robots: s.robots.len(),
            robot_steps: steps * s.robots.len() as f64,
            rows,
            recorded,
            series_bytes,
            state_bytes,
            fixed_state_bytes,
            memory_bytes: series_bytes + state_bytes,
        }
    }

    /// True when the run is big enough to say so before it starts.
    pub fn is_big(&self) -> bool {
        self.robot_steps > ROBOT_STEPS_TO_REPORT || self.memory_bytes > BYTES_TO_REPORT
    }

    /// Why the run cannot fit in `available` bytes, naming the fields that bound it.
    pub fn refusal(&self, s: &Scenario, available: f64) -> Option<String> {
        (self.memory_bytes > available).then(|| {
            let fix = if self.fixed_state_bytes > available {
                format!(
                    "lower fleet.followers (or the robots listed): {} robots need {} of \
                     state, {} a robot",
                    self.robots,
                    bytes(self.fixed_state_bytes),
                    bytes(self.fixed_state_bytes / self.robots.max(1) as f64)
                )
            } else {
                format!(
                    "raise output.record_period_s (now {} s), lower output.recorded_followers \
                     (now {}) or shorten duration_s (now {} s)",
                    s.output.record_period_s, s.output.recorded_followers, s.duration_s
                )
            };
            format!(
                "this run would hold {} ({} of time series: {} rows × {} robots; {} of engine \
                 state for {} robots), more than the {} of memory this machine has free.\n\
                 {fix}.\nnothing was run and nothing was written.",
                bytes(self.memory_bytes),
                bytes(self.series_bytes),
                count(self.rows),
                self.recorded,
                bytes(self.state_bytes),
                self.robots,
                bytes(available),
            )
        })
    }
}

/// Seconds the whole run would take, from running a few of its steps now (`None` when the
/// probe cannot run).
pub fn wall_time_s(s: &Scenario, e: &Estimate) -> Option<f64> {
    let probe_steps = (PROBE_ROBOT_STEPS / e.robots.max(1) as f64)
        .floor()
        .clamp(1.0, e.steps);
    let mut probe = s.clone();
    let per = s.steps_per_frame().max(s.steps_per_record()) as f64;
    let probe_steps = (probe_steps / per).ceil().max(1.0) * per;
    probe.duration_s = probe_steps * s.step_s;
    probe.metrics.settle_s = 0.0;
    probe.link.restarts.clear();
    let start = Instant::now();
    robosync_sim::run(&probe, |_, _| {}).ok()?;
    let secs = start.elapsed().as_secs_f64();
    Some(secs * e.steps / probe_steps)
}

/// Free memory of this machine (`MemAvailable` of /proc/meminfo), bytes; `None` elsewhere.
pub fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// `1.2 GB`, `340 MB`, `12 kB`.
pub fn bytes(b: f64) -> String {
    let units = [
        (1e15, "PB"),
        (1e12, "TB"),
        (1e9, "GB"),
        (1e6, "MB"),
        (1e3, "kB"),
    ];
    units
        .iter()
        .find(|(u, _)| b >= *u)
        .map(|(u, n)| format!("{:.1} {n}", b / u))
        .unwrap_or_else(|| format!("{b:.0} B"))
}

/// `1.2e9` as `1.2e9`, small numbers as they are.
pub fn count(n: f64) -> String {
    if n < 1e6 {
        format!("{n:.0}")
    } else {
        format!("{n:.1e}")
    }
}

/// `3 h 20 min`, `4 min 10 s`, `12 s`, or years for absurd runs.
pub fn duration(s: f64) -> String {
    if s >= 3.15e7 {
        format!("{:.1e} years", s / 3.15e7)
    } else if s >= 3600.0 {
        format!(
            "{:.0} h {:.0} min",
            (s / 3600.0).floor(),
            (s % 3600.0) / 60.0
        )
    } else if s >= 60.0 {
        format!("{:.0} min {:.0} s", (s / 60.0).floor(), s % 60.0)
    } else {
        format!("{s:.1} s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robosync_scenario::{resolve, Source};

    fn with(sets: &[&str]) -> Scenario {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        resolve(&Source::Preset("paper".into()), &sets).unwrap()
    }

    #[test]
    fn the_estimate_counts_what_a_run_records() {
        let s = with(&["duration_s=2", "metrics.settle_s=1"]);
        let e = Estimate::of(&s);
        assert_eq!((e.steps, e.robots, e.recorded), (2000.0, 2, 2));
        let out = robosync_sim::run(&s, |_, _| {}).unwrap();
        // The rows the engine reserves: those it records, and one more at most.
        let recorded = out.timeseries.t_s.len() as f64;
        assert!(
            e.rows - 1.0 <= recorded && recorded <= e.rows,
            "{} vs {recorded}",
            e.rows
        );
        // The engine's own count of its series' bytes (the cipher trace is apart).
        let cipher = (e.steps / 20.0 + 1.0) * CIPHER_SERIES * 8.0;
        let series = e.series_bytes - cipher - e.rows * 8.0;
        let state = out.memory.state_bytes as f64;
        assert!(
            (e.state_bytes - state).abs() <= 0.01 * state,
            "{e:?} vs {state}"
        );
        let measured = out.memory.series_bytes as f64;
        assert!(
            (series - measured).abs() <= 0.01 * measured,
            "{series} vs {measured}"
        );
        assert!(!e.is_big());
        // The paper with an absurd duration is refused, naming the fields to change.
        let big = with(&["duration_s=1e12"]);
        let e = Estimate::of(&big);
        assert!(e.is_big() && e.memory_bytes > 1e15);
        let why = e.refusal(&big, 16e9).unwrap();
        assert!(
            why.contains("output.record_period_s") && why.contains("duration_s"),
            "{why}"
        );
        assert!(Estimate::of(&s).refusal(&s, 16e9).is_none());
        // A fleet whose state alone is too big is told to shrink the fleet.
        let fleet = with(&[
            "duration_s=1",
            "metrics.settle_s=0.5",
            "fleet.followers=100000",
        ]);
        let e = Estimate::of(&fleet);
        assert!(e.state_bytes > 100.0 * 100_000.0, "{e:?}");
        let why = e.refusal(&fleet, e.series_bytes + 1e6).unwrap();
        assert!(why.contains("lower fleet.followers"), "{why}");
    }

    #[test]
    fn sizes_read_as_units() {
        assert_eq!(bytes(1.5e9), "1.5 GB");
        assert_eq!(bytes(512.0), "512 B");
        assert_eq!(duration(125.0), "2 min 5 s");
        assert_eq!(count(2.5e9), "2.5e9");
    }
}
