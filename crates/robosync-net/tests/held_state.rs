//! Held state under attack, through the real node loop on a clock that delivers the frames:
//! one forged far-ahead frame (`plain`, `chaos`) costs a follower a bounded number of frames,
//! and frames of an older stream interleaved with a newer one's never bring the older state
//! back.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_chaos::ChaosKey;
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Sender, StreamId,
    REJOIN_AFTER_REFUSALS,
};
use robosync_net::{
    run_node_with, state_key, Clock, MemoryBus, NodeConfig, NodeRecord, Publish, Transport,
};
use robosync_scenario::{Mode, Scenario};
use std::collections::VecDeque;
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;
use std::time::Duration;

const FLEET: &str = "held";
const T0: u64 = 1_800_000_000_000_000_000;
/// The leader's frame period in the paper scenario, ns.
const PERIOD_NS: u64 = 20_000_000;

/// A clock whose sleeps advance time at once and publish the frames that are due by then, so
/// every run sees the same frames at the same steps.
struct FeedClock {
    feed: Mutex<Feed>,
}

struct Feed {
    mono_ns: u64,
    /// `(due, bytes)`, in publishing order.
    due: VecDeque<(u64, Vec<u8>)>,
    wire: Box<dyn Publish>,
}

impl FeedClock {
    fn new(bus: &MemoryBus, frames: Vec<(u64, Vec<u8>)>) -> Self {
        let wire = bus
            .publisher(&state_key(FLEET, "leader", "follower"))
            .unwrap();
        Self {
            feed: Mutex::new(Feed {
                mono_ns: 0,
                due: frames.into(),
                wire,
            }),
        }
    }
}

impl Clock for FeedClock {
    fn monotonic(&self) -> Duration {
        Duration::from_nanos(self.feed.lock().unwrap().mono_ns)
    }

    fn unix_ns(&self) -> u64 {
        T0 + self.feed.lock().unwrap().mono_ns
    }

    fn sleep(&self, d: Duration) {
        let mut f = self.feed.lock().unwrap();
        f.mono_ns += u64::try_from(d.as_nanos()).unwrap();
        while f.due.front().is_some_and(|(t, _)| *t <= f.mono_ns) {
            let (_, bytes) = f.due.pop_front().unwrap();
            f.wire.put(&bytes).unwrap();
        }
    }
}

fn scenario(cipher: Mode) -> Scenario {
    let mut s = Scenario::paper();
    s.link.cipher = cipher;
    s
}

fn chaos_mask(s: &Scenario, key: ChaosKey) -> ChaosMask {
    ChaosMask {
        key,
        variant: s.link.masking,
    }
}

/// One start of the leader (stream `stream`) under `secret`.
fn leader(s: &Scenario, secret: &LinkSecret, stream: u64) -> Sender {
    let mut lc = LinkConfig::new(NodeId(0), NodeId(1)).in_fleet(FLEET);
    lc.replay_window = s.link.replay_window;
    Sender::with_stream(lc, secret, StreamId(stream)).unwrap()
}

/// Frame `sequence` of `tx` at x = `x`, time-stamped `at_ns` after T0.
fn frame(tx: &mut Sender, sequence: u64, x: f64, at_ns: u64) -> Vec<u8> {
    tx.resume_at(sequence);
    let state = LeaderState {
        position: [x, 0.0],
        velocity: [0.0, 0.0],
        acceleration: None,
    };
    let mut out = Vec::new();
    tx.seal_into(&state, T0 + at_ns, &mut out).unwrap();
    out
}

/// Runs the follower for `duration_s` on the frames given (due times in ns after T0).
fn follower(
    s: &Scenario,
    psk: Option<PresharedKey>,
    frames: Vec<(u64, Vec<u8>)>,
    duration_s: f64,
) -> NodeRecord {
    let bus = MemoryBus::new();
    let clock = FeedClock::new(&bus, frames);
    let config = NodeConfig {
        robot: 1,
        fleet: FLEET.into(),
        time_scale: 1.0,
        origin_unix_ns: T0,
        duration_s,
        psk,
        identity: None,
    };
    let stop = AtomicBool::new(false);
    run_node_with(s, &config, &bus, &clock, &stop, |_| {}).unwrap()
}

/// Due time of frame slot `q`: just before step `20 q + 1` (one frame per 20 ms).
fn due(q: u64) -> u64 {
    q * PERIOD_NS + 500_000
}

/// The reference x of the rows recorded at or after `t_s`.
fn ref_x_from(rec: &NodeRecord, t_s: f64) -> Vec<f64> {
    let s = &rec.series;
    s.t_s
        .iter()
        .zip(&s.robot.ref_x_m)
        .filter(|(t, _)| **t >= t_s)
        .map(|(_, x)| *x)
        .collect()
}

/// The follower's reference x minus the leader's x: the formation offset between them.
fn offset_x(s: &Scenario) -> f64 {
    s.robots[1].offset_m[0] - s.robots[0].offset_m[0]
}

