//! The lab's verdicts on the paper preset, asserted: the report that `robosync attack report`
//! prints, computed once and checked row by row.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use std::sync::OnceLock;

use robosync_attack::{run_report, Cell, LabConfig, Report, Selection};
use robosync_link::Mode;

const AUTHENTICATED: [Mode; 4] = [
    Mode::Aead,
    Mode::ChaosAead,
    Mode::Session,
    Mode::ChaosSession,
];
const SESSIONS: [Mode; 2] = [Mode::Session, Mode::ChaosSession];

fn report() -> &'static Report {
    static R: OnceLock<Report> = OnceLock::new();
    R.get_or_init(|| {
        run_report(
            LabConfig::paper(),
            &Selection {
                skip_unknown_params: false,
            },
        )
        .unwrap()
    })
}

fn cell(row: &str, mode: Mode) -> &'static Cell {
    report()
        .row(row)
        .unwrap_or_else(|| panic!("row {row}"))
        .cell(mode)
        .unwrap()
}

fn fig(row: &str, mode: Mode, name: &str) -> f64 {
    *cell(row, mode)
        .figures
        .get(name)
        .unwrap_or_else(|| panic!("{row}/{mode}: no figure {name}"))
}

#[test]
fn known_plaintext_recovers_the_chaos_state_and_fails_against_aead() {
    let c = cell("kpa_known_params", Mode::Chaos);
    assert!(c.attacker_succeeds, "{}", c.summary);
    assert!(fig("kpa_known_params", Mode::Chaos, "frames_known") <= 10.0);
    assert!(fig("kpa_known_params", Mode::Chaos, "max_error_m") < 1e-9);
    assert!(fig("kpa_known_params", Mode::Chaos, "later_frames") >= 2400.0);
    for m in AUTHENTICATED {
        let c = cell("kpa_known_params", m);
        assert!(!c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig("kpa_known_params", m, "later_frames_decrypted"), 0.0);
    }
    // b, c, η unknown: found (or an equivalent set) and every later frame decrypted.
    let u = cell("kpa_unknown_params", Mode::Chaos);
    assert!(u.attacker_succeeds, "{}", u.summary);
    assert!(!cell("kpa_unknown_params", Mode::Aead).attacker_succeeds);
}

#[test]
fn forged_and_replayed_frames_are_accepted_by_plain_and_chaos_and_refused_by_authenticated_modes() {
    let n = report().active_frames as f64;
    assert_eq!(n, 500.0);
    for row in ["forge", "forge_guessed_key", "replay"] {
        for m in [Mode::None, Mode::Chaos] {
            assert_eq!(fig(row, m, "sent"), n);
            assert_eq!(fig(row, m, "accepted"), n, "{row}/{m}");
            assert!(cell(row, m).attacker_succeeds);
        }
        for m in AUTHENTICATED {
            assert_eq!(fig(row, m, "sent"), n);
            assert_eq!(fig(row, m, "accepted"), 0.0, "{row}/{m}: 0 of {n}");
            assert!(!cell(row, m).attacker_succeeds);
        }
    }
    // With the recovered keystream the chaos follower reads exactly the forged position.
    assert!(fig("forge", Mode::Chaos, "max_error_m") < 1e-9);
    // Verbatim replays are refused by every authenticated mode's replay window; an
    // unauthenticated stream that refuses REJOIN_AFTER_REFUSALS frames in a row starts over
    // (so that no forgery locks it out), and then takes the rest of the recording.
    let rejoin = f64::from(robosync_link::REJOIN_AFTER_REFUSALS);
    for m in [Mode::None, Mode::Chaos] {
        assert_eq!(fig("replay_verbatim", m, "accepted"), n - rejoin, "{m}");
        assert!(cell("replay_verbatim", m).attacker_succeeds);
    }
    for m in AUTHENTICATED {
        assert_eq!(fig("replay_verbatim", m, "accepted"), 0.0, "{m}");
    }
    // …but a follower that restarts with an empty receiver accepts them in every mode with
    // a pre-shared key, and refuses them in the session modes (a new handshake, a new
    // session: verbatim and re-labelled copies alike).
    for m in [Mode::None, Mode::Chaos, Mode::Aead, Mode::ChaosAead] {
        assert_eq!(fig("replay_restarted_follower", m, "accepted"), n, "{m}");
        assert!(cell("replay_restarted_follower", m).attacker_succeeds);
    }
    for m in SESSIONS {
        let c = cell("replay_restarted_follower", m);
        assert!(!c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig("replay_restarted_follower", m, "sent"), 2.0 * n);
        assert_eq!(fig("replay_restarted_follower", m, "accepted"), 0.0);
        assert_eq!(fig("replay_restarted_follower", m, "live_accepted"), 1.0);
    }
}

