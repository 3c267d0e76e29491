//! `robosync chaos sensitivity`: how soon a 1-ulp change of the key shows.

use super::output::pretty;
use super::KeyArgs;
use crate::ui::emit;
use clap::Args;
use robosync_report::chaos::sensitivity::{sensitivity_human, sensitivity_json};

/// Arguments of `robosync chaos sensitivity`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  robosync chaos sensitivity\n  robosync chaos sensitivity --key my-key.toml --json"
)]
pub struct SensitivityArgs {
    #[command(flatten)]
    pub key: KeyArgs,
    /// Print JSON: {"first_bit_difference", "first_propagated_difference", "horizons": [{"threshold", "iteration", "meaning"}], …}.
    #[arg(long)]
    pub json: bool,
}

pub(super) fn sensitivity(a: &SensitivityArgs) -> anyhow::Result<()> {
    let key = a.key.load()?;
    let doc = sensitivity_json(&key);
    if a.json {
        return emit(|w| writeln!(w, "{}", pretty(&doc)));
    }
    let text = sensitivity_human(&key, &a.key.describe(), &doc);
    emit(|w| w.write_all(text.as_bytes()))
}
