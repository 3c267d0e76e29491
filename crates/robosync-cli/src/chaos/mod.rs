//! `robosync chaos lyapunov | bifurcation | keystream | sensitivity`: the chaos analysis of
//! robosync-chaos, printed as text or JSON and drawn with robosync-plot.
//!
//! Every command works on one key: the paper key unless `--key FILE` names a TOML key file
//! (the layout of `crates/robosync-chaos/keys/paper.toml`). A key that fails validation is a
//! user mistake: exit status 2 with the library's message, which names the field.

use crate::ui::{usage, with_usage_errors};
use clap::{Args, Subcommand};
use robosync_chaos::{load_key_toml, ChaosKey};
use std::path::PathBuf;
use std::process::ExitCode;

mod bifurcation;
mod keystream;
mod lyapunov;
mod output;
mod sensitivity;

use bifurcation::{bifurcation, BifurcationArgs};
use keystream::{keystream, KeystreamArgs};
use lyapunov::{lyapunov, LyapunovArgs};
use sensitivity::{sensitivity, SensitivityArgs};

/// Most keystream samples `robosync chaos keystream` prints (the JSON is ~25 bytes a sample).
pub const MAX_KEYSTREAM_COUNT: u64 = 10_000_000;

/// Which chaos key a command analyses.
#[derive(Args, Clone, Debug)]
pub struct KeyArgs {
    /// Chaos key file (TOML, the layout of crates/robosync-chaos/keys/paper.toml: b, c, eta,
    /// coupling, x_a, x_b, masked, amplitude). Without it: the paper key (b = −0.5, c = 4,
    /// η = −0.5, x_a(0) = (1, 2π), x_b(0) = (1.1, 2.2π), s = x_a1).
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
}

impl KeyArgs {
    /// The key, validated. An unreadable or invalid file is a [`UsageError`](crate::ui::UsageError).
    pub fn load(&self) -> anyhow::Result<ChaosKey> {
        let Some(path) = &self.key else {
            return Ok(ChaosKey::paper());
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| usage(format!("cannot read key file {}: {e}", path.display())))?;
        load_key_toml(&text).map_err(|e| usage(format!("in {}: {e}", path.display())))
    }

    /// `"the paper key"` or `"the key in FILE"`, for human output.
    fn describe(&self) -> String {
        match &self.key {
            Some(p) => format!("the key in {}", p.display()),
            None => "the paper key".into(),
        }
    }
}

/// Long help of `robosync chaos lyapunov`.
const LYAPUNOV_LONG: &str =
    "Lyapunov spectrum of the key's orbit, by QR re-orthonormalisation of the Jacobian \
products (modified Gram–Schmidt every step).\n\n\
The four exponents λ1 ≥ λ2 ≥ λ3 ≥ λ4 are in nats per iteration: along direction i a small \
difference between two orbits grows on average by the factor e^λi each step. One positive \
exponent means chaos; two or more mean hyperchaos (stretching in several independent \
directions), which is what the paper claims for its map. Their sum is the mean of ln|det J| \
along the orbit (the rate at which the map changes volumes); the command prints both as a \
check.";

/// Long help of `robosync chaos bifurcation`.
const BIFURCATION_LONG: &str =
    "Bifurcation diagram: for --steps values of one parameter evenly spaced over \
[--from, --to] (both ends included), the map is iterated from the key's initial state, the first \
--transient iterations are thrown away, and the next --samples values of the masked component \
(x_a1 by default) are plotted above the parameter value.\n\n\
How to read it: a few dots above a parameter value mean the orbit settles on a fixed point or a \
short cycle; a vertical smear means chaos (the keystream never repeats). Parameter values whose \
orbit leaves |x| ≤ 1e6 diverge: they are counted, listed and left empty in the figure. The \
other two parameters stay at the key's values; a dashed line marks the paper's value of the \
swept one.\n\n\
Writes OUT/bifurcation.png, OUT/bifurcation.svg and OUT/bifurcation.csv (one row per point: \
the parameter value, then the masked component).";

/// Long help of `robosync chaos keystream`.
const KEYSTREAM_LONG: &str =
    "The unscaled keystream s(k), k = 0 … COUNT−1: the masked component of the map's \
state after k iterations (s(0) is the initial value itself). Frame k of the leader is sent as \
x̃ = x + A·s(k) and recovered as x̂ = x̃ − A·s(k), so these numbers, times the key's amplitude A \
(paper 2000), are what hides the leader's state.\n\n\
Every value is printed in shortest round-trip form: parsing it gives back the exact f64, so \
two machines can compare keystreams bit for bit (the paper key's first 64 bit patterns are in \
docs/chaos.md).";

/// Long help of `robosync chaos sensitivity`.
const SENSITIVITY_LONG: &str =
    "Key sensitivity: the keystream of the key is compared with that of the same key \
with x_a1(0) moved up by one unit in the last place (for 1.0: 1.0000000000000002), the smallest \
possible change of a key.\n\n\
Printed: the first iteration at which the two keystreams differ in any bit, the first one after \
the change has gone through the map, and the first iteration at which they differ by more than \
a threshold: A·|Δs| > 1 mm (a follower with the wrong key is off by a millimetre), |Δs| > 1e-3 \
and |Δs| > 0.1 (the keystreams are unrelated). A horizon of a few dozen iterations means a \
nearly right key is as useless as a random one after a few dozen frames.";

/// `robosync chaos ...`.
#[derive(Subcommand, Debug)]
pub enum ChaosCommand {
    /// Lyapunov spectrum of the key's orbit: how fast nearby orbits separate.
    #[command(long_about = LYAPUNOV_LONG)]
    Lyapunov(LyapunovArgs),
    /// Bifurcation diagram: the masked component's long-run values while b, c or η sweeps a range.
    #[command(long_about = BIFURCATION_LONG)]
    Bifurcation(BifurcationArgs),
    /// The unscaled keystream s(0), s(1), … that masks the leader's frames.
    #[command(long_about = KEYSTREAM_LONG)]
    Keystream(KeystreamArgs),
    /// Key sensitivity: after how many iterations a 1-ulp change of x_a1(0) changes the keystream.
    #[command(long_about = SENSITIVITY_LONG)]
    Sensitivity(SensitivityArgs),
}

/// `robosync chaos`.
pub fn chaos(c: ChaosCommand) -> anyhow::Result<ExitCode> {
    with_usage_errors(|| match c {
        ChaosCommand::Lyapunov(a) => lyapunov(&a),
        ChaosCommand::Bifurcation(a) => bifurcation(&a),
        ChaosCommand::Keystream(a) => keystream(&a),
        ChaosCommand::Sensitivity(a) => sensitivity(&a),
    })
}

/// A finite f64 (clap reports the flag and exits with status 2 otherwise).
fn finite_f64(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

    use super::*;

    #[test]
    fn finite_f64_refuses_nan_and_infinity() {
        assert_eq!(finite_f64("-1.5"), Ok(-1.5));
        assert!(finite_f64("nan").is_err());
        assert!(finite_f64("inf").is_err());
        assert!(finite_f64("-infinity").is_err());
        assert!(finite_f64("one").is_err());
    }
}
