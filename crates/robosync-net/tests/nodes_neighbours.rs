//! Neighbour poses between nodes on the in-memory bus, on a lockstep clock (simulated time:
//! the same records on any machine): every node hears every other
//! one in each link mode, sending each pose once, a pose link never opens a state link's frames, and a follower whose
//! near neighbour falls silent stops (the leader, which yields to nobody, does not).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use robosync_link::{LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Sender};
use robosync_net::{pose_domain, NodeConfig, NodeRecord};
use robosync_scenario::{Mode, Scenario};

const SCALE: f64 = 10.0;

fn config(robot: usize, origin: u64, duration_s: f64) -> NodeConfig {
    common::psk_config(robot, SCALE, origin, duration_s)
}

/// Runs the nodes of `robots` (the others never start) with `config_of`.
fn run_some(
    s: &Scenario,
    robots: &[usize],
    config_of: impl Fn(usize, u64) -> NodeConfig + Sync,
) -> Vec<NodeRecord> {
    common::run_on_bus(s, robots, 200_000_000, config_of)
}

#[test]
fn every_node_hears_every_other_one_in_each_mode() {
    for cipher in [
        Mode::None,
        Mode::Chaos,
        Mode::Aead,
        Mode::ChaosAead,
        Mode::Session,
        Mode::ChaosSession,
    ] {
        let s = common::safe_three_robots(cipher);
        let keys = common::keys(&s, "test");
        let recs = run_some(&s, &[0, 1, 2], |i, origin| {
            common::mode_config(cipher, i, SCALE, origin, 3.0, &keys)
        });
        for r in &recs {
            let st = &r.stats;
            // 3 s at 50 Hz, once (on its cell's key), heard by each of the two others.
            assert!(
                (140..=151).contains(&st.pose_frames_sent),
                "{cipher:?} {}: {st:?}",
                r.id
            );
            assert!(st.pose_frames_accepted > 250, "{cipher:?} {}: {st:?}", r.id);
            assert_eq!(st.pose_frames_refused, 0, "{cipher:?} {}: {st:?}", r.id);
            // On the simulated clock no pose ever goes stale.
            assert_eq!(st.blind_steps, 0, "{cipher:?} {}: {st:?}", r.id);
            assert_eq!(st.stale_neighbour_drops, 0, "{cipher:?} {}: {st:?}", r.id);
            assert_eq!(st.missed_deadlines, 0, "{cipher:?} {}: {st:?}", r.id);
        }
    }
}

#[test]
fn a_pose_frame_never_opens_on_the_state_link_of_the_same_pair() {
    let psk = PresharedKey::from_bytes([9; 32]);
    let state = LeaderState {
        position: [1.0, 2.0],
        velocity: [0.0, 0.0],
        acceleration: None,
    };
    let link = |fleet: &str| LinkConfig::new(NodeId(0), NodeId(1)).in_fleet(fleet);
    let secret = LinkSecret::Aead(psk);
    let mut pose_tx = Sender::new(link(&pose_domain("test")), &secret).unwrap();
    let mut state_rx = Receiver::new(link("test"), &secret).unwrap();
    let mut pose_rx = Receiver::new(link(&pose_domain("test")), &secret).unwrap();
    let frame = pose_tx.seal(&state, 1).unwrap();
    assert!(state_rx.open(&frame).is_err());
    assert_eq!(pose_rx.open(&frame).unwrap().state.position, [1.0, 2.0]);
}

#[test]
fn a_follower_stops_when_a_neighbour_within_the_sensing_radius_falls_silent() {
    // The leader and the first follower run; the second follower never starts: the pose the
    // others hold of it is its initial one (sent at t = 0), stale after link.timeout_s.
    let mut s = common::safe_three_robots(Mode::Aead);
    let timeout = s.link.timeout_s;
    let duration = 3.0;
    let recs = run_some(&s, &[0, 1], |i, o| config(i, o, duration));
    let (leader, rec) = (&recs[0].stats, &recs[1]);
    let st = &rec.stats;
    // The silent follower starts 0.78 m from the first one (within the 1 m sensing radius).
    assert_eq!(st.stale_neighbour_drops, 1, "{st:?}");
    let steps_after = ((duration - timeout) / s.step_s).round() as u64;
    assert!(st.blind_steps + 2 >= steps_after, "{st:?}");
    let xs = &rec.series.robot.x_m;
    let t = &rec.series.t_s;
    let at = |time: f64| t.iter().position(|&x| x >= time).unwrap();
    assert!(
        xs[at(timeout)] != xs[0],
        "the follower drives before the pose goes stale"
    );
    assert_eq!(
        xs[at(timeout + 0.1)],
        *xs.last().unwrap(),
        "then it stands still"
    );
    // The leader yields to nobody: it drops the stale pose but never stops for it.
    assert_eq!(leader.stale_neighbour_drops, 1, "{leader:?}");
    assert_eq!(leader.blind_steps, 0, "{leader:?}");

    // Far away (beyond the sensing radius), a silent follower does not stop it.
    s.robots[2].x_m += 5.0;
    let st = &run_some(&s, &[0, 1], |i, o| config(i, o, duration))[1].stats;
    assert_eq!(st.stale_neighbour_drops, 1, "{st:?}");
    assert_eq!(st.blind_steps, 0, "{st:?}");

    // With the filter off nothing stops.
    let mut s = common::safe_three_robots(Mode::Aead);
    s.safety.as_mut().unwrap().filter = false;
    let st = &run_some(&s, &[0, 1], |i, o| config(i, o, duration))[1].stats;
    assert_eq!(st.blind_steps, 0, "{st:?}");
    assert_eq!(st.filter_interventions, 0, "{st:?}");
}

#[test]
fn three_safe_nodes_give_the_same_records_on_every_run_in_a_session_mode_and_a_preshared_one() {
    for cipher in [Mode::ChaosSession, Mode::Aead] {
        let s = common::safe_three_robots(cipher);
        let keys = common::keys(&s, "test");
        let run = || {
            run_some(&s, &[0, 1, 2], |i, origin| {
                common::mode_config(cipher, i, SCALE, origin, 1.5, &keys)
            })
        };
        let first = run();
        common::assert_same_records(&first, &run());
        for r in &first {
            eprintln!("{cipher:?} {}: {:?}", r.id, r.stats);
            assert_eq!(r.stats.missed_deadlines, 0, "{}", r.id);
        }
    }
}
