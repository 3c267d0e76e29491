//! End-to-end tests of the real nodes: separate `robosync` processes over Zenoh on
//! loopback (tcp/127.0.0.1, ephemeral ports), sped up with --time-scale. Every child is
//! waited for with a bound and killed by its handle if it overstays.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{
    assert_success, bin, free_port, free_ports, keygen_psk, ok_json, read_json, record_series,
    run_bounded, sleep_until_unix_ns, spawn_piped, three_robot_scenario, unix_ns, wait_bounded,
};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn fleet_writes_the_run_folder_of_run_for_the_paper_preset() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_bounded(
        bin().current_dir(dir.path()).args([
            "fleet",
            "--set",
            "duration_s=5",
            "--set",
            "metrics.settle_s=2",
            "--time-scale",
            "10",
            "--startup-s",
            "1",
            "--out",
            "fleet-run",
            "--json",
        ]),
        Duration::from_secs(90),
    );
    let summary = ok_json(&out);
    let f = &summary["robots"]["follower"];
    assert_eq!(f["role"], "follower");
    assert!(f["error_final_m"].as_f64().unwrap() < 0.05, "{f}");
    assert!(
        summary["robots"]["leader"]["error_final_m"]
            .as_f64()
            .unwrap()
            < 0.1
    );
    assert_eq!(summary["link"]["frames_accepted_twice"], 0);
    assert!(summary["link"]["frames_accepted"].as_u64().unwrap() > 200);
    assert!(summary["nodes"]["latency_p50_us"].as_f64().is_some());
    let run = dir.path().join("fleet-run");
    for f in [
        "summary.json",
        "timeseries.csv",
        "states.png",
        "paths.svg",
        "errors.png",
        "cipher.png",
        "nodes.json",
    ] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    for f in ["states.svg", "paths.svg", "errors.svg", "cipher.svg"] {
        let svg = std::fs::read_to_string(run.join(f)).unwrap();
        let outside = robosync_plot::text_outside_canvas(&svg).unwrap();
        assert!(
            outside.is_empty(),
            "{f}: text outside the canvas: {outside:?}"
        );
    }
}

#[test]
fn followers_stop_when_the_leader_is_killed_and_resume_when_it_restarts() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = three_robot_scenario(dir.path());
    let key = dir.path().join("fleet.key");
    keygen_psk(&key);
    let scale = 5.0;
    let origin = unix_ns() + 1_500_000_000;
    let ports: [u16; 2] = free_ports();
    let common = |cmd: &mut Command| {
        cmd.arg(&scenario)
            .args(["--set", "link.cipher=\"aead\"", "--set", "duration_s=12"])
            .args(["--fleet", "killtest", "--time-scale", "5"])
            .args(["--origin-unix-ns", &origin.to_string()])
            .arg("--psk")
            .arg(&key);
    };
    let mut followers = Vec::new();
    for (i, id) in ["follower", "follower2"].iter().enumerate() {
        let mut cmd = bin();
        cmd.args(["follower", "--id", id])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[i])])
            .arg("--record")
            .arg(dir.path().join(format!("{id}.json")));
        common(&mut cmd);
        followers.push(spawn_piped(&mut cmd));
    }
    let leader = |cmd: &mut Command| {
        cmd.arg("leader");
        for p in ports {
            cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
        }
        common(cmd);
    };
    let mut first = bin();
    leader(&mut first);
    let mut first = spawn_piped(&mut first);
    // Kill the leader at t = 4 s (simulated), restart it at t = 6 s.
    let at = |t_s: f64| sleep_until_unix_ns(origin + (t_s / scale * 1e9) as u64);
    at(4.0);
    first.kill().unwrap();
    first.wait().unwrap();
    at(6.0);
    let mut second = bin();
    leader(&mut second);
    let second = wait_bounded(spawn_piped(&mut second), Duration::from_secs(30));
    assert_success(&second);
    for (child, id) in followers.into_iter().zip(["follower", "follower2"]) {
        let out = wait_bounded(child, Duration::from_secs(30));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert!(stderr.contains("commanding zero velocity"), "{stderr}");
        let rec = read_json(&dir.path().join(format!("{id}.json")));
        let stats = &rec["stats"];
        assert_eq!(stats["frames_accepted_twice"], 0, "{stats}");
        assert!(stats["timeouts"].as_u64().unwrap() >= 1, "{stats}");
        // The silent stretch: stopped no later than the timeout after the last frame.
        let lat = rec["latency"]["recent"].as_array().unwrap();
        let t_of = |l: &serde_json::Value| l["t_s"].as_f64().unwrap();
        let last_before = lat
            .iter()
            .filter(|l| t_of(l) < 4.5)
            .map(t_of)
            .fold(0.0, f64::max);
        let (t, stopped) = record_series(&rec);
        let first_stop = t
            .iter()
            .zip(&stopped)
            .find(|(ti, s)| **s && **ti > last_before)
            .map(|(ti, _)| *ti)
            .unwrap();
        assert!(
            first_stop <= last_before + 0.5 + 0.01 + 0.001 + 1e-9,
            "{first_stop} vs {last_before}"
        );
        // Frames came back after the restart and the follower tracks again at the end.
        assert!(lat.iter().any(|l| t_of(l) > 6.0));
        assert!(!stopped.last().unwrap());
    }
}

#[test]
fn a_follower_in_an_aead_scenario_without_a_key_is_told_how_to_make_one() {
    let out = run_bounded(
        bin().args([
            "follower",
            "--id",
            "follower",
            "--set",
            "link.cipher=\"aead\"",
            "--listen",
            &format!("tcp/127.0.0.1:{}", free_port()),
        ]),
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--psk") && stderr.contains("robosync keygen"),
        "{stderr}"
    );
}

