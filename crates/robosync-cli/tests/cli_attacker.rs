//! `robosync attacker` against a live leader and follower over Zenoh on loopback
//! (tcp/127.0.0.1, ephemeral ports, scouting off). Every child is waited for with a bound and
//! killed by its handle if it overstays.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{
    bin, free_ports, keygen_psk, ok_json, read_json, run_bounded, spawn_piped, unix_ns,
    wait_bounded,
};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

struct Outcome {
    attacker: serde_json::Value,
    follower: serde_json::Value,
}

/// Leader and follower of the paper preset in `cipher` mode, 8 simulated seconds at 4× speed,
/// and the attacker connected to both, injecting forged frames that claim (3, −2).
fn live_attack(dir: &Path, cipher: &str) -> Outcome {
    let key = dir.join("fleet.key");
    if cipher.contains("aead") {
        keygen_psk(&key);
    }
    let [lp, fp] = free_ports();
    let origin = unix_ns() + 3_000_000_000;
    let record = dir.join("follower.json");
    let common = |cmd: &mut Command| {
        cmd.args(["--set", &format!("link.cipher=\"{cipher}\"")])
            .args(["--set", "duration_s=8", "--set", "metrics.settle_s=2"])
            .args(["--fleet", "atk", "--time-scale", "4"])
            .args(["--origin-unix-ns", &origin.to_string()]);
        if cipher.contains("aead") {
            cmd.arg("--psk").arg(&key);
        }
    };
    let mut follower = bin();
    follower
        .args(["follower", "--id", "follower"])
        .args(["--listen", &format!("tcp/127.0.0.1:{fp}")])
        .arg("--record")
        .arg(&record);
    common(&mut follower);
    let follower = spawn_piped(&mut follower);
    let mut leader = bin();
    leader
        .arg("leader")
        .args(["--listen", &format!("tcp/127.0.0.1:{lp}")])
        .args(["--connect", &format!("tcp/127.0.0.1:{fp}")]);
    common(&mut leader);
    let leader = spawn_piped(&mut leader);
    let attacker = spawn_piped(
        bin()
            .arg("attacker")
            .args(["--connect", &format!("tcp/127.0.0.1:{lp}")])
            .args(["--connect", &format!("tcp/127.0.0.1:{fp}")])
            .args(["--fleet", "atk", "--duration-s", "7", "--inject", "--json"])
            .args(["--set", &format!("link.cipher=\"{cipher}\"")]),
    );
    let a = wait_bounded(attacker, Duration::from_secs(60));
    let l = wait_bounded(leader, Duration::from_secs(60));
    let f = wait_bounded(follower, Duration::from_secs(60));
    for (name, o) in [("attacker", &a), ("leader", &l), ("follower", &f)] {
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    eprintln!(
        "{cipher}: attacker {}\nfollower stats {}",
        String::from_utf8_lossy(&a.stdout),
        read_json(&record)["stats"]
    );
    Outcome {
        attacker: serde_json::from_slice(&a.stdout).unwrap(),
        follower: read_json(&record),
    }
}

/// Recorded instants at which the follower tracked the forged position (3, −2).
fn steered_rows(follower: &serde_json::Value) -> usize {
    let s = &follower["series"];
    let xs = s["ref_x_m"].as_array().unwrap();
    let ys = s["ref_y_m"].as_array().unwrap();
    xs.iter()
        .zip(ys)
        .filter(|(x, y)| {
            (x.as_f64().unwrap() - 3.0).abs() < 1e-6 && (y.as_f64().unwrap() + 2.0).abs() < 1e-6
        })
        .count()
}

#[test]
fn the_attacker_steers_a_chaos_follower_over_zenoh() {
    let dir = tempfile::tempdir().unwrap();
    let o = live_attack(dir.path(), "chaos");
    let link = &o.attacker["links"][0];
    assert_eq!(link["key"], "robosync/atk/leader/state/follower");
    assert_eq!(link["mode"], "chaos");
    assert!(link["frames_seen"].as_u64().unwrap() > 50, "{link}");
    let injected = o.attacker["injected"].as_u64().unwrap();
    assert!(injected > 50, "{}", o.attacker);
    let stats = &o.follower["stats"];
    // The leader's own frames arrive after the forgeries with the same numbers: duplicates.
    assert!(
        stats["frames_refused"]["replay"].as_u64().unwrap_or(0) > 50,
        "{stats}"
    );
    let rows = o.follower["series"]["t_s"].as_array().unwrap().len();
    let steered = steered_rows(&o.follower);
    assert!(
        steered * 2 > rows,
        "the follower tracked the forged position in {steered} of {rows} rows"
    );
}

#[test]
fn an_aead_follower_refuses_every_forgery_over_zenoh() {
    let dir = tempfile::tempdir().unwrap();
    let o = live_attack(dir.path(), "aead");
    let injected = o.attacker["injected"].as_u64().unwrap();
    assert!(injected > 50, "{}", o.attacker);
    let stats = &o.follower["stats"];
    let refused = stats["frames_refused"]["authentication"]
        .as_u64()
        .unwrap_or(0);
    // Every forgery that reached the follower was refused: 0 accepted.
    assert!(refused > 50, "{stats}");
    assert_eq!(steered_rows(&o.follower), 0);
    assert!(stats["frames_accepted"].as_u64().unwrap() > 50, "{stats}");
    assert!(
        o.follower["series"]["error_m"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .as_f64()
            .unwrap()
            < 0.1
    );
}

#[test]
fn attack_report_writes_the_table_and_json_with_every_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lab");
    let o = run_bounded(
        bin()
            .args(["attack", "report", "--json", "--skip-unknown-params"])
            .args(["--active-frames", "50", "--set", "duration_s=10"])
            .args(["--set", "metrics.settle_s=2", "--out"])
            .arg(&out),
        Duration::from_secs(120),
    );
    let printed = ok_json(&o);
    let written = read_json(&out.join("report.json"));
    assert_eq!(printed, written);
    assert_eq!(written["active_frames"], 50);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains(
            "| attack | `none` | `chaos` | `aead` | `chaos+aead` | `session` | `chaos+session` |"
        ),
        "{md}"
    );
    let row = |id: &str| {
        written["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("row {id}"))
            .clone()
    };
    let cells = |id: &str| row(id)["cells"].as_array().unwrap().clone();
    let forge = cells("forge");
    let accepted: Vec<f64> = forge
        .iter()
        .map(|c| c["figures"]["accepted"].as_f64().unwrap())
        .collect();
    assert_eq!(accepted, [50.0, 50.0, 0.0, 0.0, 0.0, 0.0]);
    let kpa = cells("kpa_known_params");
    assert_eq!(kpa[1]["attacker_succeeds"], true, "{}", kpa[1]);
    for c in &kpa[2..] {
        assert_eq!(c["attacker_succeeds"], false, "{c}");
    }
    // The attacks on a link's life: a pre-shared key falls to a stolen follower, a session
    // does not; a replayed handshake makes no session.
    let stolen = cells("compromised_follower");
    let verdicts: Vec<bool> = stolen
        .iter()
        .map(|c| c["attacker_succeeds"].as_bool().unwrap())
        .collect();
    assert_eq!(verdicts, [true, true, true, true, false, false]);
    let hs = cells("handshake_replay");
    assert_eq!(hs[0]["applicable"], false);
    assert_eq!(hs[4]["applicable"], true);
    assert_eq!(hs[4]["figures"]["sessions_established"], 0.0);
}

#[test]
fn attack_lab_sizes_that_cannot_work_are_refused_with_the_fix() {
    let o = bin()
        .args(["attack", "dos", "--active-frames", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("active_frames") && e.contains("between 1 and"),
        "{e}"
    );
    let o = bin()
        .args([
            "attack",
            "kpa",
            "--set",
            "duration_s=1",
            "--set",
            "metrics.settle_s=0",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("duration_s") && e.contains("200 frames"), "{e}");
}
