//! The node processes of a [`Fleet`]: each started from the node binary with its standard
//! error relayed line by line, looked at without waiting, killed (SIGKILL by its handle),
//! stopped (SIGTERM by its pid, a grace period, then a kill), frozen and let run again
//! (SIGSTOP and SIGCONT, for a fault run).

use super::{system, Fleet, FleetError, PlannedNode, WaitEnd};
use std::ffi::OsString;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

impl Fleet {
    /// Starts one process of `node` with `args`, its standard error relayed line by line.
    pub(crate) fn start_node(
        &mut self,
        exe: &Path,
        node: &PlannedNode,
        args: Vec<OsString>,
        feed: bool,
    ) -> Result<u32, FleetError> {
        let mut cmd = Command::new(exe);
        cmd.args(args).stdin(Stdio::null()).stderr(Stdio::piped());
        if feed {
            cmd.arg("--live-feed").stdout(Stdio::piped());
        } else {
            cmd.stdout(Stdio::null());
        }
        let mut c = cmd.spawn().map_err(system("starting a node"))?;
        if let Some(err) = c.stderr.take() {
            self.relays.push(relay_lines(node.id.clone(), err));
        }
        let pid = c.id();
        self.children.push((node.id.clone(), c));
        self.records.push((node.record.clone(), node.mcap.clone()));
        Ok(pid)
    }

    /// Kills running process `i` (SIGKILL, by its handle), reaps it and takes it out of the
    /// running ones.
    pub(crate) fn kill_node(&mut self, i: usize) {
        let (_, mut c) = self.children.remove(i);
        let _ = c.kill();
        let _ = c.wait();
    }

    /// Why a wait ends now, if it does: every node has exited (their relayed output then
    /// complete), the deadline has passed, `stop` is set or a node has failed, in that order.
    pub(crate) fn ended(&mut self, stop: &AtomicBool) -> Option<WaitEnd> {
        if self.poll() == 0 {
            self.join_relays();
            return Some(WaitEnd::Exited);
        }
        if self.start.elapsed() > self.deadline {
            return Some(WaitEnd::TimedOut);
        }
        if stop.load(Ordering::SeqCst) {
            return Some(WaitEnd::Stopped);
        }
        if !self.failed.is_empty() {
            return Some(WaitEnd::Failed);
        }
        None
    }

    /// Looks at every node once, noting those that failed; returns how many still run.
    pub(crate) fn poll(&mut self) -> usize {
        let mut running = 0;
        for (id, c) in self.children.iter_mut() {
            match c.try_wait() {
                Ok(Some(status)) if !status.success() => {
                    if !self.failed.contains(id) {
                        self.failed.push(id.clone());
                    }
                }
                Ok(Some(_)) => {}
                Ok(None) => running += 1,
                Err(_) => self.failed.push(id.clone()),
            }
        }
        running
    }

    /// Asks every running node to stop (SIGTERM to its pid), waits up to `grace` for them,
    /// then kills the rest by their pid; those killed or exiting with failure count as failed.
    pub fn stop(&mut self, grace: Duration) {
        terminate(&mut self.children);
        let stragglers = reap(&mut self.children, grace);
        for id in stragglers {
            if !self.failed.contains(&id) {
                self.failed.push(id);
            }
        }
        self.join_relays();
    }

    /// Waits for the copies of the exited nodes' standard error to end (each ends when its
    /// node's pipe closes), so that every line a node wrote is out before the caller prints.
    pub(crate) fn join_relays(&mut self) {
        for r in self.relays.drain(..) {
            let _ = r.join();
        }
    }
}

/// The longest line a node's standard error passes through whole, bytes; a longer one is
/// cut into pieces of this size, each prefixed.
pub const RELAY_LINE_MAX: usize = 16 * 1024;

/// Copies a node's standard error to the fleet's, one whole line per write, each line
/// starting with `id: ` (added when the node did not start it so): lines of nodes that
/// write at the same time never mix.
fn relay_lines(id: String, from: ChildStderr) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut reader = BufReader::new(from);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match (&mut reader)
                .take(RELAY_LINE_MAX as u64)
                .read_until(b'\n', &mut buf)
            {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
            let text = String::from_utf8_lossy(&buf);
            let text = text.trim_end_matches(['\n', '\r']);
            let line = prefixed_line(&id, text);
            let _ = std::io::stderr().lock().write_all(line.as_bytes());
        }
    })
}

/// `text` as a line of node `id`'s output: `id: text\n`, unless it already starts with `id:`.
fn prefixed_line(id: &str, text: &str) -> String {
    let own = text
        .strip_prefix(id)
        .is_some_and(|rest| rest.starts_with(':'));
    if own {
        format!("{text}\n")
    } else {
        format!("{id}: {text}\n")
    }
}

