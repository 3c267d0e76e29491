//! A node's flight recording on the lockstep clock: streamed while the node runs, so that a
//! node that ends without finishing it (what a kill leaves) has its recording up to its last
//! flush; a node that finishes has a complete, indexed file with its counters.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::{on_lockstep, Job, T0_NS};
use robosync_net::node_recording::{FlightLog, FLUSH_PERIOD_S};
use robosync_net::{run_node_observed_with, LockstepClock, MemoryBus, NodeConfig, NodeRecord};
use robosync_records::flight::recover_file;
use robosync_records::mcap::read_recording;
use robosync_scenario::{Mode, Scenario};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("robosync-flight-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Leader and follower (aead) for `duration_s` at real time on the lockstep clock, each with
/// a flight log in `d`; `finish`: whether the nodes finish their logs.
fn run(d: &std::path::Path, duration_s: f64, finish: bool) -> Vec<NodeRecord> {
    let mut s = Scenario::paper();
    s.link.cipher = Mode::Aead;
    let bus = MemoryBus::new();
    let never = AtomicBool::new(false);
    let (s, bus, never) = (&s, &bus, &never);
    let jobs: Vec<Job<'_, NodeRecord>> = (0..2)
        .map(|i| {
            let path = d.join(format!("{}.mcap", s.robots[i].id));
            Box::new(move |clock: &LockstepClock| {
                let c: NodeConfig = common::psk_config(i, 1.0, T0_NS + 100_000_000, duration_s);
                let log = FlightLog::create(&path, s, i).unwrap();
                let rec = run_node_observed_with(s, &c, bus, clock, never, |_| {}, &log).unwrap();
                if finish {
                    log.finish(&rec, s).unwrap();
                }
                rec
            }) as Job<'_, NodeRecord>
        })
        .collect();
    on_lockstep(&common::lockstep(), jobs)
}

#[test]
fn a_node_that_never_finishes_its_recording_leaves_it_up_to_its_last_flush() {
    let d = dir("killed");
    let duration_s = 3.25;
    let recs = run(&d, duration_s, false);
    for r in &recs {
        let path = d.join(format!("{}.mcap", r.id));
        let bytes = std::fs::read(&path).unwrap();
        // The stream as it is: every MCAP stream reader gets the messages of every chunk.
        let streamed = mcap::MessageStream::new_with_options(
            &bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .unwrap()
        .take_while(Result::is_ok)
        .count();
        let fixed = d.join(format!("{}-recovered.mcap", r.id));
        let got = recover_file(&path, &fixed).unwrap();
        assert!(!got.complete);
        assert_eq!(got.messages as usize, streamed);
        let last = got.last_s.unwrap();
        println!(
            "{}: {} messages on {} channels, the last at {last:.3} s of {duration_s} s",
            r.id, got.messages, got.channels
        );
        assert!(
            last >= duration_s - FLUSH_PERIOD_S - 0.11,
            "{}: last message at {last} s",
            r.id
        );
        let back = read_recording(&std::fs::read(&fixed).unwrap()).unwrap();
        let state = back
            .channels
            .iter()
            .find(|c| c.topic == format!("/robots/{}/state", r.id))
            .unwrap();
        assert!(state.messages >= 250, "{state:?}");
        assert_eq!(
            back.summary.unwrap()["running"],
            true,
            "the start's metadata says the node was running"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_finished_recording_is_indexed_with_the_final_counters_and_every_row() {
    let d = dir("finished");
    let recs = run(&d, 2.0, true);
    for r in &recs {
        let bytes = std::fs::read(d.join(format!("{}.mcap", r.id))).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert!(summary.stats.unwrap().message_count > 0);
        let back = read_recording(&bytes).unwrap();
        let s = back.summary.unwrap();
        assert_eq!(s["stop_reason"], "completed");
        assert_eq!(s["stats"]["steps"], r.stats.steps);
        let state = back
            .channels
            .iter()
            .find(|c| c.topic == format!("/robots/{}/state", r.id))
            .unwrap();
        assert_eq!(state.messages as usize, r.series.t_s.len());
        let frames = back.channels.iter().find(|c| c.topic == "/link/frames");
        assert!(
            frames.is_some_and(|c| c.messages >= 99),
            "{:?}",
            back.channels
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}
