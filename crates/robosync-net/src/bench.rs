//! `robosync bench link`: one leader publishing sealed frames to N followers at a fixed
//! rate, each follower opening them as it receives them; end-to-end latency is the
//! follower's clock at acceptance minus the frame's send time stamp (one machine, one clock).
//!
//! In the session modes every link first runs its Noise KK handshake over the transport
//! (the node's own [`InitiatorLink`]/[`ResponderLink`], fresh identities made for the run);
//! the report gives each link's handshake time, from the follower's first hello to the
//! leader's verified confirmation, on the monotonic clock.

use crate::clock::unix_ns;
use crate::history::percentiles;
use crate::keyexpr::state_key;
use crate::session::{HandshakeCounts, InitiatorLink, ResponderLink};
use crate::transport::{Inbox, Publish, Transport, TransportError};
use robosync_chaos::ChaosKey;
use robosync_link::handshake::LinkIdentity;
use robosync_link::identity::{IdentityError, StaticKeypair};
use robosync_link::{
    ChaosMask, ConfigError, FleetTag, LeaderState, LinkConfig, LinkSecret, Mode, NodeId,
    PresharedKey, Receiver, Sender,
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
    /// Channel mode (serialised as its name).
    pub mode: Mode,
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
    /// Session modes: each link's handshake over the transport, first hello to verified
    /// confirmation (`None` in the other modes).
    pub handshake: Option<HandshakeTimes>,
}

