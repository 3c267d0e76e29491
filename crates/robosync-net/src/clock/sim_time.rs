//! Simulated time from a physics process in another process (`--use-sim-time`): the node's
//! clock moves only when the physics grants it a turn, and a turn starts only once every
//! frame the other nodes published before it has arrived, so a run repeats exactly and goes
//! as fast as the machine allows (docs/physics.md, *Lockstep*).
//!
//! The protocol (docs/physics.md, *Lockstep*), over any [`Transport`]; every message is a
//! `rosgraph_msgs/msg/Clock` in CDR ([`robosync_ros::Clock`]):
//!
//! ```text
//! node <id>                                                  physics
//!   │ request: "wake me at t"  robosync/<fleet>/<id>/clock/physics  │
//!   │ ───────────────────────────────────────────────────────────▶ │ steps the world to the
//!   │                                                              │ earliest request, then
//!   │ grant: "it is t, your turn" robosync/<fleet>/physics/clock/<id>   grants turns at t one
//!   │ ◀─────────────────────────────────────────────────────────── │ node at a time
//!   │ (the node's step: read odometry, control, publish cmd_vel)  │
//!   │ request: "wake me at t + step"                               │
//! ```
//!
//! The first reading of the clock asks for a turn at 0. A node that leaves asks for the
//! largest time there is ([`robosync_ros::Time::MAX`]). Requests go on a publisher with the
//! priority and congestion control of the node's `cmd_vel` commands and of its frames in a
//! lockstep physics run, so the physics sees a step's command before the request that ends
//! the step.
//!
//! Frames go node to node, not through the physics, so a grant alone does not say that the
//! frames of the turns before it have arrived. Every node therefore also hears the other
//! nodes' requests ([`SimTimeClock::open`] with their ids): a peer's request travels the
//! same link, at the same priority, after the frames of the turn it ends, so once a node
//! has heard it those frames are in its inboxes. A grant ([`Grant`]) names, for every other
//! node of the lockstep, the request the physics holds from it (the end of its latest
//! turn); the node's turn starts when it has heard each of them. Which frames a node opens
//! in a turn is then the same in every run.
//!
//! Every wait is bounded: while it waits the node repeats its request every [`RESEND`] (a
//! lost message costs time, never the run), and after [`SimTimeLimits::stall`] of real time
//! without its turn (`start` for the first one) it panics with what it waited for, since a
//! [`Clock`] has no error to return: the node ends (its ROS link stops the robot on the
//! way) instead of hanging.

use super::Clock;
use crate::keyexpr::{sim_grant_key, sim_request_key};
use crate::transport::{Inbox, InboxLimits, Publish, Transport, TransportError, Urgency};
use robosync_ros::cdr::{CdrError, Reader, Writer};
use robosync_ros::{Clock as ClockMsg, Time};
use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How often a waiting node repeats its request (real time).
pub const RESEND: Duration = Duration::from_millis(200);

/// How long a node waits to hear the last request of a peer that has left (real time): a
/// peer that has left sends it three times and never again, so this wait is bounded short.
pub const LEFT_PEER_WAIT: Duration = Duration::from_secs(1);

/// The largest grant a node takes, bytes (a few hundred peers with their names).
pub const GRANT_MAX_LEN: usize = 16 * 1024;

/// The type name of a [`Grant`] in CDR errors.
pub const GRANT_TYPE: &str = "robosync/msg/LockstepGrant";

/// A turn granted by the physics: the time of the turn and, for every other node of the
/// lockstep, the time of the last request the physics has from it.
///
/// In CDR it is a `rosgraph_msgs/msg/Clock` followed by a sequence:
///
/// ```text
/// builtin_interfaces/Time clock          the turn's time (a Clock's 12 bytes)
/// Peer[] peers                           uint32 count, then per peer:
///   string node                            its id
///   builtin_interfaces/Time requested      its request the physics holds
/// ```
///
/// A bare `Clock` (12 bytes) is a grant with no peers.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Grant {
    /// The turn's time.
    pub clock: Time,
    /// `(node, the time it asked for)` of every other node of the lockstep.
    pub peers: Vec<(String, Time)>,
}

