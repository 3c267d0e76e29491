//! A seeded, deterministic model of an unreliable channel, for the simulator.
//!
//! Each frame handed to [`ChannelModel::send`] at its send time is, independently:
//!
//! 1. lost with probability `loss_probability`; otherwise
//! 2. delivered once at `send + fixed_delay_s + U·jitter_s` (U uniform in `[0, 1)`), plus
//!    `reorder_delay_s` with probability `reorder_probability` (a frame held back so that later
//!    frames overtake it); and
//! 3. with probability `duplicate_probability` delivered a second time, with its own jitter.
//!
//! Every frame draws the same five uniforms from a ChaCha8 generator seeded with the `u64` seed
//! whatever happens to it, so one seed gives one sequence of fates, and changing one
//! probability does not shift the random stream of the others. [`ChannelModel::poll`] hands the
//! deliveries back in arrival order (ties in the order they were produced).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Parameters of [`ChannelModel`]. Times in seconds. A scenario's `[channel]` table reads
/// straight into it (absent fields: the ideal channel's).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelParams {
    /// Probability that a frame is lost, in `[0, 1]`.
    pub loss_probability: f64,
    /// Delay every delivery has, in seconds (≥ 0).
    pub fixed_delay_s: f64,
    /// Width of the uniform random delay added to the fixed delay, in seconds (≥ 0).
    pub jitter_s: f64,
    /// Probability that a delivered frame is delivered a second time, in `[0, 1]`.
    pub duplicate_probability: f64,
    /// Probability that a frame is held back by `reorder_delay_s`, in `[0, 1]`.
    pub reorder_probability: f64,
    /// Extra delay of a held-back frame, in seconds (≥ 0).
    pub reorder_delay_s: f64,
}

impl ChannelParams {
    /// A perfect channel: no loss, no delay, no duplicates, no reordering.
    pub const IDEAL: ChannelParams = ChannelParams {
        loss_probability: 0.0,
        fixed_delay_s: 0.0,
        jitter_s: 0.0,
        duplicate_probability: 0.0,
        reorder_probability: 0.0,
        reorder_delay_s: 0.0,
    };

    /// Checks every field; the error names the field, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ChannelParamsError> {
        let probs = [
            ("loss_probability", self.loss_probability),
            ("duplicate_probability", self.duplicate_probability),
            ("reorder_probability", self.reorder_probability),
        ];
        for (field, value) in probs {
            if !(0.0..=1.0).contains(&value) {
                return Err(ChannelParamsError {
                    field,
                    value,
                    expected: "a probability in [0, 1]",
                });
            }
        }
        let times = [
            ("fixed_delay_s", self.fixed_delay_s),
            ("jitter_s", self.jitter_s),
            ("reorder_delay_s", self.reorder_delay_s),
        ];
        for (field, value) in times {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ChannelParamsError {
                    field,
                    value,
                    expected: "a finite time in seconds, ≥ 0",
                });
            }
        }
        Ok(())
    }
}

impl Default for ChannelParams {
    fn default() -> Self {
        Self::IDEAL
    }
}

/// A channel parameter outside its range.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("channel {field} is {value}; expected {expected}")]
pub struct ChannelParamsError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What is allowed.
    pub expected: &'static str,
}

/// One frame arriving at the receiver.
#[derive(Clone, Debug, PartialEq)]
pub struct Delivery<T> {
    /// Arrival time in seconds.
    pub arrival_s: f64,
    /// Send time in seconds.
    pub sent_s: f64,
    /// Whether this is the extra copy of a duplicated frame.
    pub duplicate: bool,
    /// The frame.
    pub frame: T,
}

/// Counters of what the channel did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ChannelStats {
    /// Frames handed to `send`.
    pub sent: u64,
    /// Frames dropped.
    pub lost: u64,
    /// Extra copies produced.
    pub duplicated: u64,
    /// Frames held back by the reorder delay.
    pub held_back: u64,
    /// Deliveries handed out by `poll`.
    pub delivered: u64,
}

struct Pending<T> {
    arrival_s: f64,
    order: u64,
    delivery: Delivery<T>,
}

impl<T> PartialEq for Pending<T> {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl<T> Eq for Pending<T> {}
impl<T> PartialOrd for Pending<T> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> Ord for Pending<T> {
    // Reversed: `BinaryHeap` is a max-heap and the earliest arrival must come out first.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .arrival_s
            .total_cmp(&self.arrival_s)
            .then_with(|| other.order.cmp(&self.order))
    }
}

/// The channel: a seeded fate for each frame and a queue of pending deliveries.
pub struct ChannelModel<T> {
    params: ChannelParams,
    rng: ChaCha8Rng,
    queue: BinaryHeap<Pending<T>>,
    order: u64,
    stats: ChannelStats,
}

