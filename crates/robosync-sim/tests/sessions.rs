//! Sessions in the simulator: the session modes run the real handshake per link, rekey at
//! `link.rekey_s` and restart robots' links at `link.restarts`, and none of that changes a
//! decoded state.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_scenario::Scenario;
use robosync_scenario::{Mode, RestartEvent};
use robosync_sim::run;

fn paper(cipher: Mode) -> Scenario {
    let mut s = Scenario::paper();
    s.link.cipher = cipher;
    s.duration_s = 30.0;
    s
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn session_modes_track_exactly_like_the_unauthenticated_ones() {
    let plain = run(&paper(Mode::None), |_, _| {}).unwrap();
    let chaos = run(&paper(Mode::Chaos), |_, _| {}).unwrap();
    for (cipher, base) in [(Mode::Session, &plain), (Mode::ChaosSession, &chaos)] {
        let out = run(&paper(cipher), |_, _| {}).unwrap();
        assert_eq!(out.metrics, base.metrics, "{cipher:?}");
        assert_eq!(out.link.handshakes, 1, "one handshake for the one link");
        assert_eq!(out.link.frames_accepted, base.link.frames_accepted);
        assert!(
            out.link.frames_refused.is_empty(),
            "{:?}",
            out.link.frames_refused
        );
    }
}

#[test]
fn restarts_and_rekeys_at_scenario_times_are_followed_without_a_lost_frame() {
    for cipher in [
        Mode::None,
        Mode::Chaos,
        Mode::Aead,
        Mode::ChaosAead,
        Mode::Session,
        Mode::ChaosSession,
    ] {
        let base = run(&paper(cipher), |_, _| {}).unwrap();
        let mut s = paper(cipher);
        s.link.rekey_s = 7.0;
        s.link.restarts = vec![
            RestartEvent {
                robot: "leader".into(),
                t_s: 11.0,
            },
            RestartEvent {
                robot: "follower".into(),
                t_s: 17.5,
            },
        ];
        s.validate().unwrap();
        let out = run(&s, |_, _| {}).unwrap();
        assert_eq!(out.link.link_restarts, 2, "{cipher:?}");
        if cipher.is_session() {
            // At start, rekeys at 7, 14, 21, 28 s, and a new session for each restart.
            assert_eq!(out.link.handshakes, 1 + 4 + 2, "{cipher:?}");
        } else {
            assert_eq!(out.link.handshakes, 0);
        }
        assert_eq!(
            out.link.frames_accepted, base.link.frames_accepted,
            "{cipher:?}"
        );
        assert_eq!(out.link.frames_accepted_twice, 0);
        assert!(
            out.link.frames_refused.is_empty(),
            "{cipher:?}: {:?}",
            out.link.frames_refused
        );
        assert_eq!(out.metrics, base.metrics, "{cipher:?}");
        for (a, b) in out.timeseries.robots.iter().zip(&base.timeseries.robots) {
            assert_eq!(bits(&a.x_m), bits(&b.x_m));
        }
    }
}

#[test]
fn bad_restart_fields_are_named() {
    let mut s = paper(Mode::Session);
    s.link.restarts = vec![RestartEvent {
        robot: "nobody".into(),
        t_s: -1.0,
    }];
    s.link.rekey_s = 0.0;
    let e = s.validate().unwrap_err().to_string();
    for field in [
        "link.restarts[0].robot",
        "link.restarts[0].t_s",
        "link.rekey_s",
    ] {
        assert!(e.contains(field), "{e}");
    }
}
