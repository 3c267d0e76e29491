//! Seeking equals stepping, for any access pattern and cache size; mask/unmask round trips.

use proptest::prelude::*;
use robosync_chaos::{
    step, ChaosKey, Keystream, KeystreamError, MaskVariant, MaskedComponent, Masker,
};

const MAX_INDEX: u64 = 3_000;

fn stepped_reference(key: &ChaosKey) -> Vec<f64> {
    let mut s = key.initial;
    let mut out = Vec::with_capacity(MAX_INDEX as usize + 1);
    for _ in 0..=MAX_INDEX {
        out.push(key.masked.of(&s));
        s = step(&key.params, &s);
    }
    out
}

fn masked_component() -> impl Strategy<Value = MaskedComponent> {
    prop::sample::select(MaskedComponent::ALL.to_vec())
}

proptest! {
    #[test]
    fn seeking_equals_stepping(
        cache_len in 0usize..200,
        masked in masked_component(),
        requests in prop::collection::vec(0..=MAX_INDEX, 1..60),
    ) {
        let mut key = ChaosKey::paper();
        key.masked = masked;
        let reference = stepped_reference(&key);
        let mut ks = Keystream::new(&key, cache_len);
        let mut head = 0u64;
        for index in requests {
            head = head.max(index);
            let oldest = head.saturating_sub(cache_len as u64);
            let got = ks.sample(index);
            if index >= oldest {
                // Bit-identical to plain stepping, whichever way we got there.
                prop_assert_eq!(got.map(f64::to_bits), Ok(reference[index as usize].to_bits()));
            } else {
                prop_assert_eq!(got, Err(KeystreamError::TooOld { index, oldest_available: oldest }));
            }
            prop_assert_eq!(ks.head(), head);
            prop_assert_eq!(ks.oldest_available(), oldest);
        }
    }

    #[test]
    fn mask_unmask_round_trip(
        per_value in any::<bool>(),
        frame in 0u64..5_000,
        values in prop::collection::vec(-1000.0f64..1000.0, 1..8),
    ) {
        let key = ChaosKey::paper();
        let variant = if per_value { MaskVariant::PerValue } else { MaskVariant::PerSample };
        let mut tx = Masker::new(&key, variant, 8, 4);
        let mut rx = Masker::new(&key, variant, 8, 4);
        let mut v = values.clone();
        tx.mask(frame, &mut v).unwrap();
        rx.unmask(frame, &mut v).unwrap();
        // |x̂ − x| ≤ ulp(|x| + A) ≤ ulp(3000) ≈ 4.5e-13 for |x| ≤ 1000, A = 2000, |s| ≤ 1.
        for (a, b) in values.iter().zip(&v) {
            prop_assert!((a - b).abs() <= 5e-13, "{} vs {}", a, b);
        }
    }
}

#[test]
fn wrong_key_does_not_decrypt() {
    let key = ChaosKey::paper();
    let wrong = key.with_perturbed_xa1(1e-10);
    let mut tx = Masker::new(&key, MaskVariant::PerSample, 1, 4);
    let mut rx = Masker::new(&wrong, MaskVariant::PerSample, 1, 4);
    let mut worst = 0.0f64;
    for frame in 0..200 {
        let mut v = [0.5];
        tx.mask(frame, &mut v).unwrap();
        rx.unmask(frame, &mut v).unwrap();
        worst = worst.max((v[0] - 0.5).abs());
    }
    // A relative change of 1e-10 in x_a1(0) gives decryption errors of the order of A = 2000.
    assert!(worst > 100.0, "worst error {worst}");
}
