//! Reducing the rows: mean and min–max of each metric for every value of one swept
//! parameter, over the seeds and the other parameters.

use super::*;

/// Mean and min–max of one metric over a group of runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// Arithmetic mean.
    pub mean: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Spread {
    pub(super) fn of(values: impl Iterator<Item = f64>) -> Self {
        let (mut n, mut sum, mut min, mut max) = (0usize, 0.0, f64::INFINITY, f64::NEG_INFINITY);
        for v in values {
            n += 1;
            sum += v;
            min = min.min(v);
            max = max.max(v);
        }
        if n == 0 {
            return Spread {
                mean: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        Spread {
            mean: sum / n as f64,
            min,
            max,
        }
    }
}

/// One robot's metrics at one value of a swept parameter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotSpread {
    /// Robot id.
    pub id: String,
    /// RMS error, m.
    pub error_rms_m: Spread,
    /// Largest error after settling, m, over the runs that took samples after settling (all
    /// fields NaN, JSON `null`, when none did).
    pub error_max_after_settle_m: Spread,
    /// Energy proxy, rad²/s.
    pub energy_rad2_per_s: Spread,
}

/// The runs that share one value of a swept parameter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParameterPoint {
    /// The parameter's value.
    pub value: f64,
    /// Runs in the group (seeds × the other parameters' values).
    pub runs: usize,
    /// Per robot, in scenario order.
    pub robots: Vec<RobotSpread>,
}

/// Groups the rows by the value of range `k` and reduces each group (over seeds and the other
/// parameters) to mean and min–max per robot and metric, in the range's value order.
pub fn by_parameter(plan: &SweepPlan, rows: &[SweepRow], k: usize) -> Vec<ParameterPoint> {
    let Some(range) = plan.ranges.get(k) else {
        return Vec::new();
    };
    range
        .values
        .iter()
        .map(|&value| {
            let group: Vec<&SweepRow> = rows.iter().filter(|r| r.values[k] == value).collect();
            let robots = plan
                .base
                .robots
                .iter()
                .enumerate()
                .map(|(i, cfg)| {
                    let pick =
                        |f: fn(&RobotRow) -> f64| Spread::of(group.iter().map(|r| f(&r.robots[i])));
                    RobotSpread {
                        id: cfg.id.clone(),
                        error_rms_m: pick(|r| r.error_rms_m),
                        error_max_after_settle_m: Spread::of(
                            group
                                .iter()
                                .filter_map(|r| r.robots[i].error_max_after_settle_m),
                        ),
                        energy_rad2_per_s: pick(|r| r.energy_rad2_per_s),
                    }
                })
                .collect();
            ParameterPoint {
                value,
                runs: group.len(),
                robots,
            }
        })
        .collect()
}
