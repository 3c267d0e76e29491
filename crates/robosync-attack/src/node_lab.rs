//! Attacks run against the real node: the paper's leader and follower as `robosync_net` nodes
//! (their own receive path, held state and handshakes) on in-memory buses and one lockstep
//! clock, the attacker a third participant. A verdict here is what the follower *did*: the
//! frames it used, the time it stood still, how far its reference was from the leader.
//!
//! Every run is deterministic (simulated time; see `robosync_net::clock::lockstep`), and each
//! attack is compared with the same run without the attacker.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use robosync_link::identity::{Roster, StaticKeypair};
use robosync_link::{Mode, PresharedKey};
use robosync_net::{
    run_node_with, state_key, Clock, InboxLimits, Lockstep, LockstepClock, MemoryBus, NodeConfig,
    NodeRecord, Publish, SessionIdentity, Transport,
};
use robosync_scenario::Scenario;

use crate::attacks::{Cell, Row};
use crate::lab::MODES;
use crate::LabError;

const FLEET: &str = "lab";
/// The wall reading at the start of every lockstep run (2026-01-01T00:00:00Z).
const T0_NS: u64 = 1_767_225_600_000_000_000;
/// The nodes' shared origin after the start of the run, ns.
const LEAD_NS: u64 = 100_000_000;
/// Length of every run, simulated s.
const DURATION_S: f64 = 4.0;
/// Sequence jump of the far-ahead forgery: 2⁶³ where the mode does not bound it, 60 000 in
/// `chaos` (within its keystream seek budget, so the receiver takes it).
const FAR_AHEAD: u64 = 1 << 63;
const FAR_AHEAD_CHAOS: u64 = 60_000;

fn err(e: impl std::fmt::Display) -> LabError {
    LabError::Link(e.to_string())
}

/// The paper's leader and follower in `mode`, and their node configurations.
struct Pair {
    scenario: Scenario,
    configs: [NodeConfig; 2],
}

impl Pair {
    fn new(mode: Mode) -> Result<Self, LabError> {
        let mut scenario = Scenario::paper();
        scenario.link.cipher = mode;
        let keys: Vec<StaticKeypair> = (0..2)
            .map(|_| StaticKeypair::generate().map_err(err))
            .collect::<Result<_, _>>()?;
        let roster = Roster {
            fleet: FLEET.into(),
            robots: scenario
                .robots
                .iter()
                .zip(&keys)
                .map(|(r, k)| (r.id.clone(), k.public()))
                .collect(),
        };
        let config = |robot: usize| NodeConfig {
            robot,
            fleet: FLEET.into(),
            time_scale: 1.0,
            origin_unix_ns: T0_NS + LEAD_NS,
            duration_s: DURATION_S,
            psk: mode
                .is_authenticated()
                .then(|| PresharedKey::from_bytes([0x5a; 32]))
                .filter(|_| !mode.is_session()),
            identity: mode.is_session().then(|| SessionIdentity {
                keypair: keys[robot].clone(),
                roster: roster.clone(),
            }),
        };
        Ok(Self {
            scenario,
            configs: [config(0), config(1)],
        })
    }

    /// The follower's largest distance, at or after `from_s`, between its reference and where
    /// the leader (plus the follower's offset) is, m.
    fn reference_error_m(&self, leader: &NodeRecord, follower: &NodeRecord, from_s: f64) -> f64 {
        let offset = self.scenario.robots[1].offset_m;
        let (l, f) = (&leader.series, &follower.series);
        let mut worst = 0.0f64;
        for (k, t) in f.t_s.iter().enumerate() {
            let Some(j) = l.t_s.iter().position(|lt| lt == t) else {
                continue;
            };
            if *t < from_s || f.stopped[k] {
                continue;
            }
            let dx = f.robot.ref_x_m[k] - (l.robot.x_m[j] + offset[0]);
            let dy = f.robot.ref_y_m[k] - (l.robot.y_m[j] + offset[1]);
            worst = worst.max(dx.hypot(dy));
        }
        worst
    }
}

/// What one run of the pair gave.
struct Outcome {
    leaders: Vec<NodeRecord>,
    follower: NodeRecord,
}

impl Outcome {
    fn follower_used(&self) -> u64 {
        let st = &self.follower.stats;
        st.frames_accepted - st.frames_late
    }

    fn stopped_s(&self, step_s: f64) -> f64 {
        self.follower.stats.stopped_steps as f64 * step_s
    }
}

