//! The simulated network: every listening edge is a real robosync link (the versioned frame
//! format of `robosync-link`, in the edge's channel mode) behind a seeded channel model.
//!
//! Each period every sender seals its state once per listening edge (per-link keys in the
//! AEAD modes; the chaos keystream index is the sequence number), the frame goes through the
//! edge's [`ChannelModel`] (loss, delay, duplication, reordering), and the receiver opens
//! whatever arrives — authenticating, replay-checking and unmasking as its mode says — and
//! holds the last state it accepted.

use robosync_chaos::ChaosKey;
use robosync_core::graph::Digraph;
use robosync_link::channel::ChannelModel;
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkSecret, NodeId, PresharedKey, Receiver, Sender,
};
use robosync_records::{CipherTrace, LinkStats};
use robosync_scenario::{Mode, Scenario};

/// One link instance: a sender, a receiver and the channel between them, serving one
/// listener — or, on an ideal channel in the `none` and `chaos` modes (no per-link keys, no
/// per-link losses), every listener of a sender that holds the same key, which then seals
/// each frame once for all of them.
struct Edge {
    sender: usize,
    tx: Sender,
    rx: Receiver,
    /// What rebuilds the link's ends on a restart or a rekey.
    config: LinkConfig,
    tx_secret: LinkSecret,
    rx_secret: LinkSecret,
    session: bool,
    /// Starts of this link's sender so far (for its next deterministic stream id).
    starts: u64,
    channel: ChannelModel<(u64, Vec<u8>)>,
    wrong_key: bool,
    /// (receiver robot, slot in its `in_neighbors`) that get what this link accepts.
    destinations: Vec<(usize, usize)>,
    /// Bit `seq` set once frame `seq` has been accepted (to count double acceptance).
    accepted: Vec<u64>,
}

/// What a sender measured for its most recent frames, by sequence number. Bounded: a
/// receiver refuses anything older than its replay window, so older entries are never asked for.
struct History {
    first: u64,
    values: std::collections::VecDeque<[f64; 6]>,
    capacity: usize,
}

impl History {
    fn new(capacity: usize) -> Self {
        History {
            first: 0,
            // Grows on first use: only senders record, and most robots send nothing.
            values: std::collections::VecDeque::new(),
            capacity,
        }
    }

    fn record(&mut self, sequence: u64, values: [f64; 6]) {
        if sequence != self.first + self.values.len() as u64 {
            return;
        }
        self.values.push_back(values);
        if self.values.len() > self.capacity {
            self.values.pop_front();
            self.first += 1;
        }
    }

    fn get(&self, sequence: u64) -> Option<&[f64; 6]> {
        let k = usize::try_from(sequence.checked_sub(self.first)?).ok()?;
        self.values.get(k)
    }
}

/// Every link of a scenario's graph.
pub struct SimNetwork {
    edges: Vec<Edge>,
    /// What each sender measured, per sequence number (for the decryption error).
    history: Vec<History>,
    eavesdropper: Option<(usize, Receiver)>,
    /// `(t_s, event)` in time order, and how many have happened.
    events: Vec<(f64, NetEvent)>,
    next_event: usize,
    fleet: String,
    /// Counters.
    pub stats: LinkStats,
    /// Fig. 7 data.
    pub trace: CipherTrace,
}

/// Something that happens to the links during a run.
#[derive(Clone, Copy, Debug, PartialEq)]
enum NetEvent {
    /// A robot's process restarts: its outgoing links get a new sender start (or session),
    /// its incoming links an empty receiver (and a new session).
    Restart(usize),
    /// Every session link runs a new handshake.
    Rekey,
}

/// Why the network of a scenario could not be built.
#[derive(Debug, thiserror::Error)]
#[error("link {from} → {to}: {message}")]
pub struct NetworkError {
    /// Sender id.
    pub from: String,
    /// Receiver id.
    pub to: String,
    /// What failed.
    pub message: String,
}

/// The simulation's pre-shared secret: derived from `channel.seed` (a simulation needs
/// reproducible keys, not secret ones; real nodes load key files made by `robosync keygen`).
fn sim_psk(seed: u64) -> PresharedKey {
    let mut bytes = [0u8; 32];
    let mut x = seed ^ 0x726f_626f_7379_6e63;
    for chunk in bytes.chunks_mut(8) {
        // splitmix64
        x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        chunk.copy_from_slice(&(z ^ (z >> 31)).to_le_bytes());
    }
    PresharedKey::from_bytes(bytes)
}

