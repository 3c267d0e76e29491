//! The receiving end of a link direction: its streams (starts or sessions), replay windows
//! and keystreams, and the checks of [`Receiver::open`] in the order of the
//! [module docs](super).

use robosync_chaos::Masker;

use super::{
    validate, ChaosMask, ConfigError, LinkConfig, LinkSecret, Refusal, SessionKeys,
    FOLLOW_OLDER_STREAM_AFTER, REJOIN_AFTER_REFUSALS, SESSIONS_KEPT, UNAUTHENTICATED_STREAMS,
};
use crate::crypto::{nonce, session_nonce, Cipher};
use crate::frame::{
    decode, read_values, state_from_values, FrameRef, Header, KeyEpoch, LeaderState, Mode,
    StreamId, MAX_VALUES, PAYLOAD_LEN_PVA,
};
use crate::keys::PresharedKey;
use crate::replay::ReplayWindow;

/// When a receiver took a stream on, counted per receiver: each session it installs, each new
/// start it follows and each stream it starts over gets the next number, so a higher order
/// is a newer stream. Sequence numbers compare only within one order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct StreamOrder(pub u64);

/// An accepted frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accepted {
    /// Its header (stream, sequence number, time stamp, epoch, …).
    pub header: Header,
    /// The leader state it carried.
    pub state: LeaderState,
    /// The order of its stream at this receiver (see [`StreamOrder`]). A holder of the newest
    /// state replaces it only with a frame of a higher order, or of the same order and a
    /// higher sequence number: the newest stream's frames always win, and a stream the
    /// receiver started over (after a forgery moved it) wins over what it held before.
    pub order: StreamOrder,
}

/// Where a receiving stream's keystream stands.
#[derive(Clone, Debug)]
enum Keystream {
    /// Frames are unmasked directly (within the seek budget).
    Synced(Masker),
    /// Catching up: a copy iterated towards the stream's frames, adopted once it reaches one.
    Joining(Masker),
}

/// The receiving side of one stream.
struct RecvStream {
    id: StreamId,
    epoch: KeyEpoch,
    /// Authenticated modes: ciphers of the epochs accepted (aead: previous, current, next;
    /// session: the one key).
    ciphers: Vec<(KeyEpoch, Cipher)>,
    window: ReplayWindow,
    keystream: Option<Keystream>,
    refusals_in_a_row: u32,
    /// Unauthenticated modes, while a newer stream exists: frames accepted on this stream
    /// minus frames accepted on the newest one (never below 0).
    lead: u32,
    /// When this receiver took the stream on (0 until it is kept, see [`StreamOrder`]).
    order: StreamOrder,
    last_used: u64,
    newest_timestamp_ns: u64,
}

/// The receiving end of a link direction.
pub struct Receiver {
    config: LinkConfig,
    mode: Mode,
    mask: Option<ChaosMask>,
    psk: Option<PresharedKey>,
    /// Unauthenticated: up to [`UNAUTHENTICATED_STREAMS`]; aead: the current start; session:
    /// newest first, up to [`SESSIONS_KEPT`].
    streams: Vec<RecvStream>,
    uses: u64,
    /// The order of the newest stream taken on (never goes back, whatever is dropped).
    orders: u64,
}

impl core::fmt::Debug for Receiver {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Receiver")
            .field("config", &self.config)
            .field("mode", &self.mode)
            .field(
                "streams",
                &self.streams.iter().map(|s| s.id).collect::<Vec<_>>(),
            )
            .finish_non_exhaustive()
    }
}

impl Receiver {
    /// A receiver for `config.sender → config.receiver`. In chaos modes the keystream cache
    /// covers the whole replay window, so every frame the window accepts can be unmasked.
    pub fn new(config: LinkConfig, secret: &LinkSecret) -> Result<Self, ConfigError> {
        validate(&config, secret)?;
        let (mask, psk) = secret.parts();
        Ok(Self {
            config,
            mode: secret.mode(),
            mask: mask.copied(),
            psk: psk.cloned(),
            streams: Vec::new(),
            uses: 0,
            orders: 0,
        })
    }

