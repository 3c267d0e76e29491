//! The additive mask `x̃ = x + A·s`, `x̂ = x̃ − A·s`.

use crate::key::ChaosKey;
use crate::keystream::{Keystream, KeystreamError};

/// How many earlier frames a [`Masker`] keeps reachable unless told otherwise.
pub const DEFAULT_CACHE_FRAMES: usize = 64;

/// Which keystream sample masks which value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum MaskVariant {
    /// The paper's scheme: every value of frame `k` uses `s(k)`.
    #[default]
    PerSample,
    /// A fresh iterate per value: value `j` of frame `k` uses `s(k·values_per_frame + j)`.
    PerValue,
}

/// Additive masking of frames: `x̃ = x + A·s`, `x̂ = x̃ − A·s`, with the frame sequence number as
/// the keystream position (never a clock).
///
/// The round trip is exact up to floating-point rounding: `|x̂ − x| ≤ ulp(|x| + |A·s|)`, which is
/// below 5e-13 for `|x| ≤ 1000` and the paper key (`|s| ≤ 1`, `A = 2000`).
///
/// ```
/// use robosync_chaos::{ChaosKey, MaskVariant, Masker, DEFAULT_CACHE_FRAMES};
/// let key = ChaosKey::paper();
/// let mut tx = Masker::new(&key, MaskVariant::PerSample, 4, DEFAULT_CACHE_FRAMES);
/// let mut rx = Masker::new(&key, MaskVariant::PerSample, 4, DEFAULT_CACHE_FRAMES);
/// let plain = [0.1, -0.2, 0.3, 0.0];
/// let mut frame = plain;
/// tx.mask(7, &mut frame)?;
/// rx.unmask(7, &mut frame)?;
/// for (a, b) in plain.iter().zip(frame) { assert!((a - b).abs() < 1e-12); }
/// # Ok::<(), robosync_chaos::KeystreamError>(())
/// ```
#[derive(Clone, Debug)]
pub struct Masker {
    keystream: Keystream,
    amplitude: f64,
    variant: MaskVariant,
    values_per_frame: usize,
}

impl Masker {
    /// A masker keeping `cache_frames` frames before the newest one reachable
    /// ([`DEFAULT_CACHE_FRAMES`] = 64 is the project default).
    ///
    /// `values_per_frame` is the largest frame [`PerValue`](MaskVariant::PerValue) masks (0 is
    /// treated as 1); [`PerSample`](MaskVariant::PerSample) accepts frames of any length.
    pub fn new(
        key: &ChaosKey,
        variant: MaskVariant,
        values_per_frame: usize,
        cache_frames: usize,
    ) -> Self {
        let values_per_frame = values_per_frame.max(1);
        let cache_len = match variant {
            MaskVariant::PerSample => cache_frames,
            // Frame F − cache_frames starts (cache_frames + 1)·vpf − 1 samples before the
            // last sample of frame F.
            MaskVariant::PerValue => {
                cache_frames
                    .saturating_add(1)
                    .saturating_mul(values_per_frame)
                    - 1
            }
        };
        Self {
            keystream: Keystream::new(key, cache_len),
            amplitude: key.amplitude,
            variant,
            values_per_frame,
        }
    }

    /// Encrypts `values` of frame `frame` in place: `x̃ = x + A·s`. On error `values` is unchanged.
    pub fn mask(&mut self, frame: u64, values: &mut [f64]) -> Result<(), KeystreamError> {
        self.apply(frame, values, 1.0)
    }

    /// Decrypts `values` of frame `frame` in place: `x̂ = x̃ − A·s`. On error `values` is unchanged.
    pub fn unmask(&mut self, frame: u64, values: &mut [f64]) -> Result<(), KeystreamError> {
        self.apply(frame, values, -1.0)
    }

    /// The variant.
    pub fn variant(&self) -> MaskVariant {
        self.variant
    }