/// A relay or an attacker: a lockstep participant with the leader's and the follower's buses.
type Attacker<'a> = Box<dyn FnOnce(&LockstepClock, &MemoryBus, &MemoryBus) + Send + 'a>;

/// Runs the pair: the leader on bus `L` (restarted at `restart_at_s` after an outage of
/// `outage_s` if given), the follower on bus `F`; without `attacker`, one bus for both.
fn run(
    pair: &Pair,
    restart: Option<(f64, f64)>,
    attacker: Option<Attacker<'_>>,
) -> Result<Outcome, LabError> {
    let lbus = MemoryBus::new();
    let fbus = if attacker.is_some() {
        MemoryBus::new()
    } else {
        lbus.clone()
    };
    let ls = Lockstep::new(T0_NS);
    // Turn order: the leader, then the attacker (so it acts right after the leader's frame),
    // then the follower.
    let lc = ls.participant();
    let ac = attacker.as_ref().map(|_| ls.participant());
    let fc = ls.participant();
    let stop = AtomicBool::new(false);
    let s = &pair.scenario;
    let (lconf, fconf) = (&pair.configs[0], &pair.configs[1]);
    std::thread::scope(|scope| {
        let (lbus, fbus, stop) = (&lbus, &fbus, &stop);
        let leader = scope.spawn(move || -> Result<Vec<NodeRecord>, LabError> {
            let mut recs = Vec::new();
            match restart {
                None => recs.push(run_node_with(s, lconf, lbus, &lc, stop, |_| {}).map_err(err)?),
                Some((at_s, outage_s)) => {
                    let first = NodeConfig {
                        duration_s: at_s,
                        ..lconf.clone()
                    };
                    recs.push(run_node_with(s, &first, lbus, &lc, stop, |_| {}).map_err(err)?);
                    lc.sleep(Duration::from_secs_f64(outage_s));
                    recs.push(run_node_with(s, lconf, lbus, &lc, stop, |_| {}).map_err(err)?);
                }
            }
            Ok(recs)
        });
        if let (Some(a), Some(ac)) = (attacker, ac) {
            scope.spawn(move || a(&ac, lbus, fbus));
        }
        let follower = scope.spawn(move || run_node_with(s, fconf, fbus, &fc, stop, |_| {}));
        let leaders = leader
            .join()
            .map_err(|_| LabError::Link("the leader node panicked".into()))??;
        let follower = follower
            .join()
            .map_err(|_| LabError::Link("the follower node panicked".into()))?
            .map_err(err)?;
        Ok(Outcome { leaders, follower })
    })
}

/// A relay between the two buses for every key of the fleet: it forwards what it does not
/// hold back, in order, within the step it arrived in.
struct Relay {
    from_leader: robosync_net::Inbox,
    from_follower: robosync_net::Inbox,
    to_follower: HashMap<String, Box<dyn Publish>>,
    to_leader: HashMap<String, Box<dyn Publish>>,
}

fn all() -> InboxLimits {
    InboxLimits {
        capacity: 100_000,
        ..InboxLimits::default()
    }
}

impl Relay {
    fn open(lbus: &MemoryBus, fbus: &MemoryBus) -> Result<Self, LabError> {
        Ok(Self {
            from_leader: lbus
                .subscribe_with(&format!("robosync/{FLEET}/leader/**"), all())
                .map_err(err)?,
            from_follower: fbus
                .subscribe_with(&format!("robosync/{FLEET}/follower/**"), all())
                .map_err(err)?,
            to_follower: HashMap::new(),
            to_leader: HashMap::new(),
        })
    }

    /// The key a message of `from` was published on: the relay keeps one subscription per
    /// direction, so it tells frames (`…/state/…`) from handshakes (`…/hs/…`) by their layout.
    fn key_of(from: &str, to: &str, bytes: &[u8]) -> String {
        if robosync_link::frame::decode(bytes).is_ok() {
            state_key(FLEET, from, to)
        } else {
            robosync_net::hs_key(FLEET, from, to)
        }
    }

    fn put(
        map: &mut HashMap<String, Box<dyn Publish>>,
        bus: &MemoryBus,
        key: String,
        bytes: &[u8],
    ) {
        if !map.contains_key(&key) {
            if let Ok(p) = bus.publisher(&key) {
                map.insert(key.clone(), p);
            }
        }
        if let Some(p) = map.get(&key) {
            let _ = p.put(bytes);
        }
    }