    /// The mode of this link.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// The key epoch of the most recently used stream.
    pub fn epoch(&self) -> KeyEpoch {
        self.newest().map(|s| s.epoch).unwrap_or_default()
    }

    /// The streams held, most recently used first.
    pub fn streams(&self) -> Vec<StreamId> {
        let mut v: Vec<&RecvStream> = self.streams.iter().collect();
        v.sort_by_key(|s| core::cmp::Reverse(s.last_used));
        v.into_iter().map(|s| s.id).collect()
    }

    /// The replay window of the most recently used stream.
    pub fn window(&self) -> Option<&ReplayWindow> {
        self.newest().map(|s| &s.window)
    }

    fn newest(&self) -> Option<&RecvStream> {
        self.streams.iter().max_by_key(|s| s.last_used)
    }

    fn fresh_stream(
        &self,
        id: StreamId,
        epoch: KeyEpoch,
        ciphers: Vec<(KeyEpoch, Cipher)>,
    ) -> RecvStream {
        RecvStream {
            id,
            epoch,
            ciphers,
            // validate() checked the size in new().
            window: ReplayWindow::new(self.config.replay_window).unwrap_or_default(),
            keystream: self
                .mask
                .map(|m| Keystream::Joining(m.masker(self.config.replay_window))),
            refusals_in_a_row: 0,
            lead: 0,
            order: StreamOrder(0),
            last_used: 0,
            newest_timestamp_ns: 0,
        }
    }

    /// The next [`StreamOrder`] of this receiver.
    fn next_order(&mut self) -> StreamOrder {
        self.orders += 1;
        StreamOrder(self.orders)
    }

    /// The order of the newest stream taken on so far (`StreamOrder(0)` before any).
    pub fn newest_order(&self) -> StreamOrder {
        StreamOrder(self.orders)
    }

    /// Session modes: accept frames of `keys` from now on, as the newest [`StreamOrder`]. The
    /// session installed before stays acceptable (frames sealed before the sender switched)
    /// until the first frame of the new one is accepted, the next install or
    /// [`drop_previous_session`], whichever comes first; older ones are forgotten, so their
    /// frames are refused.
    ///
    /// [`drop_previous_session`]: Self::drop_previous_session
    pub fn install_session(&mut self, keys: &SessionKeys) {
        if !self.mode.is_session() || self.streams.iter().any(|s| s.id == keys.id) {
            return;
        }
        self.uses += 1;
        let mut s = self.fresh_stream(
            keys.id,
            KeyEpoch(0),
            vec![(KeyEpoch(0), Cipher::new(&keys.key))],
        );
        s.last_used = self.uses;
        s.order = self.next_order();
        // Newest first; keep SESSIONS_KEPT.
        self.streams.insert(0, s);
        self.streams.truncate(SESSIONS_KEPT);
    }

    /// Session modes: forget every session but the newest (its grace period is over).
    pub fn drop_previous_session(&mut self) {
        if self.mode.is_session() {
            self.streams.truncate(1);
        }
    }

    /// Session modes: forget every session (the sender restarted or went silent).
    pub fn drop_sessions(&mut self) {
        if self.mode.is_session() {
            self.streams.clear();
        }
    }

    /// The newest installed session, if any.
    pub fn current_session(&self) -> Option<StreamId> {
        if self.mode.is_session() {
            self.streams.first().map(|s| s.id)
        } else {
            None
        }
    }

    fn aead_ciphers(
        &self,
        psk: &PresharedKey,
        id: StreamId,
        epoch: KeyEpoch,
    ) -> Vec<(KeyEpoch, Cipher)> {
        [
            epoch.0.checked_sub(1),
            Some(epoch.0),
            epoch.0.checked_add(1),
        ]
        .into_iter()
        .flatten()
        .map(|e| {
            let key = psk.derive_link_key(
                &self.config.fleet,
                self.config.sender,
                self.config.receiver,
                id,
                KeyEpoch(e),
            );
            (KeyEpoch(e), Cipher::new(&key))
        })
        .collect()
    }

