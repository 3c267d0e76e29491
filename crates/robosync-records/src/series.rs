//! Recorded signals: one series per robot, one row per recorded instant.

use robosync_core::controller::TrackingState;
use robosync_core::{DiffDrive, Twist, Vec2, WheelSpeeds};
use serde::{Deserialize, Serialize};

/// Recorded signals of one robot, one entry per recorded instant.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotSeries {
    /// x, m.
    pub x_m: Vec<f64>,
    /// y, m.
    pub y_m: Vec<f64>,
    /// Heading θ, rad, in (−π, π].
    pub theta_rad: Vec<f64>,
    /// Forward speed ν, m/s.
    pub nu_mps: Vec<f64>,
    /// Turn rate ω, rad/s.
    pub omega_radps: Vec<f64>,
    /// ξ₁, m/s.
    pub xi_x_mps: Vec<f64>,
    /// ξ₂, m/s.
    pub xi_y_mps: Vec<f64>,
    /// Tracking (leader) or synchronisation (follower) error, m.
    pub error_m: Vec<f64>,
    /// The reference position this robot tracks (true-state version), x, m.
    pub ref_x_m: Vec<f64>,
    /// The reference position, y, m.
    pub ref_y_m: Vec<f64>,
}

impl RobotSeries {
    /// The wheel speeds of the recorded commands (ν, ω), through `drive` (erratum E1).
    pub fn wheel_speeds<'a>(
        &'a self,
        drive: &'a DiffDrive,
    ) -> impl Iterator<Item = WheelSpeeds> + 'a {
        self.nu_mps
            .iter()
            .zip(&self.omega_radps)
            .map(|(&linear_mps, &angular_radps)| {
                drive.wheels_from_twist(Twist {
                    linear_mps,
                    angular_radps,
                })
            })
    }

    /// The names of the recorded signals, in the order of [`RobotSeries::columns`] (the
    /// column suffixes of `timeseries.csv` and the fields of the recordings).
    pub const COLUMNS: [&'static str; 10] = [
        "x_m",
        "y_m",
        "theta_rad",
        "nu_mps",
        "omega_radps",
        "xi_x_mps",
        "xi_y_mps",
        "error_m",
        "ref_x_m",
        "ref_y_m",
    ];

    /// The recorded signals, in the order of [`RobotSeries::COLUMNS`].
    pub fn columns(&self) -> [&Vec<f64>; 10] {
        [
            &self.x_m,
            &self.y_m,
            &self.theta_rad,
            &self.nu_mps,
            &self.omega_radps,
            &self.xi_x_mps,
            &self.xi_y_mps,
            &self.error_m,
            &self.ref_x_m,
            &self.ref_y_m,
        ]
    }

    /// The recorded signals, mutable, in the order of [`RobotSeries::COLUMNS`].
    pub fn columns_mut(&mut self) -> [&mut Vec<f64>; 10] {
        [
            &mut self.x_m,
            &mut self.y_m,
            &mut self.theta_rad,
            &mut self.nu_mps,
            &mut self.omega_radps,
            &mut self.xi_x_mps,
            &mut self.xi_y_mps,
            &mut self.error_m,
            &mut self.ref_x_m,
            &mut self.ref_y_m,
        ]
    }

    /// Bytes the series hold on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.columns()
            .iter()
            .map(|v| v.capacity() * std::mem::size_of::<f64>())
            .sum()
    }

    /// True when nothing was recorded for this robot (see `output.recorded_followers`).
    pub fn is_empty(&self) -> bool {
        self.x_m.is_empty()
    }

    /// Drops the oldest `n` rows (all of them when there are fewer).
    pub fn drop_oldest(&mut self, n: usize) {
        for v in self.columns_mut() {
            let n = n.min(v.len());
            v.drain(..n);
        }
    }

    /// Reserves room for `n` more rows in every signal.
    pub fn reserve(&mut self, n: usize) {
        for v in self.columns_mut() {
            v.reserve_exact(n);
        }
    }

    /// Appends one row: the state, the command (ν, ω), the error and the reference position.
    pub fn push(&mut self, st: &TrackingState, nu: f64, omega: f64, error: f64, p_ref: Vec2) {
        self.x_m.push(st.position.x);
        self.y_m.push(st.position.y);
        self.theta_rad.push(st.heading.angle());
        self.nu_mps.push(nu);
        self.omega_radps.push(omega);
        self.xi_x_mps.push(st.xi.x);
        self.xi_y_mps.push(st.xi.y);
        self.error_m.push(error);
        self.ref_x_m.push(p_ref.x);
        self.ref_y_m.push(p_ref.y);
    }
}

/// Everything recorded during a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timeseries {
    /// Recorded instants, s.
    pub t_s: Vec<f64>,
    /// One series per robot, in scenario order.
    pub robots: Vec<RobotSeries>,
}
