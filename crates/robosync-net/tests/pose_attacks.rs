//! Attacks on the pose grid of `[safety]` nodes, against the real node loop: the leader and
//! two followers on the in-memory bus and a lockstep clock, an attacker a fourth participant
//! that publishes on every cell of the grid around them. Each attack is run next to the same
//! run with a passive attacker; the attacked nodes must refuse every attacking pose in their
//! own receive path (`pose_frames_refused`) and do exactly what they did without it (the same
//! series, bit for bit, and the same accepted poses).
//!
//! * a forged pose: follower2's id, signed with a key pair that is not follower2's (session)
//!   or sealed under another pre-shared secret (aead), fresh time stamp, placed on the first
//!   follower's point ahead;
//! * a replayed pose: follower2's own signed frames, recorded and published again 0.1 s
//!   (within the freshness window, older than what the nodes hold) and 1 s later (stale);
//! * a pose from a robot not in the roster: sender id 7, signed with its own key.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::Job;
use robosync_link::identity::StaticKeypair;
use robosync_link::xeddsa::SigningKey;
use robosync_link::{LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Sender};
use robosync_net::{
    cell_pose_key, pose_domain, run_node_with, Clock, InboxLimits, LockstepClock, MemoryBus,
    NodeConfig, NodeRecord, Publish, Transport,
};
use robosync_scenario::{Mode, Scenario};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const SCALE: f64 = 10.0;
const DURATION_S: f64 = 3.0;
const LEAD_NS: u64 = 200_000_000;
const BROADCAST: NodeId = NodeId(u32::MAX);

/// What the attacker does at simulated time `t` (every 20 ms): the frames it publishes.
type Attack<'a> = Box<dyn FnMut(f64, u64, &[Vec<u8>]) -> Vec<Vec<u8>> + Send + 'a>;

/// Runs the three nodes and the attacker; the nodes' records and the frames it published.
fn run(s: &Scenario, configs: &[NodeConfig], mut attack: Attack<'_>) -> (Vec<NodeRecord>, u64) {
    let bus = MemoryBus::new();
    let stop = AtomicBool::new(false);
    let (bus, stop) = (&bus, &stop);
    let origin = configs[0].origin_unix_ns;
    let mut jobs: Vec<Job<'_, (Option<NodeRecord>, u64)>> = configs
        .iter()
        .map(|c| {
            Box::new(move |clock: &LockstepClock| {
                let rec = run_node_with(s, c, bus, clock, stop, |_| {}).unwrap();
                (Some(rec), 0u64)
            }) as Job<'_, _>
        })
        .collect();
    jobs.push(Box::new(move |clock: &LockstepClock| {
        let limits = InboxLimits {
            capacity: 4096,
            ..InboxLimits::default()
        };
        let heard = bus
            .subscribe_with(&cell_pose_key("test", "*", "*", "*"), limits)
            .unwrap();
        // Every cell within 3 of the robots' starts (the nodes subscribe to 5 × 5 cells).
        let publishers: Vec<Box<dyn Publish>> = (-3..=3)
            .flat_map(|i| (-3..=3).map(move |j| (i, j)))
            .map(|(i, j)| {
                bus.publisher(&cell_pose_key(
                    "test",
                    &i.to_string(),
                    &j.to_string(),
                    "attacker",
                ))
                .unwrap()
            })
            .collect();
        let period = Duration::from_secs_f64(s.link.period_s / SCALE);
        let mut published = 0u64;
        loop {
            clock.sleep(period);
            let now = clock.unix_ns();
            let t = (now as f64 - origin as f64) * 1e-9 * SCALE;
            if t > DURATION_S + 0.1 {
                break;
            }
            let mut samples = Vec::new();
            while let Some(b) = heard.try_recv() {
                samples.push(b);
            }
            for frame in attack(t, now, &samples) {
                for p in &publishers {
                    p.put(&frame).unwrap();
                }
                published += 1;
            }
        }
        (None, published)
    }));
    let out = common::on_lockstep(&common::lockstep(), jobs);
    let published = out.iter().map(|o| o.1).sum();
    (out.into_iter().filter_map(|o| o.0).collect(), published)
}

fn configs(s: &Scenario, cipher: Mode) -> Vec<NodeConfig> {
    let origin = common::T0_NS + LEAD_NS;
    let keys = common::keys(s, "test");
    (0..3)
        .map(|i| common::mode_config(cipher, i, SCALE, origin, DURATION_S, &keys))
        .collect()
}

/// A pose frame of sender `from` at `position`, sealed under `secret`, signed with `sign`.
fn pose(
    from: u32,
    secret: &LinkSecret,
    sign: Option<&SigningKey>,
    sequence: u64,
    now_ns: u64,
    position: [f64; 2],
) -> Vec<u8> {
    let config = LinkConfig::new(NodeId(from), BROADCAST).in_fleet(&pose_domain("test"));
    let mut tx = Sender::new(config, secret).unwrap();
    tx.resume_at(sequence);
    let state = LeaderState {
        position,
        velocity: [0.0, 0.0],
        acceleration: None,
    };
    let mut frame = tx.seal(&state, now_ns).unwrap();
    if let Some(key) = sign {
        let mut m = pose_domain("test").into_bytes();
        m.push(0);
        m.extend_from_slice(&frame);
        frame.extend_from_slice(&key.sign(&m).unwrap());
    }
    frame
}

