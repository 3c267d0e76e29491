//! `robosync check`: the pre-flight check of a planned run.

use crate::run::ScenarioArgs;
use clap::Args;
use robosync_report::preflight::{check as preflight, CheckOptions};
use robosync_scenario::Limits;
use std::process::ExitCode;

/// Arguments of `robosync check`.
#[derive(Args, Debug)]
#[command(
    after_help = "Simulates the run and reports, before anything moves: command limit \
violations with their times (ROSbot defaults; rates are finite differences over \
output.record_period_s), wheel speeds when robot_model has max_wheel_speed_radps, robots closer \
than the safety radius (with a start position and formation offset that fix it, verified in \
simulation), and followers whose reference moves slower than alpha_mps.\n\n\
Exit status: 0 clean, 1 the run would violate a limit, the safety radius or the speed \
assumption, 2 the scenario is invalid."
)]
pub struct CheckArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Robots closer than this are flagged, m.
    #[arg(long, default_value_t = 0.3)]
    pub safety_radius: f64,
    /// Largest |ν|, m/s.
    #[arg(long, default_value_t = Limits::ROSBOT.max_linear_mps)]
    pub max_linear_mps: f64,
    /// Largest |ω|, rad/s.
    #[arg(long, default_value_t = Limits::ROSBOT.max_angular_radps)]
    pub max_angular_radps: f64,
    /// Largest |ν̇|, m/s².
    #[arg(long, default_value_t = Limits::ROSBOT.max_linear_accel_mps2)]
    pub max_linear_accel_mps2: f64,
    /// Largest |ω̇|, rad/s².
    #[arg(long, default_value_t = Limits::ROSBOT.max_angular_accel_radps2)]
    pub max_angular_accel_radps2: f64,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `robosync check`.
pub fn check(a: CheckArgs) -> anyhow::Result<ExitCode> {
    for (flag, v) in [
        ("--safety-radius", a.safety_radius),
        ("--max-linear-mps", a.max_linear_mps),
        ("--max-angular-radps", a.max_angular_radps),
        ("--max-linear-accel-mps2", a.max_linear_accel_mps2),
        ("--max-angular-accel-radps2", a.max_angular_accel_radps2),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(crate::ui::usage(format!(
                "{flag} {v}: give a finite number ≥ 0"
            )));
        }
    }
    let scenario = a.scenario.load()?;
    if let Some(w) = scenario.settle_window_warning(scenario.duration_s) {
        eprintln!("warning: {w}");
    } else if let Some(w) = scenario.settle_window_warning(scenario.last_recorded_s()) {
        eprintln!("warning (for robosync fleet and real nodes, whose records end earlier): {w}");
    }
    let opts = CheckOptions {
        limits: Limits {
            max_linear_mps: a.max_linear_mps,
            max_angular_radps: a.max_angular_radps,
            max_linear_accel_mps2: a.max_linear_accel_mps2,
            max_angular_accel_radps2: a.max_angular_accel_radps2,
        },
        safety_radius_m: a.safety_radius,
    };
    let report = preflight(&scenario, &opts)?;
    if a.json {
        let mut v = serde_json::to_value(&report)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("violates".into(), report.violates().into());
        }
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        out!("{}", report.human())?;
    }
    Ok(if report.violates() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
