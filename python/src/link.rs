//! `robosync.link`: the frame format and channel modes of `robosync-link` (seal and open
//! bytes), for Python programs that read or drive robosync nodes over their own transport.

use crate::chaos::key_of;
use crate::{FrameRefused, LinkError};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyString};
use robosync_chaos::MaskVariant;
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::{
    load_key_file, ChaosMask, LeaderState, LinkConfig, LinkKey, LinkSecret, Mode, NodeId,
    PresharedKey, Receiver as RsReceiver, Sender as RsSender, SessionKeys, StreamId,
};
use std::path::PathBuf;
use std::sync::Mutex;

/// The channel modes, as scenarios and the CLI spell them (`"plain"` is also read as `"none"`).
pub const MODES: [&str; 6] = [
    "none",
    "chaos",
    "aead",
    "chaos+aead",
    "session",
    "chaos+session",
];

/// A 32-byte key from `bytes`, or for a pre-shared secret also a key file's path.
fn key_bytes(v: &Bound<'_, PyAny>, what: &str) -> PyResult<[u8; 32]> {
    let b: Vec<u8> = v
        .cast::<PyBytes>()
        .map(|b| b.as_bytes().to_vec())
        .map_err(|_| PyTypeError::new_err(format!("{what}: give 32 bytes")))?;
    <[u8; 32]>::try_from(b.as_slice()).map_err(|_| {
        PyValueError::new_err(format!(
            "{what}: {} bytes given, a key is 32 bytes",
            b.len()
        ))
    })
}

fn psk_of(v: &Bound<'_, PyAny>) -> PyResult<PresharedKey> {
    if v.is_instance_of::<PyString>() || v.hasattr("__fspath__")? {
        let path: PathBuf = v.extract()?;
        return load_key_file(&path).map_err(|e| LinkError::new_err(e.to_string()));
    }
    Ok(PresharedKey::from_bytes(key_bytes(v, "psk")?))
}

/// The link's secrets and settings from the constructor's arguments.
#[allow(clippy::too_many_arguments)] // the keyword arguments of the Python constructor
fn link_of(
    mode: &str,
    sender: u32,
    receiver: u32,
    fleet: Option<&str>,
    chaos_key: Option<&Bound<'_, PyAny>>,
    masking: &str,
    psk: Option<&Bound<'_, PyAny>>,
    replay_window: usize,
) -> PyResult<(LinkConfig, LinkSecret)> {
    let mode: Mode = mode
        .parse()
        .map_err(|e: robosync_link::frame::ParseModeError| PyValueError::new_err(e.to_string()))?;
    let variant = match masking {
        "per_sample" => MaskVariant::PerSample,
        "per_value" => MaskVariant::PerValue,
        other => {
            return Err(PyValueError::new_err(format!(
                "masking = {other:?}: use \"per_sample\" (the paper's) or \"per_value\""
            )))
        }
    };
    let mask = || -> PyResult<ChaosMask> {
        Ok(ChaosMask {
            key: key_of(chaos_key)?,
            variant,
        })
    };
    let psk = || -> PyResult<PresharedKey> {
        psk.filter(|p| !p.is_none()).map(psk_of).unwrap_or_else(|| {
            Err(PyValueError::new_err(format!(
                "mode {mode} needs psk= (32 bytes, or the path of a `robosync keygen` key file)"
            )))
        })
    };
    let psk = if mode.uses_psk() { Some(psk()?) } else { None };
    let secret = LinkSecret::of_mode(mode, mask()?, psk.as_ref())
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let mut config = LinkConfig::new(NodeId(sender), NodeId(receiver));
    if let Some(f) = fleet {
        config = config.in_fleet(f);
    }
    config.replay_window = replay_window;
    Ok((config, secret))
}

fn session_keys(session_id: u64, key: &Bound<'_, PyAny>) -> PyResult<SessionKeys> {
    Ok(SessionKeys::new(
        StreamId(session_id),
        LinkKey::from_bytes(key_bytes(key, "key")?),
    ))
}

