//! Recovery in half a second, in the session mode on the lockstep clock (real time, so every
//! timer runs as on a robot): a leader that stops at t = 4 s and starts again 2 s later, and a
//! follower that does the same. Every follower commands zero within `link.timeout_s` + 0.2 s
//! of losing its leader, commands zero until it tracks again, tracks again within 0.5 s of the
//! restart (the restarted leader announces itself, so nobody waits out a backoff), and never
//! accepts a frame twice. Deterministic: the same figures on any machine.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::{on_lockstep, Job, T0_NS};
use robosync_net::{run_node_with, Clock, LockstepClock, MemoryBus, NodeConfig, NodeRecord};
use robosync_scenario::{Mode, Scenario};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const KILL_S: f64 = 4.0;
const RESTART_S: f64 = 6.0;
const END_S: f64 = 8.0;

fn scenario(followers: usize) -> Scenario {
    let mut s = Scenario::paper();
    for n in 2..=followers {
        let mut f = s.robots[1].clone();
        f.id = format!("follower{n}");
        f.x_m = 0.1 * n as f64;
        f.y_m = -0.1 * n as f64;
        s.robots.push(f);
    }
    s.link.cipher = Mode::Session;
    s
}

/// What a follower's record says about one outage: when it first commanded zero after
/// `lost_s`, whether it commanded zero on every row from then until it tracked again, and
/// the first instants after `back_s` of an accepted frame and of a moving row.
struct Outage {
    zero_at_s: f64,
    zero_throughout: bool,
    frame_at_s: f64,
    moving_at_s: f64,
}

fn outage(f: &NodeRecord, lost_s: f64, back_s: f64) -> Outage {
    let s = &f.series;
    let rows = || s.t_s.iter().copied().enumerate();
    let zero_at = rows()
        .find(|&(i, t)| t > lost_s && s.stopped[i])
        .map(|(i, _)| i)
        .unwrap();
    let moving_at = rows()
        .find(|&(i, t)| t > back_s && !s.stopped[i])
        .map(|(i, _)| i)
        .unwrap();
    let zero_throughout = (zero_at..moving_at)
        .all(|i| s.stopped[i] && s.robot.nu_mps[i] == 0.0 && s.robot.omega_radps[i] == 0.0);
    let frame_at_s = f
        .latency
        .recent
        .iter()
        .map(|l| l.t_s)
        .find(|&t| t > back_s)
        .unwrap();
    Outage {
        zero_at_s: s.t_s[zero_at],
        zero_throughout,
        frame_at_s,
        moving_at_s: s.t_s[moving_at],
    }
}

fn config(
    robot: usize,
    duration_s: f64,
    kps: &[robosync_link::identity::StaticKeypair],
    roster: &robosync_link::identity::Roster,
) -> NodeConfig {
    common::session_config(
        robot,
        "test",
        1.0,
        T0_NS + 100_000_000,
        duration_s,
        kps,
        roster,
    )
}

/// Robot `restarted` runs until `KILL_S`, is away until `RESTART_S` and runs again until
/// `END_S`; the others run throughout. Records in robot order, the restarted one's two
/// starts last.
fn run_with_restart(s: &Scenario, restarted: usize) -> (Vec<NodeRecord>, [NodeRecord; 2]) {
    let (kps, roster) = common::keys(s, "test");
    let bus = MemoryBus::new();
    let never = AtomicBool::new(false);
    let (kps, roster, bus, never) = (&kps, &roster, &bus, &never);
    let jobs: Vec<Job<'_, Vec<NodeRecord>>> = (0..s.robots.len())
        .map(|i| {
            Box::new(move |clock: &LockstepClock| {
                let run =
                    |d| run_node_with(s, &config(i, d, kps, roster), bus, clock, never, |_| {});
                if i != restarted {
                    return vec![run(END_S).unwrap()];
                }
                let first = run(KILL_S).unwrap();
                // Away: a new process at RESTART_S, same key pair, no state.
                let away = T0_NS + 100_000_000 + (RESTART_S * 1e9) as u64;
                clock.sleep(Duration::from_nanos(away.saturating_sub(clock.unix_ns())));
                vec![first, run(END_S).unwrap()]
            }) as Job<'_, Vec<NodeRecord>>
        })
        .collect();
    let mut out = on_lockstep(&common::lockstep(), jobs);
    let mut starts = out.remove(restarted);
    let second = starts.pop().unwrap();
    let first = starts.pop().unwrap();
    (out.into_iter().flatten().collect(), [first, second])
}