#[test]
fn one_forged_far_ahead_frame_costs_a_follower_at_most_seventy_frames() {
    const GENUINE: u64 = 300;
    const FORGED_AFTER: u64 = 50;
    let plain = scenario(Mode::None);
    let chaos = scenario(Mode::Chaos);
    let real = LinkSecret::Chaos(chaos_mask(&chaos, chaos.link.chaos_key()));
    // The forger has no key: its guess is a perturbed one (the values open as noise).
    let guess = LinkSecret::Chaos(chaos_mask(
        &chaos,
        chaos.link.chaos_key().with_perturbed_xa1(1e-3),
    ));
    let cases = [
        (
            "plain, sequence + 2^63",
            &plain,
            LinkSecret::Plain,
            LinkSecret::Plain,
            1u64 << 63,
        ),
        ("chaos, sequence + 60 000", &chaos, real, guess, 60_000),
    ];
    for (name, s, secret, forger_secret, jump) in cases {
        let mut tx = leader(s, &secret, 7);
        let mut forger = leader(s, &forger_secret, 7);
        let mut frames = Vec::new();
        for q in 0..GENUINE {
            frames.push((due(q), frame(&mut tx, q, 1.0, q * PERIOD_NS)));
            if q == FORGED_AFTER {
                let f = frame(&mut forger, q + jump, -1_000.0, q * PERIOD_NS);
                frames.push((due(q), f));
            }
        }
        let duration_s = (GENUINE + 5) as f64 * PERIOD_NS as f64 * 1e-9;
        let rec = follower(s, None, frames, duration_s);
        let st = &rec.stats;
        let refused: u64 = st.frames_refused.values().sum();
        assert_eq!(st.frames_received, GENUINE + 1, "{name}: {st:?}");
        // Frames that moved the held state: the genuine ones up to the forgery, the forgery,
        // and the genuine ones after it the follower used.
        let used = st.frames_accepted - st.frames_late;
        let used_after = used - (FORGED_AFTER + 1) - 1;
        let lost = (GENUINE - FORGED_AFTER - 1) - used_after;
        eprintln!(
            "{name}: {lost} genuine frames lost after one forged frame ({refused} refused by \
             the receiver, {} late at the node), {} timeouts",
            st.frames_late, st.timeouts
        );
        assert!(lost <= 70, "{name}: {lost} frames lost: {st:?}");
        assert!(
            lost >= u64::from(REJOIN_AFTER_REFUSALS) - 1,
            "{name}: {st:?}"
        );
        // After the lockout the follower uses every genuine frame again …
        assert_eq!(used_after + lost, GENUINE - FORGED_AFTER - 1);
        // … and its reference is the leader's again, to the end of the run.
        let back_s = (FORGED_AFTER + 80) as f64 * PERIOD_NS as f64 * 1e-9;
        let xs = ref_x_from(&rec, back_s);
        assert!(!xs.is_empty());
        for x in xs {
            assert!((x - offset_x(s) - 1.0).abs() < 1e-9, "{name}: {x}");
        }
    }
}

#[test]
fn frames_of_an_older_stream_interleaved_with_a_newer_one_never_bring_it_back() {
    const OLD: u64 = 30;
    const NEW: u64 = 100;
    let psk = PresharedKey::from_bytes([8; 32]);
    let cases = [
        ("plain", scenario(Mode::None), LinkSecret::Plain, None),
        (
            "aead",
            scenario(Mode::Aead),
            LinkSecret::Aead(psk.clone()),
            Some(psk),
        ),
    ];
    for (name, s, secret, psk) in cases {
        let mut old = leader(&s, &secret, 1);
        let mut new = leader(&s, &secret, 2);
        let mut frames = Vec::new();
        // The old start sends OLD frames, the last ten held back by a relay.
        let mut held_back = VecDeque::new();
        for q in 0..OLD {
            let f = frame(&mut old, q, 1.0, q * PERIOD_NS);
            if q < OLD - 10 {
                frames.push((due(q), f));
            } else {
                held_back.push_back(f);
            }
        }
        // The new start: after each of its frames the relay puts one of the old start's —
        // held back ones first, then (plain) ever newer forgeries in the old stream.
        for k in 0..NEW {
            let q = OLD + k;
            frames.push((due(q), frame(&mut new, k, 2.0, q * PERIOD_NS)));
            let f = match held_back.pop_front() {
                Some(f) => Some(f),
                None if psk.is_none() => Some(frame(&mut old, q, -5.0, q * PERIOD_NS)),
                None => None,
            };
            frames.extend(f.map(|f| (due(q), f)));
        }
        let duration_s = (OLD + NEW + 5) as f64 * PERIOD_NS as f64 * 1e-9;
        let rec = follower(&s, psk, frames, duration_s);
        let st = &rec.stats;
        eprintln!(
            "{name}: {} frames accepted, {} late, refused {:?}",
            st.frames_accepted, st.frames_late, st.frames_refused
        );
        // Every frame of the new start was used.
        assert_eq!(
            st.frames_accepted - st.frames_late,
            (OLD - 10) + NEW,
            "{name}: {st:?}"
        );
        // From the new start's first frame on, the reference is the new start's.
        let first_new_s = (OLD as f64 * PERIOD_NS as f64 + 1e6) * 1e-9;
        let xs = ref_x_from(&rec, first_new_s);
        assert!(xs.len() > 100, "{name}");
        for x in xs {
            assert!(
                (x - offset_x(&s) - 2.0).abs() < 1e-9,
                "{name}: went back to {x}"
            );
        }
    }
}
