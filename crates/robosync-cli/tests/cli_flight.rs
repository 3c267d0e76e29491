//! The flight recorder and recovery, as `robosync` processes on loopback in the session mode:
//! a leader and three followers in real time, the leader killed with SIGKILL at t = 4 s and
//! started again 2 s later.
//!
//! Asserted (invariants, and bounds in simulated time that load does not move): every
//! follower commands zero within `link.timeout_s` + 0.2 s of its last frame and on every row
//! until it tracks again, tracks again after the restart, never accepts a frame twice; the
//! killed leader's recording holds its messages up to its last second and `robosync replay
//! --recover` makes it whole. The times from the restart to tracking again depend on process
//! start-up and the machine's load: printed, not asserted (the lockstep test
//! `robosync-net/tests/restart_recovery.rs` asserts them where they are deterministic).
//! With `ROBOSYNC_FLIGHT_PYTHON` naming a Python that has the `mcap` package (what
//! `.ci/flight-interop.sh` does), the killed leader's file is also read by that package's
//! stream reader (`tests/python/flight_recorder.py`).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::{
    assert_success, bin, free_ports, read_json, record_series, sleep_until_unix_ns, spawn_piped,
    unix_ns, wait_bounded,
};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const FOLLOWERS: [&str; 3] = ["follower", "follower2", "follower3"];

