//! MCAP recordings written and read back: every channel of a run, with random rows (a
//! property test), across the writer's chunk boundaries, and a truncated file refused.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use proptest::prelude::*;
use robosync_records::mcap::{read_recording, Recorder, Recording};
use robosync_records::{topics, CipherTrace, RobotSeries, RunOutput, Timeseries};
use robosync_scenario::{resolve, Scenario, Source};
use serde_json::json;
use std::io::Cursor;

/// JSON numbers are parsed back to within one or two ulps (serde_json's default float
/// parser): a relative tolerance of 1e-15, and NaN (written as `null`) reads back as NaN.
fn same(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || a == b || (a - b).abs() <= 1e-15 * a.abs().max(b.abs())
}

fn paper() -> Scenario {
    resolve(&Source::Preset("paper".into()), &[]).unwrap()
}

/// A run output of `rows` recorded instants for every robot and `frames` cipher frames.
fn output(scenario: &Scenario, values: &[f64], rows: usize, frames: usize) -> RunOutput {
    let mut v = values.iter().copied().cycle();
    let t_s: Vec<f64> = (0..rows).map(|k| k as f64 * 0.02).collect();
    let robots = scenario
        .robots
        .iter()
        .map(|_| {
            let mut s = RobotSeries::default();
            for col in s.columns_mut() {
                col.extend((0..rows).map(|_| v.next().unwrap_or(0.0)));
            }
            s
        })
        .collect();
    let mut c = CipherTrace::default();
    for k in 0..frames {
        c.t_s.push(k as f64 * 0.02);
        for col in [
            &mut c.plain_x_m,
            &mut c.encrypted_x_m,
            &mut c.decrypted_x_m,
            &mut c.wrong_key_x_m,
        ] {
            col.push(v.next().unwrap_or(0.0));
        }
    }
    RunOutput {
        metrics: Vec::new(),
        timeseries: Timeseries { t_s, robots },
        events: Default::default(),
        link: Default::default(),
        cipher_trace: c,
        realism: Vec::new(),
        steps: 0,
        memory: Default::default(),
        safety: None,
    }
}

fn record(scenario: &Scenario, out: &RunOutput) -> Vec<u8> {
    let mut rec = Recorder::new(Cursor::new(Vec::new())).unwrap();
    rec.run_metadata(scenario, &json!({"robots": {}})).unwrap();
    rec.run_output(scenario, out).unwrap();
    rec.finish().unwrap().into_inner()
}

fn messages(r: &Recording, topic: &str) -> u64 {
    r.channels
        .iter()
        .find(|c| c.topic == topic)
        .map_or(0, |c| c.messages)
}

/// Every channel is there with one message per row (per robot on `/tf`), and the rows and
/// frames read back as they were written.
fn check_round_trip(scenario: &Scenario, out: &RunOutput) {
    let bytes = record(scenario, out);
    let r = read_recording(&bytes).unwrap();
    let rows = out.timeseries.t_s.len() as u64;
    let frames = out.cipher_trace.t_s.len() as u64;
    for cfg in &scenario.robots {
        for topic in [
            topics::robot_pose(&cfg.id),
            topics::robot_reference(&cfg.id),
            topics::robot_state(&cfg.id),
        ] {
            assert_eq!(messages(&r, &topic), rows, "{topic}");
        }
    }
    assert_eq!(
        messages(&r, topics::TF),
        rows * scenario.robots.len() as u64
    );
    assert_eq!(messages(&r, topics::LINK_FRAMES), frames);
    let expected_channels = if rows == 0 {
        0
    } else {
        3 * scenario.robots.len() + 1
    } + usize::from(frames > 0);
    assert_eq!(r.channels.len(), expected_channels, "{:?}", r.channels);
    assert_eq!(r.scenario.as_ref(), Some(scenario));
    assert_eq!(r.version.as_deref(), Some(env!("CARGO_PKG_VERSION")));
    let back = r.output.expect("a robosync recording rebuilds its output");
    if rows > 0 {
        assert_eq!(back.timeseries.t_s.len(), out.timeseries.t_s.len());
        for (a, b) in back.timeseries.t_s.iter().zip(&out.timeseries.t_s) {
            assert!(same(*a, *b), "t_s {a} != {b}");
        }
        for (i, (sb, sa)) in back
            .timeseries
            .robots
            .iter()
            .zip(&out.timeseries.robots)
            .enumerate()
        {
            for (name, (cb, ca)) in RobotSeries::COLUMNS
                .iter()
                .zip(sb.columns().into_iter().zip(sa.columns()))
            {
                assert_eq!(cb.len(), ca.len(), "robot {i} {name}");
                for (k, (b, a)) in cb.iter().zip(ca).enumerate() {
                    assert!(same(*a, *b), "robot {i} {name}[{k}]: wrote {a}, read {b}");
                }
            }
        }
    }
    let (cb, ca) = (&back.cipher_trace, &out.cipher_trace);
    for (b, a) in [
        (&cb.t_s, &ca.t_s),
        (&cb.plain_x_m, &ca.plain_x_m),
        (&cb.encrypted_x_m, &ca.encrypted_x_m),
        (&cb.decrypted_x_m, &ca.decrypted_x_m),
        (&cb.wrong_key_x_m, &ca.wrong_key_x_m),
    ] {
        assert_eq!(b.len(), a.len());
        for (x, y) in b.iter().zip(a) {
            assert!(same(*x, *y), "cipher trace: wrote {y}, read {x}");
        }
    }
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1e6f64..1e6,
        1 => prop::num::f64::NORMAL,
        1 => Just(f64::NAN),
        1 => Just(0.0),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn random_rows_read_back_on_every_channel(
        values in prop::collection::vec(value(), 1..64),
        rows in 0usize..40,
        frames in 0usize..30,
    ) {
        let scenario = paper();
        check_round_trip(&scenario, &output(&scenario, &values, rows, frames));
    }
}

/// Far more messages than fit in one chunk of the writer (its default chunk is 1 MiB): the
/// reader finds every message of every chunk, in order.
#[test]
fn a_recording_of_many_chunks_reads_back_whole() {
    let scenario = paper();
    let values: Vec<f64> = (0..997).map(|k| (k as f64 * 0.37).sin() * 3.0).collect();
    let out = output(&scenario, &values, 12_000, 2_500);
    let bytes = record(&scenario, &out);
    let chunks = mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .filter(|r| matches!(r, Ok(mcap::records::Record::Chunk { .. })))
        .count();
    assert!(chunks >= 4, "{chunks} chunks in {} bytes", bytes.len());
    check_round_trip(&scenario, &out);
}

/// A recording cut anywhere (a full disk, a copy stopped half-way) is refused with an error,
/// never read as a shorter run and never a panic.
#[test]
fn a_truncated_recording_is_refused() {
    let scenario = paper();
    let values: Vec<f64> = (0..31).map(|k| k as f64 * 0.125).collect();
    let bytes = record(&scenario, &output(&scenario, &values, 50, 20));
    assert!(read_recording(&bytes).is_ok());
    for cut in [
        0,
        7,
        8,
        100,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 9,
        bytes.len() - 1,
    ] {
        assert!(
            read_recording(&bytes[..cut]).is_err(),
            "a recording cut at {cut} of {} bytes was read",
            bytes.len()
        );
    }
}
