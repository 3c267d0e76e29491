//! The lab bench: the paper's leader on its lemniscate, its frames sealed by a real
//! `robosync-link` [`Sender`] in each channel mode, and what an eavesdropper records.

use robosync_chaos::{ChaosKey, MaskVariant};
use robosync_core::controller::{rk4_step, Gains, Reference, StepOutcome, TrackingState};
use robosync_core::kinematics::unicycle_velocity;
use robosync_core::{Heading, Trajectory, TrajectoryKind, Vec2};
use robosync_link::frame::{decode, HEADER_LEN};
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::handshake::{run_in_memory, Initiator, LinkIdentity, Responder};
use robosync_link::identity::StaticKeypair;
use robosync_link::{
    ChaosMask, FleetTag, LeaderState, LinkConfig, LinkSecret, Mode, NodeId, PresharedKey, Receiver,
    Sender, SessionKeys,
};
use robosync_scenario::Scenario;
use serde::Serialize;

use crate::LabError;

/// The stream id of the lab's recorded leader run (fixed, so runs repeat bit for bit).
pub const LAB_STREAM: robosync_link::StreamId = robosync_link::StreamId(1);

/// The six channel modes, in report column order (the link's wire-code order).
pub const MODES: [Mode; 6] = Mode::ALL;

/// Everything the lab runs on. [`LabConfig::paper`] is the paper preset.
#[derive(Clone, Debug)]
pub struct LabConfig {
    /// Length of the recorded run, s.
    pub duration_s: f64,
    /// Integration step, s.
    pub step_s: f64,
    /// Time between frames, s (a whole multiple of `step_s`).
    pub period_s: f64,
    /// The leader's path.
    pub trajectory: TrajectoryKind,
    /// Controller gains (leader and follower).
    pub gains: Gains,
    /// ξ(0) of both robots, m/s.
    pub xi0_mps: [f64; 2],
    /// The chaotic key of the chaos modes.
    pub key: ChaosKey,
    /// per_sample (the paper's) or per_value.
    pub masking: MaskVariant,
    /// The pre-shared secret of the AEAD modes (the attacker never sees it).
    pub psk: PresharedKey,
    /// How many forged / replayed frames each active attack sends.
    pub active_frames: usize,
    /// Forward jump of the denial-of-service frame, frames.
    pub dos_jump: u64,
    /// The session modes' robots and the session of the recorded run (one in-memory
    /// handshake between them); `None` until [`LabConfig::with_session`].
    pub session: Option<LabSession>,
}

impl LabConfig {
    /// The paper preset: 50 s at 1 ms steps, a frame every 20 ms (2500 frames), the paper key
    /// (A = 2000, per_sample masking), 500 frames per active attack, a far-ahead jump of the default seek budget (2¹⁶ frames).
    pub fn paper() -> Self {
        Self::from_scenario(&Scenario::paper())
    }

    /// The lab for a resolved scenario (its duration, step, frame period, path, follower gains,
    /// the first robot's ξ(0), key and masking).
    pub fn from_scenario(s: &Scenario) -> Self {
        let xi0 = s.robots.first().map_or([0.1, 0.1], |r| r.xi0_mps);
        let mut psk = [0u8; 32];
        for (i, b) in psk.iter_mut().enumerate() {
            // A fixed lab secret (not a deployment key): the attacker is never given it.
            *b = (i as u8).wrapping_mul(37).wrapping_add(11);
        }
        Self {
            duration_s: s.duration_s,
            step_s: s.step_s,
            period_s: s.link.period_s,
            trajectory: s.trajectory,
            gains: s.gains.follower,
            xi0_mps: xi0,
            key: s.link.chaos_key(),
            masking: s.link.masking,
            psk: PresharedKey::from_bytes(psk),
            active_frames: 500,
            dos_jump: robosync_link::DEFAULT_MAX_SEQUENCE_JUMP,
            session: None,
        }
    }

    /// This configuration with a fresh session for the session modes: two generated
    /// identities (leader and follower) and one in-memory handshake between them.
    pub fn with_session(mut self) -> Result<Self, LabError> {
        let leader = LabParty::generate()?;
        let follower = LabParty::generate()?;
        let keys = lab_session(&self.link(), &leader, &follower)?;
        self.session = Some(LabSession {
            leader,
            follower,
            keys,
        });
        Ok(self)
    }

    /// Integration steps per frame.
    pub fn steps_per_frame(&self) -> usize {
        ((self.period_s / self.step_s).round() as usize).max(1)
    }

    /// Number of frames of the recorded run.
    pub fn frames(&self) -> usize {
        ((self.duration_s / self.period_s).round() as usize).max(1)
    }

