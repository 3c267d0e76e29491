//! Hosts of a test as network namespaces joined by veth pairs (needs root and `ip netns`):
//! a hub namespace with one veth pair to each spoke namespace, hub `10.N.k.1/24` and spoke
//! `k` `10.N.k.2/24` (its interface `eth0`). The namespaces carry the test process's id
//! and are deleted on drop, after the processes started in them are killed by their
//! handles, even when the test fails.
//!
//! [`star_fleet`] is the three-robot fleet the link-cut tests share on such a star.

use super::{keygen_psk, sleep_until_unix_ns, spawn_piped, three_robot_scenario, unix_ns, BIN};
use std::path::PathBuf;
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

    /// [`wait_all`](Self::wait_all), asserting that every process exited with success.
    pub fn wait_all_succeeded(&mut self, limit: Duration) -> Vec<(String, Output)> {
        let outputs = self.wait_all(limit);
        for (name, out) in &outputs {
            assert!(
                out.status.success(),
                "{name} failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        outputs
    }
}

/// Seconds of silence after which a follower of a [`StarFleet`] stops (`link.timeout_s` of
/// the paper preset, which [`three_robot_scenario`] extends).
pub const TIMEOUT_S: f64 = 0.5;

/// What every node of a [`StarFleet`] has to start in: t = 0 this long after [`star_fleet`]
/// (or [`StarFleet::start_clock`]).
pub const START_LEAD: Duration = Duration::from_secs(3);

/// The leader and the two followers of [`three_robot_scenario`] on a star of namespaces,
/// aead links: the files they share, their clock and their arguments.
pub struct StarFleet {
    /// The namespaces and the processes (dropped first: the processes are killed and the
    /// namespaces deleted before the files go).
    pub lab: Lab,
    /// The folder of the files: the scenario, the key, the Zenoh file, the records.
    pub dir: tempfile::TempDir,
    /// The scenario (`three.toml`).
    pub scenario: PathBuf,
    /// The pre-shared key (`fleet.key`).
    pub key: PathBuf,
    /// [`RECOVERY_JSON5`] as a file (`recovery.json5`).
    pub zenoh: PathBuf,
    /// The second octet of the addresses (`10.<net>.<k>.<host>`).
    pub net: u8,
    /// The fleet name (`--fleet`).
    pub fleet: String,
    /// The simulated duration, s (`--set duration_s`).
    pub duration_s: f64,
    /// t = 0 of the nodes, ns since the Unix epoch.
    pub origin: u64,
}

/// A [`Lab::star`] of the hub `hosts[0]` and the spokes `hosts[1]` and `hosts[2]` with the
/// fleet's files written, t = 0 [`START_LEAD`] from now; `None` (after saying why) where
/// network namespaces are not available.
pub fn star_fleet(net: u8, hosts: [&str; 3], fleet: &str, duration_s: f64) -> Option<StarFleet> {
    let lab = match Lab::star(net, &hosts) {
        Ok(lab) => lab,
        Err(why) => {
            println!("skipped: network namespaces are not available here ({why})");
            return None;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let scenario = three_robot_scenario(dir.path());
    let key = dir.path().join("fleet.key");
    let zenoh = dir.path().join("recovery.json5");
    std::fs::write(&zenoh, RECOVERY_JSON5).unwrap();
    keygen_psk(&key);
    let mut f = StarFleet {
        lab,
        dir,
        scenario,
        key,
        zenoh,
        net,
        fleet: fleet.to_string(),
        duration_s,
        origin: 0,
    };
    f.start_clock();
    Some(f)
}

impl StarFleet {
    /// Sets t = 0 [`START_LEAD`] from now.
    pub fn start_clock(&mut self) {
        self.origin = unix_ns() + START_LEAD.as_nanos() as u64;
    }

    /// Where robot `id` writes its record.
    pub fn record(&self, id: &str) -> PathBuf {
        self.dir.path().join(format!("{id}.json"))
    }

    /// The scenario, `--fleet` and `--zenoh-config`: what the nodes and a router share.
    pub fn scenario_args(&self) -> Vec<String> {
        vec![
            self.scenario.display().to_string(),
            "--fleet".into(),
            self.fleet.clone(),
            "--zenoh-config".into(),
            self.zenoh.display().to_string(),
        ]
    }

    /// A node's arguments: `role` (the subcommand and its own flags), then
    /// [`scenario_args`](Self::scenario_args), the aead links, the duration, the origin and
    /// the key.
    pub fn node_args(&self, role: Vec<String>) -> Vec<String> {
        let mut v = role;
        v.extend(self.scenario_args());
        v.extend([
            "--set".into(),
            "link.cipher=\"aead\"".into(),
            "--set".into(),
            format!("duration_s={}", self.duration_s),
            "--origin-unix-ns".into(),
            self.origin.to_string(),
            "--psk".into(),
            self.key.display().to_string(),
        ]);
        v
    }

    /// Starts the leader in the hub, listening on both spokes (`10.<net>.k.1:7447`), and
    /// `follower` and `follower2` in spokes 1 and 2, each connecting to its hub address and
    /// writing its [`record`](Self::record); `extra` goes to every node.
    pub fn spawn_nodes(&mut self, extra: &[&str]) {
        let s = |x: &str| x.to_string();
        let with_extra = |mut v: Vec<String>| {
            v.extend(extra.iter().map(|x| x.to_string()));
            v
        };
        let net = self.net;
        let leader = self.node_args(vec![
            s("leader"),
            s("--listen"),
            format!("tcp/10.{net}.1.1:7447"),
            s("--listen"),
            format!("tcp/10.{net}.2.1:7447"),
        ]);
        self.lab.spawn("leader", 0, &with_extra(leader));
        for (k, id) in [(1, "follower"), (2, "follower2")] {
            let follower = self.node_args(vec![
                s("follower"),
                s("--id"),
                s(id),
                s("--connect"),
                format!("tcp/10.{net}.{k}.1:7447"),
                s("--record"),
                self.record(id).display().to_string(),
            ]);
            self.lab.spawn(id, k, &with_extra(follower));
        }
    }

    /// Sleeps until simulated time `t_s` (s after the origin).
    pub fn at(&self, t_s: f64) {
        sleep_until_unix_ns(self.origin + (t_s * 1e9) as u64);
    }

    /// Simulated time now, s.
    pub fn sim_now(&self) -> f64 {
        (unix_ns() as f64 - self.origin as f64) / 1e9
    }

    /// Cuts spoke `k`'s link (`eth0` down) at `cut_at_s` and restores it at `restore_at_s`;
    /// the simulated times it was actually cut and restored.
    pub fn cut_link(&self, k: usize, cut_at_s: f64, restore_at_s: f64) -> (f64, f64) {
        let spoke = &self.lab.namespaces[k];
        self.at(cut_at_s);
        ip(&["-n", spoke, "link", "set", "eth0", "down"]).unwrap();
        let t_cut = self.sim_now();
        self.at(restore_at_s);
        ip(&["-n", spoke, "link", "set", "eth0", "up"]).unwrap();
        (t_cut, self.sim_now())
    }
}

/// The standard error of process `name` of `outputs` (from [`Lab::wait_all`]).
pub fn stderr_of(outputs: &[(String, Output)], name: &str) -> String {
    outputs
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, o)| String::from_utf8_lossy(&o.stderr).to_string())
        .unwrap_or_else(|| panic!("no process {name}"))
}
