//! What a run produced: metrics, series, events, the network's counters and the realism
//! model's report, as the simulator and the merged records of real nodes both give them.

use crate::metrics::Events;
use crate::metrics::RobotMetrics;
use crate::series::Timeseries;
use serde::Serialize;
use std::collections::BTreeMap;

/// Memory the engine used, reported by `robosync bench sim`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MemoryUse {
    /// Robots in the run.
    pub robots: u64,
    /// Bytes of integration state: packs, held frames, position snapshot, offsets.
    pub state_bytes: u64,
    /// Bytes of recorded time series.
    pub series_bytes: u64,
}

impl MemoryUse {
    /// Integration state per robot, bytes.
    pub fn state_bytes_per_robot(&self) -> f64 {
        self.state_bytes as f64 / self.robots.max(1) as f64
    }
}

/// The result of a run (the simulator's, or real nodes' records merged).
#[derive(Clone, Debug, Serialize)]
pub struct RunOutput {
    /// Per-robot metrics in scenario order.
    pub metrics: Vec<RobotMetrics>,
    /// Recorded signals.
    pub timeseries: Timeseries,
    /// Exceptional events.
    pub events: Events,
    /// Link statistics.
    pub link: LinkStats,
    /// The leader's x plain, encrypted, decrypted and with a wrong key, per frame.
    pub cipher_trace: CipherTrace,
    /// Per robot in scenario order, what the `[realism]` model saw (empty when it is off).
    pub realism: Vec<RealismReport>,
    /// Integration steps taken.
    pub steps: u64,
    /// Memory the engine used.
    pub memory: MemoryUse,
    /// Collisions and the safety filter's work (with `[safety]` only).
    pub safety: Option<SafetyReport>,
}

/// How close the robots came and what the safety filter did, over a run with `[safety]`.
///
/// Distances are between robot centres, sampled at the start of every step and at the end;
/// pairs are found among the robots whose points ahead are within the sensing radius (which
/// exceeds the safety radius plus twice the look-ahead, so no pair closer than the radius is
/// missed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct SafetyReport {
    /// Whether the filter acted (`false`: the robots were only measured).
    pub filter: bool,
    /// The safety radius, m.
    pub radius_m: f64,
    /// The smallest distance between two robots' centres (none: no two ever came within the
    /// sensing radius), m.
    pub min_pair_distance_m: Option<f64>,
    /// When it happened, s.
    pub min_pair_t_s: Option<f64>,
    /// Time during which some pair was closer than the radius, s.
    pub time_below_radius_s: f64,
    /// Robot-steps in which the filter replaced the nominal command.
    pub filter_interventions: u64,
    /// Robot-steps in which the filter's QP had no solution and the robot stopped.
    pub infeasible_steps: u64,
}

impl SafetyReport {
    /// One line for a terminal: closest approach against the radius, and the counters.
    pub fn describe(&self) -> String {
        let closest = match (self.min_pair_distance_m, self.min_pair_t_s) {
            (Some(d), Some(t)) => format!("closest pair {d:.3} m at t = {t:.2} s"),
            _ => "no two robots within the sensing radius".to_string(),
        };
        format!(
            "safety (filter {}): {closest} (radius {:.3} m), {:.3} s with a pair closer than the radius; {} filter interventions, {} infeasible robot-steps",
            if self.filter { "on" } else { "off, measured only" },
            self.radius_m,
            self.time_below_radius_s,
            self.filter_interventions,
            self.infeasible_steps
        )
    }
}

/// The leader's x as plain, encrypted, decrypted and decrypted with a wrong key, per frame
/// (the paper's Fig. 7), for links in `chaos` mode.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CipherTrace {
    /// Frame times, s.
    pub t_s: Vec<f64>,
    /// x as the leader measured it, m.
    pub plain_x_m: Vec<f64>,
    /// x as sent on the wire.
    pub encrypted_x_m: Vec<f64>,
    /// x as the first listener with the right key recovered it (NaN when not accepted), m.
    pub decrypted_x_m: Vec<f64>,
    /// x as a receiver whose x_a1(0) is off by `link.wrong_key_relative` recovers it.
    pub wrong_key_x_m: Vec<f64>,
}

/// Counters of the network, reported in `summary.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LinkStats {
    /// Frames sealed: one per link per period (a broadcast link of an ideal channel seals
    /// once for all its listeners).
    pub frames_sent: u64,
    /// Frames the channel model dropped.
    pub frames_lost: u64,
    /// Extra copies the channel model made.
    pub frames_duplicated: u64,
    /// Frames handed to receiving links (copies included).
    pub frames_delivered: u64,
    /// Frames receivers accepted.
    pub frames_accepted: u64,
    /// Frames receivers refused, by reason (`replay`, `authentication`, `too_old`, …).
    pub frames_refused: BTreeMap<String, u64>,
    /// Frames accepted more than once (must be 0: the replay window forbids it).
    pub frames_accepted_twice: u64,
    /// Largest |x̂ − x| over every value accepted with the right key.
    pub max_decryption_error: f64,
    /// Largest |x̂ − x| over every value accepted with a wrong chaos key (0 when none).
    pub max_wrong_key_error: f64,
    /// Session modes: handshakes run (one per link at start, then rekeys and restarts).
    pub handshakes: u64,
    /// Links restarted by `link.restarts` (sender or receiver side).
    pub link_restarts: u64,
}

/// What the realism model saw of one robot over a run (the `realism` entry of `summary.json`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RealismReport {
    /// ‖p_true − p_odometry‖ at the end of the run, m (0 without odometry).
    pub odometry_drift_final_m: f64,
    /// Largest ‖p_true − p_odometry‖ over the run, m.
    pub odometry_drift_max_m: f64,
    /// |θ_true − θ_odometry| at the end of the run, rad.
    pub odometry_heading_drift_final_rad: f64,
    /// Steps in which the speed limits scaled the command down.
    pub speed_limited_steps: u64,
    /// Steps in which the acceleration limits slowed the command.
    pub rate_limited_steps: u64,
    /// Steps in which the wheel-speed limit scaled the command down.
    pub wheel_limited_steps: u64,
}
