//! `robosync fleet --live` end to end: one Foxglove WebSocket server on loopback carries
//! the poses and states of every node of a three-robot fleet, and each live message equals
//! the row of the fleet's `timeseries.csv` at its simulated time; it carries every node's
//! link frames (`/link/frames`) and link counters (`/robots/<id>/link`) too, which agree with
//! the run's own record (`timeseries.csv`, the nodes' counters). Every wait is bounded; the
//! fleet is killed by its handle if it overstays.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{bin, free_port, ok_json, spawn_piped, three_robot_scenario, wait_bounded};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

type Ws = WebSocket<MaybeTlsStream<TcpStream>>;

/// Connects with the Foxglove subprotocol, retrying until `until` (the server starts with
/// the fleet).
fn connect(url: &str, until: Instant) -> Ws {
    loop {
        let mut req = url.into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        match tungstenite::client::connect(req) {
            Ok((ws, resp)) => {
                assert_eq!(
                    resp.headers()
                        .get("Sec-WebSocket-Protocol")
                        .map(|v| v.to_str().unwrap()),
                    Some("foxglove.sdk.v1")
                );
                if let MaybeTlsStream::Plain(s) = ws.get_ref() {
                    s.set_read_timeout(Some(Duration::from_millis(500)))
                        .unwrap();
                }
                return ws;
            }
            Err(e) if Instant::now() < until => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => panic!("no live server at {url}: {e}"),
        }
    }
}

/// One decoded message: the topic it came on, its log time and its JSON body.
struct Got {
    topic: String,
    log_time: u64,
    body: Value,
}

/// Subscribes to `topics` as they are advertised and collects their messages until the
/// server closes the connection or `until`.
fn collect(ws: &mut Ws, topics: &[String], until: Instant) -> (Vec<Got>, Vec<String>) {
    let mut subscribed: BTreeMap<u32, String> = BTreeMap::new();
    let mut advertised = Vec::new();
    let mut got = Vec::new();
    while Instant::now() < until {
        let msg = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(_) => break, // the fleet ended and stopped its server
        };
        match msg {
            Message::Text(t) => {
                let m: Value = serde_json::from_str(t.as_str()).unwrap();
                if m["op"] != "advertise" {
                    continue;
                }
                let mut subs = Vec::new();
                for ch in m["channels"].as_array().unwrap() {
                    let topic = ch["topic"].as_str().unwrap().to_string();
                    advertised.push(topic.clone());
                    if topics.contains(&topic) {
                        let id = subscribed.len() as u32 + 1;
                        subscribed.insert(id, topic);
                        subs.push(json!({"id": id, "channelId": ch["id"]}));
                    }
                }
                if !subs.is_empty() {
                    let sub = json!({"op": "subscribe", "subscriptions": subs});
                    ws.send(Message::Text(sub.to_string().into())).unwrap();
                }
            }
            // op 0x01: u32 subscription id, u64 log time, then the message (JSON).
            Message::Binary(b) if b.first() == Some(&1) && b.len() > 13 => {
                let sid = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
                if let Some(topic) = subscribed.get(&sid) {
                    got.push(Got {
                        topic: topic.clone(),
                        log_time,
                        body: serde_json::from_slice(&b[13..]).unwrap(),
                    });
                }
            }
            _ => {}
        }
    }
    (got, advertised)
}

/// `timeseries.csv` as rows keyed by t_s (rounded to ns): column name → value.
fn csv_rows(path: &std::path::Path) -> BTreeMap<i64, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            let row: BTreeMap<String, f64> = head
                .iter()
                .zip(l.split(','))
                .map(|(h, v)| (h.to_string(), v.parse().unwrap_or(f64::NAN)))
                .collect();
            ((row["t_s"] * 1e9).round() as i64, row)
        })
        .collect()
}

