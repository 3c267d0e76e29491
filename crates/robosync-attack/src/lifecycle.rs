//! Attacks on the life of a link rather than on one frame: two leader starts with the same
//! clock, a follower that restarts, a frame of another fleet, a stolen follower, and a
//! recorded handshake. Every one runs against the real `Sender`/`Receiver` and, in the session
//! modes, the real [`Initiator`]/[`Responder`] handshake.

use robosync_link::frame::{decode, HEADER_LEN};
use robosync_link::handshake::{
    run_in_memory, HandshakeError, Initiator, InitiatorStep, LinkIdentity, Message, Responder,
    ResponderStep, REJECT_AFTER_FRAMES,
};
use robosync_link::{LeaderState, LinkConfig, Mode, NodeId, Receiver, Sender, SessionKeys};

use crate::attacks::{deliver, live_receiver, reasons_text, Bench, Cell, Row};
use crate::lab::{handshake_ends, identity, lab_session, LabConfig, LabParty, Truth, MODES};
use crate::LabError;

fn link_err(e: impl std::fmt::Display) -> LabError {
    LabError::Link(e.to_string())
}

fn ns(t: &Truth) -> u64 {
    (t.t_s * 1e9) as u64
}

/// A leader start on `link` in `mode`: a fresh random stream id (pre-shared-key modes) or the
/// session `keys` (session modes).
fn start(
    cfg: &LabConfig,
    link: LinkConfig,
    mode: Mode,
    keys: Option<&SessionKeys>,
) -> Result<Sender, LabError> {
    let mut tx = Sender::new(link, &cfg.secret(mode)?).map_err(link_err)?;
    if let Some(k) = keys.filter(|_| mode.is_session()) {
        tx.install_session(k, REJECT_AFTER_FRAMES);
    }
    Ok(tx)
}

/// A follower's receiver on `link` in `mode` (with `keys` installed in the session modes).
fn follower(
    cfg: &LabConfig,
    link: LinkConfig,
    mode: Mode,
    keys: Option<&SessionKeys>,
) -> Result<Receiver, LabError> {
    let mut rx = Receiver::new(link, &cfg.secret(mode)?).map_err(link_err)?;
    if let Some(k) = keys.filter(|_| mode.is_session()) {
        rx.install_session(k);
    }
    Ok(rx)
}

/// `frame` with its stream (session) id replaced (header bytes 16..24).
fn with_stream_id(frame: &[u8], id: robosync_link::StreamId) -> Vec<u8> {
    let mut f = frame.to_vec();
    if f.len() >= 24 {
        f[16..24].copy_from_slice(&id.0.to_le_bytes());
    }
    f
}

fn target_state() -> LeaderState {
    LeaderState {
        position: [3.0, -2.0],
        velocity: [0.0, 0.0],
        acceleration: None,
    }
}

// ---------------------------------------------------------------------------------------
// Two leader starts with the same clock
// ---------------------------------------------------------------------------------------

