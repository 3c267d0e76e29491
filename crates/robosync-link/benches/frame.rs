//! Seal + open cost per frame for each channel mode (payload with acceleration, 6 values).
//!
//! `raw_seal_48` is the ChaCha20-Poly1305 crate alone on a 48-byte payload with 32 bytes of
//! associated data: the floor under the AEAD modes.
//!
//! `handshake_kk` is one whole Noise KK handshake of the session modes (both ends).
//!
//! `cargo bench -p robosync-link --bench frame`

// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Sender,
};

fn secrets() -> Vec<LinkSecret> {
    let mask = ChaosMask {
        key: ChaosKey::paper(),
        variant: MaskVariant::PerSample,
    };
    let psk = PresharedKey::from_bytes([3; 32]);
    vec![
        LinkSecret::Plain,
        LinkSecret::Chaos(mask),
        LinkSecret::Aead(psk.clone()),
        LinkSecret::ChaosAead { mask, psk },
        LinkSecret::Session,
        LinkSecret::ChaosSession(mask),
    ]
}

/// One Noise KK handshake between two fresh identities, in memory (both ends' work).
fn handshake(c: &mut Criterion) {
    use robosync_link::handshake::{run_in_memory, Initiator, LinkIdentity, Responder};
    use robosync_link::identity::StaticKeypair;
    let (Ok(a), Ok(b)) = (StaticKeypair::generate(), StaticKeypair::generate()) else {
        panic!("key generation failed");
    };
    let fleet = robosync_link::FleetTag::from_name("bench");
    let id = |l: &StaticKeypair, r: &StaticKeypair| LinkIdentity {
        fleet,
        local: l.clone(),
        remote: r.public(),
        psk: None,
    };
    c.bench_function("handshake_kk", |bch| {
        bch.iter(|| {
            let mut resp = Responder::new(id(&a, &b), NodeId(0), NodeId(1));
            let mut init = Initiator::new(id(&b, &a), NodeId(1), NodeId(0));
            black_box(run_in_memory(&mut init, &mut resp, 0).is_ok())
        })
    });
}

fn seal_open(c: &mut Criterion) {
    let state = LeaderState {
        position: [0.8, -0.3],
        velocity: [0.1, 0.05],
        acceleration: Some([-0.01, 0.02]),
    };
    let mut group = c.benchmark_group("seal_open");
    for secret in secrets() {
        let config = LinkConfig::new(NodeId(0), NodeId(1));
        let (Ok(mut tx), Ok(mut rx)) =
            (Sender::new(config, &secret), Receiver::new(config, &secret))
        else {
            panic!("bench link setup failed");
        };
        // Session modes: keys as a handshake installs them.
        let keys = robosync_link::SessionKeys::new(
            robosync_link::StreamId(1),
            robosync_link::LinkKey::from_bytes([5; 32]),
        );
        tx.install_session(&keys, u64::MAX);
        rx.install_session(&keys);
        let mut buf = Vec::with_capacity(robosync_link::frame::MAX_FRAME_LEN);
        let mut ts = 0u64;
        group.bench_function(secret.mode().as_str(), |b| {
            b.iter(|| {
                ts += 10_000_000;
                let sealed = tx.seal_into(black_box(&state), ts, &mut buf);
                let opened = rx.open(black_box(&buf));
                black_box((sealed.is_ok(), opened.is_ok()))
            })
        });
    }
    group.finish();
}

/// The AEAD primitive alone, as the floor of the AEAD modes.
fn raw_cipher(c: &mut Criterion) {
    let cipher = robosync_link::crypto::Cipher::new(&robosync_link::LinkKey::from_bytes([1; 32]));
    let mut buf = [0u8; 48];
    c.bench_function("raw_seal_48", |b| {
        b.iter(|| cipher.seal_in_place(&[0; 12], &[0; 32], black_box(&mut buf)))
    });
}

criterion_group!(benches, seal_open, raw_cipher, handshake);
criterion_main!(benches);
