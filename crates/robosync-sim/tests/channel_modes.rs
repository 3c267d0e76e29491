//! Every channel mode in the loop, over an ideal and over a hostile channel.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_records::RunOutput;
use robosync_scenario::{resolve, Source};
use robosync_sim::run;

const MODES: [&str; 4] = ["none", "chaos", "aead", "chaos+aead"];

fn run_with(sets: &[String]) -> RunOutput {
    let s = resolve(&Source::Preset("paper".into()), sets).unwrap();
    run(&s, |_, _| {}).unwrap()
}

fn follower(out: &RunOutput) -> robosync_records::metrics::ErrorMetrics {
    out.metrics
        .iter()
        .find(|m| m.id == "follower")
        .unwrap()
        .errors
}

#[test]
fn every_mode_gives_the_metrics_of_the_unmasked_run() {
    let reference = run_with(&["link.cipher=none".into()]);
    for mode in MODES {
        let out = run_with(&[format!("link.cipher=\"{mode}\"")]);
        for (a, b) in out.metrics.iter().zip(&reference.metrics) {
            assert!(
                (a.errors.error_rms_m - b.errors.error_rms_m).abs() < 1e-9,
                "{mode}"
            );
            assert!(
                (a.errors.error_max_after_settle_m.unwrap()
                    - b.errors.error_max_after_settle_m.unwrap())
                .abs()
                    < 1e-9,
                "{mode}"
            );
        }
        assert_eq!(out.link.frames_sent, 2500, "{mode}");
        assert_eq!(out.link.frames_accepted, 2500, "{mode}");
        assert!(
            out.link.frames_refused.is_empty(),
            "{mode}: {:?}",
            out.link.frames_refused
        );
        assert!(out.link.max_decryption_error < 1e-9, "{mode}");
    }
}

#[test]
fn a_hostile_channel_never_gets_a_frame_accepted_twice_or_decrypted_wrongly() {
    let plain_follower = follower(&run_with(&["link.cipher=none".into()]));
    for mode in MODES {
        let out = run_with(&[
            format!("link.cipher=\"{mode}\""),
            "follower.mode=feedforward".into(),
            "channel.seed=7".into(),
            "channel.loss_probability=0.3".into(),
            "channel.duplicate_probability=0.05".into(),
            "channel.reorder_probability=0.1".into(),
            "channel.reorder_delay_s=0.05".into(),
            "channel.fixed_delay_s=0.005".into(),
            "channel.jitter_s=0.01".into(),
        ]);
        let l = &out.link;
        assert_eq!(l.frames_accepted_twice, 0, "{mode}");
        assert!(l.frames_lost > 600 && l.frames_lost < 900, "{mode}: {l:?}");
        assert!(l.frames_duplicated > 50, "{mode}: {l:?}");
        let replays = l.frames_refused.get("replay").copied().unwrap_or(0);
        // Every mode's receiver keeps a replay window (a plain one too: it counts, it does not
        // authenticate), so each duplicate that arrives is refused.
        assert!(replays > 40, "{mode}: {l:?}");
        assert_eq!(
            l.frames_delivered,
            l.frames_accepted + l.frames_refused.values().sum::<u64>()
        );
        assert!(l.max_decryption_error < 1e-9, "{mode}: {l:?}");
        let f = follower(&out);
        assert!(
            f.error_max_after_settle_m.unwrap() < 0.03,
            "{mode}: follower {f:?}"
        );
        assert!(
            f.error_final_m < 0.02,
            "{mode}: follower {f:?} vs ideal {plain_follower:?}"
        );
    }
}

#[test]
fn a_link_can_have_its_own_mode() {
    let out = run_with(&[
        "link.cipher=none".into(),
        "link.overrides=[{ from = \"leader\", to = \"follower\", cipher = \"aead\" }]".into(),
    ]);
    assert_eq!(out.link.frames_accepted, 2500);
    let bad = resolve(
        &Source::Preset("paper".into()),
        &["link.overrides=[{ from = \"leader\", to = \"ghost\", cipher = \"aead\" }]".into()],
    )
    .unwrap_err()
    .to_string();
    assert!(
        bad.contains("link.overrides[0].to") && bad.contains("ghost"),
        "{bad}"
    );
}

#[test]
fn channel_parameters_out_of_range_are_refused() {
    let e = resolve(
        &Source::Preset("paper".into()),
        &["channel.loss_probability=1.5".into()],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("channel.loss_probability") && e.contains("1.5"),
        "{e}"
    );
}
