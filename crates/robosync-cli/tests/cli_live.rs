//! `robosync fleet --live` end to end: one Foxglove WebSocket server on loopback carries
//! the poses and states of every node of a three-robot fleet, and each live message equals
//! the row of the fleet's `timeseries.csv` at its simulated time. Every wait is bounded; the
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
    let topics: Vec<String> = ids
        .iter()
        .flat_map(|id| [format!("/robots/{id}/pose"), format!("/robots/{id}/state")])
        .collect();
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
}