    /// Forwards the follower's messages; hands every leader message to `keep` (true: forward).
    fn step(&mut self, fbus: &MemoryBus, lbus: &MemoryBus, mut keep: impl FnMut(&[u8]) -> bool) {
        while let Some(b) = self.from_follower.try_recv() {
            let key = Self::key_of("follower", "leader", &b);
            Self::put(&mut self.to_leader, lbus, key, &b);
        }
        while let Some(b) = self.from_leader.try_recv() {
            if keep(&b) {
                let key = Self::key_of("leader", "follower", &b);
                Self::put(&mut self.to_follower, fbus, key, &b);
            }
        }
    }

    /// [`step`](Self::step), returning how many of the follower's messages it forwarded.
    fn step_counting(
        &mut self,
        fbus: &MemoryBus,
        lbus: &MemoryBus,
        keep: impl FnMut(&[u8]) -> bool,
    ) -> u64 {
        let mut n = 0;
        while let Some(b) = self.from_follower.try_recv() {
            if robosync_link::frame::decode(&b).is_err() {
                n += 1;
            }
            let key = Self::key_of("follower", "leader", &b);
            Self::put(&mut self.to_leader, lbus, key, &b);
        }
        self.step(fbus, lbus, keep);
        n
    }

    fn send_to_follower(&mut self, fbus: &MemoryBus, frame: &[u8]) {
        let key = state_key(FLEET, "leader", "follower");
        Self::put(&mut self.to_follower, fbus, key, frame);
    }
}

/// Row: one forged far-ahead frame, against the node.
pub fn far_ahead_node_row() -> Result<Row, LabError> {
    let at_s = 1.0;
    let mut cells = Vec::new();
    for mode in MODES {
        let pair = Pair::new(mode)?;
        let base = run(&pair, None, None)?;
        let jump = if mode == Mode::Chaos {
            FAR_AHEAD_CHAOS
        } else {
            FAR_AHEAD
        };
        let attacker: Attacker<'_> = Box::new(move |clock, lbus, fbus| {
            let Ok(mut relay) = Relay::open(lbus, fbus) else {
                return;
            };
            let due = Duration::from_nanos(LEAD_NS) + Duration::from_secs_f64(at_s);
            let mut sent = false;
            while clock.monotonic()
                < Duration::from_nanos(LEAD_NS) + Duration::from_secs_f64(DURATION_S)
            {
                let mut newest: Option<Vec<u8>> = None;
                relay.step(fbus, lbus, |b| {
                    if robosync_link::frame::decode(b).is_ok() {
                        newest = Some(b.to_vec());
                    }
                    true
                });
                if let (false, true, Some(f)) = (sent, clock.monotonic() >= due, newest) {
                    // The newest genuine frame with its sequence number moved far ahead (its
                    // tag, if any, left as it is).
                    let mut forged = f;
                    let q = u64::from_le_bytes(forged[24..32].try_into().unwrap_or([0; 8]));
                    forged[24..32].copy_from_slice(&q.wrapping_add(jump).to_le_bytes());
                    relay.send_to_follower(fbus, &forged);
                    sent = true;
                }
                clock.sleep(Duration::from_millis(1));
            }
        });
        let hit = run(&pair, None, Some(attacker))?;
        let lost = base.follower_used().saturating_sub(hit.follower_used());
        let step_s = pair.scenario.step_s;
        let extra_stop_s = (hit.stopped_s(step_s) - base.stopped_s(step_s)).max(0.0);
        let err_hit = pair.reference_error_m(&hit.leaders[0], &hit.follower, at_s);
        let err_base = pair.reference_error_m(&base.leaders[0], &base.follower, at_s);
        let wins = lost > 0 || err_hit > err_base + 0.05;
        let summary = format!(
            "the follower node used {} of the {} frames it uses without the forgery ({lost} lost), \
             stood still {extra_stop_s:.2} s longer; its reference came {} from the leader \
             ({} without)",
            hit.follower_used(),
            base.follower_used(),
            crate::attacks::meters(err_hit),
            crate::attacks::meters(err_base),
        );
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("jump_frames", jump as f64)
                .fig("frames_lost", lost as f64)
                .fig("extra_stopped_s", extra_stop_s)
                .fig("reference_error_m", err_hit)
                .fig("baseline_reference_error_m", err_base),
        );
    }
    Ok(Row {
        id: "far_ahead_node".into(),
        attack: "one far-ahead frame, against the node".into(),
        how: format!(
            "An on-path attacker at t = {at_s} s sends the follower node one copy of the newest \
             genuine frame with its sequence number moved {FAR_AHEAD_CHAOS} (chaos, within its seek \
             budget) or 2⁶³ (the others) ahead; the leader and follower are real nodes on the \
             lockstep clock, {DURATION_S} s. Succeeds when the follower uses fewer frames than \
             without it or its reference moves 5 cm further from the leader."
        ),
        cells,
    })
}