impl Grant {
    /// The CDR bytes (little-endian).
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        w.i32(self.clock.sec);
        w.u32(self.clock.nanosec);
        w.u32(self.peers.len() as u32);
        for (node, t) in &self.peers {
            w.string(node);
            w.i32(t.sec);
            w.u32(t.nanosec);
        }
        w.finish()
    }

    /// Decodes CDR bytes (either byte order); a bare `Clock` has no peers.
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes, GRANT_TYPE)?;
        let clock = read_time(&mut r, "clock")?;
        let mut peers = Vec::new();
        let payload_len = bytes.len().saturating_sub(4);
        if payload_len >= r.offset() + 4 {
            let n = r.u32("peers.len")?;
            // Each peer takes at least 16 bytes: a count larger than the message is refused
            // before anything is allocated for it.
            if n as usize > bytes.len() / 16 {
                return Err(CdrError::Truncated {
                    type_name: GRANT_TYPE,
                    field: "peers",
                    offset: r.offset(),
                    need: n as usize * 16,
                    len: bytes.len(),
                });
            }
            for _ in 0..n {
                let node = r.string("peers.node")?;
                peers.push((node, read_time(&mut r, "peers.requested")?));
            }
        }
        r.finish()?;
        Ok(Self { clock, peers })
    }
}

fn read_time(r: &mut Reader<'_>, field: &'static str) -> Result<Time, CdrError> {
    let sec = r.i32(field)?;
    let at = r.offset();
    let nanosec = r.u32(field)?;
    if nanosec >= 1_000_000_000 {
        return Err(CdrError::OutOfRange {
            type_name: GRANT_TYPE,
            field,
            offset: at,
        });
    }
    Ok(Time { sec, nanosec })
}

/// How long a node waits for a turn before it gives up (real time).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimTimeLimits {
    /// For the first turn (the physics process and every other node are starting).
    pub start: Duration,
    /// For every later turn.
    pub stall: Duration,
}

impl Default for SimTimeLimits {
    fn default() -> Self {
        Self {
            start: Duration::from_secs(120),
            stall: Duration::from_secs(30),
        }
    }
}

#[derive(Debug)]
struct State {
    /// Simulated time of the turn the node holds, ns (`None` before the first).
    now_ns: Option<u64>,
    turns: u64,
    resent: u64,
    /// Turns that waited for a peer's request after their grant had come.
    waited_for_peers: u64,
    /// Peers that had left and whose last request was not heard within [`LEFT_PEER_WAIT`].
    unheard_left: u64,
}

/// What a node hears of another node's requests.
struct Peer {
    inbox: Inbox,
    /// The latest time it asked for, ns (requests only move forward).
    heard_ns: Option<u64>,
}

impl Peer {
    /// Notes one request (a malformed one is ignored).
    fn note(&mut self, bytes: &[u8]) {
        if let Ok(m) = ClockMsg::from_cdr(bytes) {
            let t = m.clock.as_ns();
            self.heard_ns = Some(self.heard_ns.map_or(t, |h| h.max(t)));
        }
    }

    /// Takes every request that has arrived.
    fn drain(&mut self) {
        while let Some(b) = self.inbox.try_recv() {
            self.note(&b);
        }
    }

    fn has_heard(&self, t_ns: u64) -> bool {
        self.heard_ns.is_some_and(|h| h >= t_ns)
    }
}

/// A node's clock driven by the physics process's grants (see the module docs).
pub struct SimTimeClock {
    /// Behind a mutex only for `Sync` (an inbox is `Send`); one thread reads it.
    grants: Mutex<Inbox>,
    requests: Mutex<Box<dyn Publish>>,
    origin_unix_ns: u64,
    limits: SimTimeLimits,
    who: String,
    /// The other nodes' requests, by id.
    peers: Mutex<BTreeMap<String, Peer>>,
    state: Mutex<State>,
}

impl std::fmt::Debug for SimTimeClock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimTimeClock")
            .field("who", &self.who)
            .finish_non_exhaustive()
    }
}

