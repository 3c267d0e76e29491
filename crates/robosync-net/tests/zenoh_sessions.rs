//! The session mode over real Zenoh sessions on loopback: a leader process that stops and
//! starts again (a new Zenoh session on the same endpoint, a new responder with the same
//! key pair) gets a new handshake from the follower, which commands zero velocity while the
//! leader is away and accepts no frame twice.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::free_port;
use robosync_link::identity::{Roster, StaticKeypair};
use robosync_net::{run_node, unix_ns, NodeConfig, ZenohOptions, ZenohTransport};
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// Simulated seconds per wall second: slow enough for Zenoh to reconnect within the run.
const SCALE: f64 = 2.0;

fn config(
    robot: usize,
    origin: u64,
    duration_s: f64,
    kps: &[StaticKeypair],
    roster: &Roster,
) -> NodeConfig {
    common::session_config(robot, "zs", SCALE, origin, duration_s, kps, roster)
}

#[test]
fn a_restarted_leader_process_over_zenoh_gets_a_new_session() {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::Session;
    let (kps, roster) = common::keys(&s, "zs");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let listen = ZenohOptions {
        listen: vec![ep.clone()],
        ..Default::default()
    };
    let follower_net = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep.clone()],
        ..Default::default()
    })
    .unwrap();
    let never = AtomicBool::new(false);
    let origin = unix_ns() + 500_000_000;
    let (first, second, follower) = std::thread::scope(|scope| {
        let f = scope.spawn(|| {
            run_node(
                &s,
                &config(1, origin, 16.0, &kps, &roster),
                &follower_net,
                &never,
                |_| {},
            )
            .unwrap()
        });
        let net = ZenohTransport::open(&listen).unwrap();
        let first = run_node(
            &s,
            &config(0, origin, 4.0, &kps, &roster),
            &net,
            &never,
            |_| {},
        )
        .unwrap();
        net.close().unwrap();
        // The process is gone for a while; a new one listens on the same endpoint.
        std::thread::sleep(Duration::from_millis(500));
        let net = ZenohTransport::open(&listen).unwrap();
        let second = run_node(
            &s,
            &config(0, origin, 16.0, &kps, &roster),
            &net,
            &never,
            |_| {},
        )
        .unwrap();
        net.close().unwrap();
        (first, second, f.join().unwrap())
    });
    let _ = follower_net.close();
    let fs = &follower.stats;
    println!(
        "first leader {:?}\nsecond leader {:?}\nfollower {fs:?}",
        first.stats, second.stats
    );
    assert_eq!(first.stats.handshakes_completed, 1, "{:?}", first.stats);
    assert_eq!(second.stats.handshakes_completed, 1, "{:?}", second.stats);
    assert_eq!(fs.handshakes_completed, 2, "{fs:?}");
    assert_eq!(fs.frames_accepted_twice, 0, "{fs:?}");
    assert!(fs.timeouts >= 1, "{fs:?}");
    // The gap: the old session's last frame, the new session's first.
    let times: Vec<f64> = follower.latency.recent.iter().map(|l| l.t_s).collect();
    let (i, gap) = times
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i, w[1] - w[0]))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    let (last_old, first_new) = (times[i], times[i + 1]);
    assert!(gap > 0.5, "no silence in the frames: largest gap {gap} s");
    // Once the link timed out (0.5 s after the old session's last frame, plus a step to see
    // it) until the new session's first frame, the follower stood still.
    let still: Vec<usize> = (0..follower.series.t_s.len())
        .filter(|&k| {
            let t = follower.series.t_s[k];
            t > last_old + s.link.timeout_s + 0.05 && t < first_new
        })
        .collect();
    assert!(!still.is_empty(), "{last_old} -> {first_new}");
    for k in still {
        assert!(
            follower.series.stopped[k],
            "moved at {} s",
            follower.series.t_s[k]
        );
        assert_eq!(follower.series.robot.nu_mps[k], 0.0);
        assert_eq!(follower.series.robot.omega_radps[k], 0.0);
    }
    // Frames of the second session arrived and the follower tracks again at the end.
    let after = times.iter().filter(|&&t| t >= first_new).count();
    assert!(after > 100, "{after} frames after the restart");
    assert!(!follower.series.stopped.last().unwrap());
    let back = first_new - last_old;
    println!(
        "the follower accepted the new leader's first frame {back:.2} s (simulated) after the old one's last, {after} frames of the new session"
    );
}
