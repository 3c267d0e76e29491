//! `robosync bench link`: one leader publishing sealed frames to N followers at a fixed
//! rate, each follower opening them as it receives them; end-to-end latency is the
//! follower's clock at acceptance minus the frame's send time stamp (one machine, one clock).

use crate::node::{percentiles, state_key, unix_ns};
use crate::transport::{Inbox, Transport, TransportError};
use robosync_chaos::ChaosKey;
use robosync_link::{
    ChaosMask, ConfigError, LeaderState, LinkConfig, LinkSecret, Mode, NodeId, PresharedKey,
    Receiver, Sender,
};
use serde::Serialize;
use std::time::{Duration, Instant};

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Number of followers (one link each).
    pub followers: usize,
    /// Frames per second on every link.
    pub rate_hz: f64,
    /// Measured time, s (after the warm-up).
    pub duration_s: f64,
    /// Channel mode of every link.
    pub mode: Mode,
}

/// The measured figures.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Followers.
    pub followers: usize,
    /// Frames per second per link.
    pub rate_hz: f64,
    /// Measured time, s.
    pub duration_s: f64,
    /// Channel mode.
    pub mode: String,
    /// Frames published (all links).
    pub frames_sent: u64,
    /// Frames accepted (all followers).
    pub frames_accepted: u64,
    /// Frames refused.
    pub frames_refused: u64,
    /// accepted / sent.
    pub delivery_ratio: f64,
    /// Median latency, µs.
    pub latency_p50_us: f64,
    /// 99th percentile, µs.
    pub latency_p99_us: f64,
    /// Largest latency, µs.
    pub latency_max_us: f64,
    /// Publish instants that were more than one period late.
    pub missed_deadlines: u64,
}

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// Bad arguments.
    #[error("{field} is {value}; {fix}")]
    Argument {
        /// The argument.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        fix: &'static str,
    },
    /// A link could not be set up.
    #[error(transparent)]
    Link(#[from] ConfigError),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A key could not be generated.
    #[error("generating the pre-shared secret: {0}")]
    Key(#[from] robosync_link::KeyFileError),
    /// The followers never heard the leader.
    #[error("follower {0} received nothing within {1} s of warm-up; are the sessions connected?")]
    NoRoute(usize, u64),
}

fn secret(mode: Mode, psk: &PresharedKey) -> LinkSecret {
    let mask = ChaosMask {
        key: ChaosKey::paper(),
        variant: Default::default(),
    };
    match mode {
        Mode::Plain => LinkSecret::Plain,
        Mode::Chaos => LinkSecret::Chaos(mask),
        Mode::Aead => LinkSecret::Aead(psk.clone()),
        Mode::ChaosAead => LinkSecret::ChaosAead {
            mask,
            psk: psk.clone(),
        },
        Mode::Session => LinkSecret::Session,
        Mode::ChaosSession => LinkSecret::ChaosSession(mask),
    }
}

/// Warm-up limit, s.
const WARMUP_S: u64 = 10;

/// Runs the benchmark: `leader` publishes, `followers[i]` receives link `i`.
pub fn bench_link(
    config: &BenchConfig,
    leader: &dyn Transport,
    followers: &[&dyn Transport],
) -> Result<BenchReport, BenchError> {
    if config.followers == 0 || followers.len() != config.followers {
        return Err(BenchError::Argument {
            field: "followers",
            value: config.followers.to_string(),
            fix: "use at least 1",
        });
    }
    if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 100_000.0) {
        return Err(BenchError::Argument {
            field: "rate",
            value: config.rate_hz.to_string(),
            fix: "use a rate in (0, 100000] Hz",
        });
    }
    if !(config.duration_s.is_finite() && config.duration_s > 0.0) {
        return Err(BenchError::Argument {
            field: "duration",
            value: config.duration_s.to_string(),
            fix: "use a positive number of seconds",
        });
    }
    let psk = PresharedKey::generate()?;
    let fleet = "bench";
    let name = |i: usize| format!("f{i}");
    let mut txs = Vec::new();
    let mut rxs: Vec<(Receiver, Inbox)> = Vec::new();
    let mut pubs = Vec::new();
    for (i, t) in followers.iter().enumerate() {
        let lc = LinkConfig::new(NodeId(0), NodeId(i as u32 + 1));
        let key = state_key(fleet, "leader", &name(i));
        rxs.push((
            Receiver::new(lc, &secret(config.mode, &psk))?,
            t.subscribe(&key)?,
        ));
        txs.push(Sender::new(lc, &secret(config.mode, &psk))?);
        pubs.push(leader.publisher(&key)?);
    }
    let state = LeaderState {
        position: [0.5, -0.25],
        velocity: [0.1, 0.2],
        acceleration: None,
    };
    // Warm-up: publish until every follower has heard one frame.
    let start = Instant::now();
    let mut heard = vec![false; followers.len()];
    while heard.iter().any(|h| !h) {
        if start.elapsed() > Duration::from_secs(WARMUP_S) {
            let i = heard.iter().position(|h| !h).unwrap_or(0);
            return Err(BenchError::NoRoute(i, WARMUP_S));
        }
        for (i, (tx, p)) in txs.iter_mut().zip(&pubs).enumerate() {
            if !heard[i] {
                p.put(
                    &tx.seal(&state, unix_ns())
                        .map_err(|_| BenchError::Argument {
                            field: "state",
                            value: "non-finite".into(),
                            fix: "internal error",
                        })?,
                )?;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
        for (i, (rx, inbox)) in rxs.iter_mut().enumerate() {
            while let Some(b) = inbox.try_recv() {
                if rx.open(&b).is_ok() {
                    heard[i] = true;
                }
            }
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    for (rx, inbox) in rxs.iter_mut() {
        while let Some(b) = inbox.try_recv() {
            let _ = rx.open(&b);
        }
    }

    let frames = (config.duration_s * config.rate_hz).round().max(1.0) as u64;
    let period_ns = 1e9 / config.rate_hz;
    let report = std::thread::scope(|scope| -> Result<BenchReport, BenchError> {
        let handles: Vec<_> = rxs
            .into_iter()
            .map(|(mut rx, inbox)| {
                scope.spawn(move || {
                    let mut lat = Vec::new();
                    let mut refused = 0u64;
                    let tail = Duration::from_secs_f64(config.duration_s + 2.0);
                    let until = Instant::now() + tail;
                    while (lat.len() as u64) < frames {
                        let left = until.saturating_duration_since(Instant::now());
                        if left.is_zero() {
                            break;
                        }
                        let Some(b) = inbox.recv_timeout(left.min(Duration::from_millis(100)))
                        else {
                            continue;
                        };
                        match rx.open(&b) {
                            Ok(a) => lat.push(unix_ns().saturating_sub(a.header.timestamp_ns)),
                            Err(_) => refused += 1,
                        }
                    }
                    (lat, refused)
                })
            })
            .collect();
        let origin = unix_ns();
        let mut sent = 0u64;
        let mut missed = 0u64;
        for f in 0..frames {
            let due = origin + (f as f64 * period_ns) as u64;
            let now = unix_ns();
            if now < due {
                std::thread::sleep(Duration::from_nanos(due - now));
            } else if (now - due) as f64 > period_ns {
                missed += 1;
            }
            for (tx, p) in txs.iter_mut().zip(&pubs) {
                if let Ok(bytes) = tx.seal(&state, unix_ns()) {
                    p.put(&bytes)?;
                    sent += 1;
                }
            }
        }
        let mut all = Vec::new();
        let mut refused = 0;
        for h in handles {
            let (lat, r) = h.join().unwrap_or_default();
            all.extend(lat);
            refused += r;
        }
        let accepted = all.len() as u64;
        let (p50, p99, max) = percentiles(&mut all).unwrap_or((0, 0, 0));
        Ok(BenchReport {
            followers: config.followers,
            rate_hz: config.rate_hz,
            duration_s: config.duration_s,
            mode: config.mode.as_str().to_string(),
            frames_sent: sent,
            frames_accepted: accepted,
            frames_refused: refused,
            delivery_ratio: if sent == 0 {
                0.0
            } else {
                accepted as f64 / sent as f64
            },
            latency_p50_us: p50 as f64 / 1e3,
            latency_p99_us: p99 as f64 / 1e3,
            latency_max_us: max as f64 / 1e3,
            missed_deadlines: missed,
        })
    })?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::MemoryBus;

    #[test]
    fn every_frame_is_delivered_on_the_memory_bus() {
        let bus = MemoryBus::new();
        let f: Vec<&dyn Transport> = vec![&bus, &bus];
        let r = bench_link(
            &BenchConfig {
                followers: 2,
                rate_hz: 500.0,
                duration_s: 0.1,
                mode: Mode::Aead,
            },
            &bus,
            &f,
        )
        .unwrap();
        assert_eq!(r.frames_sent, 100);
        assert_eq!(r.frames_accepted, 100);
        assert_eq!(r.delivery_ratio, 1.0);
        assert!(r.latency_p50_us <= r.latency_p99_us && r.latency_p99_us <= r.latency_max_us);
    }

    #[test]
    fn zero_followers_is_refused() {
        let bus = MemoryBus::new();
        let e = bench_link(
            &BenchConfig {
                followers: 0,
                rate_hz: 10.0,
                duration_s: 1.0,
                mode: Mode::Plain,
            },
            &bus,
            &[],
        )
        .unwrap_err();
        assert!(e.to_string().contains("followers"));
    }
}