    /// Where the lab's robots start (the origin, heading +x, ξ(0) = `xi0_mps`) with the
    /// desired heading of ξ(0) (held while ‖ξ‖ ≈ 0).
    pub(crate) fn start(&self) -> (TrackingState, Heading) {
        let xi = Vec2::new(self.xi0_mps[0], self.xi0_mps[1]);
        let state = TrackingState {
            position: Vec2::ZERO,
            heading: Heading::IDENTITY,
            xi,
        };
        (state, Heading::from_vector(xi).unwrap_or(Heading::IDENTITY))
    }

    /// One integration step of the leader on its path, from `s` at time `t_s`.
    pub(crate) fn leader_step(&self, s: &TrackingState, t_s: f64, last_rd: Heading) -> StepOutcome {
        let traj = self.trajectory;
        rk4_step(
            &self.gains,
            s,
            self.step_s,
            |tau| Reference::from(traj.sample(t_s + tau)),
            last_rd,
            None,
        )
    }

    /// The link secret of `mode` with this lab's key(s).
    pub fn secret(&self, mode: Mode) -> Result<LinkSecret, LabError> {
        self.secret_with(mode, self.key)
    }

    /// The link secret of `mode` with another chaotic key (amplitude experiments).
    pub fn secret_with(&self, mode: Mode, key: ChaosKey) -> Result<LinkSecret, LabError> {
        let mask = ChaosMask {
            key,
            variant: self.masking,
        };
        LinkSecret::of_mode(mode, mask, Some(&self.psk)).map_err(|e| LabError::Link(e.to_string()))
    }

    /// The lab leader's sender of `secret`: stream [`LAB_STREAM`] in the pre-shared-key
    /// modes, the lab's session in the session modes.
    pub fn sender(&self, secret: &LinkSecret) -> Result<Sender, LabError> {
        let mut tx = Sender::with_stream(self.link(), secret, LAB_STREAM).map_err(link_err)?;
        if secret.mode().is_session() {
            tx.install_session(self.session_keys()?, REJECT_AFTER_FRAMES);
        }
        Ok(tx)
    }

    /// The lab follower's receiver of `secret` (with the lab's session in the session modes).
    pub fn receiver(&self, secret: &LinkSecret) -> Result<Receiver, LabError> {
        let mut rx = Receiver::new(self.link(), secret).map_err(link_err)?;
        if secret.mode().is_session() {
            rx.install_session(self.session_keys()?);
        }
        Ok(rx)
    }

    /// The robots and session of the session modes.
    pub fn lab_session(&self) -> Result<&LabSession, LabError> {
        self.session.as_ref().ok_or(LabError::Link(
            "the session modes need a handshake first (LabConfig::with_session)".into(),
        ))
    }

    fn session_keys(&self) -> Result<&SessionKeys, LabError> {
        self.lab_session().map(|s| &s.keys)
    }

    /// The link the lab attacks: leader (node 0) → follower (node 1), default settings.
    ///
    /// The lab's leader seals in stream [`LAB_STREAM`] so that runs repeat bit for bit.
    pub fn link(&self) -> LinkConfig {
        LinkConfig::new(NodeId(0), NodeId(1))
    }

    /// Checks the sizes before anything runs.
    pub fn validate(&self) -> Result<(), LabError> {
        let bad = |field: &'static str, value: f64, fix: &'static str| {
            Err(LabError::Config { field, value, fix })
        };
        if !(self.step_s > 0.0 && self.step_s.is_finite()) {
            return bad("step_s", self.step_s, "use a positive step, e.g. 0.001");
        }
        if !(self.period_s >= self.step_s && self.period_s.is_finite()) {
            return bad(
                "period_s",
                self.period_s,
                "use a frame period of at least one step, e.g. 0.02",
            );
        }
        if !(self.duration_s.is_finite() && self.duration_s >= 200.0 * self.period_s) {
            return bad(
                "duration_s",
                self.duration_s,
                "record at least 200 frames (duration_s >= 200 * period_s)",
            );
        }
        if self.duration_s / self.step_s > 2.0e7 {
            return bad(
                "duration_s",
                self.duration_s,
                "at most 2e7 integration steps; shorten the run or enlarge step_s",
            );
        }
        if self.active_frames == 0 || self.active_frames > 1_000_000 {
            return bad(
                "active_frames",
                self.active_frames as f64,
                "use between 1 and 1e6 frames per active attack",
            );
        }
        if self.dos_jump == 0 {
            return bad("dos_jump", 0.0, "use a positive jump, e.g. 1048576");
        }
        self.key
            .validate()
            .map_err(|e| LabError::Key(e.to_string()))?;
        Ok(())
    }
}

fn link_err(e: impl std::fmt::Display) -> LabError {
    LabError::Link(e.to_string())
}

/// One robot of a session-mode fleet: its static key pair.
#[derive(Clone, Debug)]
pub struct LabParty {
    /// The robot's static X25519 key pair.
    pub keys: StaticKeypair,
}