/// The deterministic stream id of start `start` of link `edge` (a simulation repeats bit for
/// bit; real senders draw theirs at random).
fn stream_id(edge: usize, start: u64) -> robosync_link::StreamId {
    robosync_link::StreamId(((start + 1) << 32) | (edge as u64 + 1))
}

impl Edge {
    fn cipher_is_session(&self) -> bool {
        self.session
    }
}

/// One handshake of the link `sender → receiver` as the nodes run it (Noise KK between two
/// fresh identities, in memory): the simulator's sessions use the real handshake, so a
/// session run costs what it costs on robots.
fn simulated_session(
    fleet: &str,
    sender: NodeId,
    receiver: NodeId,
) -> Result<robosync_link::SessionKeys, String> {
    use robosync_link::handshake::{run_in_memory, Initiator, LinkIdentity, Responder};
    use robosync_link::identity::StaticKeypair;
    let fleet = robosync_link::FleetTag::from_name(fleet);
    let s = StaticKeypair::generate().map_err(|e| e.to_string())?;
    let r = StaticKeypair::generate().map_err(|e| e.to_string())?;
    let mut responder = Responder::new(
        LinkIdentity {
            fleet,
            local: s.clone(),
            remote: r.public(),
            psk: None,
        },
        sender,
        receiver,
    );
    let mut initiator = Initiator::new(
        LinkIdentity {
            fleet,
            local: r,
            remote: s.public(),
            psk: None,
        },
        receiver,
        sender,
    );
    run_in_memory(&mut initiator, &mut responder, 0).map_err(|e| e.to_string())
}

/// True when the link into robot `i` in `cipher` may be one broadcast link shared with its
/// sender's other listeners (an ideal channel, no wrong key, nothing per receiver to seal).
fn shares_broadcast(scenario: &Scenario, ideal: bool, i: usize, cipher: Mode) -> bool {
    ideal
        && scenario.robots[i].wrong_key_relative.is_none()
        && matches!(cipher, Mode::None | Mode::Chaos)
}

/// The links [`SimNetwork::new`] builds for `graph` (a broadcast link counts once) and the
/// robots that send on at least one, counted without building them.
pub fn planned_links(scenario: &Scenario, graph: &Digraph) -> (usize, usize) {
    let ideal = scenario.channel.model == robosync_link::ChannelParams::IDEAL;
    // Per robot: bit 0 / bit 1 once it has a broadcast link in `none` / `chaos`, bit 2 once
    // it sends at all (one byte a robot, not a hash set, for fleets of millions).
    let mut seen = vec![0u8; graph.len()];
    let mut links = 0;
    for i in 0..graph.len() {
        for &j in graph.in_neighbors(i) {
            let cipher = scenario.cipher_of(j, i);
            if shares_broadcast(scenario, ideal, i, cipher) {
                let bit = if cipher == Mode::None { 1 } else { 2 };
                if seen[j] & bit != 0 {
                    continue;
                }
                seen[j] |= bit;
            }
            seen[j] |= 4;
            links += 1;
        }
    }
    (links, seen.iter().filter(|&&b| b & 4 != 0).count())
}

impl SimNetwork {
    /// Bytes the network holds: every link's fixed-size ends (sealing state, replay window,
    /// secrets, channel model), their listeners and accepted bits, and the senders' histories
    /// (in use, not capacity; frames in flight on a delaying channel are not counted).
    pub fn state_bytes(&self) -> usize {
        let links: usize = self
            .edges
            .iter()
            .map(|e| {
                std::mem::size_of::<Edge>()
                    + e.destinations.len() * std::mem::size_of::<(usize, usize)>()
                    + e.accepted.len() * 8
            })
            .sum();
        let history: usize = self
            .history
            .iter()
            .map(|h| {
                std::mem::size_of::<History>() + h.values.len() * std::mem::size_of::<[f64; 6]>()
            })
            .sum();
        links + history
    }

    /// Bytes a network of `links` links (`listeners` in all, `senders` of them sending) over
    /// `robots` robots holds after `frames` frames on each link, as [`Self::state_bytes`] counts.
    pub fn planned_state_bytes(
        robots: usize,
        links: usize,
        listeners: usize,
        senders: usize,
        frames: usize,
        replay_window: usize,
    ) -> usize {
        links * (std::mem::size_of::<Edge>() + frames.div_ceil(64) * 8)
            + listeners * std::mem::size_of::<(usize, usize)>()
            + robots * std::mem::size_of::<History>()
            + senders * frames.min(replay_window + 64) * std::mem::size_of::<[f64; 6]>()
    }

