//! The keystream `s(k)` with forward seek and a bounded cache of earlier samples.

use alloc::vec::Vec;

use crate::key::{ChaosKey, MaskedComponent};
use crate::map::{step, ChaosState, MapParams};

/// Why a keystream sample (or a masking operation) was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum KeystreamError {
    /// The index lies before the oldest cached sample: the frame is older than the cache and is
    /// refused rather than decrypted with a wrong keystream.
    #[error(
        "keystream index {index} is older than the cache (oldest available: {oldest_available}); \
         the frame is too late to decrypt — enlarge the cache (cache_len / cache_frames) if such delays are expected"
    )]
    TooOld {
        /// The requested index.
        index: u64,
        /// The oldest index still reachable.
        oldest_available: u64,
    },
    /// The orbit produced a non-finite value (the key was not validated, or it diverges).
    #[error("keystream sample {index} is not finite: the key's orbit diverges; check it with ChaosKey::validate")]
    NonFinite {
        /// The first index whose sample is not finite.
        index: u64,
    },
    /// A per-value frame has more values than `values_per_frame`; masking it would reuse the next
    /// frame's keystream.
    #[error(
        "frame has {len} values but the masker was built for at most {values_per_frame} values per frame; \
         build the Masker with values_per_frame >= {len}"
    )]
    FrameTooLong {
        /// Number of values in the frame.
        len: usize,
        /// The masker's `values_per_frame`.
        values_per_frame: usize,
    },
    /// `frame · values_per_frame + j` does not fit in a u64 keystream index.
    #[error("frame number {frame} is too large: its keystream index overflows u64")]
    IndexOverflow {
        /// The frame number.
        frame: u64,
    },
}

/// `s(k)` = the masked component of the state after `k` iterations of the map from the key's
/// initial state (`s(0)` is the initial value itself).
///
/// The keystream keeps the newest state (at index [`head`](Self::head)) and a ring of the
/// `cache_len` samples before it. A request ahead of `head` iterates forward (O(Δk) map steps);
/// a request within the cache is a lookup; a request older than
/// [`oldest_available`](Self::oldest_available) returns [`KeystreamError::TooOld`], never a wrong
/// value. Memory: `8·(cache_len + 1)` bytes, allocated as samples arrive.
#[derive(Clone, Debug)]
pub struct Keystream {
    params: MapParams,
    masked: MaskedComponent,
    state: ChaosState,
    head: u64,
    cache_len: usize,
    /// Sample `i` lives in slot `i % ring_capacity` while `oldest_available() <= i <= head`.
    ring: Vec<f64>,
    ring_capacity: usize,
}

impl Keystream {
    /// A keystream positioned at `k = 0`; `cache_len` earlier samples stay reachable behind the
    /// newest one.
    pub fn new(key: &ChaosKey, cache_len: usize) -> Self {
        let ring_capacity = cache_len.saturating_add(1);
        let mut ring = Vec::with_capacity(ring_capacity.min(1024));
        ring.push(key.masked.of(&key.initial));
        Self {
            params: key.params,
            masked: key.masked,
            state: key.initial,
            head: 0,
            cache_len,
            ring,
            ring_capacity,
        }
    }

    /// Unscaled `s(index)`. Forward seek costs `index − head` map iterations.
    pub fn sample(&mut self, index: u64) -> Result<f64, KeystreamError> {
        if index > self.head {
            self.advance_to(index);
        } else if index < self.oldest_available() {
            return Err(KeystreamError::TooOld {
                index,
                oldest_available: self.oldest_available(),
            });
        }
        let value = self.ring[self.slot(index)];
        if value.is_finite() {
            Ok(value)
        } else {
            Err(KeystreamError::NonFinite { index })
        }
    }

    /// The newest index computed so far.
    pub fn head(&self) -> u64 {
        self.head
    }

    /// The oldest index [`sample`](Self::sample) still answers: `head − cache_len` (or 0).
    pub fn oldest_available(&self) -> u64 {
        let back = u64::try_from(self.cache_len).unwrap_or(u64::MAX);
        self.head.saturating_sub(back)
    }

    /// How many samples before `head` stay reachable.
    pub fn cache_len(&self) -> usize {
        self.cache_len
    }

    /// The full map state at [`head`](Self::head).
    pub fn state(&self) -> &ChaosState {
        &self.state
    }

    fn slot(&self, index: u64) -> usize {
        // ring_capacity ≤ usize::MAX ≤ u64::MAX, and the remainder is < ring_capacity.
        (index % self.ring_capacity as u64) as usize
    }

    fn advance_to(&mut self, index: u64) {
        while self.head < index {
            self.state = step(&self.params, &self.state);
            self.head += 1;
            let v = self.masked.of(&self.state);
            if self.ring.len() < self.ring_capacity {
                // Indices arrive in order 0, 1, 2, …, so while the ring fills, slot == index.
                self.ring.push(v);
            } else {
                let slot = self.slot(self.head);
                self.ring[slot] = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_zero_is_the_initial_value() {
        let key = ChaosKey::paper();
        let mut ks = Keystream::new(&key, 4);
        assert_eq!(ks.sample(0), Ok(1.0));
        assert_eq!(ks.sample(1), Ok(libm::sin(core::f64::consts::TAU)));
    }

    #[test]
    fn cache_edges() {
        let key = ChaosKey::paper();
        let mut reference = Keystream::new(&key, 0);
        let expected: Vec<f64> = (0..=100).map(|k| reference.sample(k).unwrap()).collect();
        for cache_len in [0usize, 1, 7, 64] {
            let mut ks = Keystream::new(&key, cache_len);
            assert_eq!(ks.sample(100), Ok(expected[100]));
            let limit = 100 - cache_len as u64;
            assert_eq!(ks.oldest_available(), limit);
            // Exactly at the limit: answered, with the right value.
            assert_eq!(ks.sample(limit), Ok(expected[limit as usize]));
            // One past it: refused.
            assert_eq!(
                ks.sample(limit - 1),
                Err(KeystreamError::TooOld {
                    index: limit - 1,
                    oldest_available: limit
                })
            );
            // Everything in between is right.
            for k in limit..=100 {
                assert_eq!(
                    ks.sample(k),
                    Ok(expected[k as usize]),
                    "cache {cache_len}, k {k}"
                );
            }
        }
    }

    #[test]
    fn cache_larger_than_history_reaches_zero() {
        let key = ChaosKey::paper();
        let mut ks = Keystream::new(&key, usize::MAX);
        assert!(ks.sample(10).is_ok());
        assert_eq!(ks.oldest_available(), 0);
        assert_eq!(ks.sample(0), Ok(1.0));
    }

    #[test]
    fn diverging_key_reports_non_finite_instead_of_a_value() {
        let mut key = ChaosKey::paper();
        key.params.b = 1e300;
        let mut ks = Keystream::new(&key, 4);
        let first_bad = (0..100).find(|&k| ks.sample(k).is_err()).unwrap();
        assert!(matches!(
            ks.sample(first_bad),
            Err(KeystreamError::NonFinite { .. })
        ));
    }
}
