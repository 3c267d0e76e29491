//! Nodes of one process stepped in turn on one thread ([`run_nodes_in_turn`]): the lockstep
//! clock's order without its threads.
//!
//! On a [`Lockstep`](crate::clock::Lockstep) every node is a thread and every step a handover
//! of the turn between threads: a context switch, which costs far more than the step itself
//! (tens of µs against about 2 µs on a shared 2-core machine). Here one thread holds every
//! node and runs, again and again, the step whose deadline comes first (the lowest node
//! number among equal ones, as the lockstep's participant order), the one clock set to that
//! deadline: the same steps in the same order on the same simulated time, so the records are
//! those of the same nodes on a lockstep clock, at the cost of the steps alone. The
//! transport must deliver at once, as the in-memory bus does.

use super::node_loop::NodeLoop;
use super::{run_node_checked, NodeConfig, NodeError, NodeEvent, NodeObserver, NodeRecord};
use crate::clock::Clock;
use crate::transport::MemoryBus;
use robosync_scenario::Scenario;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// The one clock of nodes run in turn: monotonic time set by the driver, the wall clock
/// `start_unix_ns` ahead of it.
struct TurnClock {
    mono_ns: AtomicU64,
    start_unix_ns: u64,
}

impl Clock for TurnClock {
    fn monotonic(&self) -> Duration {
        Duration::from_nanos(self.mono_ns.load(Ordering::Relaxed))
    }

    fn unix_ns(&self) -> u64 {
        self.start_unix_ns
            .saturating_add(self.mono_ns.load(Ordering::Relaxed))
    }

    fn sleep(&self, d: Duration) {
        let d = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.mono_ns.fetch_add(d, Ordering::Relaxed);
    }
}

/// Runs one node per configuration of `configs` on `bus`, on one thread, each step when its
/// deadline comes on one simulated clock (monotonic time 0 at the wall reading
/// `start_unix_ns`); `observers` is empty or one observer per configuration, and `at` is
/// told of the clock's new time before each step that moves it. Returns the records in the
/// order of `configs`: those of the same nodes on a lockstep clock started at
/// `start_unix_ns` (module docs).
pub fn run_nodes_in_turn(
    scenario: &Scenario,
    configs: &[NodeConfig],
    bus: &MemoryBus,
    start_unix_ns: u64,
    observers: &[&dyn NodeObserver],
    mut at: impl FnMut(Duration),
) -> Result<Vec<NodeRecord>, NodeError> {
    let clock = TurnClock {
        mono_ns: AtomicU64::new(0),
        start_unix_ns,
    };
    let never = AtomicBool::new(false);
    let quiet: fn(&NodeEvent) = |_| {};
    let mut nodes = Vec::with_capacity(configs.len());
    for (i, c) in configs.iter().enumerate() {
        run_node_checked(scenario, c)?;
        let observer = observers.get(i).copied();
        nodes.push(NodeLoop::new(
            scenario, c, bus, &clock, &never, quiet, observer,
        )?);
    }
    for n in &mut nodes {
        n.started();
    }
    loop {
        let next = nodes
            .iter()
            .enumerate()
            .filter_map(|(i, n)| n.next_deadline().map(|d| (d, i)))
            .min();
        let Some((due, i)) = next else {
            break;
        };
        let now = i128::from(clock.mono_ns.load(Ordering::Relaxed));
        if due > now {
            let due_ns = u64::try_from(due).unwrap_or(u64::MAX);
            at(Duration::from_nanos(due_ns));
            clock.mono_ns.store(due_ns, Ordering::Relaxed);
        }
        nodes[i].step(due.max(now))?;
    }
    nodes.into_iter().map(|n| n.finish("completed")).collect()
}
