//! What a node keeps of its past, in memory that does not grow with run time.
//!
//! * Latency: every accepted frame goes into a fixed log-linear histogram
//!   ([`LatencyHistogram`], 976 counters, 6.25 % relative resolution) that gives the count,
//!   exact minimum and maximum, and percentiles; the newest [`TRACE_LEN`] samples are kept
//!   as they are ([`LatencyRecord::recent`]).
//! * Per-frame traces (frames received, the cipher trace, ROS 2 commands and odometry): the
//!   newest [`TRACE_LEN`] entries.
//! * The recorded series: the newest [`RECORD_ROWS`] rows.
//!
//! A bounded list drops its oldest eighth when it is full ([`push_bounded`]), so it always
//! holds between 7/8 of its bound and its bound once full, and dropping costs O(1) per push
//! on average.

use serde::{Deserialize, Serialize};

/// Rows of the recorded series a node keeps (the newest; at the default 10 ms record period,
/// the last 2 min 43 s; about 1.5 MB).
pub const RECORD_ROWS: usize = 16_384;

/// Entries of each per-frame trace a node keeps (the newest; at 50 frames/s, the last 82 s).
pub const TRACE_LEN: usize = 4_096;

/// Appends `item` to `v`, first dropping the oldest eighth of `bound` entries when `v` holds
/// `bound` already; returns how many were dropped.
pub fn push_bounded<T>(v: &mut Vec<T>, item: T, bound: usize) -> usize {
    let bound = bound.max(1);
    let mut dropped = 0;
    if v.len() >= bound {
        dropped = (bound / 8).max(1).min(v.len());
        v.drain(..dropped);
    }
    v.push(item);
    dropped
}

/// Sub-buckets per power of two (4 bits: 6.25 % resolution).
const SUB_BITS: u32 = 4;
const SUB: u64 = 1 << SUB_BITS;
/// Buckets covering every `u64`.
const BUCKETS: usize = ((64 - SUB_BITS as usize) + 1) * SUB as usize;

fn bucket_of(v: u64) -> usize {
    if v < 2 * SUB {
        return v as usize;
    }
    let msb = 63 - v.leading_zeros();
    let shift = msb - SUB_BITS;
    ((shift as u64 + 1) * SUB + (v >> shift) - SUB) as usize
}

/// The largest value of bucket `i`.
fn bucket_top(i: usize) -> u64 {
    let i = i as u64;
    if i < 2 * SUB {
        return i;
    }
    let shift = i / SUB - 1;
    let mantissa = i % SUB + SUB;
    ((mantissa + 1) << shift).wrapping_sub(1)
}

/// A log-linear histogram of latencies in ns: exact below 32 ns, then 16 buckets per power of
/// two. Fixed size; histograms of several nodes add up ([`LatencyHistogram::merge`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "HistogramRepr", into = "HistogramRepr")]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    count: u64,
    min_ns: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; BUCKETS],
            count: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            sum_ns: 0,
        }
    }
}

/// The serialised form: the non-empty buckets as `[bucket, count]` pairs.
#[derive(Serialize, Deserialize)]
struct HistogramRepr {
    count: u64,
    min_ns: Option<u64>,
    max_ns: Option<u64>,
    mean_ns: Option<f64>,
    buckets: Vec<[u64; 2]>,
}

impl From<LatencyHistogram> for HistogramRepr {
    fn from(h: LatencyHistogram) -> Self {
        Self {
            count: h.count,
            min_ns: h.min(),
            max_ns: h.max(),
            mean_ns: h.mean_ns(),
            buckets: h
                .counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(i, c)| [i as u64, *c])
                .collect(),
        }
    }
}

impl From<HistogramRepr> for LatencyHistogram {
    fn from(r: HistogramRepr) -> Self {
        let mut h = LatencyHistogram::default();
        for [i, c] in r.buckets {
            if let Some(slot) = usize::try_from(i).ok().and_then(|i| h.counts.get_mut(i)) {
                *slot += c;
                h.count += c;
            }
        }
        h.min_ns = r.min_ns.unwrap_or(u64::MAX);
        h.max_ns = r.max_ns.unwrap_or(0);
        h.sum_ns = r.mean_ns.map_or(0, |m| (m * h.count as f64) as u128);
        h
    }
}

impl LatencyHistogram {
    /// Counts one latency.
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.count += 1;
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// Adds the counts of `other`.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        self.count += other.count;
        self.min_ns = self.min_ns.min(other.min_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
        self.sum_ns += other.sum_ns;
    }

