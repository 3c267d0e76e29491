//! A simulated clock shared by the nodes of one process: they take turns, and time moves on
//! only when every one of them is waiting for it (ROS 2's `use_sim_time`, with the test as
//! the simulator).
//!
//! Each node gets its own [`LockstepClock`] from one [`Lockstep`]. A node *holds the turn*
//! from the moment its clock hands it over until it sleeps; while one node holds it, every
//! other one waits. When the holder sleeps, the turn goes to the waiting node with the
//! earliest wake-up time (the lowest participant number among equal ones); when every node is
//! asleep, time jumps to the earliest wake-up. Nobody waits in real time, so a run is as fast
//! as the machine allows, and since a node's step (open what arrived, control, seal and
//! publish on the in-memory bus) runs alone, every run of the same nodes delivers the same
//! frames at the same steps on any machine, however busy: the records are the same.
//!
//! Rules for a participant:
//! * it is created (with [`Lockstep::participant`]) before any participant's turn can start,
//!   in the same order in every run (that order breaks ties);
//! * until its first clock reading it runs freely (setting up, e.g. subscribing); time does
//!   not move while any participant is setting up;
//! * it blocks only in its clock: a participant that waits on something else (a thread's
//!   join, a socket) while holding the turn stops every other one. It leaves the lockstep by
//!   being dropped (or [`LockstepClock::leave`]), e.g. when its thread ends.
//!
//! A participant that has waited [`STALL_LIMIT`] of real time for its turn panics with the
//! reason, so a participant blocked outside its clock fails a test instead of hanging it.

use super::{Clock, FakeAction};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Real time a participant waits for its turn before it gives up with a panic (a participant
/// blocked outside its clock holds the turn for ever).
pub const STALL_LIMIT: Duration = Duration::from_secs(120);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    /// Created, not yet read its clock: runs freely; time does not move.
    SettingUp,
    /// Waiting for its turn at this monotonic time, ns.
    Waiting(u64),
    /// Holds the turn.
    Running,
    /// Left.
    Done,
}

#[derive(Debug)]
struct State {
    mono_ns: u64,
    wall_ns: i128,
    slots: Vec<Slot>,
    schedule: Vec<(u64, FakeAction)>,
    /// Times the clock jumped forward.
    advances: u64,
    /// Turns handed over.
    turns: u64,
}

impl State {
    /// Hands the turn on when nobody holds it and nobody is setting up: to the waiting
    /// participant due first, moving time to its wake-up if everyone sleeps.
    fn hand_over(&mut self) -> bool {
        if self
            .slots
            .iter()
            .any(|s| matches!(s, Slot::SettingUp | Slot::Running))
        {
            return false;
        }
        let next = self
            .slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| match s {
                Slot::Waiting(wake) => Some((*wake, i)),
                _ => None,
            })
            .min();
        let Some((wake, i)) = next else {
            return false;
        };
        if wake > self.mono_ns {
            self.advance_to(wake);
        }
        self.slots[i] = Slot::Running;
        self.turns += 1;
        true
    }

    fn advance_to(&mut self, mono_ns: u64) {
        let step = mono_ns - self.mono_ns;
        self.mono_ns = mono_ns;
        self.wall_ns += i128::from(step);
        self.advances += 1;
        let (due, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.schedule)
            .into_iter()
            .partition(|(at, _)| *at <= mono_ns);
        self.schedule = later;
        for (_, action) in due {
            match action {
                FakeAction::StepWall(delta) => self.wall_ns += i128::from(delta),
                FakeAction::Set(flag) => flag.store(true, Ordering::SeqCst),
            }
        }
    }
}

#[derive(Debug)]
struct Shared {
    state: Mutex<State>,
    turn: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // Every update leaves the state consistent, so a panic elsewhere does not spoil it.
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The coordinator of a lockstep run: it makes one [`LockstepClock`] per node and holds the
/// schedule of what happens at given instants.
#[derive(Clone, Debug)]
pub struct Lockstep {
    shared: Arc<Shared>,
}

impl Lockstep {
    /// A lockstep run whose wall reading starts at `unix_ns` (monotonic time at 0).
    pub fn new(unix_ns: u64) -> Self {
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    mono_ns: 0,
                    wall_ns: i128::from(unix_ns),
                    slots: Vec::new(),
                    schedule: Vec::new(),
                    advances: 0,
                    turns: 0,
                }),
                turn: Condvar::new(),
            }),
        }
    }

    /// The clock of one more participant (numbered in the order of these calls).
    pub fn participant(&self) -> LockstepClock {
        let mut st = self.shared.lock();
        st.slots.push(Slot::SettingUp);
        LockstepClock {
            shared: self.shared.clone(),
            id: st.slots.len() - 1,
        }
    }

    /// Does `action` when the monotonic time reaches `at` (steps the wall clock as NTP may,
    /// or sets a flag such as a node's stop request).
    pub fn at(&self, at: Duration, action: FakeAction) {
        let at_ns = u64::try_from(at.as_nanos()).unwrap_or(u64::MAX);
        self.shared.lock().schedule.push((at_ns, action));
    }

    /// The monotonic time now.
    pub fn now(&self) -> Duration {
        Duration::from_nanos(self.shared.lock().mono_ns)
    }

    /// The wall reading now, ns since the Unix epoch.
    pub fn unix_ns(&self) -> u64 {
        wall_of(&self.shared.lock())
    }

    /// `(turns handed over, forward jumps of the clock)` so far.
    pub fn counts(&self) -> (u64, u64) {
        let st = self.shared.lock();
        (st.turns, st.advances)
    }
}