    /// The mask amplitude A.
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }

    /// The newest frame whose keystream is reached without iterating the map (the frame that
    /// holds the keystream's head sample).
    pub fn ready_frame(&self) -> u64 {
        match self.variant {
            MaskVariant::PerSample => self.keystream.head(),
            MaskVariant::PerValue => self.keystream.head() / self.values_per_frame as u64,
        }
    }

    /// Iterates the map until every sample of frame `frame` is computed (no-op when it is
    /// already). Costs `(frame − ready_frame)` map iterations per sample of a frame; callers
    /// bound the distance (the link receivers seek at most a fixed budget per frame).
    pub fn seek_frame(&mut self, frame: u64) -> Result<(), KeystreamError> {
        let last = match self.variant {
            MaskVariant::PerSample => frame,
            MaskVariant::PerValue => frame
                .checked_mul(self.values_per_frame as u64)
                .and_then(|f| f.checked_add(self.values_per_frame as u64 - 1))
                .ok_or(KeystreamError::IndexOverflow { frame })?,
        };
        if last > self.keystream.head() {
            self.keystream.sample(last)?;
        }
        Ok(())
    }

    /// The underlying keystream (for inspection of the cache window).
    pub fn keystream(&self) -> &Keystream {
        &self.keystream
    }

    fn apply(&mut self, frame: u64, values: &mut [f64], sign: f64) -> Result<(), KeystreamError> {
        match self.variant {
            MaskVariant::PerSample => {
                let m = self.amplitude * self.keystream.sample(frame)?;
                for v in values.iter_mut() {
                    *v = add_signed(*v, m, sign);
                }
            }
            MaskVariant::PerValue => {
                if values.len() > self.values_per_frame {
                    return Err(KeystreamError::FrameTooLong {
                        len: values.len(),
                        values_per_frame: self.values_per_frame,
                    });
                }
                let first = frame
                    .checked_mul(self.values_per_frame as u64)
                    .ok_or(KeystreamError::IndexOverflow { frame })?;
                // The frame's whole index range must exist, not only the values present.
                first
                    .checked_add(self.values_per_frame as u64 - 1)
                    .ok_or(KeystreamError::IndexOverflow { frame })?;
                // Validate the whole frame before touching `values`: the cache always holds a whole
                // frame, so once every index answered, the second pass cannot fail.
                for j in 0..values.len() as u64 {
                    self.keystream.sample(first + j)?;
                }
                for (j, v) in values.iter_mut().enumerate() {
                    let m = self.amplitude * self.keystream.sample(first + j as u64)?;
                    *v = add_signed(*v, m, sign);
                }
            }
        }
        Ok(())
    }
}

#[inline]
fn add_signed(x: f64, m: f64, sign: f64) -> f64 {
    if sign > 0.0 {
        x + m
    } else {
        x - m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plain(n: usize, frame: u64) -> alloc::vec::Vec<f64> {
        (0..n)
            .map(|j| (frame as f64) * 0.01 + j as f64 - 1.5)
            .collect()
    }

    #[test]
    fn round_trip_both_variants_with_late_frames() {
        let key = ChaosKey::paper();
        for variant in [MaskVariant::PerSample, MaskVariant::PerValue] {
            let mut tx = Masker::new(&key, variant, 6, 8);
            let mut rx = Masker::new(&key, variant, 6, 8);
            let mut sent = alloc::vec::Vec::new();
            for frame in 0..50u64 {
                let mut v = plain(6, frame);
                tx.mask(frame, &mut v).unwrap();
                assert_ne!(v, plain(6, frame));
                sent.push(v);
            }
            // Receiver gets frame 49 first, then the late frames 41..=48 (the cache holds 8).
            let mut order = alloc::vec![49u64];
            order.extend(41..49);
            for frame in order {
                let mut v = sent[frame as usize].clone();
                rx.unmask(frame, &mut v).unwrap();
                for (a, b) in v.iter().zip(plain(6, frame)) {
                    assert!(
                        (a - b).abs() <= 5e-13,
                        "{variant:?} frame {frame}: {a} vs {b}"
                    );
                }
            }
            // Frame 40 is one frame too old: refused, values untouched.
            let mut v = sent[40].clone();
            let err = rx.unmask(40, &mut v).unwrap_err();
            assert!(matches!(err, KeystreamError::TooOld { .. }), "{err:?}");
            assert_eq!(v, sent[40]);
        }
    }

    #[test]
    fn per_sample_uses_one_sample_per_frame_and_per_value_fresh_ones() {
        let key = ChaosKey::paper();
        let mut ks = Keystream::new(&key, 100);
        let mut m = Masker::new(&key, MaskVariant::PerSample, 3, 4);
        let mut v = [0.0; 3];
        m.mask(5, &mut v).unwrap();
        let s5 = ks.sample(5).unwrap();
        assert_eq!(v, [2000.0 * s5; 3]);

        let mut m = Masker::new(&key, MaskVariant::PerValue, 3, 4);
        let mut v = [0.0; 3];
        m.mask(5, &mut v).unwrap();
        for (j, x) in v.iter().enumerate() {
            assert_eq!(*x, 2000.0 * ks.sample(15 + j as u64).unwrap());
        }
    }

    #[test]
    fn per_value_refuses_oversized_frames_and_overflow() {
        let key = ChaosKey::paper();
        let mut m = Masker::new(&key, MaskVariant::PerValue, 2, 4);
        let mut v = [0.0; 3];
        assert_eq!(
            m.mask(0, &mut v),
            Err(KeystreamError::FrameTooLong {
                len: 3,
                values_per_frame: 2
            })
        );
        let mut v = [0.0; 2];
        assert_eq!(
            m.mask(u64::MAX, &mut v),
            Err(KeystreamError::IndexOverflow { frame: u64::MAX })
        );
    }

    #[test]
    fn per_value_cache_edge_in_frames() {
        let key = ChaosKey::paper();
        let mut m = Masker::new(&key, MaskVariant::PerValue, 5, 3);
        let mut v = [0.0; 5];
        m.mask(10, &mut v).unwrap();
        assert!(m.mask(7, &mut v).is_ok(), "exactly cache_frames back");
        assert!(matches!(
            m.mask(6, &mut v),
            Err(KeystreamError::TooOld { .. })
        ));
    }
}