fn pair(v: Vec<f64>, what: &str) -> PyResult<[f64; 2]> {
    <[f64; 2]>::try_from(v.as_slice())
        .map_err(|_| PyValueError::new_err(format!("{what}: give two numbers (x, y)")))
}

/// The sending end of one link direction (the leader's side): seals the leader's state into
/// frames of `docs/frame-format.md`.
///
/// `mode` is one of none (or plain), chaos, aead, chaos+aead, session, chaos+session. `sender` and
/// `receiver` are node ids (the leader is 0 in robosync's fleets), `fleet` the fleet name
/// (part of every key derivation; None: the unnamed fleet). The chaos modes mask with
/// `chaos_key` (None: the paper key; or a dict / TOML text / key file as in
/// `robosync.chaos`) and `masking`; the aead modes need `psk` (32 bytes or a key file path).
/// The session modes seal nothing until `install_session`. `stream` fixes the stream id
/// (tests only: never reuse one with the same secret).
#[pyclass(module = "robosync.link")]
pub struct Sender {
    inner: Mutex<RsSender>,
}

#[pymethods]
impl Sender {
    #[new]
    #[pyo3(signature = (mode, *, sender = 0, receiver = 1, fleet = None, chaos_key = None,
                        masking = "per_sample", psk = None, stream = None, replay_window = 1024))]
    #[allow(clippy::too_many_arguments)] // the keyword arguments of the Python constructor
    fn new(
        mode: &str,
        sender: u32,
        receiver: u32,
        fleet: Option<&str>,
        chaos_key: Option<&Bound<'_, PyAny>>,
        masking: &str,
        psk: Option<&Bound<'_, PyAny>>,
        stream: Option<u64>,
        replay_window: usize,
    ) -> PyResult<Self> {
        let (config, secret) = link_of(
            mode,
            sender,
            receiver,
            fleet,
            chaos_key,
            masking,
            psk,
            replay_window,
        )?;
        let tx = match stream {
            Some(id) => RsSender::with_stream(config, &secret, StreamId(id)),
            None => RsSender::new(config, &secret),
        }
        .map_err(|e| LinkError::new_err(e.to_string()))?;
        Ok(Self {
            inner: Mutex::new(tx),
        })
    }

    /// Seals one leader state: `position` (x, y) in m, `velocity` (x, y) in m/s, optional
    /// `acceleration` (x, y) in m/s² (feed-forward mode), `timestamp_ns` the sender's clock in
    /// ns. Returns the frame's bytes; each call uses the next sequence number.
    #[pyo3(signature = (position, velocity, acceleration = None, *, timestamp_ns = 0))]
    fn seal<'py>(
        &self,
        py: Python<'py>,
        position: Vec<f64>,
        velocity: Vec<f64>,
        acceleration: Option<Vec<f64>>,
        timestamp_ns: u64,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let state = LeaderState {
            position: pair(position, "position")?,
            velocity: pair(velocity, "velocity")?,
            acceleration: acceleration.map(|a| pair(a, "acceleration")).transpose()?,
        };
        let frame = self
            .lock()?
            .seal(&state, timestamp_ns)
            .map_err(|e| LinkError::new_err(e.to_string()))?;
        Ok(PyBytes::new(py, &frame))
    }

    /// Session modes: seal from now on under the session `session_id` with the 32-byte frame
    /// key `key` (what a handshake produced), from sequence number 0.
    #[pyo3(signature = (session_id, key, *, frame_limit = REJECT_AFTER_FRAMES))]
    fn install_session(
        &self,
        session_id: u64,
        key: &Bound<'_, PyAny>,
        frame_limit: u64,
    ) -> PyResult<()> {
        let keys = session_keys(session_id, key)?;
        self.lock()?.install_session(&keys, frame_limit);
        Ok(())
    }

    /// The channel mode.
    #[getter]
    fn mode(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.mode().as_str())
    }

    /// The stream (or session) id frames are sealed in; None before a session is installed.
    #[getter]
    fn stream(&self) -> PyResult<Option<u64>> {
        Ok(self.lock()?.stream().map(|s| s.0))
    }

    /// The sequence number of the next frame; None when none can be sealed.
    #[getter]
    fn next_sequence(&self) -> PyResult<Option<u64>> {
        Ok(self.lock()?.next_sequence())
    }

    fn __repr__(&self) -> PyResult<String> {
        let tx = self.lock()?;
        Ok(format!(
            "<robosync.link.Sender {} {} → {}>",
            tx.mode(),
            tx.config().sender,
            tx.config().receiver
        ))
    }
}

