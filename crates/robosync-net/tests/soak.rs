//! Soak: a leader and a follower over Zenoh on loopback run 1000 simulated seconds at 200×
//! (5 s of wall-clock time); the process's resident memory must not grow with run time.
//! Alone in its test binary, so nothing else allocates in the process while it runs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::free_port;
use robosync_net::{run_node, unix_ns, NodeConfig, NodeRecord, ZenohOptions, ZenohTransport};
use robosync_scenario::Mode;
use robosync_scenario::Scenario;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const SCALE: f64 = 200.0;
const DURATION_S: f64 = 1000.0;
/// Simulated time of the early measurement: the bounded series (16 384 rows at 10 ms) and
/// traces (4096 frames at 50 Hz) are full by then.
const EARLY_S: f64 = 250.0;

#[test]
fn a_follower_s_memory_does_not_grow_over_1000_simulated_seconds() {
    let Some(rss0) = common::rss_bytes() else {
        eprintln!("no /proc/self/status: soak skipped");
        return;
    };
    let mut s = Scenario::paper();
    s.link.cipher = Mode::Aead;
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let leader_t = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        ..Default::default()
    })
    .unwrap();
    let follower_t = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep],
        ..Default::default()
    })
    .unwrap();
    let psk = Some(robosync_link::PresharedKey::from_bytes([3; 32]));
    let config = |robot: usize, origin: u64| NodeConfig {
        robot,
        fleet: "soak".into(),
        time_scale: SCALE,
        origin_unix_ns: origin,
        duration_s: DURATION_S,
        psk: psk.clone(),
        identity: None,
    };
    let origin = unix_ns() + 1_000_000_000;
    let stop = AtomicBool::new(false);
    let done = AtomicBool::new(false);
    // (simulated time, VmRSS) every 50 ms of wall-clock time.
    let samples: Mutex<Vec<(f64, u64)>> = Mutex::new(Vec::new());
    let wall = Instant::now();
    let (leader, follower, rss_final) = std::thread::scope(|scope| {
        scope.spawn(|| {
            while !done.load(Ordering::SeqCst) {
                let t = (unix_ns() as f64 - origin as f64) * 1e-9 * SCALE;
                if let Some(r) = common::rss_bytes() {
                    samples.lock().unwrap().push((t, r));
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        });
        let l = scope.spawn(|| run_node(&s, &config(0, origin), &leader_t, &stop, |_| {}));
        let f = scope.spawn(|| run_node(&s, &config(1, origin), &follower_t, &stop, |_| {}));
        let (l, f): (NodeRecord, NodeRecord) =
            (l.join().unwrap().unwrap(), f.join().unwrap().unwrap());
        // The final measurement, with both records still held.
        let rss_final = common::rss_bytes().unwrap();
        done.store(true, Ordering::SeqCst);
        (l, f, rss_final)
    });
    let wall_s = wall.elapsed().as_secs_f64();
    let samples = samples.into_inner().unwrap();
    let early = samples
        .iter()
        .find(|(t, _)| *t >= EARLY_S)
        .map(|&(_, r)| r)
        .expect("a measurement after the early instant");
    let peak = samples
        .iter()
        .map(|&(_, r)| r)
        .max()
        .unwrap_or(0)
        .max(rss_final);
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    let growth = rss_final as i64 - early as i64;
    let record_json = serde_json::to_vec(&follower).unwrap().len();
    let st = &follower.stats;
    eprintln!(
        "soak: {DURATION_S} s simulated at {SCALE}× in {wall_s:.1} s wall; VmRSS at start {:.1} MiB, \
         at t = {EARLY_S} s {:.1} MiB, final {:.1} MiB (growth {:+.3} MiB), peak {:.1} MiB; \
         follower: {} steps, {} missed deadlines, {} of {} frames accepted, {} rows kept \
         ({} dropped), record {:.2} MB as JSON",
        mib(rss0),
        mib(early),
        mib(rss_final),
        growth as f64 / (1 << 20) as f64,
        mib(peak),
        st.steps,
        st.missed_deadlines,
        st.frames_accepted,
        leader.stats.frames_sent,
        follower.series.t_s.len(),
        st.rows_dropped,
        record_json as f64 / 1e6,
    );
    let _ = follower_t.close();
    let _ = leader_t.close();
    assert_eq!(st.steps, (DURATION_S / s.step_s).round() as u64);
    assert!(st.frames_accepted > 0);
    assert!(follower.series.t_s.len() <= robosync_net::history::RECORD_ROWS);
    assert!(
        growth < 2 << 20,
        "resident memory grew by {:.3} MiB between t = {EARLY_S} s and the end",
        growth as f64 / (1 << 20) as f64
    );
}