    /// Opens one frame (see the [module docs](super) for the order of the checks).
    pub fn open(&mut self, bytes: &[u8]) -> Result<Accepted, Refusal> {
        let frame = decode(bytes)?;
        let h = frame.header;
        if h.mode != self.mode {
            return Err(Refusal::WrongMode {
                expected: self.mode,
                found: h.mode,
            });
        }
        if h.sender != self.config.sender {
            return Err(Refusal::UnknownSender {
                expected: self.config.sender,
                found: h.sender,
            });
        }
        let mut payload_buf = [0u8; PAYLOAD_LEN_PVA];
        let payload = &mut payload_buf[..frame.payload.len()];
        payload.copy_from_slice(frame.payload);

        // 3–4. Find (or, after authentication, make) the frame's stream.
        let index = self.streams.iter().position(|s| s.id == h.stream);
        let mut candidate = self.find_stream(&frame, index, payload)?;
        // 5–8.
        let rules = self.rules();
        let result = match (&mut candidate, index) {
            (Some(c), _) => open_stream(c, &h, payload, rules),
            (None, Some(i)) => self.open_known(i, &h, payload),
            (None, None) => return Err(Refusal::UnknownSession { stream: h.stream }),
        };
        let order = self.remember(candidate, index, &h, &result);
        let state = result?;
        Ok(Accepted {
            header: h,
            state,
            order,
        })
    }

    /// Steps 3–4: the stream of `frame`, its payload authenticated (in place) in the
    /// authenticated modes. `Some` is a new stream to try (another start of the sender, or
    /// an unauthenticated newcomer), `None` the known stream at `index`.
    fn find_stream(
        &self,
        frame: &FrameRef<'_>,
        index: Option<usize>,
        payload: &mut [u8],
    ) -> Result<Option<RecvStream>, Refusal> {
        let h = frame.header;
        match (self.mode.is_session(), &self.psk, index) {
            (true, _, None) => Err(Refusal::UnknownSession { stream: h.stream }),
            (true, _, Some(i)) => {
                if h.epoch != self.streams[i].epoch {
                    return Err(Refusal::WrongEpoch {
                        current: self.streams[i].epoch,
                        found: h.epoch,
                    });
                }
                authenticate(&self.streams[i].ciphers, frame, payload)?;
                Ok(None)
            }
            (false, Some(_), Some(i)) => {
                let s = &self.streams[i];
                if h.epoch.0.abs_diff(s.epoch.0) > 1 {
                    return Err(Refusal::WrongEpoch {
                        current: s.epoch,
                        found: h.epoch,
                    });
                }
                authenticate(&s.ciphers, frame, payload)?;
                Ok(None)
            }
            (false, Some(psk), None) => {
                // Another start of the sender: authentic under its own key, and newer than
                // everything accepted, or an old recording.
                let ciphers = self.aead_ciphers(psk, h.stream, h.epoch);
                authenticate(&ciphers, frame, payload)?;
                let newest = self.streams.iter().map(|s| s.newest_timestamp_ns).max();
                if newest.is_some_and(|t| h.timestamp_ns <= t) {
                    return Err(Refusal::StaleStream { stream: h.stream });
                }
                Ok(Some(self.fresh_stream(h.stream, h.epoch, ciphers)))
            }
            (false, None, None) => Ok(Some(self.fresh_stream(h.stream, h.epoch, Vec::new()))),
            (false, None, Some(_)) => Ok(None),
        }
    }

    /// What steps 5–8 need of this receiver's settings.
    fn rules(&self) -> OpenRules {
        OpenRules {
            authenticated: self.mode.is_authenticated(),
            budget: self.config.max_sequence_jump,
            mask: self.mask.map(|m| (m, self.config.replay_window)),
        }
    }