#[test]
fn fleet_live_serves_every_robots_poses_from_one_server() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = three_robot_scenario(dir.path());
    let port = free_port();
    let fleet = spawn_piped(
        bin()
            .current_dir(dir.path())
            .arg("fleet")
            .arg(&scenario)
            .args(["--set", "duration_s=4", "--set", "metrics.settle_s=2"])
            .args(["--time-scale", "2", "--startup-s", "2", "--out", "live-run"])
            .arg(format!("--live=127.0.0.1:{port}"))
            .arg("--json"),
    );
    let ids = ["leader", "follower", "follower2"];
    let mut topics: Vec<String> = ids
        .iter()
        .flat_map(|id| {
            [
                format!("/robots/{id}/pose"),
                format!("/robots/{id}/state"),
                format!("/robots/{id}/link"),
            ]
        })
        .collect();
    topics.push("/link/frames".into());
    let start = Instant::now();
    let mut ws = connect(
        &format!("ws://127.0.0.1:{port}"),
        start + Duration::from_secs(30),
    );
    let (got, advertised) = collect(&mut ws, &topics, start + Duration::from_secs(90));
    drop(ws);
    let summary = ok_json(&wait_bounded(fleet, Duration::from_secs(120)));

    for t in topics.iter().chain([&"/tf".to_string()]) {
        assert!(advertised.contains(t), "{t} not advertised: {advertised:?}");
    }
    let rows = csv_rows(&dir.path().join("live-run/timeseries.csv"));
    let mut worst = 0.0f64;
    for id in ids {
        let states: BTreeMap<u64, &Value> = got
            .iter()
            .filter(|g| g.topic == format!("/robots/{id}/state"))
            .map(|g| (g.log_time, &g.body))
            .collect();
        let poses: Vec<&Got> = got
            .iter()
            .filter(|g| g.topic == format!("/robots/{id}/pose"))
            .collect();
        assert!(
            poses.len() >= 50 && states.len() >= 50,
            "{id}: {} poses, {} states",
            poses.len(),
            states.len()
        );
        let mut paired = 0;
        for p in &poses {
            assert_eq!(p.body["frame_id"], "world");
            let Some(state) = states.get(&p.log_time) else {
                continue;
            };
            let t = state["t_s"].as_f64().unwrap();
            let row = &rows[&((t * 1e9).round() as i64)];
            let pos = &p.body["pose"]["position"];
            for (live, col) in [
                (pos["x"].as_f64().unwrap(), "x_m"),
                (pos["y"].as_f64().unwrap(), "y_m"),
                (state["x_m"].as_f64().unwrap(), "x_m"),
            ] {
                worst = worst.max((live - row[&format!("{id}.{col}")]).abs());
            }
            paired += 1;
        }
        assert!(paired >= 50, "{id}: only {paired} poses with their state");
    }
    assert!(
        worst <= 1e-9,
        "largest difference to timeseries.csv {worst} m"
    );
    let live = &summary["live"];
    assert!(
        live["rows_served"].as_u64().unwrap() >= 150,
        "{}",
        summary["live"]
    );
    assert_eq!(live["rows_served"], live["rows_recorded"], "{live}");
    assert_eq!(live["url"], format!("ws://127.0.0.1:{port}"));
    check_link_frames(&got, &rows, &summary);
    check_link_counters(&got, &summary, &ids);
}