impl<T: Clone> ChannelModel<T> {
    /// A channel with `params`, its random choices seeded by `seed`.
    pub fn new(params: ChannelParams, seed: u64) -> Result<Self, ChannelParamsError> {
        params.validate()?;
        Ok(Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(seed),
            queue: BinaryHeap::new(),
            order: 0,
            stats: ChannelStats::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ChannelParams {
        &self.params
    }

    /// What the channel did so far.
    pub fn stats(&self) -> ChannelStats {
        self.stats
    }

    /// Frames still in flight.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }

    fn push(&mut self, arrival_s: f64, sent_s: f64, duplicate: bool, frame: T) {
        self.order += 1;
        self.queue.push(Pending {
            arrival_s,
            order: self.order,
            delivery: Delivery {
                arrival_s,
                sent_s,
                duplicate,
                frame,
            },
        });
    }

    /// Hands `frame`, sent at `sent_s` seconds, to the channel.
    pub fn send(&mut self, sent_s: f64, frame: T) {
        let p = self.params;
        // Always five draws, in this order, whatever the outcome.
        let u_loss: f64 = self.rng.random();
        let u_jitter: f64 = self.rng.random();
        let u_reorder: f64 = self.rng.random();
        let u_dup: f64 = self.rng.random();
        let u_dup_jitter: f64 = self.rng.random();
        self.stats.sent += 1;
        if u_loss < p.loss_probability {
            self.stats.lost += 1;
            return;
        }
        let mut arrival = sent_s + p.fixed_delay_s + u_jitter * p.jitter_s;
        if u_reorder < p.reorder_probability {
            arrival += p.reorder_delay_s;
            self.stats.held_back += 1;
        }
        if u_dup < p.duplicate_probability {
            self.stats.duplicated += 1;
            let dup_arrival = sent_s + p.fixed_delay_s + u_dup_jitter * p.jitter_s;
            self.push(dup_arrival, sent_s, true, frame.clone());
        }
        self.push(arrival, sent_s, false, frame);
    }

    /// The earliest pending delivery with arrival time ≤ `now_s`, if any.
    pub fn poll(&mut self, now_s: f64) -> Option<Delivery<T>> {
        if self.queue.peek()?.arrival_s > now_s {
            return None;
        }
        let d = self.queue.pop()?.delivery;
        self.stats.delivered += 1;
        Some(d)
    }

    /// Every pending delivery, in arrival order (end of a run).
    pub fn drain(&mut self) -> Vec<Delivery<T>> {
        let mut out = Vec::with_capacity(self.queue.len());
        while let Some(d) = self.poll(f64::INFINITY) {
            out.push(d);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lossy() -> ChannelParams {
        ChannelParams {
            loss_probability: 0.3,
            fixed_delay_s: 0.02,
            jitter_s: 0.01,
            duplicate_probability: 0.05,
            reorder_probability: 0.1,
            reorder_delay_s: 0.05,
        }
    }

    fn run(params: ChannelParams, seed: u64, n: u64) -> Vec<Delivery<u64>> {
        let mut ch = ChannelModel::new(params, seed).unwrap();
        let mut out = Vec::new();
        for k in 0..n {
            let t = k as f64 * 0.01;
            ch.send(t, k);
            while let Some(d) = ch.poll(t) {
                out.push(d);
            }
        }
        out.extend(ch.drain());
        out
    }

    #[test]
    fn same_seed_same_deliveries_other_seed_differs() {
        let a = run(lossy(), 7, 2000);
        let b = run(lossy(), 7, 2000);
        let c = run(lossy(), 8, 2000);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn ideal_channel_delivers_everything_in_order_at_send_time() {
        let d = run(ChannelParams::IDEAL, 1, 500);
        assert_eq!(d.len(), 500);
        for (k, x) in d.iter().enumerate() {
            assert_eq!(x.frame, k as u64);
            assert_eq!(x.arrival_s, x.sent_s);
            assert!(!x.duplicate);
        }
    }

    /// 10^5 frames: each rate within 0.01 absolute of its probability (more than 6 standard
    /// deviations for p ≤ 0.3), mean delay within 2 % of its expectation.
    #[test]
    fn statistics_within_tolerance() {
        let n = 100_000u64;
        let p = lossy();
        let mut ch = ChannelModel::new(p, 42).unwrap();
        for k in 0..n {
            ch.send(k as f64 * 0.01, k);
        }
        let d = ch.drain();
        let s = ch.stats();
        let rate = |x: u64| x as f64 / n as f64;
        assert!((rate(s.lost) - 0.3).abs() < 0.01, "loss {}", rate(s.lost));
        let kept = (n - s.lost) as f64;
        assert!((s.duplicated as f64 / kept - 0.05).abs() < 0.01);
        assert!((s.held_back as f64 / kept - 0.1).abs() < 0.01);
        assert_eq!(d.len() as u64, n - s.lost + s.duplicated);
        assert_eq!(s.delivered, d.len() as u64);
        let originals: Vec<_> = d.iter().filter(|x| !x.duplicate).collect();
        let mean_delay = originals
            .iter()
            .map(|x| x.arrival_s - x.sent_s)
            .sum::<f64>()
            / originals.len() as f64;
        let expected = 0.02 + 0.01 / 2.0 + 0.1 * 0.05;
        assert!(
            (mean_delay - expected).abs() < 0.02 * expected,
            "mean delay {mean_delay}, expected {expected}"
        );
        for x in &d {
            let delay = x.arrival_s - x.sent_s;
            assert!((0.02..0.02 + 0.01 + 0.05 + 1e-12).contains(&delay));
        }
        // Arrival order is non-decreasing.
        assert!(d.windows(2).all(|w| w[0].arrival_s <= w[1].arrival_s));
        // Reordering happened: some frame arrives after a later-sent one.
        assert!(d.windows(2).any(|w| w[0].frame > w[1].frame));
    }

    #[test]
    fn changing_loss_keeps_the_other_fates() {
        let mut p0 = lossy();
        p0.loss_probability = 0.0;
        let all = run(p0, 9, 1000);
        let some = run(lossy(), 9, 1000);
        // Every delivery of the lossy run is one of the loss-free run, same arrival time.
        for x in &some {
            assert!(all.contains(x));
        }
    }

    #[test]
    fn bad_params_name_the_field() {
        let mut p = lossy();
        p.loss_probability = 1.5;
        let e = ChannelModel::<u8>::new(p, 0).err().unwrap();
        assert_eq!(e.field, "loss_probability");
        assert!(e.to_string().contains("1.5"));
        let mut p = lossy();
        p.jitter_s = f64::NAN;
        assert_eq!(
            ChannelModel::<u8>::new(p, 0).err().unwrap().field,
            "jitter_s"
        );
    }
}