#[test]
fn followers_of_a_leader_restarted_2_s_after_it_stopped_track_again_within_half_a_second() {
    let s = scenario(3);
    let timeout_s = s.link.timeout_s;
    let (followers, [first, second]) = run_with_restart(&s, 0);
    assert_eq!(first.stats.handshakes_completed, 3, "{:?}", first.stats);
    assert_eq!(second.stats.handshakes_completed, 3, "{:?}", second.stats);
    for f in &followers {
        let o = outage(f, KILL_S, RESTART_S);
        println!(
            "{}: zero {:.3} s after the leader stopped, frames {:.3} s and moving {:.3} s after \
             it started again; {} announcements followed, {} ignored, {} handshakes",
            f.id,
            o.zero_at_s - KILL_S,
            o.frame_at_s - RESTART_S,
            o.moving_at_s - RESTART_S,
            f.stats.announcements_followed,
            f.stats.announcements_ignored,
            f.stats.handshakes_completed,
        );
        assert!(
            o.zero_at_s <= KILL_S + timeout_s + 0.2,
            "{}: zero only at {} s",
            f.id,
            o.zero_at_s
        );
        assert!(o.zero_throughout, "{}: moved before tracking again", f.id);
        assert!(
            o.moving_at_s <= RESTART_S + 0.5,
            "{}: tracking again only at {} s",
            f.id,
            o.moving_at_s
        );
        assert_eq!(f.stats.frames_accepted_twice, 0, "{}", f.id);
        assert_eq!(f.stats.timeouts, 1, "{}: {:?}", f.id, f.stats);
        assert_eq!(f.stats.handshakes_completed, 2, "{}: {:?}", f.id, f.stats);
        // The first start's announcement may be followed too (it can arrive before the
        // follower's first hello); the restart's must be.
        assert!(
            f.stats.announcements_followed >= 1,
            "{}: the restart was not followed: {:?}",
            f.id,
            f.stats
        );
        assert!(
            !f.series.stopped.last().unwrap(),
            "{} stopped at the end",
            f.id
        );
    }
}

#[test]
fn a_follower_restarted_2_s_after_it_stopped_tracks_again_within_half_a_second() {
    let s = scenario(2);
    let (others, [first, second]) = run_with_restart(&s, 1);
    let leader = &others[0];
    assert_eq!(first.stats.frames_accepted_twice, 0);
    assert_eq!(second.stats.frames_accepted_twice, 0);
    let tracked_at = second
        .series
        .t_s
        .iter()
        .zip(&second.series.stopped)
        .find(|(_, stopped)| !**stopped)
        .map(|(t, _)| *t)
        .unwrap();
    let first_frame = second.latency.recent.first().unwrap().t_s;
    println!(
        "restarted follower: first frame {:.3} s and moving {:.3} s after its start; leader: {} \
         handshakes",
        first_frame - RESTART_S,
        tracked_at - RESTART_S,
        leader.stats.handshakes_completed
    );
    assert!(
        tracked_at <= RESTART_S + 0.5,
        "tracking only at {tracked_at} s"
    );
    assert!(!second.series.stopped.last().unwrap());
    // The other follower never stopped.
    assert_eq!(others[1].stats.timeouts, 0, "{:?}", others[1].stats);
}
