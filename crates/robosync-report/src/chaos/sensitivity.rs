//! Key sensitivity: how soon a 1-ulp change of the key's initial condition shows in the
//! keystream.

use robosync_chaos::{key_sensitivity, ChaosKey, KEY_SENSITIVITY_MAX_ITERATIONS};
use serde_json::json;
use std::fmt::Write as _;

/// The thresholds reported, with what each means.
fn sensitivity_thresholds(key: &ChaosKey) -> [(f64, String); 3] {
    [
        (
            1e-3 / key.amplitude.abs(),
            format!("A·|Δs| > 1 mm (|Δs| > 1e-3 m / A, A = {})", key.amplitude),
        ),
        (1e-3, "|Δs| > 1e-3".into()),
        (0.1, "|Δs| > 0.1: the keystreams are unrelated".into()),
    ]
}

/// The `--json` document of `robosync chaos sensitivity`.
pub fn sensitivity_json(key: &ChaosKey) -> serde_json::Value {
    let max = KEY_SENSITIVITY_MAX_ITERATIONS;
    let moved = key.with_xa1_ulps_up(1);
    let results: Vec<_> = sensitivity_thresholds(key)
        .into_iter()
        .map(|(threshold, meaning)| (threshold, meaning, key_sensitivity(key, threshold, max)))
        .collect();
    let horizons: Vec<serde_json::Value> = results
        .iter()
        .map(|(threshold, meaning, r)| {
            json!({ "threshold": threshold, "iteration": r.horizon, "meaning": meaning })
        })
        .collect();
    // The bit differences do not depend on the threshold.
    let first = results[0].2;
    json!({
        "perturbation": "x_a1(0) moved up by 1 ulp",
        "x_a1_0": key.initial.0[0],
        "x_a1_0_perturbed": moved.initial.0[0],
        "first_bit_difference": first.first_bit_difference,
        "first_propagated_difference": first.first_propagated_difference,
        "horizons": horizons,
        "max_iterations": max,
    })
}

/// The text report of [`sensitivity_json`]'s document `doc` for `key`, named `key_name`
/// (`"the paper key"`).
pub fn sensitivity_human(key: &ChaosKey, key_name: &str, doc: &serde_json::Value) -> String {
    let at = |v: &serde_json::Value| match v.as_u64() {
        Some(k) => format!("iteration {k}"),
        None => format!("not within {KEY_SENSITIVITY_MAX_ITERATIONS} iterations"),
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "key sensitivity of {}: x_a1(0) = {:?} against {:?} (one ulp up)",
        key_name,
        key.initial.0[0],
        key.with_xa1_ulps_up(1).initial.0[0]
    );
    let _ = writeln!(
        s,
        "  first bit difference of s:                    {}",
        at(&doc["first_bit_difference"])
    );
    let _ = writeln!(
        s,
        "  first difference after going through the map: {}",
        at(&doc["first_propagated_difference"])
    );
    if let Some(hs) = doc["horizons"].as_array() {
        for h in hs {
            let _ = writeln!(
                s,
                "  {:<45} {}",
                format!("{}:", h["meaning"].as_str().unwrap_or("")),
                at(&h["iteration"])
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

    use super::*;

    #[test]
    fn sensitivity_matches_the_documented_horizons() {
        let j = sensitivity_json(&ChaosKey::paper());
        assert_eq!(j["first_bit_difference"], 0);
        assert_eq!(j["first_propagated_difference"], 2);
        let its: Vec<u64> = j["horizons"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["iteration"].as_u64().unwrap())
            .collect();
        assert_eq!(its, [39, 58, 67]); // docs/chaos.md
    }
}