#[test]
fn bench_link_prints_latency_percentiles_and_delivery() {
    let out = run_bounded(
        bin().args([
            "bench",
            "link",
            "--followers",
            "2",
            "--rate",
            "200",
            "--duration",
            "0.5",
            "--json",
        ]),
        Duration::from_secs(60),
    );
    let r = ok_json(&out);
    assert_eq!(r["frames_sent"], 200);
    let (p50, p99, max) = (
        r["latency_p50_us"].as_f64().unwrap(),
        r["latency_p99_us"].as_f64().unwrap(),
        r["latency_max_us"].as_f64().unwrap(),
    );
    assert!(p50 <= p99 && p99 <= max);
    assert!(r["delivery_ratio"].as_f64().unwrap() > 0.0);
}

/// Socket inodes of process `pid` in `/proc/<pid>/net/<table>` with state `state` (hex, as the
/// kernel prints it; `None`: any state).
#[cfg(target_os = "linux")]
fn sockets_of(pid: u32, table: &str, state: Option<&str>) -> Vec<String> {
    let mine: std::collections::HashSet<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().to_string();
            Some(l.strip_prefix("socket:[")?.strip_suffix(']')?.to_string())
        })
        .collect();
    let text = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            let (local, st, inode) = (f.get(1)?, f.get(3)?, f.get(9)?);
            (mine.contains(*inode) && state.is_none_or(|s| s == *st))
                .then(|| format!("{local} ({inode})"))
        })
        .collect()
}

#[cfg(target_os = "linux")]
#[test]
fn a_follower_started_with_only_connect_opens_no_listener_and_no_udp_socket() {
    use std::io::BufRead;
    // Nobody listens on this port: the follower keeps retrying its connection.
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = bin()
        .args(["follower", "--id", "follower", "--connect", &ep])
        .args(["--set", "duration_s=60"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut seen = Vec::new();
    let until = Instant::now() + Duration::from_secs(30);
    while !seen.iter().any(|l: &String| l.contains("started at")) && Instant::now() < until {
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) {
            seen.push(l);
        }
    }
    let listening: Vec<String> = ["tcp", "tcp6"]
        .iter()
        .flat_map(|t| sockets_of(pid, t, Some("0A")))
        .collect();
    let udp: Vec<String> = ["udp", "udp6"]
        .iter()
        .flat_map(|t| sockets_of(pid, t, None))
        .collect();
    child.kill().unwrap();
    child.wait().unwrap();
    let text = seen.join("\n");
    assert!(text.contains("started at"), "{text}");
    assert!(
        listening.is_empty(),
        "listening sockets {listening:?}\n{text}"
    );
    assert!(udp.is_empty(), "UDP sockets {udp:?}\n{text}");
    // It says what it opened.
    assert!(
        text.contains(&format!(
            "listen [none], connect [{ep}], multicast scouting off, gossip scouting off"
        )),
        "{text}"
    );
}

#[test]
fn a_fleet_with_no_sample_after_settling_reports_null_and_its_stderr_is_whole_named_lines() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_bounded(
        bin().current_dir(dir.path()).args([
            "fleet",
            "--set",
            "duration_s=2",
            "--set",
            "metrics.settle_s=2",
            "--time-scale",
            "4",
            "--startup-s",
            "1",
            "--out",
            "fleet-run",
            "--json",
        ]),
        Duration::from_secs(90),
    );
    let summary = ok_json(&out);
    for id in ["leader", "follower"] {
        let r = &summary["robots"][id];
        // The records end at t = 1.99 s: the window t ≥ 2 s is empty, which is not 0.
        assert!(r["error_max_after_settle_m"].is_null(), "{id}: {r}");
        assert!(r["error_rms_m"].as_f64().unwrap() > 0.0, "{id}: {r}");
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("fleet: warning: metrics.settle_s = 2 s leaves no sample"),
        "{stderr}"
    );
    // Both nodes talked, and every line is one whole line of one process.
    for id in ["leader", "follower"] {
        assert!(
            stderr.contains(&format!("{id}: started at t = ")),
            "{stderr}"
        );
    }
    for line in stderr.lines() {
        assert!(
            ["leader: ", "follower: ", "fleet: "]
                .iter()
                .any(|p| line.starts_with(p)),
            "a line that is not one node's: {line:?}\n{stderr}"
        );
    }
}

#[test]
fn a_follower_without_its_leader_says_that_it_waits_and_ends_saying_it_stood_still() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    // 8 s simulated at 2× real time: 4 s of wall clock, one report at 3 s.
    let out = run_bounded(
        bin().current_dir(dir.path()).args([
            "follower",
            "--id",
            "follower",
            "--set",
            "duration_s=8",
            "--set",
            "metrics.settle_s=4",
            "--time-scale",
            "2",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
        ]),
        Duration::from_secs(60),
    );
    assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("waiting for the leader's first frame, 3 s so far (report 1)"),
        "{stderr}"
    );
    assert!(
        stderr.contains("no frame accepted in the whole run, so it stood still"),
        "{stderr}"
    );
}

#[test]
fn a_key_file_others_can_read_is_the_users_to_fix_exit_2() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("fleet.key");
    keygen_psk(&key);
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let out = run_bounded(
        bin()
            .args([
                "leader",
                "--set",
                "link.cipher=\"aead\"",
                "--duration-s",
                "0.05",
            ])
            .arg("--psk")
            .arg(&key),
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("chmod 600"), "{err}");
}
