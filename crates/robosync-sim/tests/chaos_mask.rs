//! The paper's chaotic mask in the loop: transparent with the right key, useless with a wrong one.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_records::RunOutput;
use robosync_scenario::{resolve, Source};
use robosync_sim::run;

fn run_with(sets: &[&str]) -> RunOutput {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let s = resolve(&Source::Preset("paper".into()), &sets).unwrap();
    run(&s, |_, _| {}).unwrap()
}

fn assert_same_metrics(a: &RunOutput, b: &RunOutput, tol: f64) {
    for (x, y) in a.metrics.iter().zip(&b.metrics) {
        let (ex, ey) = (x.errors, y.errors);
        for (p, q) in [
            (ex.error_rms_m, ey.error_rms_m),
            (ex.error_max_m, ey.error_max_m),
            (ex.error_final_m, ey.error_final_m),
            (
                ex.error_max_after_settle_m.unwrap(),
                ey.error_max_after_settle_m.unwrap(),
            ),
        ] {
            assert!((p - q).abs() <= tol, "{}: {p} vs {q}", x.id);
        }
    }
}

#[test]
fn masked_run_equals_the_unmasked_run_in_both_modes_and_variants() {
    for mode in ["paper", "feedforward"] {
        let m = format!("follower.mode={mode}");
        let plain = run_with(&[&m, "link.cipher=none"]);
        for variant in ["per_sample", "per_value"] {
            let v = format!("link.masking={variant}");
            let masked = run_with(&[&m, &v]);
            assert_same_metrics(&plain, &masked, 1e-9);
            // |x̂ − x| is a rounding of A·s(k) ≈ 2000: a few ulps of 2000.
            assert!(
                masked.link.max_decryption_error < 1e-9,
                "{mode}/{variant}: {:?}",
                masked.link
            );
            assert!(
                masked.link.max_decryption_error > 0.0,
                "the mask is really applied"
            );
            assert!(masked.link.frames_refused.is_empty());
        }
    }
}

#[test]
fn the_wire_carries_the_masked_value_and_a_wrong_key_recovers_garbage() {
    let out = run_with(&["duration_s=20", "metrics.settle_s=5"]);
    let c = &out.cipher_trace;
    assert_eq!(c.t_s.len(), 1000, "one entry per frame");
    let frame = 500;
    assert!((c.decrypted_x_m[frame] - c.plain_x_m[frame]).abs() < 1e-9);
    assert!(
        (c.encrypted_x_m[frame] - c.plain_x_m[frame]).abs() > 1.0,
        "masked on the wire"
    );
    // A key off by 1e-6 in x_a1(0) agrees for the first frames, then is off by metres.
    assert!((c.wrong_key_x_m[1] - c.plain_x_m[1]).abs() < 1e-3);
    let late_off = c.wrong_key_x_m[200..]
        .iter()
        .zip(&c.plain_x_m[200..])
        .filter(|(w, p)| (*w - *p).abs() > 1.0)
        .count();
    assert!(
        late_off > 700,
        "{late_off} of 800 late frames off by more than 1 m"
    );
}

#[test]
fn a_follower_with_a_wrong_key_controls_with_garbage() {
    let out = run_with(&[
        "duration_s=10",
        "metrics.settle_s=5",
        "robots.1.wrong_key_relative=1e-9",
    ]);
    assert!(out.link.max_wrong_key_error > 100.0, "{:?}", out.link);
    assert_eq!(out.link.max_decryption_error, 0.0, "no right-key receiver");
    let f = out.metrics.iter().find(|m| m.id == "follower").unwrap();
    assert!(
        f.errors.error_max_after_settle_m.unwrap() > 1.0,
        "{:?}",
        f.errors
    );
    let l = out.metrics.iter().find(|m| m.id == "leader").unwrap();
    assert!(l.errors.error_max_after_settle_m.unwrap() < 1e-3);
}