#[test]
fn a_tampered_chaos_frame_steers_the_follower_and_an_aead_one_does_not() {
    for m in [Mode::None, Mode::Chaos] {
        assert!(cell("malleability", m).attacker_succeeds);
        let delta = fig("malleability", m, "delta_m");
        assert!(fig("malleability", m, "offset_error_from_delta_m") < 0.2 * delta);
    }
    for m in AUTHENTICATED {
        assert!(!cell("malleability", m).attacker_succeeds);
        assert_eq!(fig("malleability", m, "tampered_accepted"), 0.0);
        assert!(fig("malleability", m, "mean_offset_m") < 0.05);
    }
}

#[test]
fn passive_verdicts_filtering_differences_and_key_space() {
    assert!(!cell("filter_a2000", Mode::Chaos).attacker_succeeds);
    assert!(fig("filter_a2000", Mode::Chaos, "rmse_best_m") > 1.0);
    assert!(cell("filter_a1", Mode::Chaos).attacker_succeeds);
    assert!(fig("filter_a1", Mode::Chaos, "rmse_best_m") < 0.2);
    assert!(fig("differential", Mode::Chaos, "max_error_m") < 1e-9);
    assert!(fig("differential", Mode::Chaos, "max_error_per_value_m") > 1.0);
    assert!(!cell("differential", Mode::Aead).attacker_succeeds);
    assert_eq!(
        fig("key_space", Mode::Chaos, "distinct_keystreams"),
        fig("key_space", Mode::Chaos, "neighbours")
    );
    assert!(fig("key_space", Mode::Chaos, "effective_bits") < 32.0);
    assert_eq!(fig("key_space", Mode::Aead, "distinct_ciphertexts"), 256.0);
    assert_eq!(
        fig("key_space", Mode::Session, "distinct_ciphertexts"),
        256.0
    );
    for m in AUTHENTICATED {
        assert!(!cell("filter_a1", m).attacker_succeeds, "{m}");
        assert!(!cell("differential", m).attacker_succeeds, "{m}");
        assert!(!cell("key_space", m).attacker_succeeds, "{m}");
    }
}

#[test]
fn a_far_ahead_frame_cuts_off_unauthenticated_followers_for_a_bounded_time_only() {
    let jump = fig("dos_far_ahead", Mode::Chaos, "jump_frames");
    assert_eq!(jump, robosync_link::DEFAULT_MAX_SEQUENCE_JUMP as f64);
    // At the seek budget: iterated, accepted, and the leader's frames are refused until the
    // stream starts over after REJOIN_AFTER_REFUSALS refusals in a row.
    assert_eq!(fig("dos_far_ahead", Mode::Chaos, "map_iterations"), jump);
    let lost = f64::from(robosync_link::REJOIN_AFTER_REFUSALS);
    for m in [Mode::None, Mode::Chaos] {
        assert!(cell("dos_far_ahead", m).attacker_succeeds);
        assert_eq!(
            fig("dos_far_ahead", m, "legit_accepted"),
            fig("dos_far_ahead", m, "legit_after") - lost,
            "{m}"
        );
    }
    // Beyond the budget a chaos receiver refuses the frame without iterating; plain has no
    // keystream to bound.
    assert_eq!(
        fig("dos_far_ahead", Mode::Chaos, "beyond_budget_accepted"),
        0.0
    );
    assert_eq!(
        fig("dos_far_ahead", Mode::None, "beyond_budget_accepted"),
        1.0
    );
    for m in AUTHENTICATED {
        assert!(!cell("dos_far_ahead", m).attacker_succeeds);
        assert_eq!(fig("dos_far_ahead", m, "map_iterations"), 0.0);
        assert_eq!(
            fig("dos_far_ahead", m, "legit_accepted"),
            fig("dos_far_ahead", m, "legit_after")
        );
    }
}