impl SimTimeClock {
    /// The clock of node `id` of fleet `fleet` on `transport`; simulated time 0 is wall time
    /// `origin_unix_ns` (the run's origin), so frame time stamps read as in a real run.
    /// `peers`: the other nodes that may send this one frames (the fleet's robots); the node
    /// hears their requests, and a turn waits for the ones its grant names (see the module
    /// docs). A peer a grant names that is not among them is not waited for.
    pub fn open(
        transport: &dyn Transport,
        fleet: &str,
        id: &str,
        peers: &[&str],
        origin_unix_ns: u64,
        limits: SimTimeLimits,
    ) -> Result<Self, TransportError> {
        // Subscribed before the first request is sent, so that a peer's request that ends a
        // turn is never one this node could have missed but for its resends.
        let mut heard = BTreeMap::new();
        for &p in peers.iter().filter(|&&p| p != id) {
            let inbox = transport.subscribe_with(
                &sim_request_key(fleet, p),
                InboxLimits::with_max_sample_len(64),
            )?;
            heard.insert(
                p.to_string(),
                Peer {
                    inbox,
                    heard_ns: None,
                },
            );
        }
        let grants = transport.subscribe_with(
            &sim_grant_key(fleet, id),
            InboxLimits::with_max_sample_len(GRANT_MAX_LEN),
        )?;
        let requests = transport.publisher_with(&sim_request_key(fleet, id), Urgency::Control)?;
        Ok(Self {
            grants: Mutex::new(grants),
            requests: Mutex::new(requests),
            origin_unix_ns,
            limits,
            who: format!("node {id} of fleet {fleet}"),
            peers: Mutex::new(heard),
            state: Mutex::new(State {
                now_ns: None,
                turns: 0,
                resent: 0,
                waited_for_peers: 0,
                unheard_left: 0,
            }),
        })
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn request(&self, wake_ns: u64) {
        let msg = ClockMsg {
            clock: time_of(wake_ns),
        };
        let publisher = self
            .requests
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        // A failed put is retried with the next resend; the stall limit bounds the wait.
        let _ = publisher.put(&msg.to_cdr());
    }

    /// Asks for a turn at `wake_ns` and waits for it; returns the time granted.
    fn wait_for(&self, wake_ns: u64, first: bool) -> u64 {
        self.request(wake_ns);
        let limit = if first {
            self.limits.start
        } else {
            self.limits.stall
        };
        let since = Instant::now();
        let mut last_sent = Instant::now();
        loop {
            let waited = since.elapsed();
            if waited >= limit {
                panic!(
                    "sim time: {} asked the physics process for a turn at t = {:.3} s and got \
                     none in {limit:?} of real time; is robosync-physics running with this \
                     node in --lockstep, on an endpoint this node connects to?",
                    self.who,
                    wake_ns as f64 * 1e-9
                );
            }
            let slice = RESEND
                .saturating_sub(last_sent.elapsed())
                .min(limit - waited);
            let got = self
                .grants
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .recv_timeout(slice);
            match got {
                Some(bytes) => {
                    // Stale grants (a repeat of an earlier turn) and malformed ones wait on.
                    if let Ok(g) = Grant::from_cdr(&bytes) {
                        let t = g.clock.as_ns();
                        if t >= wake_ns {
                            self.hear_peers(&g, since, limit);
                            return t;
                        }
                    }
                }
                None => {
                    if last_sent.elapsed() >= RESEND {
                        self.request(wake_ns);
                        self.lock().resent += 1;
                        last_sent = Instant::now();
                    }
                }
            }
        }
    }

    /// Waits until this node has heard, from every peer `grant` names, the request the
    /// physics holds from it: then every frame the peer published before it is in this
    /// node's inboxes. A peer that has not left is waiting for its own turn and repeats its
    /// request every [`RESEND`]; one that has left is waited for [`LEFT_PEER_WAIT`] at most.
    fn hear_peers(&self, grant: &Grant, since: Instant, limit: Duration) {
        let mut peers = self
            .peers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut waited = false;
        for (node, asked) in &grant.peers {
            let Some(peer) = peers.get_mut(node) else {
                continue;
            };
            let asked_ns = asked.as_ns();
            let left = *asked == Time::MAX;
            let start = Instant::now();
            peer.drain();
            while !peer.has_heard(asked_ns) {
                waited = true;
                if left && start.elapsed() >= LEFT_PEER_WAIT {
                    self.lock().unheard_left += 1;
                    break;
                }
                if since.elapsed() >= limit {
                    panic!(
                        "sim time: {} was granted its turn but did not hear node {node} ask \
                         for t = {:.3} s within {limit:?} of real time (its request goes to \
                         this node too, over the link its frames take)",
                        self.who,
                        asked_ns as f64 * 1e-9
                    );
                }
                if let Some(b) = peer.inbox.recv_timeout(RESEND) {
                    peer.note(&b);
                    peer.drain();
                }
            }
        }
        // The other peers' inboxes are kept short.
        for p in peers.values_mut() {
            p.drain();
        }
        if waited {
            self.lock().waited_for_peers += 1;
        }
    }

    /// `(turns taken, requests repeated)` so far.
    pub fn counts(&self) -> (u64, u64) {
        let st = self.lock();
        (st.turns, st.resent)
    }

    /// `(turns that waited to hear a peer after their grant, peers that had left and were
    /// not heard)` so far.
    pub fn peer_waits(&self) -> (u64, u64) {
        let st = self.lock();
        (st.waited_for_peers, st.unheard_left)
    }

    /// The simulated time of the turn the node holds, waiting for the first turn if needed.
    fn now_ns(&self) -> u64 {
        if let Some(t) = self.lock().now_ns {
            return t;
        }
        let t = self.wait_for(0, true);
        let mut st = self.lock();
        st.now_ns = Some(t);
        st.turns += 1;
        t
    }
}

fn time_of(ns: u64) -> Time {
    if ns >= Time::MAX.as_ns() {
        Time::MAX
    } else {
        Time::from_ns(ns)
    }
}

impl Clock for SimTimeClock {
    fn monotonic(&self) -> Duration {
        Duration::from_nanos(self.now_ns())
    }