fn wall_of(st: &State) -> u64 {
    u64::try_from(st.wall_ns.max(0)).unwrap_or(u64::MAX)
}

/// One participant's clock of a [`Lockstep`] run (see the module docs).
#[derive(Debug)]
pub struct LockstepClock {
    shared: Arc<Shared>,
    id: usize,
}

impl LockstepClock {
    /// The participant's number (its rank among equal wake-up times).
    pub fn id(&self) -> usize {
        self.id
    }

    /// Leaves the run (as dropping the clock does).
    pub fn leave(self) {}

    /// Holds the turn on return: at once if it holds it, else after waiting for it at the
    /// current time (a first reading) or at `wake_ns` (a sleep).
    fn take_turn(&self, wake_ns: Option<u64>) -> MutexGuard<'_, State> {
        let mut st = self.shared.lock();
        match (st.slots[self.id], wake_ns) {
            (Slot::Running, None) => return st,
            (Slot::Done, _) => {
                // A clock used after `leave` cannot happen (it consumes the clock); keep
                // the state as it is.
                return st;
            }
            (_, wake) => {
                let wake = wake.unwrap_or(st.mono_ns);
                st.slots[self.id] = Slot::Waiting(wake);
            }
        }
        if st.hand_over() {
            self.shared.turn.notify_all();
        }
        let since = Instant::now();
        while st.slots[self.id] != Slot::Running {
            let left = STALL_LIMIT.saturating_sub(since.elapsed());
            if left.is_zero() {
                let slots = format!("{:?}", st.slots);
                // Leave before failing, so the others are not stopped by this one too.
                st.slots[self.id] = Slot::Done;
                drop(st);
                panic!(
                    "lockstep clock: participant {} waited {STALL_LIMIT:?} of real time for its \
                     turn; participants: {slots} (one that holds the turn is blocked outside \
                     its clock)",
                    self.id
                );
            }
            st = self
                .shared
                .turn
                .wait_timeout(st, left)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        st
    }
}

impl Drop for LockstepClock {
    fn drop(&mut self) {
        let mut st = self.shared.lock();
        st.slots[self.id] = Slot::Done;
        if st.hand_over() {
            self.shared.turn.notify_all();
        }
    }
}

impl Clock for LockstepClock {
    fn monotonic(&self) -> Duration {
        Duration::from_nanos(self.take_turn(None).mono_ns)
    }

    fn unix_ns(&self) -> u64 {
        wall_of(&self.take_turn(None))
    }

    fn sleep(&self, d: Duration) {
        let now = self.shared.lock().mono_ns;
        let step = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        drop(self.take_turn(Some(now.saturating_add(step))));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    /// Two participants that log (time, who) at each wake-up: every run gives the same log.
    fn two_sleepers() -> Vec<(u128, usize)> {
        let ls = Lockstep::new(1_000);
        let clocks = [ls.participant(), ls.participant()];
        let log = Mutex::new(Vec::new());
        std::thread::scope(|s| {
            for (c, period_us) in clocks.into_iter().zip([300, 200]) {
                let log = &log;
                s.spawn(move || {
                    for _ in 0..5 {
                        c.sleep(Duration::from_micros(period_us));
                        log.lock()
                            .unwrap()
                            .push((c.monotonic().as_micros(), c.id()));
                    }
                });
            }
        });
        log.into_inner().unwrap()
    }

    #[test]
    fn participants_take_turns_in_time_order_and_every_run_is_the_same() {
        let log = two_sleepers();
        let times: Vec<u128> = log.iter().map(|&(t, _)| t).collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "{log:?}");
        // At 600 µs both wake: participant 0 first.
        let at_600: Vec<usize> = log
            .iter()
            .filter(|&&(t, _)| t == 600)
            .map(|&(_, i)| i)
            .collect();
        assert_eq!(at_600, [0, 1], "{log:?}");
        assert_eq!(log.len(), 10);
        for _ in 0..20 {
            assert_eq!(two_sleepers(), log);
        }
    }

    #[test]
    fn time_waits_for_a_participant_that_is_setting_up() {
        let ls = Lockstep::new(0);
        let (fast, slow) = (ls.participant(), ls.participant());
        let seen = Mutex::new(None);
        let seen_by_slow = &seen;
        std::thread::scope(|s| {
            s.spawn(move || {
                fast.sleep(Duration::from_secs(10));
            });
            s.spawn(move || {
                // Real time passes before the first reading; simulated time must not.
                std::thread::sleep(Duration::from_millis(50));
                *seen_by_slow.lock().unwrap() = Some(slow.monotonic());
            });
        });
        assert_eq!(seen.into_inner().unwrap(), Some(Duration::ZERO));
    }

    #[test]
    fn a_left_participant_does_not_hold_time_and_scheduled_actions_fire() {
        let ls = Lockstep::new(5_000_000_000);
        let flag = Arc::new(AtomicBool::new(false));
        ls.at(Duration::from_secs(1), FakeAction::Set(flag.clone()));
        ls.at(Duration::from_secs(2), FakeAction::StepWall(-1_000_000_000));
        let (a, b) = (ls.participant(), ls.participant());
        b.leave();
        a.sleep(Duration::from_millis(1500));
        assert!(flag.load(Ordering::SeqCst));
        assert_eq!(a.unix_ns(), 6_500_000_000);
        a.sleep(Duration::from_secs(1));
        assert_eq!(a.unix_ns(), 6_500_000_000, "stepped back by 1 s at t = 2 s");
        assert_eq!(a.monotonic(), Duration::from_millis(2500));
        drop(a);
        assert_eq!(ls.now(), Duration::from_millis(2500));
    }
}