    /// Builds the links of every edge of `graph`.
    pub fn new(scenario: &Scenario, graph: &Digraph) -> Result<Self, NetworkError> {
        let cfg = &scenario.link;
        let key = cfg.chaos_key();
        let psk = sim_psk(scenario.channel.seed);
        let params = scenario.channel.model;
        let ideal = params == robosync_link::ChannelParams::IDEAL;
        let mask = |k: ChaosKey| ChaosMask {
            key: k,
            variant: cfg.masking,
        };
        let mut edges: Vec<Edge> = Vec::new();
        let mut eavesdropper = None;
        let leader = scenario.leader_index();
        // Broadcast link of (sender, mode), when one may serve several listeners.
        let mut shared: std::collections::HashMap<(usize, Mode), usize> =
            std::collections::HashMap::new();
        for i in 0..graph.len() {
            for (slot, &j) in graph.in_neighbors(i).iter().enumerate() {
                let cipher = scenario.cipher_of(j, i);
                let wrong = scenario.robots[i].wrong_key_relative;
                let broadcast = shares_broadcast(scenario, ideal, i, cipher);
                if broadcast {
                    if let Some(&e) = shared.get(&(j, cipher)) {
                        edges[e].destinations.push((i, slot));
                        continue;
                    }
                }
                let (from, to) = (&scenario.robots[j].id, &scenario.robots[i].id);
                let err = |message: String| NetworkError {
                    from: from.clone(),
                    to: to.clone(),
                    message,
                };
                let receiver = if broadcast {
                    NodeId(u32::MAX)
                } else {
                    NodeId(i as u32)
                };
                let mut lc = LinkConfig::new(NodeId(j as u32), receiver);
                lc.replay_window = cfg.replay_window;
                let rx_key = wrong.map(|w| key.with_perturbed_xa1(w)).unwrap_or(key);
                // Deterministic stream ids: a simulation repeats bit for bit (each link's
                // id is unique within the run, and the run's secret is its own).
                let lc = lc.in_fleet(&scenario.name);
                let tx_secret = LinkSecret::of_mode(cipher, mask(key), Some(&psk))
                    .map_err(|e| err(e.to_string()))?;
                let rx_secret = LinkSecret::of_mode(cipher, mask(rx_key), Some(&psk))
                    .map_err(|e| err(e.to_string()))?;
                let mut tx = Sender::with_stream(lc, &tx_secret, stream_id(edges.len(), 0))
                    .map_err(|e| err(e.to_string()))?;
                let mut rx = Receiver::new(lc, &rx_secret).map_err(|e| err(e.to_string()))?;
                if cipher.is_session() {
                    let keys =
                        simulated_session(&scenario.name, lc.sender, lc.receiver).map_err(err)?;
                    tx.install_session(&keys, robosync_link::handshake::REJECT_AFTER_FRAMES);
                    rx.install_session(&keys);
                }
                let edge_seed = scenario.channel.seed
                    ^ ((edges.len() as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                let channel =
                    ChannelModel::new(params, edge_seed).map_err(|e| err(e.to_string()))?;
                if j == leader && eavesdropper.is_none() && cipher == Mode::Chaos {
                    let wrong_key = key.with_perturbed_xa1(cfg.wrong_key_relative);
                    let ev = Receiver::new(lc, &LinkSecret::Chaos(mask(wrong_key)))
                        .map_err(|e| err(e.to_string()))?;
                    eavesdropper = Some((edges.len(), ev));
                }
                if broadcast {
                    shared.insert((j, cipher), edges.len());
                }
                edges.push(Edge {
                    sender: j,
                    tx,
                    rx,
                    config: lc,
                    tx_secret,
                    rx_secret,
                    session: cipher.is_session(),
                    starts: 1,
                    channel,
                    wrong_key: wrong.is_some(),
                    destinations: vec![(i, slot)],
                    accepted: Vec::new(),
                });
            }
        }
        let mut events: Vec<(f64, NetEvent)> = Vec::new();
        for r in &cfg.restarts {
            if let Some(i) = scenario.robots.iter().position(|x| x.id == r.robot) {
                events.push((r.t_s, NetEvent::Restart(i)));
            }
        }
        if edges.iter().any(|e| e.cipher_is_session()) {
            let mut t = cfg.rekey_s;
            while t < scenario.duration_s {
                events.push((t, NetEvent::Rekey));
                t += cfg.rekey_s;
            }
        }
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        let handshakes = edges.iter().filter(|e| e.session).count() as u64;
        Ok(SimNetwork {
            events,
            next_event: 0,
            fleet: scenario.name.clone(),
            edges,
            history: (0..graph.len())
                .map(|_| History::new(cfg.replay_window + 64))
                .collect(),
            eavesdropper,
            stats: LinkStats {
                handshakes,
                ..LinkStats::default()
            },
            trace: CipherTrace::default(),
        })
    }

    /// Number of links (a broadcast link counts once).
    pub fn len(&self) -> usize {
        self.edges.len()
    }

    /// True when there is no link.
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// Records what `sender` measured for its frame `sequence`.
    pub fn record_plain(&mut self, sender: usize, sequence: u64, values: [f64; 6]) {
        self.history[sender].record(sequence, values);
    }

    /// Runs every restart and rekey due by `t_s` (see `link.restarts`, `link.rekey_s`).
    ///
    /// A restarted sender seals in a new stream (pre-shared-key and unauthenticated modes) or
    /// after a new handshake (session modes); a restarted receiver starts empty. The sequence
    /// numbers on the wire run on from the previous start (real nodes do the same when they
    /// share the fleet's origin), so the recorded history keeps its meaning. Rekeys install a
    /// new session at both ends; the receiver keeps the previous one for frames in flight.
    pub fn run_events(&mut self, t_s: f64) -> Result<(), NetworkError> {
        while let Some(&(t, ev)) = self.events.get(self.next_event) {
            if t > t_s {
                break;
            }
            self.next_event += 1;
            for k in 0..self.edges.len() {
                let (restart_tx, restart_rx) = match ev {
                    NetEvent::Restart(i) => (
                        self.edges[k].sender == i,
                        self.edges[k].destinations.iter().any(|&(d, _)| d == i),
                    ),
                    NetEvent::Rekey => (false, false),
                };
                let e = &mut self.edges[k];
                if !(restart_tx || restart_rx || (ev == NetEvent::Rekey && e.session)) {
                    continue;
                }
                let err = |message: String| NetworkError {
                    from: format!("robot {}", e.config.sender.0),
                    to: format!("robot {}", e.config.receiver.0),
                    message,
                };
                // Sequence numbers run on across the restart (see above).
                let next = e.tx.next_sequence().unwrap_or(u64::MAX);
                if restart_tx {
                    e.tx = Sender::with_stream(e.config, &e.tx_secret, stream_id(k, e.starts))
                        .map_err(|x| err(x.to_string()))?;
                    e.tx.resume_at(next);
                    e.starts += 1;
                    self.stats.link_restarts += 1;
                }
                if restart_rx {
                    e.rx = Receiver::new(e.config, &e.rx_secret).map_err(|x| err(x.to_string()))?;
                    self.stats.link_restarts += 1;
                }
                if e.session {
                    let keys = simulated_session(&self.fleet, e.config.sender, e.config.receiver)
                        .map_err(err)?;
                    e.tx.install_session(&keys, robosync_link::handshake::REJECT_AFTER_FRAMES);
                    e.tx.resume_at(next);
                    e.rx.install_session(&keys);
                    self.stats.handshakes += 1;
                }
            }
        }
        Ok(())
    }

    /// Seals `state` on `edge` at time `t_s` and hands it to the channel.
    pub fn send(&mut self, edge: usize, state: &LeaderState, t_s: f64) {
        let e = &mut self.edges[edge];
        let Some(seq) = e.tx.next_sequence() else {
            return;
        };
        // Non-finite states are not sealed: the receivers keep their copies.
        let Ok(bytes) = e.tx.seal(state, (t_s.max(0.0) * 1e9) as u64) else {
            return;
        };
        self.stats.frames_sent += 1;
        if let Some((ev_edge, ev)) = &mut self.eavesdropper {
            if *ev_edge == edge {
                let plain_x = state.position[0];
                let wire_x = robosync_link::frame::decode(&bytes)
                    .ok()
                    .and_then(|f| f.payload.get(..8).and_then(|b| b.try_into().ok()))
                    .map(f64::from_le_bytes)
                    .unwrap_or(f64::NAN);
                let wrong = ev
                    .open(&bytes)
                    .map(|a| a.state.position[0])
                    .unwrap_or(f64::NAN);
                self.trace.t_s.push(t_s);
                self.trace.plain_x_m.push(plain_x);
                self.trace.encrypted_x_m.push(wire_x);
                self.trace.wrong_key_x_m.push(wrong);
                // Filled in when the right receiver opens frame `seq` (NaN if it never does).
                self.trace.decrypted_x_m.push(f64::NAN);
                debug_assert_eq!(self.trace.t_s.len() as u64, seq + 1);
            }
        }
        e.channel.send(t_s, (seq, bytes));
    }

    /// Seals every sender's state (`states[sender]`) on each of its links at time `t_s`.
    pub fn send_frame(&mut self, states: &[LeaderState], t_s: f64) {
        for e in 0..self.edges.len() {
            let j = self.edges[e].sender;
            self.send(e, &states[j], t_s);
        }
    }

    /// Opens every frame that has arrived by `now_s` on every link; calls
    /// `accept(receiver, slot, state)` for each destination of each accepted frame.
    pub fn receive_all(&mut self, now_s: f64, mut accept: impl FnMut(usize, usize, &LeaderState)) {
        for e in 0..self.edges.len() {
            let mut last = None;
            self.receive(e, now_s, |s| last = Some(*s));
            if let Some(s) = last {
                for &(i, slot) in &self.edges[e].destinations {
                    accept(i, slot, &s);
                }
            }
        }
    }

    /// Opens every frame that has arrived by `now_s` on every link; calls `accept(link, state)`
    /// for each accepted frame, in arrival order. Every destination of the link
    /// ([`SimNetwork::destinations`]) holds that same state, so a receiver can keep one copy
    /// per link instead of one per listener.
    pub fn receive_links(&mut self, now_s: f64, mut accept: impl FnMut(usize, &LeaderState)) {
        for e in 0..self.edges.len() {
            self.receive(e, now_s, |s| accept(e, s));
        }
    }

    /// Whether some frame is still in flight on some link (none: nothing can arrive before
    /// the next send).
    pub fn in_flight(&self) -> bool {
        self.edges.iter().any(|e| e.channel.in_flight() > 0)
    }

    /// The `(receiver robot, slot in its in_neighbors)` pairs that link `edge` serves.
    pub fn destinations(&self, edge: usize) -> &[(usize, usize)] {
        &self.edges[edge].destinations
    }

    /// Opens every frame that has arrived on `edge` by `now_s`; calls `accept` with each
    /// accepted state, in arrival order.
    pub fn receive(&mut self, edge: usize, now_s: f64, mut accept: impl FnMut(&LeaderState)) {
        let traced = matches!(self.eavesdropper, Some((ev, _)) if ev == edge);
        let e = &mut self.edges[edge];
        while let Some(d) = e.channel.poll(now_s) {
            self.stats.frames_delivered += 1;
            let (seq, bytes) = d.frame;
            match e.rx.open(&bytes) {
                Ok(a) => {
                    self.stats.frames_accepted += 1;
                    let (word, bit) = ((seq / 64) as usize, seq % 64);
                    if e.accepted.len() <= word {
                        e.accepted.resize(word + 1, 0);
                    }
                    if e.accepted[word] & (1 << bit) != 0 {
                        self.stats.frames_accepted_twice += 1;
                    }
                    e.accepted[word] |= 1 << bit;
                    let got = a.state.to_values().0;
                    if let Some(sent) = self.history[e.sender].get(a.header.sequence) {
                        let err = got
                            .iter()
                            .zip(sent)
                            .map(|(x, y)| (x - y).abs())
                            .fold(0.0, f64::max);
                        let slot = if e.wrong_key {
                            &mut self.stats.max_wrong_key_error
                        } else {
                            &mut self.stats.max_decryption_error
                        };
                        *slot = slot.max(err);
                    }
                    if traced {
                        if let Some(x) =
                            self.trace.decrypted_x_m.get_mut(a.header.sequence as usize)
                        {
                            *x = a.state.position[0];
                        }
                    }
                    accept(&a.state);
                }
                Err(r) => {
                    *self
                        .stats
                        .frames_refused
                        .entry(r.reason().as_str().to_string())
                        .or_default() += 1;
                }
            }
        }
    }

    /// Adds the channel models' loss and duplication counts to the statistics.
    pub fn finish(&mut self) {
        for e in &self.edges {
            let c = e.channel.stats();
            self.stats.frames_lost += c.lost;
            self.stats.frames_duplicated += c.duplicated;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::History;

    #[test]
    fn history_keeps_the_last_frames_only() {
        let mut h = History::new(100);
        for seq in 0..2000u64 {
            h.record(seq, [seq as f64; 6]);
        }
        assert_eq!(h.get(1999), Some(&[1999.0; 6]));
        assert_eq!(h.get(1900), Some(&[1900.0; 6]));
        assert_eq!(h.get(1899), None);
        assert_eq!(h.get(2000), None);
        assert_eq!(h.values.len(), 100);
        // A gap in the sequence is not recorded out of place.
        h.record(2005, [0.0; 6]);
        assert_eq!(h.get(2005), None);
    }
}
