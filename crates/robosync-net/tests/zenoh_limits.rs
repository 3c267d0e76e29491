//! The limits of a Zenoh session on loopback: a 64 MiB sample is dropped by Zenoh itself
//! (`transport/link/rx/max_message_size`), a sample larger than a subscription takes is
//! dropped before it is copied, and the session goes on delivering frames.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::free_port;
use robosync_net::{InboxCounters, Transport, ZenohOptions, ZenohTransport, MAX_SAMPLE_LEN};
use std::time::{Duration, Instant};

#[test]
fn a_huge_sample_and_an_oversized_one_are_dropped_and_frames_still_flow() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let follower = ZenohTransport::open(&ZenohOptions {
        listen: vec![ep.clone()],
        ..Default::default()
    })
    .unwrap();
    let attacker = ZenohTransport::open(&ZenohOptions {
        connect: vec![ep],
        ..Default::default()
    })
    .unwrap();
    let key = "robosync/limits/leader/state/follower";
    let inbox = follower.subscribe(key).unwrap();
    let p = attacker.publisher(key).unwrap();
    // Wait until the sessions route to each other.
    let until = Instant::now() + Duration::from_secs(20);
    while inbox.recv_timeout(Duration::from_millis(50)).is_none() {
        assert!(Instant::now() < until, "the sessions never connected");
        p.put(b"hello").unwrap();
    }
    while inbox.try_recv().is_some() {}
    let before = inbox.counters();
    p.put(&vec![0xA5; 64 << 20]).unwrap();
    p.put(&[1; MAX_SAMPLE_LEN + 1]).unwrap();
    p.put(&[2; MAX_SAMPLE_LEN]).unwrap();
    let got = inbox.recv_timeout(Duration::from_secs(20)).unwrap();
    assert_eq!(got, vec![2; MAX_SAMPLE_LEN]);
    let after = inbox.counters();
    eprintln!("before {before:?}, after {after:?}");
    assert_eq!(
        InboxCounters {
            arrived: after.arrived - before.arrived,
            too_large: after.too_large - before.too_large,
            overflowed: after.overflowed - before.overflowed,
        },
        // The 64 MiB sample never reached the subscription; the 257-byte one was dropped.
        InboxCounters {
            arrived: 2,
            too_large: 1,
            overflowed: 0,
        }
    );
    let _ = attacker.close();
    let _ = follower.close();
}