    /// Steps 5–8 on the known stream `i`; an unauthenticated stream that refuses
    /// [`REJOIN_AFTER_REFUSALS`] frames in a row starts over, as the newest [`StreamOrder`].
    fn open_known(&mut self, i: usize, h: &Header, payload: &[u8]) -> Result<LeaderState, Refusal> {
        let rules = self.rules();
        let s = &mut self.streams[i];
        let r = open_stream(s, h, payload, rules);
        if r.is_err() && !rules.authenticated {
            s.refusals_in_a_row += 1;
            if s.refusals_in_a_row >= REJOIN_AFTER_REFUSALS {
                // The stream is lost (a forgery moved it, or the sender restarted
                // at the same id): start it over.
                let (id, epoch) = (s.id, s.epoch);
                let mut fresh = self.fresh_stream(id, epoch, Vec::new());
                fresh.order = self.next_order();
                fresh.last_used = self.streams[i].last_used;
                self.streams[i] = fresh;
            }
        }
        r
    }

    /// After steps 5–8: keeps a new stream once its first frame decoded or started its
    /// keystream catch-up (an aead one only after it authenticated and proved newer), as the
    /// newest order; marks a known stream used and follows its authenticated next epoch; a
    /// frame accepted under the newest session ends the one before it; an unauthenticated
    /// older stream that leads the newest by [`FOLLOW_OLDER_STREAM_AFTER`] frames becomes
    /// the newest. Returns the order of the frame's stream.
    fn remember(
        &mut self,
        candidate: Option<RecvStream>,
        index: Option<usize>,
        h: &Header,
        result: &Result<LeaderState, Refusal>,
    ) -> StreamOrder {
        let keep = matches!(result, Ok(_) | Err(Refusal::Syncing { .. }));
        self.uses += 1;
        let uses = self.uses;
        if let Some(mut c) = candidate {
            if keep {
                let order = self.next_order();
                c.order = order;
                c.last_used = uses;
                c.newest_timestamp_ns = c.newest_timestamp_ns.max(h.timestamp_ns);
                if self.psk.is_some() {
                    // One start at a time: the newer start replaces the older.
                    self.streams.clear();
                } else if self.streams.len() >= UNAUTHENTICATED_STREAMS {
                    if let Some(lru) =
                        (0..self.streams.len()).min_by_key(|&i| self.streams[i].last_used)
                    {
                        self.streams.swap_remove(lru);
                    }
                }
                self.streams.push(c);
                return order;
            }
            StreamOrder(0)
        } else if let (Some(i), Ok(_)) = (index, result) {
            let next = match &self.psk {
                Some(psk) if h.epoch.0 > self.streams[i].epoch.0 => {
                    Some(self.aead_ciphers(psk, h.stream, h.epoch))
                }
                _ => None,
            };
            let s = &mut self.streams[i];
            s.last_used = uses;
            s.refusals_in_a_row = 0;
            if let Some(ciphers) = next {
                s.ciphers = ciphers;
                s.epoch = h.epoch;
            }
            if self.mode.is_session() {
                // Newest first: the sender sealed under this session, so the ones before it
                // are over (their frames would only be older states).
                self.streams.truncate(i + 1);
                self.streams[i].order
            } else if self.mode.is_authenticated() {
                self.streams[i].order
            } else {
                self.follow_the_stream_that_speaks(i)
            }
        } else {
            index.map_or(StreamOrder(0), |i| self.streams[i].order)
        }
    }

    /// Unauthenticated modes, after a frame accepted on stream `i`: the newest stream's frames
    /// take a frame of lead from every older stream; an older stream's frame adds one to its
    /// own, and at [`FOLLOW_OLDER_STREAM_AFTER`] it becomes the newest. So one forged frame
    /// of a new stream id cuts the real sender off for that many frames, and interleaved
    /// frames of an old stream never win over a newer one that keeps speaking.
    fn follow_the_stream_that_speaks(&mut self, i: usize) -> StreamOrder {
        let newest = self.streams.iter().map(|s| s.order).max();
        if Some(self.streams[i].order) == newest {
            for s in &mut self.streams {
                s.lead = s.lead.saturating_sub(1);
            }
            self.streams[i].lead = 0;
        } else {
            self.streams[i].lead += 1;
            if self.streams[i].lead >= FOLLOW_OLDER_STREAM_AFTER {
                let order = self.next_order();
                for s in &mut self.streams {
                    s.lead = 0;
                }
                self.streams[i].order = order;
            }
        }
        self.streams[i].order
    }
}