fn scenario(dir: &Path) -> std::path::PathBuf {
    let out = bin()
        .args(["scenario", "show", "--preset", "paper"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let mut toml = String::from_utf8(out.stdout).unwrap();
    for (i, id) in FOLLOWERS[1..].iter().enumerate() {
        toml.push_str(&format!(
            "\n[[robots]]\nid = \"{id}\"\nrole = \"follower\"\nx_m = {}\ny_m = -0.1\n\
             theta_rad = 0.0\nxi0_mps = [0.1, 0.1]\n",
            0.2 * (i + 1) as f64
        ));
    }
    let path = dir.join("four.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

#[test]
fn a_leader_killed_and_restarted_2_s_later_is_tracked_again_and_leaves_its_recording() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scenario = scenario(d);
    let keys = d.join("keys");
    let mut nodes = vec!["leader"];
    nodes.extend(FOLLOWERS);
    assert_success(
        &bin()
            .args(["keygen", "--fleet", "flight", "--nodes", &nodes.join(",")])
            .arg("--out")
            .arg(&keys)
            .output()
            .unwrap(),
    );
    let origin = unix_ns() + 2_000_000_000;
    let ports: [u16; 3] = free_ports();
    let common = |cmd: &mut Command, id: &str| {
        cmd.arg(&scenario)
            .args(["--set", "link.cipher=\"session\"", "--set", "duration_s=10"])
            .args(["--fleet", "flight", "--time-scale", "1"])
            .args(["--origin-unix-ns", &origin.to_string()])
            .arg("--roster")
            .arg(keys.join("roster.toml"))
            .arg("--identity")
            .arg(keys.join(format!("{id}.key")));
    };
    let mut followers = Vec::new();
    for (i, id) in FOLLOWERS.iter().enumerate() {
        let mut cmd = bin();
        cmd.args(["follower", "--id", id])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[i])])
            .arg("--record")
            .arg(d.join(format!("{id}.json")));
        common(&mut cmd, id);
        followers.push(spawn_piped(&mut cmd));
    }
    let leader = |cmd: &mut Command, mcap: &str| {
        cmd.arg("leader").arg("--mcap").arg(d.join(mcap));
        for p in ports {
            cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
        }
        common(cmd, "leader");
    };
    let mut first = bin();
    leader(&mut first, "leader-first.mcap");
    let mut first = spawn_piped(&mut first);
    let at = |t_s: f64| sleep_until_unix_ns(origin + (t_s * 1e9) as u64);
    at(4.0);
    first.kill().unwrap(); // SIGKILL
    let killed = first.wait_with_output().unwrap();
    at(6.0);
    let restarted_ns = unix_ns();
    let mut second = bin();
    leader(&mut second, "leader-second.mcap");
    let second = wait_bounded(spawn_piped(&mut second), Duration::from_secs(40));
    assert_success(&second);
    let second_err = String::from_utf8_lossy(&second.stderr);
    let started_s = second_err
        .lines()
        .find_map(|l| l.strip_prefix("leader: started at t = "))
        .and_then(|l| l.trim_end_matches(" s").parse::<f64>().ok())
        .unwrap();
    let restart_s = (restarted_ns - origin) as f64 * 1e-9;
    println!(
        "leader killed at t = 4.0 s; restarted process spawned at t = {restart_s:.3} s, its first \
         step at t = {started_s:.3} s"
    );
    for (child, id) in followers.into_iter().zip(FOLLOWERS) {
        let out = wait_bounded(child, Duration::from_secs(40));
        assert!(
            out.status.success(),
            "{id}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rec = read_json(&d.join(format!("{id}.json")));
        let stats = &rec["stats"];
        assert_eq!(stats["frames_accepted_twice"], 0, "{id}: {stats}");
        let t_of = |l: &serde_json::Value| l["t_s"].as_f64().unwrap();
        let lat = rec["latency"]["recent"].as_array().unwrap();
        let last_before = lat
            .iter()
            .map(t_of)
            .filter(|&t| t < 5.0)
            .fold(0.0, f64::max);
        let back = lat.iter().map(t_of).find(|&t| t > 5.0).unwrap();
        let (t, stopped) = record_series(&rec);
        let nu = rec["series"]["nu_mps"].as_array().unwrap();
        let zero_at = t
            .iter()
            .position(|&ti| ti > last_before && stopped[t.iter().position(|&x| x == ti).unwrap()])
            .unwrap();
        let moving_at = (zero_at..t.len()).find(|&i| !stopped[i]).unwrap();
        assert!(
            t[zero_at] <= last_before + 0.5 + 0.2,
            "{id}: last frame at {last_before} s, zero only at {} s",
            t[zero_at]
        );
        assert!(
            (zero_at..moving_at).all(|i| stopped[i] && nu[i].as_f64() == Some(0.0)),
            "{id}: moved before tracking again"
        );
        assert!(t[moving_at] > 6.0, "{id}: moved before the restart");
        assert!(!stopped.last().unwrap(), "{id}: stopped at the end");
        println!(
            "{id}: last frame at t = {last_before:.3} s, zero {:.3} s after it; first frame {:.3} s \
             and moving {:.3} s after the restart was spawned ({:.3} s after its first step); \
             announcements followed {}, handshakes {}",
            t[zero_at] - last_before,
            back - restart_s,
            t[moving_at] - restart_s,
            t[moving_at] - started_s,
            stats["announcements_followed"],
            stats["handshakes_completed"],
        );
    }
    // The killed leader's flight recording: cut off after its last complete chunk.
    let killed_mcap = d.join("leader-first.mcap");
    let whole = d.join("leader-first-whole.mcap");
    let out = bin()
        .arg("replay")
        .arg(&killed_mcap)
        .arg("--recover")
        .arg(&whole)
        .arg("--json")
        .output()
        .unwrap();
    assert_success(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v["recovered"];
    println!(
        "killed leader's recording: {} messages, the last at t = {} s; {} bytes after the last \
         complete chunk (stderr of the killed process: {} bytes)",
        r["messages"],
        r["last_s"],
        r["dropped_bytes"],
        killed.stderr.len()
    );
    assert_eq!(r["complete"], false);
    let last_s = r["last_s"].as_f64().unwrap();
    assert!((3.0..4.1).contains(&last_s), "last message at {last_s} s");
    let state = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/robots/leader/state")
        .unwrap();
    assert!(state["messages"].as_u64().unwrap() >= 300, "{state}");
    // The restarted leader ended cleanly: its recording is complete.
    let out = bin()
        .arg("replay")
        .arg(d.join("leader-second.mcap"))
        .arg("--json")
        .output()
        .unwrap();
    assert_success(&out);
    if let Ok(py) = std::env::var("ROBOSYNC_FLIGHT_PYTHON") {
        let script =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python/flight_recorder.py");
        let out = Command::new(py)
            .arg(script)
            .arg("--file")
            .arg(&killed_mcap)
            .args(["--min-last-s", "3.0"])
            .arg("--recovered")
            .arg(&whole)
            .output()
            .unwrap();
        println!(
            "python mcap: {}",
            String::from_utf8_lossy(&out.stdout).trim()
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        println!(
            "ROBOSYNC_FLIGHT_PYTHON not set: the Python mcap check is .ci/flight-interop.sh's"
        );
    }
}

/// The pids of the children of process `pid` (their parent in /proc/PID/stat; Linux).
fn children_of(pid: u32) -> Vec<u32> {
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    procs
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|p| {
            std::fs::read_to_string(format!("/proc/{p}/stat")).is_ok_and(|s| {
                // pid (comm) state ppid …: the fields after the last ')'.
                s.rsplit_once(')')
                    .and_then(|(_, rest)| rest.split_whitespace().nth(1)?.parse::<u32>().ok())
                    == Some(pid)
            })
        })
        .collect()
}

#[test]
fn fleet_gathers_what_a_killed_node_left_says_when_it_died_and_writes_the_run_folder() {
    if !Path::new("/proc/self/stat").exists() {
        println!("skipped: needs /proc to find the fleet's node processes");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = bin();
    cmd.current_dir(dir.path()).args([
        "fleet",
        "--set",
        "duration_s=8",
        "--set",
        "metrics.settle_s=1",
        "--time-scale",
        "1",
        "--startup-s",
        "1",
        "--out",
        "run",
        "--json",
    ]);
    let fleet = spawn_piped(&mut cmd);
    // The follower node: the fleet's child whose command line says so.
    let follower = (0..200)
        .find_map(|_| {
            std::thread::sleep(Duration::from_millis(50));
            children_of(fleet.id()).into_iter().find(|p| {
                std::fs::read(format!("/proc/{p}/cmdline"))
                    .is_ok_and(|c| c.split(|b| *b == 0).any(|a| a == b"follower"))
            })
        })
        .expect("the fleet started no follower");
    let _ = &fleet;
    // About 3 s into the run (1 s of start-up), SIGKILL by its pid.
    std::thread::sleep(Duration::from_secs(4));
    let killed = Command::new("kill")
        .args(["-KILL", &follower.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = wait_bounded(fleet, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!(
        "{}",
        stderr
            .lines()
            .filter(|l| l.starts_with("fleet:"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("follower died at about t = "), "{stderr}");
    let nodes = read_json(&dir.path().join("run/nodes.json"));
    let f = &nodes["by_node"]["follower"];
    assert_eq!(f["stop_reason"], "died", "{f}");
    let last = f["last_row_s"].as_f64().unwrap();
    assert!(
        (1.0..4.5).contains(&last),
        "the follower's last row at {last} s"
    );
    assert!(f["stats"]["frames_accepted"].as_u64().unwrap() > 10, "{f}");
    let l = &nodes["by_node"]["leader"];
    assert_eq!(l["stop_reason"], "signal", "{l}");
    let summary = read_json(&dir.path().join("run/summary.json"));
    assert!(
        summary["robots"]["follower"]["error_rms_m"]
            .as_f64()
            .is_some(),
        "{summary}"
    );
}