/// `/link/frames`: the leader's sealed frames carry the x of the leader's recorded row at
/// their time, each follower decodes the x the leader sealed in the frame of the same
/// sequence number, and no node shows more frames than it counted.
fn check_link_frames(got: &[Got], rows: &BTreeMap<i64, BTreeMap<String, f64>>, summary: &Value) {
    let frames: Vec<&Value> = got
        .iter()
        .filter(|g| g.topic == "/link/frames")
        .map(|g| &g.body)
        .collect();
    let of = |node: &str, outcome: &str| -> Vec<&Value> {
        frames
            .iter()
            .copied()
            .filter(|f| f["node"] == node && f["outcome"] == outcome)
            .collect()
    };
    let sealed = of("leader", "sealed");
    assert!(sealed.len() >= 50, "{} sealed frames live", sealed.len());
    let stats = |id: &str| &summary["nodes"]["by_node"][id]["stats"];
    assert!(sealed.len() as u64 <= stats("leader")["frames_sent"].as_u64().unwrap());
    // Sealed: chaos, the leader's x of its recorded row, sequences rising per link.
    let mut by_link: BTreeMap<(String, u64), f64> = BTreeMap::new();
    let mut last_seq: BTreeMap<String, u64> = BTreeMap::new();
    let mut on_rows = 0;
    for f in &sealed {
        assert_eq!(
            (&f["cipher"], &f["from"]),
            (&json!("chaos"), &json!("leader"))
        );
        let to = f["to"].as_str().unwrap().to_string();
        let seq = f["sequence"].as_u64().unwrap();
        if let Some(prev) = last_seq.insert(to.clone(), seq) {
            assert!(seq > prev, "{to}: sequence {seq} after {prev}");
        }
        let plain = f["plain_x_m"].as_f64().unwrap();
        assert!(f["length_bytes"].as_u64().unwrap() > 32);
        if let Some(row) = rows.get(&((f["t_s"].as_f64().unwrap() * 1e9).round() as i64)) {
            assert!((plain - row["leader.x_m"]).abs() <= 1e-9, "{f} vs {row:?}");
            on_rows += 1;
        }
        by_link.insert((to, seq), plain);
    }
    assert!(
        on_rows >= 50,
        "only {on_rows} sealed frames at recorded instants"
    );
    for id in ["follower", "follower2"] {
        let accepted = of(id, "accepted");
        let n = stats(id)["frames_accepted"].as_u64().unwrap();
        assert!(
            accepted.len() >= 50,
            "{id}: {} accepted frames live",
            accepted.len()
        );
        assert!(
            accepted.len() as u64 <= n,
            "{id}: {} live, {n} counted",
            accepted.len()
        );
        let mut paired = 0;
        for f in accepted {
            assert_eq!((&f["from"], &f["to"]), (&json!("leader"), &json!(id)));
            let key = (id.to_string(), f["sequence"].as_u64().unwrap());
            if let Some(plain) = by_link.get(&key) {
                let dec = f["decrypted_x_m"].as_f64().unwrap();
                assert!(
                    (dec - plain).abs() <= 1e-9,
                    "{id}: {dec} decoded, {plain} sealed"
                );
                paired += 1;
            }
        }
        assert!(
            paired >= 50,
            "{id}: only {paired} accepted frames with their sealed one"
        );
        eprintln!("{id}: {paired} accepted frames paired with the leader's sealed ones");
        assert!(of(id, "refused").len() as u64 <= n.max(1));
    }
}

/// `/robots/<id>/link`: each node's counters rise and never pass the run's final counts;
/// a node's final report, when it arrived before the server stopped, equals them.
fn check_link_counters(got: &[Got], summary: &Value, ids: &[&str]) {
    for id in ids {
        let reports: Vec<&Value> = got
            .iter()
            .filter(|g| g.topic == format!("/robots/{id}/link"))
            .map(|g| &g.body)
            .collect();
        // 4 s at 2× real time: 2 s of wall time, a report every 0.1 s.
        assert!(
            reports.len() >= 10,
            "{id}: {} counter reports",
            reports.len()
        );
        let fin = &summary["nodes"]["by_node"][id]["stats"];
        for key in ["steps", "frames_sent", "frames_received", "frames_accepted"] {
            let v: Vec<u64> = reports.iter().map(|r| r[key].as_u64().unwrap()).collect();
            assert!(v.windows(2).all(|w| w[0] <= w[1]), "{id}.{key}: {v:?}");
            assert!(
                *v.last().unwrap() <= fin[key].as_u64().unwrap(),
                "{id}.{key}"
            );
        }
        let traffic = if *id == "leader" {
            "frames_sent"
        } else {
            "frames_accepted"
        };
        assert!(
            reports.last().unwrap()[traffic].as_u64().unwrap() > 0,
            "{id}"
        );
        let last = reports.last().unwrap();
        let final_arrived = last["steps"] == fin["steps"];
        if final_arrived {
            for (k, v) in fin.as_object().unwrap() {
                assert_eq!(&last[k], v, "{id}.{k}: final report vs the record");
            }
        }
        eprintln!(
            "{id}: {} counter reports, final one received and equal to nodes.json: {final_arrived}",
            reports.len()
        );
    }
}