impl Sender {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, RsSender>> {
        self.inner
            .lock()
            .map_err(|_| LinkError::new_err("the sender was poisoned by an earlier failure"))
    }
}

/// The receiving end of one link direction (a follower's side): opens frames, refusing
/// replays, forgeries and frames of other modes, links or fleets. Arguments as for `Sender`.
#[pyclass(module = "robosync.link")]
pub struct Receiver {
    inner: Mutex<RsReceiver>,
}

#[pymethods]
impl Receiver {
    #[new]
    #[pyo3(signature = (mode, *, sender = 0, receiver = 1, fleet = None, chaos_key = None,
                        masking = "per_sample", psk = None, replay_window = 1024))]
    #[allow(clippy::too_many_arguments)] // the keyword arguments of the Python constructor
    fn new(
        mode: &str,
        sender: u32,
        receiver: u32,
        fleet: Option<&str>,
        chaos_key: Option<&Bound<'_, PyAny>>,
        masking: &str,
        psk: Option<&Bound<'_, PyAny>>,
        replay_window: usize,
    ) -> PyResult<Self> {
        let (config, secret) = link_of(
            mode,
            sender,
            receiver,
            fleet,
            chaos_key,
            masking,
            psk,
            replay_window,
        )?;
        let rx = RsReceiver::new(config, &secret).map_err(|e| LinkError::new_err(e.to_string()))?;
        Ok(Self {
            inner: Mutex::new(rx),
        })
    }

    /// Opens one frame. Returns a dict: `position` (x, y) m, `velocity` (x, y) m/s,
    /// `acceleration` (x, y) m/s² or None, `sequence`, `timestamp_ns`, `stream`, `sender`,
    /// `epoch`, `mode`. Raises `robosync.link.FrameRefused` (with `.reason`, e.g. "replay",
    /// "authentication") when the frame is refused.
    fn open<'py>(&self, py: Python<'py>, frame: &[u8]) -> PyResult<Bound<'py, PyDict>> {
        let accepted = self.lock()?.open(frame).map_err(|refusal| {
            let err = FrameRefused::new_err(refusal.to_string());
            let _ = err.value(py).setattr("reason", refusal.reason().as_str());
            err
        })?;
        let d = PyDict::new(py);
        let s = accepted.state;
        d.set_item("position", (s.position[0], s.position[1]))?;
        d.set_item("velocity", (s.velocity[0], s.velocity[1]))?;
        d.set_item("acceleration", s.acceleration.map(|a| (a[0], a[1])))?;
        let h = accepted.header;
        d.set_item("sequence", h.sequence)?;
        d.set_item("timestamp_ns", h.timestamp_ns)?;
        d.set_item("stream", h.stream.0)?;
        d.set_item("sender", h.sender.0)?;
        d.set_item("epoch", h.epoch.0)?;
        d.set_item("mode", h.mode.as_str())?;
        Ok(d)
    }

    /// Session modes: accept frames of the session `session_id` under the 32-byte frame key
    /// `key` (the previous session stays accepted for a grace period).
    fn install_session(&self, session_id: u64, key: &Bound<'_, PyAny>) -> PyResult<()> {
        let keys = session_keys(session_id, key)?;
        self.lock()?.install_session(&keys);
        Ok(())
    }

    /// The channel mode.
    #[getter]
    fn mode(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.mode().as_str())
    }

    fn __repr__(&self) -> PyResult<String> {
        let rx = self.lock()?;
        Ok(format!(
            "<robosync.link.Receiver {} {} → {}>",
            rx.mode(),
            rx.config().sender,
            rx.config().receiver
        ))
    }
}

impl Receiver {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, RsReceiver>> {
        self.inner
            .lock()
            .map_err(|_| LinkError::new_err("the receiver was poisoned by an earlier failure"))
    }
}