impl LabParty {
    /// A robot with a freshly generated static key pair.
    pub fn generate() -> Result<Self, LabError> {
        Ok(Self {
            keys: StaticKeypair::generate().map_err(link_err)?,
        })
    }
}

/// The lab's session-mode robots and the session of its recorded run.
#[derive(Clone, Debug)]
pub struct LabSession {
    /// The leader (the handshake's responder, the frames' sender).
    pub leader: LabParty,
    /// The follower (initiator, receiver).
    pub follower: LabParty,
    /// The keys of the recorded run's session.
    pub keys: SessionKeys,
}

/// The handshake identity of `local` talking to `remote` in `fleet` (no second factor).
pub fn identity(fleet: FleetTag, local: &LabParty, remote: &LabParty) -> LinkIdentity {
    LinkIdentity {
        fleet,
        local: local.keys.clone(),
        remote: remote.keys.public(),
        psk: None,
    }
}

/// A leader's responder and a follower's initiator for the link `link.sender → link.receiver`.
pub fn handshake_ends(
    link: &LinkConfig,
    leader: &LabParty,
    follower: &LabParty,
) -> (Responder, Initiator) {
    (
        Responder::new(
            identity(link.fleet, leader, follower),
            link.sender,
            link.receiver,
        ),
        Initiator::new(
            identity(link.fleet, follower, leader),
            link.receiver,
            link.sender,
        ),
    )
}

/// One complete in-memory handshake for `link` between `leader` and `follower`.
pub fn lab_session(
    link: &LinkConfig,
    leader: &LabParty,
    follower: &LabParty,
) -> Result<SessionKeys, LabError> {
    let (mut resp, mut init) = handshake_ends(link, leader, follower);
    run_in_memory(&mut init, &mut resp, 0).map_err(link_err)
}

/// The leader's state at one frame: what it sends.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Truth {
    /// Simulated time, s.
    pub t_s: f64,
    /// `[p_x, p_y, v_x, v_y]` (m, m/s).
    pub values: [f64; 4],
}

impl Truth {
    /// As a link payload.
    pub fn state(&self) -> LeaderState {
        LeaderState {
            position: [self.values[0], self.values[1]],
            velocity: [self.values[2], self.values[3]],
            acceleration: None,
        }
    }
}

/// The leader's run, one [`Truth`] per frame (frame k is sent at `t = k·period_s`).
pub fn leader_run(cfg: &LabConfig) -> Vec<Truth> {
    let n = cfg.frames();
    let spf = cfg.steps_per_frame();
    let (mut s, mut last_rd) = cfg.start();
    let mut out = Vec::with_capacity(n);
    let mut step = 0usize;
    for _ in 0..n {
        let t_frame = step as f64 * cfg.step_s;
        for j in 0..spf {
            let t = step as f64 * cfg.step_s;
            let o = cfg.leader_step(&s, t, last_rd);
            if j == 0 {
                let v = unicycle_velocity(s.heading, o.command.twist);
                out.push(Truth {
                    t_s: t_frame,
                    values: [s.position.x, s.position.y, v.x, v.y],
                });
            }
            s = o.state;
            last_rd = o.last_rd;
            step += 1;
        }
    }
    out
}

/// What an eavesdropper recorded from one link.
#[derive(Clone, Debug)]
pub struct Capture {
    /// The channel mode.
    pub mode: Mode,
    /// Every frame, in sending order (sequence numbers 0, 1, 2, …).
    pub frames: Vec<Vec<u8>>,
}

impl Capture {
    /// The payload of frame `k` read as little-endian f64 values — what the paper's scheme puts
    /// on the wire. In the AEAD modes these are ChaCha20 ciphertext bytes, not values.
    pub fn wire_values(&self, k: usize) -> Option<[f64; 4]> {
        let f = decode(self.frames.get(k)?).ok()?;
        let mut v = [0.0; 4];
        for (i, chunk) in f.payload.chunks_exact(8).take(4).enumerate() {
            let mut b = [0u8; 8];
            b.copy_from_slice(chunk);
            v[i] = f64::from_le_bytes(b);
        }
        Some(v)
    }

    /// Byte offset of value `i` in every frame.
    pub fn value_offset(i: usize) -> usize {
        HEADER_LEN + 8 * i
    }
}

/// Seals `truth` with a real [`Sender`] of `secret` (time stamps = simulated time).
pub fn capture(cfg: &LabConfig, secret: &LinkSecret, truth: &[Truth]) -> Result<Capture, LabError> {
    let mut tx = cfg.sender(secret)?;
    let mut frames = Vec::with_capacity(truth.len());
    for t in truth {
        let f = tx
            .seal(&t.state(), (t.t_s * 1e9) as u64)
            .map_err(|e| LabError::Link(e.to_string()))?;
        frames.push(f);
    }
    Ok(Capture {
        mode: secret.mode(),
        frames,
    })
}