/// Row: an on-path relay that holds back the previous start's (session's) last frames and
/// sends each right after a frame of the new one, against the node.
pub fn relay_previous_stream_node_row() -> Result<Row, LabError> {
    let (hold_from_s, restart_s, outage_s) = (1.0, 1.5, 0.5);
    let settle_s = restart_s + outage_s + 0.5;
    let mut cells = Vec::new();
    for mode in MODES {
        let pair = Pair::new(mode)?;
        let restart = Some((restart_s, outage_s));
        let base = run(&pair, restart, None)?;
        let attacker: Attacker<'_> = Box::new(move |clock, lbus, fbus| {
            let Ok(mut relay) = Relay::open(lbus, fbus) else {
                return;
            };
            let origin = Duration::from_nanos(LEAD_NS);
            let t = |c: &LockstepClock| c.monotonic().saturating_sub(origin).as_secs_f64();
            let mut held: VecDeque<Vec<u8>> = VecDeque::new();
            while t(clock) < DURATION_S {
                let now = t(clock);
                let mut fresh = 0;
                relay.step(fbus, lbus, |b| {
                    if robosync_link::frame::decode(b).is_err() {
                        return true; // handshakes pass
                    }
                    if (hold_from_s..restart_s).contains(&now) {
                        held.push_back(b.to_vec());
                        return false;
                    }
                    fresh += usize::from(now >= restart_s);
                    true
                });
                // Right after each frame of the new start: one held frame of the old one.
                for _ in 0..fresh {
                    if let Some(old) = held.pop_front() {
                        relay.send_to_follower(fbus, &old);
                    }
                }
                clock.sleep(Duration::from_millis(1));
            }
        });
        let hit = run(&pair, restart, Some(attacker))?;
        let last = hit.leaders.len() - 1;
        let err_hit = pair.reference_error_m(&hit.leaders[last], &hit.follower, settle_s);
        let err_base = pair.reference_error_m(&base.leaders[last], &base.follower, settle_s);
        let wins = err_hit > err_base + 0.05;
        let st = &hit.follower.stats;
        let refused: u64 = st.frames_refused.values().sum();
        let summary = format!(
            "{} old frames interleaved: the follower node refused {refused}, took {} as late; \
             its reference came {} from the leader after t = {settle_s} s ({} without the relay)",
            ((restart_s - hold_from_s) / pair.scenario.link.period_s).round(),
            st.frames_late,
            crate::attacks::meters(err_hit),
            crate::attacks::meters(err_base),
        );
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("refused", refused as f64)
                .fig("late", st.frames_late as f64)
                .fig("reference_error_m", err_hit)
                .fig("baseline_reference_error_m", err_base),
        );
    }
    Ok(Row {
        id: "relay_previous_stream_node".into(),
        attack: "on-path relay of the previous start's frames, against the node".into(),
        how: format!(
            "An on-path relay between the leader and the follower node holds back the leader's \
             frames from t = {hold_from_s} s until the leader restarts at {restart_s} s (a new \
             stream, or a new session after the follower's timeout and a new handshake; away \
             {outage_s} s), then sends one held frame of the old start right after each frame \
             of the new one. Succeeds when the follower's reference moves 5 cm further from the \
             leader (after t = {settle_s} s) than without the relay."
        ),
        cells,
    })
}

/// What a handshake flood forges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flood {
    /// Hellos to the leader (each used to cost it a stored challenge).
    Hello,
    /// Noise message 1s to the leader (each used to cost it two X25519 on its control thread).
    Init,
    /// Challenges to the follower (it used to take the first one for its attempt).
    Challenge,
}

/// Forged handshake messages an attacker publishes per millisecond of simulated time.
pub const FLOOD_PER_MS: usize = 100;