    fn unix_ns(&self) -> u64 {
        self.origin_unix_ns.saturating_add(self.now_ns())
    }

    fn sleep(&self, d: Duration) {
        let now = self.now_ns();
        let step = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        if step == 0 {
            return;
        }
        let wake = now.saturating_add(step).min(Time::MAX.as_ns() - 1);
        let t = self.wait_for(wake, false);
        let mut st = self.lock();
        st.now_ns = Some(t);
        st.turns += 1;
    }
}

impl Drop for SimTimeClock {
    /// Leaves the run: asks for the largest time there is, so the physics waits no more.
    fn drop(&mut self) {
        for _ in 0..3 {
            self.request(Time::MAX.as_ns());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::MemoryBus;
    use std::sync::Arc;

    /// A physics stand-in: grants `id` every turn it asks for until it leaves; returns the
    /// requested times.
    fn grant_all(bus: Arc<MemoryBus>, fleet: &str, id: &str) -> std::thread::JoinHandle<Vec<u64>> {
        let requests = bus.subscribe(&sim_request_key(fleet, id)).unwrap();
        let grants = bus.publisher(&sim_grant_key(fleet, id)).unwrap();
        std::thread::spawn(move || {
            let mut asked = Vec::new();
            while let Some(b) = requests.recv_timeout(Duration::from_secs(10)) {
                let t = ClockMsg::from_cdr(&b).unwrap().clock;
                if t == Time::MAX {
                    break;
                }
                asked.push(t.as_ns());
                grants.put(&ClockMsg { clock: t }.to_cdr()).unwrap();
            }
            asked
        })
    }

    #[test]
    fn a_node_moves_only_on_its_grants_and_leaves_at_the_end() {
        let bus = Arc::new(MemoryBus::new());
        let physics = grant_all(bus.clone(), "f", "follower");
        let clock = SimTimeClock::open(
            bus.as_ref(),
            "f",
            "follower",
            &[],
            1_000_000_000,
            SimTimeLimits::default(),
        )
        .unwrap();
        assert_eq!(clock.monotonic(), Duration::ZERO);
        assert_eq!(clock.unix_ns(), 1_000_000_000);
        clock.sleep(Duration::from_millis(10));
        clock.sleep(Duration::ZERO);
        clock.sleep(Duration::from_millis(5));
        assert_eq!(clock.monotonic(), Duration::from_millis(15));
        assert_eq!(clock.unix_ns(), 1_015_000_000);
        assert_eq!(clock.counts().0, 3);
        drop(clock);
        assert_eq!(physics.join().unwrap(), [0, 10_000_000, 15_000_000]);
    }

    /// The bytes `python/robosync/physics/cdr.py` writes for the same grant
    /// (`python/tests/test_physics.py` holds the same literal).
    const GRANT_BYTES: &str =
        "00010000010000000065cd1d01000000070000006c656164657200000200000000000000";

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn a_grant_is_a_clock_with_its_peers_and_reads_back() {
        let g = Grant {
            clock: Time::from_ns(1_500_000_000),
            peers: vec![("leader".into(), Time::from_ns(2_000_000_000))],
        };
        assert_eq!(hex(&g.to_cdr()), GRANT_BYTES);
        assert_eq!(Grant::from_cdr(&g.to_cdr()).unwrap(), g);
        // A bare Clock is a grant without peers; a Clock reader sees the turn's time.
        let bare = ClockMsg { clock: g.clock }.to_cdr();
        assert_eq!(Grant::from_cdr(&bare).unwrap().peers, []);
        assert_eq!(
            ClockMsg::from_cdr(&g.to_cdr()[..12]).unwrap().clock,
            g.clock
        );
        // A count larger than the message is refused, not allocated.
        let mut big = g.to_cdr();
        big[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(Grant::from_cdr(&big).is_err());
        assert!(Grant::from_cdr(&g.to_cdr()[..30]).is_err());
    }

    #[test]
    fn a_turn_starts_only_once_the_peers_named_in_its_grant_are_heard() {
        let bus = Arc::new(MemoryBus::new());
        let requests = bus.subscribe(&sim_request_key("f", "follower")).unwrap();
        let grants = bus.publisher(&sim_grant_key("f", "follower")).unwrap();
        let clock = SimTimeClock::open(
            bus.as_ref(),
            "f",
            "follower",
            &["leader", "follower"],
            0,
            SimTimeLimits::default(),
        )
        .unwrap();
        let leader = bus.publisher(&sim_request_key("f", "leader")).unwrap();
        let frames = bus.subscribe("frames").unwrap();
        let frame_pub = bus.publisher("frames").unwrap();
        let physics = std::thread::spawn(move || {
            requests.recv_timeout(Duration::from_secs(10)).unwrap();
            // The grant names the leader's request at 5 ms; it comes 300 ms later, after a
            // frame of the leader's turn.
            let g = Grant {
                clock: Time::from_ns(0),
                peers: vec![
                    ("leader".into(), Time::from_ns(5_000_000)),
                    ("ghost".into(), Time::from_ns(1)),
                ],
            };
            grants.put(&g.to_cdr()).unwrap();
            std::thread::sleep(Duration::from_millis(300));
            frame_pub.put(b"frame").unwrap();
            leader
                .put(
                    &ClockMsg {
                        clock: Time::from_ns(5_000_000),
                    }
                    .to_cdr(),
                )
                .unwrap();
        });
        let since = Instant::now();
        assert_eq!(clock.monotonic(), Duration::ZERO);
        assert!(since.elapsed() >= Duration::from_millis(300));
        assert_eq!(frames.try_recv().as_deref(), Some(&b"frame"[..]));
        assert_eq!(clock.peer_waits(), (1, 0));
        physics.join().unwrap();
    }

    #[test]
    fn a_node_without_physics_fails_with_a_message_instead_of_hanging() {
        let bus = MemoryBus::new();
        let limits = SimTimeLimits {
            start: Duration::from_millis(300),
            stall: Duration::from_millis(300),
        };
        let clock = SimTimeClock::open(&bus, "f", "follower", &[], 0, limits).unwrap();
        let requests = bus.subscribe(&sim_request_key("f", "follower")).unwrap();
        let e = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| clock.monotonic()))
            .unwrap_err();
        let msg = e.downcast_ref::<String>().unwrap();
        assert!(
            msg.contains("robosync-physics") && msg.contains("t = 0.000 s"),
            "{msg}"
        );
        // The request was repeated while it waited (at least once in 300 ms).
        assert!(!requests.is_empty());
    }
}