/// Handshake times of the session modes, µs on the monotonic clock.
#[derive(Clone, Debug, Serialize)]
pub struct HandshakeTimes {
    /// Links whose handshake completed (all of them, or the benchmark fails).
    pub links: usize,
    /// Median over the links.
    pub p50_us: f64,
    /// Slowest link.
    pub max_us: f64,
    /// Handshake messages refused on either side (0 on a clean run).
    pub refused: u64,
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
    /// A pre-shared-key mode without its key (a bug: the bench makes one).
    #[error(transparent)]
    MissingPsk(#[from] robosync_link::MissingPsk),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A key could not be generated.
    #[error("generating the pre-shared secret: {0}")]
    Key(#[from] robosync_link::KeyFileError),
    /// The followers never heard the leader.
    #[error("follower {0} received nothing within {1} s of warm-up; are the sessions connected?")]
    NoRoute(usize, u64),
    /// An identity for the session modes could not be generated.
    #[error("generating an identity: {0}")]
    Identity(#[from] IdentityError),
    /// An in-memory handshake failed (a bug: both ends are made here).
    #[error("handshake: {0}")]
    Handshake(String),
    /// Sealing or opening a frame failed (a bug: the state is finite, the keys agree).
    #[error("sealing: {0}")]
    Seal(String),
    /// A session-mode link did not complete its handshake.
    #[error(
        "the handshake of link {0} did not complete within {1} s; are the sessions connected?"
    )]
    NoHandshake(usize, u64),
}

fn secret(mode: Mode, psk: &PresharedKey) -> Result<LinkSecret, BenchError> {
    let mask = ChaosMask {
        key: ChaosKey::paper(),
        variant: Default::default(),
    };
    Ok(LinkSecret::of_mode(mode, mask, Some(psk))?)
}

/// Warm-up limit, s.
const WARMUP_S: u64 = 10;

/// Runs every link's handshake over the transports (session modes): the follower of link
/// `i` initiates on `followers[i]`, the leader answers on `leader`. Installs the sessions
/// into `txs`/`rxs` and returns the handshake times.
fn handshakes(
    fleet: &str,
    leader: &dyn Transport,
    followers: &[&dyn Transport],
    txs: &mut [Sender],
    rxs: &mut [(Receiver, Inbox)],
) -> Result<HandshakeTimes, BenchError> {
    let tag = FleetTag::from_name(fleet);
    let leader_key = StaticKeypair::generate()?;
    let mut ends = Vec::new();
    for (i, t) in followers.iter().enumerate() {
        let follower_key = StaticKeypair::generate()?;
        let (l, f) = (NodeId(0), NodeId(i as u32 + 1));
        let name = format!("f{i}");
        let ini = InitiatorLink::open(
            *t,
            fleet,
            (&name, "leader"),
            (f, l),
            LinkIdentity {
                fleet: tag,
                local: follower_key.clone(),
                remote: leader_key.public(),
                psk: None,
            },
        )?;
        let resp = ResponderLink::open(
            leader,
            fleet,
            ("leader", &name),
            (l, f),
            LinkIdentity {
                fleet: tag,
                local: leader_key.clone(),
                remote: follower_key.public(),
                psk: None,
            },
        )?;
        ends.push((ini, resp));
    }
    // Let the subscriptions propagate before the first hello, as a node's startup does.
    std::thread::sleep(Duration::from_millis(200));
    let origin = Instant::now();
    let mut done: Vec<Option<Duration>> = vec![None; ends.len()];
    let mut counts = HandshakeCounts::default();
    while done.iter().any(Option::is_none) {
        if origin.elapsed() > Duration::from_secs(WARMUP_S) {
            let i = done.iter().position(Option::is_none).unwrap_or(0);
            return Err(BenchError::NoHandshake(i, WARMUP_S));
        }
        let now_ns = origin.elapsed().as_nanos() as u64;
        for (i, (ini, resp)) in ends.iter_mut().enumerate() {
            ini.step(&mut rxs[i].0, now_ns, false, &mut counts)?;
            resp.step(&mut txs[i], now_ns, &mut counts)?;
            // The leader's verified confirmation (it seals from then on) ends the handshake.
            if done[i].is_none() && txs[i].stream().is_some() {
                done[i] = Some(origin.elapsed());
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let mut us: Vec<u64> = done
        .iter()
        .map(|d| d.map_or(0, |d| d.as_micros() as u64))
        .collect();
    let (p50, _, max) = percentiles(&mut us).unwrap_or((0, 0, 0));
    Ok(HandshakeTimes {
        links: ends.len(),
        p50_us: p50 as f64,
        max_us: max as f64,
        refused: counts.refused,
    })
}

impl BenchConfig {
    /// Refuses a fleet size that does not match `transports` followers, a rate outside
    /// (0, 100 000] Hz or a non-positive duration.
    fn check(&self, transports: usize) -> Result<(), BenchError> {
        if self.followers == 0 || transports != self.followers {
            return Err(BenchError::Argument {
                field: "followers",
                value: self.followers.to_string(),
                fix: "use at least 1",
            });
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 100_000.0) {
            return Err(BenchError::Argument {
                field: "rate",
                value: self.rate_hz.to_string(),
                fix: "use a rate in (0, 100000] Hz",
            });
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(BenchError::Argument {
                field: "duration",
                value: self.duration_s.to_string(),
                fix: "use a positive number of seconds",
            });
        }
        Ok(())
    }

    /// Frames per link in the measured time (at least one).
    fn frames(&self) -> u64 {
        (self.duration_s * self.rate_hz).round().max(1.0) as u64
    }
}

/// The fleet name of the benchmark's key expressions.
const BENCH_FLEET: &str = "bench";

/// The state every frame carries.
const BENCH_STATE: LeaderState = LeaderState {
    position: [0.5, -0.25],
    velocity: [0.1, 0.2],
    acceleration: None,
};

/// The leader's end of every link and the followers' ends with their inboxes.
struct Links {
    txs: Vec<Sender>,
    pubs: Vec<Box<dyn Publish>>,
    rxs: Vec<(Receiver, Inbox)>,
}

impl Links {
    /// Link `i` from the leader (node 0) to follower `i` (node `i + 1`), on its own key.
    fn open(
        mode: Mode,
        leader: &dyn Transport,
        followers: &[&dyn Transport],
    ) -> Result<Self, BenchError> {
        let psk = PresharedKey::generate()?;
        let mut links = Links {
            txs: Vec::new(),
            pubs: Vec::new(),
            rxs: Vec::new(),
        };
        for (i, t) in followers.iter().enumerate() {
            let lc = LinkConfig::new(NodeId(0), NodeId(i as u32 + 1));
            let key = state_key(BENCH_FLEET, "leader", &format!("f{i}"));
            links
                .rxs
                .push((Receiver::new(lc, &secret(mode, &psk)?)?, t.subscribe(&key)?));
            links.txs.push(Sender::new(lc, &secret(mode, &psk)?)?);
            links.pubs.push(leader.publisher(&key)?);
        }
        Ok(links)
    }

    /// Publishes until every follower has heard one frame, then drops what is still in
    /// flight.
    fn warm_up(&mut self) -> Result<(), BenchError> {
        let start = Instant::now();
        let mut heard = vec![false; self.rxs.len()];
        while heard.iter().any(|h| !h) {
            if start.elapsed() > Duration::from_secs(WARMUP_S) {
                let i = heard.iter().position(|h| !h).unwrap_or(0);
                return Err(BenchError::NoRoute(i, WARMUP_S));
            }
            for (i, (tx, p)) in self.txs.iter_mut().zip(&self.pubs).enumerate() {
                if !heard[i] {
                    p.put(&tx.seal(&BENCH_STATE, unix_ns()).map_err(|_| {
                        BenchError::Argument {
                            field: "state",
                            value: "non-finite".into(),
                            fix: "internal error",
                        }
                    })?)?;
                }
            }
            std::thread::sleep(Duration::from_millis(20));
            for (i, (rx, inbox)) in self.rxs.iter_mut().enumerate() {
                while let Some(b) = inbox.try_recv() {
                    if rx.open(&b).is_ok() {
                        heard[i] = true;
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
        for (rx, inbox) in self.rxs.iter_mut() {
            while let Some(b) = inbox.try_recv() {
                let _ = rx.open(&b);
            }
        }
        Ok(())
    }
}

/// What the publishing loop counted.
struct Published {
    sent: u64,
    missed: u64,
}

/// Seals and publishes `frames` frames on every link, one round every `period_ns`; a
/// round that starts more than one period late is a missed deadline.
fn publish(
    txs: &mut [Sender],
    pubs: &[Box<dyn Publish>],
    frames: u64,
    period_ns: f64,
) -> Result<Published, BenchError> {
    let origin = unix_ns();
    let mut counts = Published { sent: 0, missed: 0 };
    for f in 0..frames {
        let due = origin + (f as f64 * period_ns) as u64;
        let now = unix_ns();
        if now < due {
            std::thread::sleep(Duration::from_nanos(due - now));
        } else if (now - due) as f64 > period_ns {
            counts.missed += 1;
        }
        for (tx, p) in txs.iter_mut().zip(pubs) {
            if let Ok(bytes) = tx.seal(&BENCH_STATE, unix_ns()) {
                p.put(&bytes)?;
                counts.sent += 1;
            }
        }
    }
    Ok(counts)
}

/// What one follower measured: the latency of every accepted frame, ns, and the frames it
/// refused.
type Received = (Vec<u64>, u64);

/// One follower: opens frames until it has `frames` or `tail` has passed.
fn receive(mut rx: Receiver, inbox: Inbox, frames: u64, tail: Duration) -> Received {
    let mut lat = Vec::new();
    let mut refused = 0u64;
    let until = Instant::now() + tail;
    while (lat.len() as u64) < frames {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let Some(b) = inbox.recv_timeout(left.min(Duration::from_millis(100))) else {
            continue;
        };
        match rx.open(&b) {
            Ok(a) => lat.push(unix_ns().saturating_sub(a.header.timestamp_ns)),
            Err(_) => refused += 1,
        }
    }
    (lat, refused)
}

/// The figures of one run from what the leader published and the followers received.
fn report(
    config: &BenchConfig,
    published: &Published,
    received: Vec<Received>,
    handshake: Option<HandshakeTimes>,
) -> BenchReport {
    let mut all = Vec::new();
    let mut refused = 0;
    for (lat, r) in received {
        all.extend(lat);
        refused += r;
    }
    let accepted = all.len() as u64;
    let sent = published.sent;
    let (p50, p99, max) = percentiles(&mut all).unwrap_or((0, 0, 0));
    BenchReport {
        followers: config.followers,
        rate_hz: config.rate_hz,
        duration_s: config.duration_s,
        mode: config.mode,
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
        missed_deadlines: published.missed,
        handshake,
    }
}

/// Runs the benchmark: `leader` publishes, `followers[i]` receives link `i`.
pub fn bench_link(
    config: &BenchConfig,
    leader: &dyn Transport,
    followers: &[&dyn Transport],
) -> Result<BenchReport, BenchError> {
    config.check(followers.len())?;
    let mut links = Links::open(config.mode, leader, followers)?;
    let handshake = if config.mode.is_session() {
        Some(handshakes(
            BENCH_FLEET,
            leader,
            followers,
            &mut links.txs,
            &mut links.rxs,
        )?)
    } else {
        None
    };
    links.warm_up()?;
    let frames = config.frames();
    let period_ns = 1e9 / config.rate_hz;
    let tail = Duration::from_secs_f64(config.duration_s + 2.0);
    let Links { mut txs, pubs, rxs } = links;
    std::thread::scope(|scope| {
        let handles: Vec<_> = rxs
            .into_iter()
            .map(|(rx, inbox)| scope.spawn(move || receive(rx, inbox, frames, tail)))
            .collect();
        let published = publish(&mut txs, &pubs, frames, period_ns)?;
        let received = handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect();
        Ok(report(config, &published, received, handshake))
    })
}

/// One cell of [`bench_fanout`]: a mode at a fleet size.
#[derive(Clone, Debug, Serialize)]
pub struct FanoutCell {
    /// Channel mode (serialised as its name).
    pub mode: Mode,
    /// Followers (one link, one seal each per period).
    pub followers: usize,
    /// Periods measured.
    pub periods: usize,
    /// Median time to seal one state for every follower, µs.
    pub period_us: f64,
    /// `period_us / followers`, ns.
    pub per_frame_ns: f64,
    /// Share of the period (1 / rate) spent sealing, in percent.
    pub budget_percent: f64,
    /// `period_us` over the plain mode's at the same fleet size, measured in the same run.
    pub ratio_to_plain: f64,
    /// Session modes: median in-memory handshake time per link (CPU only; the network
    /// round trips are in `robosync bench link`), µs.
    pub handshake_us: Option<f64>,
}

/// What [`bench_fanout`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct FanoutReport {
    /// Frames per second per link the budget refers to.
    pub rate_hz: f64,
    /// Every (mode, fleet size), fleet sizes in the order given, modes within.
    pub cells: Vec<FanoutCell>,
}

/// Measures the leader's seal cost per control period: for each fleet size `n` in
/// `followers` and each mode in `modes`, `n` links (the session modes after a real
/// in-memory handshake per link), then the time to seal one state once per link, over
/// periods until `min_time_s` has passed per cell (at least 10). The modes of one fleet size
/// are measured in `rounds` interleaved rounds so that a load change on the machine hits
/// them alike; ratios are to `plain` of the same size (measured whether or not it is asked
/// for). Every link's last frame is opened by its receiver, so the figures are of frames
/// that verify.
pub fn bench_fanout(
    followers: &[usize],
    modes: &[Mode],
    rate_hz: f64,
    min_time_s: f64,
    rounds: usize,
) -> Result<FanoutReport, BenchError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(BenchError::Argument {
            field: "rate",
            value: rate_hz.to_string(),
            fix: "use a positive rate in Hz",
        });
    }
    if let Some(&n) = followers.iter().find(|&&n| n == 0 || n > 1_000_000) {
        return Err(BenchError::Argument {
            field: "followers",
            value: n.to_string(),
            fix: "use fleet sizes from 1 to 1000000",
        });
    }
    let mut all_modes = vec![Mode::None];
    all_modes.extend(modes.iter().copied().filter(|m| *m != Mode::None));
    let psk = PresharedKey::generate()?;
    let mut cells = Vec::new();
    for &n in followers {
        let mut set = Vec::new();
        for &mode in &all_modes {
            set.push(FanoutLinks::open(mode, n, &psk)?);
        }
        // The frames are real: each link's receiver opens its first frame.
        for links in &mut set {
            links.open_first_frames()?;
        }
        let mut out = Vec::with_capacity(robosync_link::frame::MAX_FRAME_LEN);
        let per_round = Duration::from_secs_f64(min_time_s.max(0.0) / rounds.max(1) as f64);
        for _ in 0..rounds.max(1) {
            for links in &mut set {
                links.measure(per_round, &mut out)?;
            }
        }
        let median = |v: &mut Vec<u64>| percentiles(v).map_or(0.0, |(p50, _, _)| p50 as f64);
        let plain_ns = median(&mut set[0].samples).max(1.0);
        for links in &mut set {
            if links.mode == Mode::None && !modes.contains(&Mode::None) {
                continue;
            }
            let ns = median(&mut links.samples);
            cells.push(FanoutCell {
                mode: links.mode,
                followers: n,
                periods: links.samples.len(),
                period_us: ns / 1e3,
                per_frame_ns: ns / n as f64,
                budget_percent: ns * rate_hz / 1e9 * 100.0,
                ratio_to_plain: ns / plain_ns,
                handshake_us: links.handshake_us,
            });
        }
    }
    Ok(FanoutReport { rate_hz, cells })
}

/// The leader's links to `n` followers in one mode, for [`bench_fanout`].
struct FanoutLinks {
    mode: Mode,
    txs: Vec<Sender>,
    rxs: Vec<Receiver>,
    /// Session modes: the median in-memory handshake, µs.
    handshake_us: Option<f64>,
    /// Time to seal one state for every link, ns, one sample per period.
    samples: Vec<u64>,
}

impl FanoutLinks {
    /// `n` links in `mode`; in the session modes each after a real in-memory handshake
    /// (fresh identities), timed.
    fn open(mode: Mode, n: usize, psk: &PresharedKey) -> Result<Self, BenchError> {
        use robosync_link::handshake::{run_in_memory, Initiator, Responder, REJECT_AFTER_FRAMES};
        let tag = FleetTag::from_name(BENCH_FLEET);
        let secret = secret(mode, psk)?;
        let leader_key = if mode.is_session() {
            Some(StaticKeypair::generate()?)
        } else {
            None
        };
        let mut txs = Vec::with_capacity(n);
        let mut rxs = Vec::with_capacity(n);
        let mut hs = Vec::new();
        for i in 0..n {
            let lc = LinkConfig::new(NodeId(0), NodeId(i as u32 + 1));
            let mut tx = Sender::new(lc, &secret)?;
            let mut rx = Receiver::new(lc, &secret)?;
            if let Some(lk) = &leader_key {
                let fk = StaticKeypair::generate()?;
                let id = |local: &StaticKeypair, remote: &StaticKeypair| LinkIdentity {
                    fleet: tag,
                    local: local.clone(),
                    remote: remote.public(),
                    psk: None,
                };
                let mut ini = Initiator::new(id(&fk, lk), lc.receiver, lc.sender);
                let mut resp = Responder::new(id(lk, &fk), lc.sender, lc.receiver);
                let t0 = Instant::now();
                let keys = run_in_memory(&mut ini, &mut resp, 0)
                    .map_err(|e| BenchError::Handshake(e.to_string()))?;
                hs.push(t0.elapsed().as_nanos() as u64);
                tx.install_session(&keys, REJECT_AFTER_FRAMES);
                rx.install_session(&keys);
            }
            txs.push(tx);
            rxs.push(rx);
        }
        Ok(Self {
            mode,
            txs,
            rxs,
            handshake_us: percentiles(&mut hs).map(|(p50, _, _)| p50 as f64 / 1e3),
            samples: Vec::new(),
        })
    }

    /// Every link's receiver opens the link's first frame.
    fn open_first_frames(&mut self) -> Result<(), BenchError> {
        for (tx, rx) in self.txs.iter_mut().zip(&mut self.rxs) {
            let frame = tx
                .seal(&BENCH_STATE, unix_ns())
                .map_err(|e| BenchError::Seal(e.to_string()))?;
            rx.open(&frame)
                .map_err(|e| BenchError::Seal(format!("a sealed frame did not open: {e}")))?;
        }
        Ok(())
    }

    /// One round: at least 10 periods and at least `per_round`, each period one state
    /// sealed for every link into `out`.
    fn measure(&mut self, per_round: Duration, out: &mut Vec<u8>) -> Result<(), BenchError> {
        let t_round = Instant::now();
        let mut k = 0;
        while k < 10 || t_round.elapsed() < per_round {
            let ts = unix_ns();
            let t0 = Instant::now();
            for tx in &mut self.txs {
                tx.seal_into(&BENCH_STATE, ts, out)
                    .map_err(|e| BenchError::Seal(e.to_string()))?;
                std::hint::black_box(&*out);
            }
            self.samples.push(t0.elapsed().as_nanos() as u64);
            k += 1;
        }
        Ok(())
    }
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
    fn session_links_shake_hands_first_and_deliver_every_frame() {
        let bus = MemoryBus::new();
        let f: Vec<&dyn Transport> = vec![&bus, &bus, &bus];
        for mode in [Mode::Session, Mode::ChaosSession] {
            let r = bench_link(
                &BenchConfig {
                    followers: 3,
                    rate_hz: 500.0,
                    duration_s: 0.1,
                    mode,
                },
                &bus,
                &f,
            )
            .unwrap();
            assert_eq!(r.frames_sent, 150, "{mode:?}");
            assert_eq!(r.frames_accepted, 150, "{mode:?}");
            let h = r.handshake.expect("session modes report their handshakes");
            assert_eq!(h.links, 3);
            assert_eq!(h.refused, 0);
            assert!(h.p50_us > 0.0 && h.p50_us <= h.max_us, "{h:?}");
        }
        let plain = bench_link(
            &BenchConfig {
                followers: 1,
                rate_hz: 500.0,
                duration_s: 0.02,
                mode: Mode::None,
            },
            &bus,
            &f[..1],
        )
        .unwrap();
        assert!(plain.handshake.is_none());
    }

    #[test]
    fn fanout_measures_every_mode_and_size_and_ratios_to_plain() {
        let modes = [Mode::None, Mode::Aead, Mode::Session];
        let r = bench_fanout(&[1, 3], &modes, 50.0, 0.0, 1).unwrap();
        assert_eq!(r.cells.len(), 6);
        for c in &r.cells {
            assert!(c.periods >= 10 && c.period_us > 0.0, "{c:?}");
            assert_eq!(c.handshake_us.is_some(), c.mode == Mode::Session, "{c:?}");
            if c.mode == Mode::None {
                assert_eq!(c.ratio_to_plain, 1.0);
            }
        }
        let e = bench_fanout(&[0], &modes, 50.0, 0.0, 1).unwrap_err();
        assert!(e.to_string().contains("followers is 0"), "{e}");
    }

    #[test]
    fn zero_followers_is_refused() {
        let bus = MemoryBus::new();
        let e = bench_link(
            &BenchConfig {
                followers: 0,
                rate_hz: 10.0,
                duration_s: 1.0,
                mode: Mode::None,
            },
            &bus,
            &[],
        )
        .unwrap_err();
        assert!(e.to_string().contains("followers"));
    }
}