/// Row: a flood of forged handshake messages from any peer of the network, against the node.
pub fn handshake_flood_node_row(flood: Flood) -> Result<Row, LabError> {
    use robosync_link::handshake::{Kind, Message, CHALLENGE_LEN};
    use robosync_link::NodeId;
    let mut cells = Vec::new();
    let (kind, body_len, to_leader, id, what) = match flood {
        Flood::Hello => (
            Kind::Hello,
            0,
            true,
            "hello_flood_node",
            "forged hellos to the leader",
        ),
        Flood::Init => (
            Kind::Init,
            robosync_link::handshake::MAX_BODY_LEN,
            true,
            "message1_flood_node",
            "forged Noise message 1s to the leader",
        ),
        Flood::Challenge => (
            Kind::Challenge,
            CHALLENGE_LEN,
            false,
            "challenge_flood_node",
            "forged challenges to the follower",
        ),
    };
    for mode in MODES {
        if !mode.is_session() {
            cells.push(Cell::not_applicable(
                mode,
                "n/a: no handshake (a flood of frames: see the frame rows)".into(),
            ));
            continue;
        }
        let pair = Pair::new(mode)?;
        let base = run(&pair, None, None)?;
        let attacker: Attacker<'_> = Box::new(move |clock, lbus, fbus| {
            let Ok(mut relay) = Relay::open(lbus, fbus) else {
                return;
            };
            let (bus, key) = if to_leader {
                (lbus, robosync_net::hs_key(FLEET, "follower", "leader"))
            } else {
                (fbus, robosync_net::hs_key(FLEET, "leader", "follower"))
            };
            let Ok(publisher) = bus.publisher(&key) else {
                return;
            };
            let (from, to) = if to_leader { (1, 0) } else { (0, 1) };
            let mut n: u64 = 0;
            // From t = 0 (the origin) to the end of the run.
            let end = Duration::from_nanos(LEAD_NS) + Duration::from_secs_f64(DURATION_S);
            relay.step(fbus, lbus, |_| true);
            while clock.monotonic() < Duration::from_nanos(LEAD_NS) {
                relay.step(fbus, lbus, |_| true);
                clock.sleep(Duration::from_millis(1));
            }
            while clock.monotonic() < end {
                relay.step(fbus, lbus, |_| true);
                for _ in 0..FLOOD_PER_MS {
                    n += 1;
                    let body = n
                        .to_le_bytes()
                        .iter()
                        .copied()
                        .cycle()
                        .take(body_len)
                        .collect();
                    let m = Message::unsigned(kind, NodeId(from), NodeId(to), n, body);
                    let _ = publisher.put(&m.encode());
                }
                clock.sleep(Duration::from_millis(1));
            }
        });
        let hit = run(&pair, None, Some(attacker))?;
        let first = |o: &Outcome| {
            o.follower
                .latency
                .recent
                .first()
                .map_or(f64::NAN, |l| l.t_s)
        };
        let (used, base_used) = (hit.follower_used(), base.follower_used());
        let delay_s = first(&hit) - first(&base);
        let wins = !(used * 10 >= base_used * 9 && delay_s <= 0.1);
        let hs = &hit.leaders[0].stats;
        let fs = &hit.follower.stats;
        let summary = format!(
            "{} forged messages ({FLOOD_PER_MS} per ms): the follower node used {used} of the \
             {base_used} frames it uses without them, its first frame {delay_s:+.3} s later; \
             handshakes refused: leader {}, follower {}; sessions: {}",
            FLOOD_PER_MS as f64 * DURATION_S * 1e3,
            hs.handshakes_refused,
            fs.handshakes_refused,
            fs.handshakes_completed,
        );
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("frames_used", used as f64)
                .fig("baseline_frames_used", base_used as f64)
                .fig("first_frame_delay_s", delay_s)
                .fig("sessions", fs.handshakes_completed as f64),
        );
    }
    Ok(Row {
        id: id.into(),
        attack: format!("{what}, against the node"),
        how: format!(
            "Any peer of the network publishes {FLOOD_PER_MS} {what} per millisecond for the \
             whole {DURATION_S} s run (more than one Python process sends), with valid headers \
             and no link MAC (it cannot compute one); leader and follower are real nodes on the \
             lockstep clock. Succeeds when the follower uses fewer than 90 % of the frames it \
             uses without the flood, or gets its first frame more than 0.1 s later."
        ),
        cells,
    })
}