/// Step 4 of an authenticated mode: the tag of `frame` under the cipher of its epoch, the
/// payload decrypted in place.
fn authenticate(
    ciphers: &[(KeyEpoch, Cipher)],
    frame: &FrameRef<'_>,
    payload: &mut [u8],
) -> Result<(), Refusal> {
    let h = frame.header;
    let cipher = ciphers
        .iter()
        .find(|(e, _)| *e == h.epoch)
        .map(|(_, c)| c)
        .ok_or(Refusal::Authentication)?;
    let tag = frame.tag.ok_or(Refusal::Authentication)?;
    let n = if h.mode.is_session() {
        session_nonce(h.sequence)
    } else {
        nonce(h.epoch, h.sequence)
    };
    cipher
        .open_in_place(&n, frame.header_bytes, payload, tag)
        .map_err(|_| Refusal::Authentication)
}

/// A receiver's settings for steps 5–8.
#[derive(Clone, Copy)]
struct OpenRules {
    /// Whether the frame was authenticated (steps 3–4).
    authenticated: bool,
    /// Keystream seek budget, frames per frame.
    budget: u64,
    /// Chaos modes: the mask and the keystream cache, frames.
    mask: Option<(ChaosMask, usize)>,
}

/// Steps 5–8 on one stream: window, keystream, values; records the frame on success.
fn open_stream(
    s: &mut RecvStream,
    h: &Header,
    payload: &[u8],
    rules: OpenRules,
) -> Result<LeaderState, Refusal> {
    let OpenRules {
        authenticated,
        budget,
        mask,
    } = rules;
    s.window.check(h.sequence)?;
    let mut values = [0.0; MAX_VALUES];
    let n = read_values(payload, &mut values)?;
    if let Some(ks) = &mut s.keystream {
        let seq = h.sequence;
        match ks {
            Keystream::Synced(m) => {
                let ahead = seq.saturating_sub(m.ready_frame());
                if ahead > budget {
                    if !authenticated {
                        return Err(Refusal::TooFarAhead {
                            sequence: seq,
                            jump: ahead,
                            max_jump: budget,
                        });
                    }
                    // Authentic: the sender really is there; catch up a budget per frame.
                    let target = m.ready_frame().saturating_add(budget);
                    m.seek_frame(target).map_err(Refusal::Keystream)?;
                    return Err(Refusal::Syncing {
                        sequence: seq,
                        remaining: seq.saturating_sub(m.ready_frame()),
                    });
                }
                m.unmask(seq, &mut values[..n])
                    .map_err(Refusal::Keystream)?;
            }
            Keystream::Joining(probe) => {
                let cache = mask.map_or(0, |(_, c)| c as u64);
                if !authenticated && probe.ready_frame() > seq.saturating_add(cache) {
                    // A forged far-ahead frame drew the copy past the real sender: start the
                    // copy over (costs nothing but time; the real frames lead it back).
                    if let Some((m, cache_frames)) = mask {
                        *probe = m.masker(cache_frames);
                    }
                }
                let ahead = seq.saturating_sub(probe.ready_frame());
                if ahead > budget {
                    let target = probe.ready_frame().saturating_add(budget);
                    probe.seek_frame(target).map_err(Refusal::Keystream)?;
                    return Err(Refusal::Syncing {
                        sequence: seq,
                        remaining: seq.saturating_sub(probe.ready_frame()),
                    });
                }
                probe
                    .unmask(seq, &mut values[..n])
                    .map_err(Refusal::Keystream)?;
                let synced = probe.clone();
                *ks = Keystream::Synced(synced);
            }
        }
    }
    let state = state_from_values(&values[..n])?;
    s.window.accept(h.sequence)?;
    s.newest_timestamp_ns = s.newest_timestamp_ns.max(h.timestamp_ns);
    Ok(state)
}
