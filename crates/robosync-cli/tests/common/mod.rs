//! Helpers shared by the CLI integration tests (`mod common;` in each test file): the
//! `robosync` binary, free ports on 127.0.0.1, bounded waits for child processes and the
//! fixtures several tests build. Every wait that can hang is bounded; a child that overstays
//! is killed by its handle.
// Each test binary uses a subset of these helpers.
#![allow(dead_code)]

pub mod netns;

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Path of the `robosync` binary built for these tests.
pub const BIN: &str = env!("CARGO_BIN_EXE_robosync");

/// A command that runs the `robosync` binary.
pub fn bin() -> Command {
    Command::new(BIN)
}

/// Runs `robosync args` in `cwd` to the end (no time bound) and returns its output.
pub fn robosync(args: &[&str], cwd: &Path) -> Output {
    bin().args(args).current_dir(cwd).output().unwrap()
}

/// The stderr of `out` as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Asserts that `out` exited with status 0; the failure message has the status and stderr.
pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "status {:?}: {}",
        out.status,
        stderr(out)
    );
}

/// Asserts that `out` exited with status 0 and returns its stdout parsed as JSON.
pub fn ok_json(out: &Output) -> serde_json::Value {
    assert_success(out);
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Reads and parses the JSON file at `path`.
pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Nanoseconds since the Unix epoch, by the wall clock.
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// Sleeps until the wall clock reads `when` (nanoseconds since the Unix epoch); returns at
/// once if that time has passed.
pub fn sleep_until_unix_ns(when: u64) {
    let now = unix_ns();
    if when > now {
        std::thread::sleep(Duration::from_nanos(when - now));
    }
}

/// A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released).
pub fn free_port() -> u16 {
    let [port] = free_ports();
    port
}

/// `N` distinct TCP ports on 127.0.0.1 that were free a moment ago: each is held until all
/// are picked, then all are released.
pub fn free_ports<const N: usize>() -> [u16; N] {
    let held: [TcpListener; N] = std::array::from_fn(|_| TcpListener::bind("127.0.0.1:0").unwrap());
    held.map(|l| l.local_addr().unwrap().port())
}

/// Spawns `cmd` with stdin closed and stdout and stderr captured.
pub fn spawn_piped(cmd: &mut Command) -> Child {
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits at most `limit` for `child` and returns its output. If it is still running then,
/// kills it by its handle and panics with its stderr. The pipes are read after the child
/// exits: a child that fills one (64 KiB on Linux) waits until the limit.
pub fn wait_bounded(child: Child, limit: Duration) -> Output {
    let what = format!("process {}", child.id());
    wait_bounded_as(child, limit, &what)
}

/// [`spawn_piped`] then [`wait_bounded`]: runs `cmd` for at most `limit`.
pub fn run_bounded(cmd: &mut Command, limit: Duration) -> Output {
    let child = spawn_piped(cmd);
    let what = format!("{cmd:?}");
    wait_bounded_as(child, limit, &what)
}

fn wait_bounded_as(mut child: Child, limit: Duration, what: &str) -> Output {
    let until = Instant::now() + limit;
    while Instant::now() < until {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    let out = child.wait_with_output().unwrap();
    panic!(
        "{what} did not finish within {limit:?} and was killed; stderr: {}",
        stderr(&out)
    );
}

/// Writes a new pre-shared key to `path` with `robosync keygen --out`, asserting success.
pub fn keygen_psk(path: &Path) {
    assert_success(&bin().arg("keygen").arg("--out").arg(path).output().unwrap());
}

/// The paper preset with a second follower `follower2` at (0.2, −0.1), written to
/// `dir/three.toml`.
pub fn three_robot_scenario(dir: &Path) -> PathBuf {
    let out = bin()
        .args(["scenario", "show", "--preset", "paper"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let mut toml = String::from_utf8(out.stdout).unwrap();
    toml.push_str(
        "\n[[robots]]\nid = \"follower2\"\nrole = \"follower\"\nx_m = 0.2\ny_m = -0.1\n\
         theta_rad = 0.0\nxi0_mps = [0.1, 0.1]\n",
    );
    let path = dir.join("three.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

/// The time stamps (`series.t_s`) and stop flags (`series.stopped`) of a node's record.
pub fn record_series(rec: &serde_json::Value) -> (Vec<f64>, Vec<bool>) {
    let column = |k: &str| rec["series"][k].as_array().unwrap().clone();
    (
        column("t_s").iter().map(|v| v.as_f64().unwrap()).collect(),
        column("stopped")
            .iter()
            .map(|v| v.as_bool().unwrap())
            .collect(),
    )
}
