//! The clocks of a node: a monotonic one for its deadlines and the wall clock for frame time
//! stamps and the fleet's shared origin.
//!
//! A node reads the wall clock once at its start to place the fleet's origin
//! (`origin_unix_ns`) on its monotonic clock; from then on every deadline comes from the
//! monotonic clock, so an NTP step of the wall clock (back or forth) neither stalls the loop
//! nor makes it race. The wall clock is still read for each frame's time stamp and for the
//! latency of each accepted frame (the sender's and the receiver's wall clocks are the only
//! common reference two machines have).
//!
//! [`SystemClock`] is the real one; [`FakeClock`] is a test double whose sleeps advance it
//! at once and whose wall reading a test steps on a schedule; [`Lockstep`] is a simulated
//! clock shared by several nodes of one process, which take turns and let time move only
//! when all of them wait for it ([`lockstep`]), so a run of many nodes gives the same records
//! on any machine. [`SimTimeClock`] is simulated time owned by a physics process elsewhere
//! (`--use-sim-time`, [`sim_time`]): the node steps when the physics grants it a turn.

pub mod lockstep;
pub mod sim_time;

pub use lockstep::{Lockstep, LockstepClock, STALL_LIMIT};
pub use sim_time::{SimTimeClock, SimTimeLimits};

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// What a node needs of time.
pub trait Clock: Send + Sync {
    /// Time on a monotonic clock since an arbitrary fixed instant; never goes back.
    fn monotonic(&self) -> Duration;
    /// Wall-clock time, ns since the Unix epoch (may be stepped either way).
    fn unix_ns(&self) -> u64;
    /// Blocks the caller for `d`.
    fn sleep(&self, d: Duration);
}

/// The machine's clocks: [`Instant`] and [`std::time::SystemTime`].
#[derive(Clone, Copy, Debug)]
pub struct SystemClock {
    start: Instant,
}

impl SystemClock {
    /// The machine's clocks, monotonic time counted from now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn monotonic(&self) -> Duration {
        self.start.elapsed()
    }

    fn unix_ns(&self) -> u64 {
        unix_ns()
    }

    fn sleep(&self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// Something a [`FakeClock`] does when its monotonic time reaches an instant.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub enum FakeAction {
    /// Steps the wall clock by this many ns (negative: back), as NTP may.
    StepWall(i64),
    /// Sets a flag (e.g. a node's stop request).
    Set(Arc<AtomicBool>),
}

#[derive(Debug)]
struct FakeState {
    mono_ns: u64,
    wall_ns: i128,
    schedule: Vec<(u64, FakeAction)>,
    sleeps: u64,
    longest_sleep: Duration,
}

/// A clock for tests: `sleep` advances both readings at once (no real waiting), and scheduled
/// [`FakeAction`]s step the wall clock or set flags when the monotonic time reaches them.
/// It records the number of sleeps and the longest one.
#[derive(Debug)]
pub struct FakeClock {
    state: Mutex<FakeState>,
}

impl FakeClock {
    /// A clock whose wall reading starts at `unix_ns`, monotonic time at 0.
    pub fn new(unix_ns: u64) -> Self {
        Self {
            state: Mutex::new(FakeState {
                mono_ns: 0,
                wall_ns: i128::from(unix_ns),
                schedule: Vec::new(),
                sleeps: 0,
                longest_sleep: Duration::ZERO,
            }),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FakeState> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Does `action` when the monotonic time reaches `at`.
    pub fn at(&self, at: Duration, action: FakeAction) {
        let at_ns = u64::try_from(at.as_nanos()).unwrap_or(u64::MAX);
        self.lock().schedule.push((at_ns, action));
    }

    /// Advances both readings by `d`, doing what is due on the way.
    pub fn advance(&self, d: Duration) {
        let mut st = self.lock();
        let step = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        st.mono_ns = st.mono_ns.saturating_add(step);
        st.wall_ns += i128::from(step);
        let now = st.mono_ns;
        let due: Vec<FakeAction> = {
            let (due, later): (Vec<_>, Vec<_>) =
                st.schedule.drain(..).partition(|(at, _)| *at <= now);
            st.schedule = later;
            due.into_iter().map(|(_, a)| a).collect()
        };
        for a in due {
            match a {
                FakeAction::StepWall(delta) => st.wall_ns += i128::from(delta),
                FakeAction::Set(flag) => flag.store(true, Ordering::SeqCst),
            }
        }
    }

    /// Sleeps taken so far.
    pub fn sleeps(&self) -> u64 {
        self.lock().sleeps
    }

    /// The longest single sleep taken so far.
    pub fn longest_sleep(&self) -> Duration {
        self.lock().longest_sleep
    }
}

impl Clock for FakeClock {
    fn monotonic(&self) -> Duration {
        Duration::from_nanos(self.lock().mono_ns)
    }

    fn unix_ns(&self) -> u64 {
        u64::try_from(self.lock().wall_ns.max(0)).unwrap_or(u64::MAX)
    }

    fn sleep(&self, d: Duration) {
        {
            let mut st = self.lock();
            st.sleeps += 1;
            st.longest_sleep = st.longest_sleep.max(d);
        }
        self.advance(d);
    }
}

/// Nanoseconds since the Unix epoch on this machine's clock (0 before 1970).
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fake_clock_steps_its_wall_reading_on_schedule_and_never_its_monotonic_one() {
        let c = FakeClock::new(1_000_000_000);
        let flag = Arc::new(AtomicBool::new(false));
        c.at(
            Duration::from_millis(10),
            FakeAction::StepWall(-500_000_000),
        );
        c.at(Duration::from_millis(20), FakeAction::Set(flag.clone()));
        c.sleep(Duration::from_millis(5));
        assert_eq!(c.unix_ns(), 1_005_000_000);
        c.sleep(Duration::from_millis(5));
        assert_eq!(c.unix_ns(), 510_000_000);
        assert_eq!(c.monotonic(), Duration::from_millis(10));
        assert!(!flag.load(Ordering::SeqCst));
        c.sleep(Duration::from_millis(15));
        assert!(flag.load(Ordering::SeqCst));
        assert_eq!(
            (c.sleeps(), c.longest_sleep()),
            (3, Duration::from_millis(15))
        );
    }

    #[test]
    fn the_system_clock_is_monotonic() {
        let c = SystemClock::new();
        let a = c.monotonic();
        c.sleep(Duration::from_millis(1));
        assert!(c.monotonic() > a);
        assert!(c.unix_ns() > 1_600_000_000_000_000_000);
    }
}