/// A signal a fleet sends to one of its processes.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Sig {
    /// SIGTERM: stop cleanly.
    Term,
    /// SIGSTOP: freeze.
    Stop,
    /// SIGCONT: run again.
    Cont,
}

/// `sig` to `pid` (a process this fleet started; nothing elsewhere, and nothing off Unix).
pub(crate) fn signal(pid: u32, sig: Sig) {
    #[cfg(unix)]
    if let Ok(pid) = i32::try_from(pid) {
        use nix::sys::signal::Signal;
        let s = match sig {
            Sig::Term => Signal::SIGTERM,
            Sig::Stop => Signal::SIGSTOP,
            Sig::Cont => Signal::SIGCONT,
        };
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), s);
    }
    #[cfg(not(unix))]
    let _ = (pid, sig);
}

/// SIGTERM to every child still running (by its pid), so it stops its robot cleanly.
fn terminate(children: &mut [(String, Child)]) {
    for (_, c) in children.iter_mut() {
        if let Ok(None) = c.try_wait() {
            #[cfg(unix)]
            signal(c.id(), Sig::Term);
            #[cfg(not(unix))]
            let _ = c.kill();
        }
    }
}

/// Waits up to `grace` for the children, then kills the rest (by their handle, that is their
/// pid); returns the ids of those that had to be killed or exited with failure.
fn reap(children: &mut [(String, Child)], grace: Duration) -> Vec<String> {
    let until = Instant::now() + grace;
    let mut bad = Vec::new();
    for (id, c) in children.iter_mut() {
        loop {
            match c.try_wait() {
                Ok(Some(s)) => {
                    if !s.success() {
                        bad.push(id.clone());
                    }
                    break;
                }
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(20)),
                _ => {
                    let _ = c.kill();
                    let _ = c.wait();
                    bad.push(id.clone());
                    break;
                }
            }
        }
    }
    bad
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::super::STOP_GRACE;
    use super::*;

    #[test]
    fn a_node_line_starts_with_the_node_name_once() {
        assert_eq!(
            prefixed_line("leader", "leader: started"),
            "leader: started\n"
        );
        assert_eq!(
            prefixed_line("leader", "thread 'main' panicked"),
            "leader: thread 'main' panicked\n"
        );
        // Another node's name, or the name as a word's start, is not the prefix.
        assert_eq!(prefixed_line("f1", "f10: started"), "f1: f10: started\n");
    }

    #[cfg(unix)]
    fn fleet_of(commands: &[(&str, &str)]) -> Fleet {
        Fleet {
            children: commands
                .iter()
                .map(|(id, script)| {
                    let c = Command::new("sh").args(["-c", script]).spawn().unwrap();
                    (id.to_string(), c)
                })
                .collect(),
            relays: Vec::new(),
            records: Vec::new(),
            failed: Vec::new(),
            start: Instant::now(),
            deadline: Duration::from_secs(60),
            origin_unix_ns: 0,
        }
    }

    #[cfg(unix)]
    #[test]
    fn a_failed_node_ends_the_wait_and_stopping_ends_the_rest_by_pid() {
        // `bad` fails two seconds in, so that `ok` has exited by then even on a loaded
        // machine (stopping a node still running counts it as failed).
        let mut fleet = fleet_of(&[
            ("ok", "exit 0"),
            ("bad", "sleep 2; exit 3"),
            ("slow", "sleep 60"),
        ]);
        let stop = AtomicBool::new(false);
        assert_eq!(fleet.wait(&stop), WaitEnd::Failed);
        assert_eq!(fleet.failed(), ["bad".to_string()]);
        fleet.stop(STOP_GRACE);
        // SIGTERM ends `sleep` long before the grace period; a signal is a failure. Each
        // node is named once.
        assert_eq!(fleet.failed(), ["bad".to_string(), "slow".into()]);
        assert!(fleet.elapsed_s() < STOP_GRACE.as_secs_f64() + 50.0);
    }

    #[cfg(unix)]
    #[test]
    fn the_wait_ends_when_every_node_has_exited_or_the_flag_is_set() {
        let mut fleet = fleet_of(&[("a", "exit 0"), ("b", "exit 0")]);
        let stop = AtomicBool::new(false);
        assert_eq!(fleet.wait(&stop), WaitEnd::Exited);
        assert!(fleet.failed().is_empty());

        let mut fleet = fleet_of(&[("a", "sleep 60")]);
        stop.store(true, Ordering::SeqCst);
        assert_eq!(fleet.wait(&stop), WaitEnd::Stopped);
        fleet.stop(STOP_GRACE);
        assert_eq!(fleet.failed(), ["a".to_string()]);
    }
}