    /// Latencies counted.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The smallest, ns.
    pub fn min(&self) -> Option<u64> {
        (self.count > 0).then_some(self.min_ns)
    }

    /// The largest, ns.
    pub fn max(&self) -> Option<u64> {
        (self.count > 0).then_some(self.max_ns)
    }

    /// The mean, ns.
    pub fn mean_ns(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_ns as f64 / self.count as f64)
    }

    /// The `p`-quantile (`0 < p ≤ 1`, nearest rank): the top of the bucket holding that
    /// rank, at most 6.25 % above the exact value, and never beyond the exact extremes.
    pub fn quantile(&self, p: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((p * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(bucket_top(i).clamp(self.min_ns, self.max_ns));
            }
        }
        Some(self.max_ns)
    }

    /// `(p50, p99, max)`, ns.
    pub fn summary(&self) -> Option<(u64, u64, u64)> {
        Some((self.quantile(0.50)?, self.quantile(0.99)?, self.max()?))
    }
}

/// The latency of a node's accepted frames: all of them counted in a histogram, the newest
/// [`TRACE_LEN`] kept one by one.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyRecord {
    /// Every accepted frame's latency.
    pub histogram: LatencyHistogram,
    /// The newest accepted frames, oldest first.
    pub recent: Vec<LatencySample>,
}

impl LatencyRecord {
    /// Counts `sample` and keeps it among the recent ones.
    pub fn push(&mut self, sample: LatencySample) {
        self.histogram.record(sample.latency_ns);
        push_bounded(&mut self.recent, sample, TRACE_LEN);
    }
}

/// One accepted frame's end-to-end latency.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencySample {
    /// Index of the sending robot.
    pub from: usize,
    /// Its sequence number.
    pub sequence: u64,
    /// From the sender's time stamp to the control update that used it, ns.
    pub latency_ns: u64,
    /// Simulated time of that control update, s.
    pub t_s: f64,
    /// The sender's time stamp (Unix ns, the sender's wall clock): with `sequence`, which
    /// frame it was (a restarted sender counts from 0 again, at a later time).
    #[serde(default)]
    pub sent_unix_ns: u64,
    /// Whether the node held it as the sender's state (false: older than the held one).
    #[serde(default)]
    pub held: bool,
}

/// `(p50, p99, max)` of `v` (nearest rank), `None` when empty.
pub fn percentiles(v: &mut [u64]) -> Option<(u64, u64, u64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Some((rank(0.50), rank(0.99), v[v.len() - 1]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_their_tops_bound_their_values() {
        let mut last = 0;
        for v in (0..4096u64).chain([u64::MAX / 3, u64::MAX - 1, u64::MAX]) {
            let b = bucket_of(v);
            assert!(b >= last && b < BUCKETS, "{v}: {b}");
            assert!(bucket_top(b) >= v, "{v}");
            if b > 0 {
                assert!(bucket_top(b - 1) < v, "{v}");
            }
            // 6.25 % resolution.
            assert!(bucket_top(b) - v <= v / 16, "{v}");
            last = b;
        }
        assert_eq!(bucket_of(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn quantiles_are_within_the_resolution_of_the_exact_ones() {
        let mut h = LatencyHistogram::default();
        let mut exact: Vec<u64> = (1..=10_000u64).map(|i| i * 997 % 1_000_003).collect();
        for &v in &exact {
            h.record(v);
        }
        let (p50, p99, max) = percentiles(&mut exact).unwrap();
        let (h50, h99, hmax) = h.summary().unwrap();
        assert_eq!(hmax, max);
        for (e, q) in [(p50, h50), (p99, h99)] {
            assert!(q >= e && q - e <= e / 16, "{e} vs {q}");
        }
        let json = serde_json::to_string(&h).unwrap();
        let back: LatencyHistogram = serde_json::from_str(&json).unwrap();
        assert_eq!(back.summary(), h.summary());
        let mut twice = h.clone();
        twice.merge(&back);
        assert_eq!(twice.count(), 20_000);
        assert_eq!(twice.quantile(0.5), h.quantile(0.5));
    }

    #[test]
    fn a_bounded_list_keeps_the_newest() {
        let mut v = Vec::new();
        for i in 0..100 {
            push_bounded(&mut v, i, 16);
            assert!(v.len() <= 16);
        }
        assert_eq!(*v.last().unwrap(), 99);
        assert!(v.len() >= 14);
        assert_eq!(v.windows(2).filter(|w| w[1] != w[0] + 1).count(), 0);
    }
}