#[test]
fn the_markdown_table_has_a_row_per_attack_and_a_column_per_mode() {
    let r = report();
    let md = r.markdown();
    let table_rows = md.lines().filter(|l| l.starts_with("| ")).count();
    assert_eq!(table_rows, r.rows.len() + 1);
    for row in &r.rows {
        assert_eq!(row.cells.len(), 6, "{}", row.id);
        assert!(md.contains(&row.attack));
    }
    let json = serde_json::to_value(r).unwrap();
    assert_eq!(json["rows"].as_array().unwrap().len(), r.rows.len());
    // Cells hold a Mode; the JSON names it as the CLI does (CI reads these names).
    let names: Vec<&str> = json["rows"][0]["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["mode"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "none",
            "chaos",
            "aead",
            "chaos+aead",
            "session",
            "chaos+session"
        ]
    );
}

#[test]
fn known_plaintext_also_recovers_the_state_under_per_value_masking() {
    use robosync_attack::attacks::{kpa_known_params, Bench};
    let mut cfg = LabConfig::paper();
    cfg.masking = robosync_chaos::MaskVariant::PerValue;
    let bench = Bench::new(cfg).unwrap();
    let chaos = &bench.captures[1];
    assert_eq!(chaos.mode, Mode::Chaos);
    let o = kpa_known_params(&bench.cfg, chaos, &bench.truth);
    assert!(o.succeeded(), "{:?}", o.decryption);
    assert!(o.frames_known <= 10);
    let aead = &bench.captures[2];
    assert!(!kpa_known_params(&bench.cfg, aead, &bench.truth).succeeded());
}

#[test]
fn two_leader_starts_with_the_same_clock_never_repeat_a_key_and_nonce() {
    let n = report().active_frames as f64;
    let row = "nonce_reuse_two_starts";
    assert!(!cell(row, Mode::None).applicable);
    // The paper's mask is the same in every start by design.
    assert!(!cell(row, Mode::Chaos).applicable);
    assert_eq!(fig(row, Mode::Chaos, "mask_repeats"), n);
    for m in AUTHENTICATED {
        let c = cell(row, m);
        assert!(c.applicable && !c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig(row, m, "frames"), n);
        assert_eq!(fig(row, m, "key_nonce_repeats"), 0.0, "{m}");
        assert_eq!(fig(row, m, "streams_differ"), 1.0, "{m}");
    }
}

#[test]
fn another_fleets_frames_are_refused_by_the_authenticated_modes_only() {
    let row = "other_fleet";
    for m in [Mode::None, Mode::Chaos] {
        assert!(cell(row, m).attacker_succeeds, "{m}");
        assert_eq!(fig(row, m, "accepted"), fig(row, m, "sent"), "{m}");
    }
    for m in AUTHENTICATED {
        let c = cell(row, m);
        assert!(!c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig(row, m, "accepted"), 0.0, "{m}");
        assert_eq!(fig(row, m, "own_leader_accepted_after"), 1.0, "{m}");
    }
    for m in SESSIONS {
        assert_eq!(fig(row, m, "handshakes_established"), 0.0, "{m}");
    }
}

#[test]
fn a_stolen_follower_forges_the_leader_with_a_psk_and_not_in_a_session() {
    let n = report().active_frames as f64;
    let row = "compromised_follower";
    for m in [Mode::None, Mode::Chaos, Mode::Aead, Mode::ChaosAead] {
        let c = cell(row, m);
        assert!(c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig(row, m, "accepted"), n, "{m}: N of N");
    }
    for m in SESSIONS {
        let c = cell(row, m);
        assert!(!c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig(row, m, "sent"), 2.0 * n);
        assert_eq!(fig(row, m, "accepted"), 0.0, "{m}");
        assert_eq!(fig(row, m, "fake_handshakes_established"), 0.0, "{m}");
    }
}

#[test]
fn a_recorded_handshake_makes_no_session() {
    let row = "handshake_replay";
    for m in [Mode::None, Mode::Chaos, Mode::Aead, Mode::ChaosAead] {
        assert!(!cell(row, m).applicable, "{m}");
    }
    for m in SESSIONS {
        let c = cell(row, m);
        assert!(c.applicable && !c.attacker_succeeds, "{m}: {}", c.summary);
        assert_eq!(fig(row, m, "sessions_established"), 0.0);
        // Message 1 is replayed twice to each of the two leaders.
        assert_eq!(fig(row, m, "stale_challenge"), 4.0, "{m}");
    }
}
