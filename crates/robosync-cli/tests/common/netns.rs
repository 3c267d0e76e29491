//! Hosts of a test as network namespaces joined by veth pairs (needs root and `ip netns`):
//! a hub namespace with one veth pair to each spoke namespace, hub `10.N.k.1/24` and spoke
//! `k` `10.N.k.2/24` (its interface `eth0`). The namespaces carry the test process's id
//! and are deleted on drop, after the processes started in them are killed by their
//! handles, even when the test fails.

use super::{spawn_piped, BIN};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Zenoh settings for quick recovery (`--zenoh-config`): a lost peer or router is noticed
/// after 1 s without traffic (keep-alives every 250 ms), a connection attempt gives up after
/// 1 s, and a connector retries every 100–200 ms.
pub const RECOVERY_JSON5: &str = r#"{
  transport: {
    link: { tx: { lease: 1000, keep_alive: 4 } },
    unicast: { open_timeout: 1000, accept_timeout: 1000 },
  },
  connect: { retry: { period_init_ms: 100, period_max_ms: 200, period_increase_factor: 2.0 } },
}"#;

/// Runs `ip args`; the error names the command and what it printed.
pub fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("running ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// The namespaces and the processes of one run.
pub struct Lab {
    /// The namespaces: the hub first, then the spokes.
    pub namespaces: Vec<String>,
    /// The processes started with [`Lab::spawn`], by name.
    pub nodes: Vec<(String, Child)>,
}

impl Drop for Lab {
    fn drop(&mut self) {
        for (_, c) in &mut self.nodes {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
        for ns in &self.namespaces {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}

impl Lab {
    /// A hub namespace `<tag>-<names[0]>` and one spoke namespace per further name, spoke `k`
    /// (1-based) joined to the hub by veth `v<k>` (hub side, `10.<net>.<k>.1/24`) and `eth0`
    /// (spoke side, `10.<net>.<k>.2/24`).
    pub fn star(net: u8, names: &[&str]) -> Result<Lab, String> {
        let pid = std::process::id();
        let mut lab = Lab {
            namespaces: Vec::new(),
            nodes: Vec::new(),
        };
        for n in names {
            let ns = format!("robosync-{pid}-{n}");
            ip(&["netns", "add", &ns])?;
            lab.namespaces.push(ns.clone());
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        }
        let hub = lab.namespaces[0].clone();
        for (k, spoke) in lab.namespaces.clone().iter().enumerate().skip(1) {
            let v = format!("v{k}");
            ip(&[
                "link", "add", &v, "netns", &hub, "type", "veth", "peer", "name", "eth0", "netns",
                spoke,
            ])?;
            let addr = |host: u8| format!("10.{net}.{k}.{host}/24");
            ip(&["-n", &hub, "addr", "add", &addr(1), "dev", &v])?;
            ip(&["-n", spoke, "addr", "add", &addr(2), "dev", "eth0"])?;
            ip(&["-n", &hub, "link", "set", &v, "up"])?;
            ip(&["-n", spoke, "link", "set", "eth0", "up"])?;
        }
        Ok(lab)
    }

    /// Starts `robosync args` in namespace `ns_index` as `name`.
    pub fn spawn(&mut self, name: &str, ns_index: usize, args: &[String]) {
        let child = spawn_piped(
            Command::new("ip")
                .args(["netns", "exec", &self.namespaces[ns_index]])
                .arg(BIN)
                .args(args),
        );
        self.nodes.push((name.to_string(), child));
    }

    /// Kills the process `name` (SIGKILL, by its handle) and returns its output.
    pub fn kill(&mut self, name: &str) -> Output {
        let i = self
            .nodes
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"));
        let (_, mut c) = self.nodes.remove(i);
        let _ = c.kill();
        c.wait_with_output()
            .expect("reading a killed process's output")
    }

    /// Waits at most `limit` for every process; returns each one's output (a process that
    /// overstays is killed and fails the test).
    pub fn wait_all(&mut self, limit: Duration) -> Vec<(String, Output)> {
        let until = Instant::now() + limit;
        while Instant::now() < until {
            if self
                .nodes
                .iter_mut()
                .all(|(_, c)| c.try_wait().ok().flatten().is_some())
            {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        std::mem::take(&mut self.nodes)
            .into_iter()
            .map(|(n, mut c)| {
                let late = c.try_wait().ok().flatten().is_none();
                if late {
                    let _ = c.kill();
                }
                let out = c.wait_with_output().expect("reading a process's output");
                assert!(
                    !late,
                    "{n} did not finish within {limit:?}: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
                (n, out)
            })
            .collect()
    }
}
