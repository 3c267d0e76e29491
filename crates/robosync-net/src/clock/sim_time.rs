//! Simulated time from a physics process in another process (`--use-sim-time`): the node's
//! clock moves only when the physics grants it a turn, so the physics and the commands repeat
//! and a run goes as fast as the machine allows (frames between nodes travel their own links:
//! docs/physics.md, *Lockstep*).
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
//! priority and congestion control of the node's `cmd_vel` commands, so the physics sees a
//! step's command before the request that ends the step.
//!
//! Every wait is bounded: while it waits the node repeats its request every [`RESEND`] (a
//! lost message costs time, never the run), and after [`SimTimeLimits::stall`] of real time
//! without its turn (`start` for the first one) it panics with what it waited for, since a
//! [`Clock`] has no error to return: the node ends (its ROS link stops the robot on the
//! way) instead of hanging.

use super::Clock;
use crate::keyexpr::{sim_grant_key, sim_request_key};
use crate::transport::{Inbox, InboxLimits, Publish, Transport, TransportError, Urgency};
use robosync_ros::{Clock as ClockMsg, Time};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How often a waiting node repeats its request (real time).
pub const RESEND: Duration = Duration::from_millis(200);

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
}

/// A node's clock driven by the physics process's grants (see the module docs).
pub struct SimTimeClock {
    /// Behind a mutex only for `Sync` (an inbox is `Send`); one thread reads it.
    grants: Mutex<Inbox>,
    requests: Mutex<Box<dyn Publish>>,
    origin_unix_ns: u64,
    limits: SimTimeLimits,
    who: String,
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
    pub fn open(
        transport: &dyn Transport,
        fleet: &str,
        id: &str,
        origin_unix_ns: u64,
        limits: SimTimeLimits,
    ) -> Result<Self, TransportError> {
        let grants = transport.subscribe_with(
            &sim_grant_key(fleet, id),
            InboxLimits::with_max_sample_len(64),
        )?;
        let requests = transport.publisher_with(&sim_request_key(fleet, id), Urgency::Control)?;
        Ok(Self {
            grants: Mutex::new(grants),
            requests: Mutex::new(requests),
            origin_unix_ns,
            limits,
            who: format!("node {id} of fleet {fleet}"),
            state: Mutex::new(State {
                now_ns: None,
                turns: 0,
                resent: 0,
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
                    if let Ok(g) = ClockMsg::from_cdr(&bytes) {
                        let t = g.clock.as_ns();
                        if t >= wake_ns {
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

    /// `(turns taken, requests repeated)` so far.
    pub fn counts(&self) -> (u64, u64) {
        let st = self.lock();
        (st.turns, st.resent)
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

    #[test]
    fn a_node_without_physics_fails_with_a_message_instead_of_hanging() {
        let bus = MemoryBus::new();
        let limits = SimTimeLimits {
            start: Duration::from_millis(300),
            stall: Duration::from_millis(300),
        };
        let clock = SimTimeClock::open(&bus, "f", "follower", 0, limits).unwrap();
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
