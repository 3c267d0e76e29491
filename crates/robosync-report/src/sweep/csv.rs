//! The sweep's CSV: one line per run, the swept values, then every robot's metrics.

use super::*;

/// The per-robot metric columns of the CSV, after `<id>.`.
pub const ROBOT_COLUMNS: [&str; 4] = [
    "error_rms_m",
    "error_max_after_settle_m",
    "error_final_m",
    "energy_rad2_per_s",
];

/// Writes the CSV: `run, seed, <swept keys…>`, then per robot
/// `<id>.error_rms_m, <id>.error_max_after_settle_m, <id>.error_final_m, <id>.energy_rad2_per_s`.
pub fn write_csv(w: impl Write, plan: &SweepPlan, rows: &[SweepRow]) -> io::Result<()> {
    let mut csv = CsvOut::new(w);
    csv.field("run")?;
    csv.field("seed")?;
    for r in &plan.ranges {
        csv.field(&r.key)?;
    }
    for r in &plan.base.robots {
        for c in ROBOT_COLUMNS {
            csv.field(format_args!("{}.{c}", r.id))?;
        }
    }
    csv.end_row()?;
    for row in rows {
        csv.field(row.index)?;
        csv.field(row.seed)?;
        for v in &row.values {
            csv.field(v)?;
        }
        for r in &row.robots {
            for v in [
                Some(r.error_rms_m),
                r.error_max_after_settle_m,
                Some(r.error_final_m),
                Some(r.energy_rad2_per_s),
            ] {
                match v {
                    Some(v) => csv.field(v)?,
                    None => csv.field("")?, // no sample at t ≥ settle_s
                }
            }
        }
        csv.end_row()?;
    }
    csv.finish()
}
