//! `robosync graph`: reachability, degrees, Laplacian spectrum and a drawing of a scenario's
//! communication graph.

use crate::run::ScenarioArgs;
use anyhow::Context;
use clap::Args;
use robosync_report::graph_report::{GraphReport, DRAWING_MAX_ROBOTS, MATRIX_MAX_ROBOTS};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `robosync graph`.
#[derive(Args, Debug)]
#[command(after_help = format!(
    "Prints the depth of every robot (hops from the leader), in- and out-degrees, the Laplacian \
L = D − Γ and coupling A = −L (up to {MATRIX_MAX_ROBOTS} robots), and the eigenvalues of the \
leader-pinned matrix L_f + G: the smallest real part bounds the convergence rate, and all real \
parts are > 0 exactly when every follower hears the leader. For undirected graphs λ₂ is given \
too. Draws OUT/graph.{{png,svg}} (up to {DRAWING_MAX_ROBOTS} robots).\n\n\
Examples:\n  robosync graph --set topology.kind=chain\n  robosync graph fleet.toml --json"
))]
pub struct GraphArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Output folder for graph.png and graph.svg (default: out/<scenario name>-graph).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `robosync graph`.
pub fn graph(a: GraphArgs) -> anyhow::Result<ExitCode> {
    let scenario = a.scenario.load()?;
    let report = GraphReport::of_scenario(&scenario)?;
    let graph = scenario
        .graph()
        .map_err(|e| anyhow::anyhow!("the scenario's graph: {e}"))?;
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-graph", scenario.name)));
    let saved = match report.figure(&graph) {
        Some(fig) => {
            std::fs::create_dir_all(&out_dir)
                .with_context(|| format!("creating {}", out_dir.display()))?;
            Some(fig.save(&out_dir.join("graph"))?)
        }
        None => None,
    };
    if a.json {
        let mut v = serde_json::to_value(&report)?;
        if let Some(obj) = v.as_object_mut() {
            obj.insert(
                "files".into(),
                match &saved {
                    Some(s) => serde_json::json!([s.png, s.svg]),
                    None => serde_json::json!([]),
                },
            );
        }
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        out!("{}", report.human())?;
        match &saved {
            Some(s) => outln!("wrote {} and {}", s.png.display(), s.svg.display())?,
            None => outln!(
                "no drawing: {} robots > {DRAWING_MAX_ROBOTS}",
                report.robots
            )?,
        }
    }
    Ok(ExitCode::SUCCESS)
}