/// Announcements an attacker replays (or forges) to the follower per millisecond.
pub const ANNOUNCE_REPLAYS_PER_MS: usize = 10;

/// The genuine announcements of a leader's start, recorded by a relay on path, and the
/// handshake messages the follower sent in that run.
fn recorded_announcements(pair: &Pair) -> Result<(Vec<Vec<u8>>, u64), LabError> {
    use std::sync::{Arc, Mutex};
    let kept: Arc<Mutex<(Vec<Vec<u8>>, u64)>> = Arc::default();
    let sink = kept.clone();
    let recorder: Attacker<'_> = Box::new(move |clock, lbus, fbus| {
        let Ok(mut relay) = Relay::open(lbus, fbus) else {
            return;
        };
        let end = Duration::from_nanos(LEAD_NS) + Duration::from_secs_f64(DURATION_S + 0.1);
        while clock.monotonic() < end {
            let mut recorded = Vec::new();
            let sent = relay.step_counting(fbus, lbus, |b| {
                if is_announcement(b) {
                    recorded.push(b.to_vec());
                }
                true
            });
            if let Ok(mut k) = sink.lock() {
                k.0.extend(recorded);
                k.1 += sent;
            }
            clock.sleep(Duration::from_millis(1));
        }
    });
    run(pair, None, Some(recorder))?;
    let k = kept
        .lock()
        .map_err(|_| LabError::Link("the recorder panicked".into()))?;
    Ok(k.clone())
}

fn is_announcement(bytes: &[u8]) -> bool {
    robosync_link::handshake::Message::decode(bytes)
        .is_ok_and(|m| m.kind == robosync_link::handshake::Kind::Announce)
}

