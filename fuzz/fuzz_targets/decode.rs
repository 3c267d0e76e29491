//! Fuzz target `decode`: arbitrary bytes through `robosync_link::frame::decode` and through
//! a fresh [`Receiver`] of each mode (plain, chaos, aead, chaos+aead).
//!
//! Each input is tried twice:
//! 1. as it is (reaches the length, magic, version and mode checks and the parser);
//! 2. XOR-ed onto one of a fixed set of sealed frames, the first input byte choosing which
//!    (reaches authentication, the replay window, unmasking and value checks, which random
//!    bytes almost never pass).
//!
//! Asserted: nothing panics; `decode` agrees with `check` and with the frame length; an
//! accepted state is finite; and an authenticated mode (aead, chaos+aead) accepts nothing
//! but the exact bytes of a frame its sender sealed.
//!
//! Every input meets receivers in their initial state, so a failing input reproduces on its
//! own: a receiver that accepted a frame (and so moved its replay window) is replaced by a
//! new one. Receivers are kept between inputs otherwise, because building one is costly in
//! the chaos modes (about 1 ms, natively, for the keystream set-up) and refusals leave the
//! window as it was.
#![no_main]
// A fixture that cannot be built is a broken harness: it must abort the run.
#![allow(clippy::expect_used)]

use std::cell::RefCell;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::frame::{self, MAX_FRAME_LEN};
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Sender,
};

/// Largest forward sequence jump the fuzzed receivers follow (see [`fixture`]).
const FUZZ_MAX_SEQUENCE_JUMP: u64 = 1 << 12;

struct Fixture {
    config: LinkConfig,
    secrets: [LinkSecret; 4],
    /// Every frame the senders sealed (all modes, with and without acceleration, epochs 0
    /// and 1).
    sealed: Vec<Vec<u8>>,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let mut config = LinkConfig::new(NodeId(0), NodeId(1));
        // The chaos receivers seek the keystream to the frame's sequence number: a jump of
        // the default 2^20 frames costs about 0.7 s natively, which would make the fuzzer
        // spend its time seeking. 2^12 keeps the same code paths at about 1 ms a jump.
        config.max_sequence_jump = FUZZ_MAX_SEQUENCE_JUMP;
        let mask = ChaosMask {
            key: ChaosKey::paper(),
            variant: MaskVariant::PerValue,
        };
        let psk = PresharedKey::from_bytes([9; 32]);
        let secrets = [
            LinkSecret::Plain,
            LinkSecret::Chaos(mask),
            LinkSecret::Aead(psk.clone()),
            LinkSecret::ChaosAead { mask, psk },
        ];
        let mut sealed = Vec::new();
        for secret in &secrets {
            let mut tx = Sender::new(config, secret).expect("fuzz fixture: sender setup");
            for epoch_step in 0..2 {
                if epoch_step == 1 {
                    tx.rotate_epoch().expect("fuzz fixture: epoch rotation");
                }
                for acceleration in [None, Some([0.3, -0.4])] {
                    let state = LeaderState {
                        position: [0.8, 0.1],
                        velocity: [0.1, -0.2],
                        acceleration,
                    };
                    sealed.push(tx.seal(&state, 42).expect("fuzz fixture: seal"));
                }
            }
        }
        Fixture {
            config,
            secrets,
            sealed,
        }
    })
}

fn check_decoder(bytes: &[u8]) {
    let checked = frame::check(bytes);
    match frame::decode(bytes) {
        Ok(f) => {
            assert_eq!(
                checked,
                Ok(f.header.mode),
                "decode accepted what check refused"
            );
            assert_eq!(bytes.len(), f.header.frame_len(), "decoded length mismatch");
            assert!(
                bytes.len() <= MAX_FRAME_LEN,
                "decoded frame longer than the maximum"
            );
            assert_eq!(f.tag.is_some(), f.header.mode.is_authenticated());
        }
        Err(_) => assert!(checked.is_err(), "check accepted what decode refused"),
    }
}

fn new_receiver(fx: &Fixture, secret: &LinkSecret) -> Receiver {
    Receiver::new(fx.config, secret).expect("fuzz fixture: receiver setup")
}

thread_local! {
    /// One receiver per mode, in the order of `Fixture::secrets`, always in its initial state
    /// between inputs.
    static RECEIVERS: RefCell<Vec<Receiver>> = RefCell::new(
        fixture().secrets.iter().map(|s| new_receiver(fixture(), s)).collect(),
    );
}

fn check_receivers(fx: &Fixture, bytes: &[u8]) {
    RECEIVERS.with_borrow_mut(|receivers| {
        for (rx, secret) in receivers.iter_mut().zip(&fx.secrets) {
            let Ok(accepted) = rx.open(bytes) else {
                continue;
            };
            let mode = secret.mode().as_str();
            assert!(
                accepted.state.first_non_finite().is_none(),
                "{mode} accepted a non-finite state"
            );
            if secret.mode().is_authenticated() {
                assert!(
                    fx.sealed.iter().any(|s| s.as_slice() == bytes),
                    "{mode} accepted bytes that no sender sealed: {bytes:02x?}"
                );
            }
            // The same bytes again are a replay: every mode refuses them.
            assert!(rx.open(bytes).is_err(), "{mode} accepted a replay");
            *rx = new_receiver(fx, secret);
        }
    });
}

fuzz_target!(|data: &[u8]| {
    let fx = fixture();
    check_decoder(data);
    check_receivers(fx, data);
    if let Some((&pick, flips)) = data.split_first() {
        let mut mutated = fx.sealed[usize::from(pick) % fx.sealed.len()].clone();
        for (byte, flip) in mutated.iter_mut().zip(flips) {
            *byte ^= flip;
        }
        check_decoder(&mutated);
        check_receivers(fx, &mutated);
    }
});