/// The attack against the passive run: the nodes refuse what reached them and do exactly what
/// they did without it; the robot whose id the attack uses, `impersonated`, takes poses under
/// its own id for its own (it hears its own cell) and ignores them uncounted.
fn assert_refused(
    name: &str,
    base: &[NodeRecord],
    attacked: &[NodeRecord],
    published: u64,
    impersonated: Option<&str>,
) {
    assert!(published > 0, "{name}: the attacker published nothing");
    for (b, a) in base.iter().zip(attacked) {
        eprintln!(
            "{name}: {}: refused {} (without the attack {}), accepted {} ({})",
            a.id,
            a.stats.pose_frames_refused,
            b.stats.pose_frames_refused,
            a.stats.pose_frames_accepted,
            b.stats.pose_frames_accepted
        );
        assert_eq!(b.stats.pose_frames_refused, 0, "{name} {}", b.id);
        if impersonated == Some(a.id.as_str()) {
            assert_eq!(a.stats.pose_frames_refused, 0, "{name} {}", a.id);
        } else {
            assert!(
                a.stats.pose_frames_refused >= published,
                "{name} {}: {:?}",
                a.id,
                a.stats
            );
        }
        assert_eq!(
            a.stats.pose_frames_accepted, b.stats.pose_frames_accepted,
            "{name} {}",
            a.id
        );
        assert_eq!(a.stats.blind_steps, b.stats.blind_steps, "{name} {}", a.id);
        assert_eq!(
            a.stats.filter_interventions, b.stats.filter_interventions,
            "{name} {}",
            a.id
        );
        assert_eq!(a.series.robot.x_m, b.series.robot.x_m, "{name} {}", a.id);
        assert_eq!(a.series.robot.y_m, b.series.robot.y_m, "{name} {}", a.id);
    }
}

fn during(t: f64) -> bool {
    (1.0..2.0).contains(&t)
}

/// The attack `attacker` makes of the scenario, against the three nodes in mode `cipher`,
/// next to the same run with a passive attacker: see [`assert_refused`].
fn attack_against_baseline<'a>(
    cipher: Mode,
    name: &str,
    impersonated: Option<&str>,
    attacker: impl FnOnce(&Scenario) -> Attack<'a>,
) {
    let s = common::safe_three_robots(cipher);
    let c = configs(&s, cipher);
    let (base, _) = run(&s, &c, Box::new(|_, _, _| Vec::new()));
    let (attacked, published) = run(&s, &c, attacker(&s));
    assert_refused(name, &base, &attacked, published, impersonated);
}

#[test]
fn a_forged_pose_is_refused_by_every_node_and_changes_nothing() {
    for cipher in [Mode::Session, Mode::ChaosSession, Mode::Aead] {
        let stranger = StaticKeypair::generate().unwrap();
        let wrong_sign = SigningKey::of(&stranger);
        let name = format!("forged {cipher:?}");
        attack_against_baseline(cipher, &name, Some("follower2"), |s| {
            let mask = robosync_link::ChaosMask {
                key: s.link.chaos_key(),
                variant: s.link.masking,
            };
            let (secret, sign) = match cipher {
                Mode::Session => (LinkSecret::Plain, Some(&wrong_sign)),
                Mode::ChaosSession => (LinkSecret::Chaos(mask), Some(&wrong_sign)),
                _ => (LinkSecret::Aead(PresharedKey::from_bytes([7; 32])), None),
            };
            let mut seq = 10_000;
            Box::new(move |t, now, _| {
                seq += 1;
                match during(t) {
                    true => vec![pose(2, &secret, sign, seq, now, [-0.45, 0.0])],
                    false => Vec::new(),
                }
            })
        });
    }
}

#[test]
fn a_replayed_pose_is_refused_by_every_node_and_changes_nothing() {
    attack_against_baseline(Mode::Session, "replayed", Some("follower2"), |_| {
        let mut recorded: Vec<(f64, Vec<u8>)> = Vec::new();
        Box::new(move |t, _, heard| {
            for b in heard {
                let from_f2 = robosync_link::frame::decode(&b[..b.len().saturating_sub(64)])
                    .is_ok_and(|f| f.header.sender == NodeId(2));
                if from_f2 && (0.5..0.7).contains(&t) {
                    recorded.push((t, b.clone()));
                }
            }
            // Each recorded frame again 0.1 s and 1 s after it was sent.
            recorded
                .iter()
                .filter(|(at, _)| {
                    let late = t - at;
                    (late - 0.1).abs() < 0.01 || (late - 1.0).abs() < 0.01
                })
                .map(|(_, b)| b.clone())
                .collect()
        })
    });
}

#[test]
fn a_pose_from_a_robot_not_in_the_roster_is_refused_by_every_node() {
    let stranger = SigningKey::of(&StaticKeypair::generate().unwrap());
    attack_against_baseline(Mode::Session, "not in the roster", None, |_| {
        let mut seq = 0;
        Box::new(move |t, now, _| {
            seq += 1;
            match during(t) {
                true => vec![pose(
                    7,
                    &LinkSecret::Plain,
                    Some(&stranger),
                    seq,
                    now,
                    [-0.45, 0.0],
                )],
                false => Vec::new(),
            }
        })
    });
}