/// Row: a restarted leader's announcement replayed (from an earlier start and from this one)
/// and forged, to a follower that tracks, against the node.
pub fn announcement_replay_node_row() -> Result<Row, LabError> {
    use robosync_link::handshake::{Kind, Message};
    use robosync_link::NodeId;
    use std::sync::atomic::{AtomicU64, Ordering};
    let from_s = 1.0;
    let mut cells = Vec::new();
    for mode in MODES {
        if !mode.is_session() {
            cells.push(Cell::not_applicable(
                mode,
                "n/a: no handshake, no announcement".into(),
            ));
            continue;
        }
        let pair = Pair::new(mode)?;
        // Two starts of the same leader (same keys): the earlier one's announcements and the
        // handshake messages a follower sends when nobody attacks.
        let (earlier, _) = recorded_announcements(&pair)?;
        let (current, base_sent) = recorded_announcements(&pair)?;
        if earlier.is_empty() || current.is_empty() {
            return Err(LabError::Link("the leader announced nothing".into()));
        }
        let base = run(&pair, None, None)?;
        let follower_sent = AtomicU64::new(0);
        let sent_ref = &follower_sent;
        let (earlier_ref, current_ref) = (&earlier, &current);
        let attacker: Attacker<'_> = Box::new(move |clock, lbus, fbus| {
            let Ok(mut relay) = Relay::open(lbus, fbus) else {
                return;
            };
            let Ok(publisher) = fbus.publisher(&robosync_net::hs_key(FLEET, "leader", "follower"))
            else {
                return;
            };
            let end = Duration::from_nanos(LEAD_NS) + Duration::from_secs_f64(DURATION_S + 0.1);
            let start = Duration::from_nanos(LEAD_NS) + Duration::from_secs_f64(from_s);
            let mut n: u64 = 0;
            while clock.monotonic() < end {
                let sent = relay.step_counting(fbus, lbus, |_| true);
                sent_ref.fetch_add(sent, Ordering::Relaxed);
                if clock.monotonic() >= start {
                    for _ in 0..ANNOUNCE_REPLAYS_PER_MS {
                        n += 1;
                        let bytes = match n % 3 {
                            0 => earlier_ref[n as usize % earlier_ref.len()].clone(),
                            1 => current_ref[n as usize % current_ref.len()].clone(),
                            // Forged: a new start id, no valid MAC.
                            _ => Message::unsigned(
                                Kind::Announce,
                                NodeId(0),
                                NodeId(1),
                                n,
                                Vec::new(),
                            )
                            .encode(),
                        };
                        let _ = publisher.put(&bytes);
                    }
                }
                clock.sleep(Duration::from_millis(1));
            }
        });
        let hit = run(&pair, None, Some(attacker))?;
        let (used, base_used) = (hit.follower_used(), base.follower_used());
        let (fs, bs) = (&hit.follower.stats, &base.follower.stats);
        let sent = follower_sent.load(Ordering::Relaxed);
        let replays =
            fs.announcements_ignored + fs.handshakes_refused.saturating_sub(bs.handshakes_refused);
        let wins = used * 10 < base_used * 9
            || fs.handshakes_completed != bs.handshakes_completed
            || fs.announcements_followed != bs.announcements_followed
            || sent != base_sent
            || fs.timeouts != bs.timeouts;
        let summary = format!(
            "{replays} announcements from t = {from_s} s (a third replayed from an \
             earlier start, a third from this start, a third forged): the follower node used \
             {used} of the {base_used} frames it uses without them, completed {} handshake(s) \
             ({} without), followed {} announcement(s) ({} without), sent {sent} handshake \
             messages ({base_sent} without), ignored the {} authentic ones after their MAC check \
             (at most one of them in its inbox at a time) and refused {} forged ones",
            fs.handshakes_completed,
            bs.handshakes_completed,
            fs.announcements_followed,
            bs.announcements_followed,
            fs.announcements_ignored,
            fs.handshakes_refused,
        );
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("frames_used", used as f64)
                .fig("baseline_frames_used", base_used as f64)
                .fig("handshake_messages_sent", sent as f64)
                .fig("baseline_handshake_messages_sent", base_sent as f64)
                .fig("announcements_ignored", fs.announcements_ignored as f64),
        );
    }
    Ok(Row {
        id: "announcement_replay_node".into(),
        attack: "a restarted leader's announcement replayed or forged, against the node".into(),
        how: format!(
            "An on-path relay records the leader's announcements of two starts; in a third run, \
             while the follower tracks (from t = {from_s} s), it sends the follower \
             {ANNOUNCE_REPLAYS_PER_MS} per millisecond: replays of the earlier start's, of this \
             start's and forgeries with fresh start ids. Leader and follower are real nodes on \
             the lockstep clock. Succeeds when the follower uses fewer than 90 % of its frames, \
             or completes, follows or sends anything of a handshake that it does not without \
             the replays."
        ),
        cells,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    #[test]
    fn a_replayed_or_forged_announcement_costs_a_tracking_follower_nothing() {
        let row = announcement_replay_node_row().unwrap();
        for c in &row.cells {
            eprintln!("{} {}: {}", row.id, c.mode.as_str(), c.summary);
            if c.applicable {
                assert!(!c.attacker_succeeds, "{}: {}", c.mode.as_str(), c.summary);
                assert!(c.figures["announcements_ignored"] > 0.0, "{}", c.summary);
            }
        }
    }

    #[test]
    fn a_far_ahead_frame_costs_an_unauthenticated_follower_at_most_70_frames_and_a_session_none() {
        let row = far_ahead_node_row().unwrap();
        for c in &row.cells {
            eprintln!("{}: {}", c.mode.as_str(), c.summary);
            let lost = c.figures["frames_lost"];
            assert!(lost <= 70.0, "{}: {}", c.mode.as_str(), c.summary);
            if c.mode.is_authenticated() {
                assert!(!c.attacker_succeeds, "{}: {}", c.mode.as_str(), c.summary);
                assert_eq!(lost, 0.0);
            }
        }
    }

    #[test]
    fn no_handshake_flood_keeps_a_session_follower_from_its_frames() {
        for flood in [Flood::Hello, Flood::Init, Flood::Challenge] {
            let row = handshake_flood_node_row(flood).unwrap();
            for c in &row.cells {
                eprintln!("{} {}: {}", row.id, c.mode.as_str(), c.summary);
                assert_eq!(c.applicable, c.mode.is_session(), "{}", c.summary);
                assert!(
                    !c.attacker_succeeds,
                    "{} {}: {}",
                    row.id,
                    c.mode.as_str(),
                    c.summary
                );
            }
        }
    }

    #[test]
    fn a_relay_of_the_previous_start_never_steers_the_follower_node() {
        let row = relay_previous_stream_node_row().unwrap();
        for c in &row.cells {
            eprintln!("{}: {}", c.mode.as_str(), c.summary);
            assert!(!c.attacker_succeeds, "{}: {}", c.mode.as_str(), c.summary);
            assert!(c.figures["reference_error_m"] < 0.05, "{}", c.summary);
        }
    }
}