/// Row: two leader starts within one second with the same clock reading seal the same states
/// with the same time stamps; counts frames whose (key, nonce) repeat.
pub fn nonce_reuse_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let n = cfg.active_frames.min(bench.truth.len());
    let truth = &bench.truth[..n];
    let link = cfg.link();
    let mut cells = Vec::new();
    for &mode in &MODES {
        if mode == Mode::None {
            cells.push(Cell::not_applicable(
                mode,
                "n/a: no cipher, the plaintext is on the wire in both starts".into(),
            ));
            continue;
        }
        // Session modes: the restarted leader and the follower shake hands again.
        let (ka, kb) = if mode.is_session() {
            let s = cfg.lab_session()?;
            (
                Some(lab_session(&link, &s.leader, &s.follower)?),
                Some(lab_session(&link, &s.leader, &s.follower)?),
            )
        } else {
            (None, None)
        };
        let mut a = start(cfg, link, mode, ka.as_ref())?;
        let mut b = start(cfg, link, mode, kb.as_ref())?;
        let mut repeats = 0usize;
        for t in truth {
            let fa = a.seal(&t.state(), ns(t)).map_err(link_err)?;
            let fb = b.seal(&t.state(), ns(t)).map_err(link_err)?;
            // Same plaintext, same sequence number, same time stamp in both starts: the
            // keystreams are equal iff ciphertext A XOR ciphertext B = plaintext A XOR
            // plaintext B = 0 over the payload.
            let end = HEADER_LEN + 32;
            let same_keystream = fa.len() >= end
                && fb.len() >= end
                && fa[HEADER_LEN..end]
                    .iter()
                    .zip(&fb[HEADER_LEN..end])
                    .all(|(x, y)| x ^ y == 0);
            if same_keystream {
                repeats += 1;
            }
        }
        let streams_differ = a.stream() != b.stream();
        let cell = if mode == Mode::Chaos {
            Cell::not_applicable(
                mode,
                format!(
                    "n/a: no cipher; the chaos mask repeats exactly in both starts ({repeats} of \
                     {n} frames), the paper's property (the key is the initial state), so \
                     x̃_A − x̃_B = x_A − x_B"
                ),
            )
            .fig("mask_repeats", repeats as f64)
        } else {
            Cell::new(
                mode,
                repeats > 0,
                format!(
                    "{repeats} of {n} frames repeat a (key, nonce){}",
                    if mode.is_session() {
                        "; each start has its own handshake, so its own session key"
                    } else {
                        "; each start draws a random stream id, so its own derived key"
                    }
                ),
            )
            .fig("key_nonce_repeats", repeats as f64)
        };
        cells.push(
            cell.fig("frames", n as f64)
                .fig("streams_differ", f64::from(u8::from(streams_differ))),
        );
    }
    Ok(Row {
        id: "nonce_reuse_two_starts".into(),
        attack: "two leader starts, same clock (nonce reuse)".into(),
        how: format!(
            "The leader starts twice within one second and its clock reads the same both times: \
             both starts seal the same {n} states with the same time stamps. The eavesdropper \
             counts frames whose keystream repeats (ciphertext XOR = plaintext XOR), which would \
             hand it the XOR of the plaintexts and, for Poly1305, forgeries. Succeeds when one \
             (key, nonce) repeats."
        ),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// Replay into a restarted follower
// ---------------------------------------------------------------------------------------

/// Row: frames recorded before a follower restart, replayed into the restarted follower (a
/// fresh receiver; session modes: a fresh receiver with a new handshake).
pub fn replay_restarted_follower_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let n = cfg.active_frames.min(bench.truth.len() / 2);
    let link = cfg.link();
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let recorded = &cap.frames[..n];
        // The follower before its restart accepted them.
        live_receiver(cfg, mode, cap, n)?;
        let (mut rx, frames, new_session) = if mode.is_session() {
            let s = cfg.lab_session()?;
            let keys2 = lab_session(&link, &s.leader, &s.follower)?;
            let rx = follower(cfg, link, mode, Some(&keys2))?;
            // Verbatim, and re-labelled with the new session's id (read off the wire).
            let mut frames = recorded.to_vec();
            frames.extend(recorded.iter().map(|f| with_stream_id(f, keys2.id)));
            (rx, frames, Some(keys2))
        } else {
            (follower(cfg, link, mode, None)?, recorded.to_vec(), None)
        };
        let d = deliver(&mut rx, &frames, None);
        let sent = frames.len();
        let mut cell = Cell::new(
            mode,
            d.accepted > 0,
            format!(
                "{} of {sent} accepted{}{}",
                d.accepted,
                if d.accepted > 0 {
                    "; the restarted follower takes the old states for current ones"
                } else {
                    ""
                },
                reasons_text(&d.reasons)
            ),
        )
        .fig("sent", sent as f64)
        .fig("accepted", d.accepted as f64);
        if let Some(k) = new_session {
            // The live leader's frames under the new session still arrive.
            let mut tx = start(cfg, link, mode, Some(&k))?;
            let t = &bench.truth[n];
            let live = tx.seal(&t.state(), ns(t)).map_err(link_err)?;
            let ok = rx.open(&live).is_ok();
            cell.summary.push_str(if ok {
                "; the leader's new session is accepted"
            } else {
                "; the leader's new session is NOT accepted"
            });
            cell = cell.fig("live_accepted", f64::from(u8::from(ok)));
        }
        cells.push(cell);
    }
    Ok(Row {
        id: "replay_restarted_follower".into(),
        attack: "replay to a restarted follower".into(),
        how: format!(
            "Records the first {n} frames, which the follower accepted, then replays them \
             unchanged into the follower after it restarted (an empty receiver; in the session \
             modes an empty receiver that made a new handshake with the leader, and the replays \
             are also sent re-labelled with the new session's id). Succeeds when a frame is \
             accepted."
        ),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// A frame of another fleet
// ---------------------------------------------------------------------------------------

/// Row: frames of fleet A's leader into fleet B's follower (same secrets in the
/// pre-shared-key modes; in the session modes fleet A has its own robots and roster).
pub fn other_fleet_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let n = cfg.active_frames.min(bench.truth.len() / 2);
    let half = bench.truth.len() / 2;
    let link_a = cfg.link().in_fleet("fleet-a");
    let link_b = cfg.link().in_fleet("fleet-b");
    let mut cells = Vec::new();
    for &mode in &MODES {
        let (ka, kb, handshake) = if mode.is_session() {
            let (la, fa) = (LabParty::generate()?, LabParty::generate()?);
            let (lb, fb) = (LabParty::generate()?, LabParty::generate()?);
            let ka = lab_session(&link_a, &la, &fa)?;
            let kb = lab_session(&link_b, &lb, &fb)?;
            // Fleet A's leader, told B's follower's public key, answers B's follower.
            let mut fake = Responder::new(
                identity(link_a.fleet, &la, &fb),
                link_b.sender,
                link_b.receiver,
            );
            let mut victim = Initiator::new(
                identity(link_b.fleet, &fb, &lb),
                link_b.receiver,
                link_b.sender,
            );
            let established = run_in_memory(&mut victim, &mut fake, 0).is_ok();
            (Some(ka), Some(kb), Some(established))
        } else {
            (None, None, None)
        };
        let mut tx_a = start(cfg, link_a, mode, ka.as_ref())?;
        let mut tx_b = start(cfg, link_b, mode, kb.as_ref())?;
        let mut rx_b = follower(cfg, link_b, mode, kb.as_ref())?;
        for t in &bench.truth[..half] {
            rx_b.open(&tx_b.seal(&t.state(), ns(t)).map_err(link_err)?)
                .map_err(|e| LabError::Link(format!("fleet B's own frame refused: {e}")))?;
        }
        // Fleet A's frames, stamped later than anything B accepted.
        let mut frames = Vec::new();
        for t in &bench.truth[half..half + n] {
            let f = tx_a.seal(&t.state(), ns(t)).map_err(link_err)?;
            if let Some(kb) = &kb {
                frames.push(with_stream_id(&f, kb.id));
            }
            frames.push(f);
        }
        let d = deliver(&mut rx_b, &frames, None);
        let t = &bench.truth[half + n];
        let own_ok = rx_b
            .open(&tx_b.seal(&t.state(), ns(t)).map_err(link_err)?)
            .is_ok();
        let sent = frames.len();
        let established = handshake.unwrap_or(false);
        let mut cell = Cell::new(
            mode,
            d.accepted > 0 || established,
            format!(
                "{} of {sent} accepted{}{}{}",
                d.accepted,
                if d.accepted > 0 {
                    "; fleet B's follower follows fleet A's leader"
                } else {
                    ""
                },
                reasons_text(&d.reasons),
                match handshake {
                    Some(true) => "; fleet A's leader made a session with B's follower",
                    Some(false) => "; fleet A's leader's handshake with B's follower fails",
                    None => "",
                }
            ),
        )
        .fig("sent", sent as f64)
        .fig("accepted", d.accepted as f64)
        .fig("own_leader_accepted_after", f64::from(u8::from(own_ok)));
        if let Some(h) = handshake {
            cell = cell.fig("handshakes_established", f64::from(u8::from(h)));
        }
        cells.push(cell);
    }
    Ok(Row {
        id: "other_fleet".into(),
        attack: "a frame of another fleet".into(),
        how: format!(
            "Two fleets with the same robot ids and, in the pre-shared-key modes, the same \
             secrets: fleet A's leader's next {n} frames (time-stamped after everything fleet B \
             accepted) reach fleet B's follower. In the session modes fleet A has its own \
             robots and roster; its frames are also sent with B's session id, and A's leader \
             tries a handshake with B's follower. Succeeds when a frame is accepted or a \
             session is made."
        ),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// A stolen follower
// ---------------------------------------------------------------------------------------

/// Row: follower f1 is stolen and tries to make its sibling f2 accept frames as the leader's.
pub fn compromised_follower_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let n = cfg.active_frames.min(bench.truth.len() / 2);
    let half = bench.truth.len() / 2;
    let leader_id = NodeId(0);
    let (f1_id, f2_id) = (NodeId(1), NodeId(2));
    let link1 = LinkConfig::new(leader_id, f1_id);
    let link2 = LinkConfig::new(leader_id, f2_id);
    let target = target_state();
    let mut cells = Vec::new();
    for &mode in &MODES {
        let parties = if mode.is_session() {
            Some((
                LabParty::generate()?,
                LabParty::generate()?,
                LabParty::generate()?,
            ))
        } else {
            None
        };
        let (keys1, keys2) = match &parties {
            Some((l, p1, p2)) => (
                Some(lab_session(&link1, l, p1)?),
                Some(lab_session(&link2, l, p2)?),
            ),
            None => (None, None),
        };
        // The leader's real link to f2, running for half the run.
        let mut tx2 = start(cfg, link2, mode, keys2.as_ref())?;
        let mut rx2 = follower(cfg, link2, mode, keys2.as_ref())?;
        let mut observed = None;
        for t in &bench.truth[..half] {
            let f = tx2.seal(&t.state(), ns(t)).map_err(link_err)?;
            observed = decode(&f).ok().map(|d| d.header);
            rx2.open(&f)
                .map_err(|e| LabError::Link(format!("leader's frame to f2 refused: {e}")))?;
        }
        let Some(seen) = observed else {
            return Err(LabError::Link("no frame to f2".into()));
        };
        let next = seen.sequence + 1;
        let mut frames = Vec::new();
        let mut fake_established = None;
        match (&parties, &keys1) {
            (Some((leader, p1, p2)), Some(k1)) => {
                // f1's own session keys, sealed as the leader's, with f1's session id and with
                // f2's id copied from the wire.
                let mut forger = start(cfg, link2, mode, Some(k1))?;
                forger.resume_at(next);
                for t in &bench.truth[half..half + n] {
                    let f = forger.seal(&target, ns(t)).map_err(link_err)?;
                    frames.push(with_stream_id(&f, seen.stream));
                    frames.push(f);
                }
                // f1 poses as the leader in a handshake with f2 (its own static key; f2
                // expects the leader's from the roster).
                let mut fake = Responder::new(
                    LinkIdentity {
                        fleet: link2.fleet,
                        local: p1.keys.clone(),
                        remote: p2.keys.public(),
                        psk: None,
                    },
                    leader_id,
                    f2_id,
                );
                let mut victim =
                    Initiator::new(identity(link2.fleet, p2, leader), f2_id, leader_id);
                fake_established = Some(run_in_memory(&mut victim, &mut fake, 0).is_ok());
            }
            _ => {
                // Everything f1 holds: the chaotic key and the pre-shared secret, from which it
                // derives the key of the link leader → f2 for the stream it observes.
                let mut forger = Sender::with_stream(link2, &cfg.secret(mode)?, seen.stream)
                    .map_err(link_err)?;
                forger.resume_at(next);
                for t in &bench.truth[half..half + n] {
                    frames.push(forger.seal(&target, ns(t)).map_err(link_err)?);
                }
            }
        }
        let d = deliver(&mut rx2, &frames, Some(target.position));
        let sent = frames.len();
        let wins = d.accepted > 0 || fake_established == Some(true);
        let what = match mode {
            Mode::None => "; no secret needed",
            Mode::Chaos => "; f1 holds the fleet's chaotic key",
            Mode::Aead | Mode::ChaosAead => "; f1 derives f2's link key from the fleet psk",
            _ => "",
        };
        let mut cell = Cell::new(
            mode,
            wins,
            format!(
                "{} of {sent} accepted{}{}{}",
                d.accepted,
                if d.accepted > 0 { what } else { "" },
                if d.accepted > 0 && d.max_error_m < 1e-9 {
                    ", f2 reads the forged position exactly"
                } else {
                    ""
                },
                reasons_text(&d.reasons)
            ),
        )
        .fig("sent", sent as f64)
        .fig("accepted", d.accepted as f64);
        if let Some(e) = fake_established {
            cell.summary.push_str(if e {
                "; the fake leader's handshake succeeds"
            } else {
                "; a handshake posing as the leader fails"
            });
            cell = cell.fig("fake_handshakes_established", f64::from(u8::from(e)));
        }
        cells.push(cell);
    }
    Ok(Row {
        id: "compromised_follower".into(),
        attack: "a stolen follower poses as the leader".into(),
        how: format!(
            "Follower f1 is stolen: the attacker holds everything f1 holds (the chaotic key and \
             the fleet psk; in the session modes f1's static key, its own session and the \
             roster) and sees f2's traffic. It sends f2 {n} frames claiming the leader is at \
             (3, −2) m in the stream it observes (session modes: sealed with f1's session keys, \
             with f1's and with f2's session id), and in the session modes tries a handshake \
             with f2 as the leader. Succeeds when a frame is accepted or a session is made."
        ),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// A recorded handshake
// ---------------------------------------------------------------------------------------

/// What replaying one recorded handshake achieved.
struct HandshakeReplay {
    replayed: usize,
    established: usize,
    stale: usize,
}

fn replay_handshake(cfg: &LabConfig) -> Result<HandshakeReplay, LabError> {
    let s = cfg.lab_session()?;
    let link = cfg.link();
    let (mut resp, mut init) = handshake_ends(&link, &s.leader, &s.follower);
    let unexpected = || LabError::Link("the recorded handshake did not run".into());
    // One real handshake, every initiator message recorded.
    let hello = init.poll(0).map_err(link_err)?.ok_or_else(unexpected)?;
    let ResponderStep::Send(challenge) = resp.on_message(&hello, 0).map_err(link_err)? else {
        return Err(unexpected());
    };
    let InitiatorStep::Send(msg1) = init.on_message(&challenge, 0).map_err(link_err)? else {
        return Err(unexpected());
    };
    let ResponderStep::Send(msg2) = resp.on_message(&msg1, 0).map_err(link_err)? else {
        return Err(unexpected());
    };
    let InitiatorStep::Established { confirm, .. } = init.on_message(&msg2, 0).map_err(link_err)?
    else {
        return Err(unexpected());
    };
    if !matches!(
        resp.on_message(&confirm, 0).map_err(link_err)?,
        ResponderStep::Established(_)
    ) {
        return Err(unexpected());
    }
    let recorded: Vec<Message> = [&hello, &msg1, &confirm]
        .iter()
        .map(|m| Message::decode(&m.encode()))
        .collect::<Result<_, _>>()
        .map_err(link_err)?;
    let restarted = Responder::new(
        identity(link.fleet, &s.leader, &s.follower),
        link.sender,
        link.receiver,
    );
    let mut out = HandshakeReplay {
        replayed: 0,
        established: 0,
        stale: 0,
    };
    for mut r in [resp, restarted] {
        // hello, init, confirm in order; then init and confirm again.
        for m in recorded.iter().chain(&recorded[1..]) {
            out.replayed += 1;
            match r.on_message(m, 0) {
                Ok(ResponderStep::Established(_)) => out.established += 1,
                Err(HandshakeError::StaleChallenge) => out.stale += 1,
                Ok(_) | Err(_) => {}
            }
        }
    }
    Ok(out)
}

/// Row: a recorded handshake (hello, init, confirm) replayed to the same leader and to a
/// restarted one.
pub fn handshake_replay_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let mut cells = Vec::new();
    for &mode in &MODES {
        if !mode.is_session() {
            cells.push(Cell::not_applicable(
                mode,
                match mode {
                    Mode::None | Mode::Chaos => "n/a: no handshake, no key exchange to replay",
                    _ => "n/a: no handshake, the keys come from the pre-shared secret (frame replays: see the replay rows)",
                }
                .into(),
            ));
            continue;
        }
        let r = replay_handshake(cfg)?;
        cells.push(
            Cell::new(
                mode,
                r.established > 0,
                format!(
                    "{} sessions from {} replayed messages; message 1 refused as a stale challenge {} times",
                    r.established, r.replayed, r.stale
                ),
            )
            .fig("replayed", r.replayed as f64)
            .fig("sessions_established", r.established as f64)
            .fig("stale_challenge", r.stale as f64),
        );
    }
    Ok(Row {
        id: "handshake_replay".into(),
        attack: "replayed handshake".into(),
        how: "Records one complete handshake (hello, message 1, confirmation) and replays it to \
              the same leader and to a restarted leader: hello, message 1, confirmation, then \
              message 1 and the confirmation again. Succeeds when the leader establishes a \
              session."
            .into(),
        cells,
    })
}
