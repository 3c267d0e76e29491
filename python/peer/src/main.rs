//! `robosync-frame-peer`: one end of a robosync link on standard input and output, so that
//! the Python package's tests can check frames sealed in Python against a Rust receiver
//! (and frames sealed in Rust against a Python receiver), in every channel mode.
//!
//! ```text
//! robosync-frame-peer open MODE [OPTIONS]   stdin: one frame per line, hex
//!                                            stdout: `ok SEQ TIMESTAMP_NS PX PY VX VY [AX AY]`
//!                                                    or `refused REASON`
//! robosync-frame-peer seal MODE [OPTIONS]   stdin: `TIMESTAMP_NS PX PY VX VY [AX AY]` per line
//!                                            stdout: one frame per line, hex
//! OPTIONS: --sender N --receiver N --fleet NAME --masking per_sample|per_value
//!          --chaos-key FILE (TOML; default the paper key) --psk HEX (32 bytes)
//!          --session ID:HEX (session id and 32-byte frame key) --stream N (seal only)
//! ```
//!
//! Values are printed with Rust's shortest round-trip formatting, so they parse back to the
//! same bits.

use robosync_chaos::{load_key_toml, ChaosKey, MaskVariant};
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::{
    ChaosMask, LeaderState, LinkConfig, LinkKey, LinkSecret, Mode, NodeId, PresharedKey, Receiver,
    Sender, SessionKeys, StreamId,
};
use std::io::{self, BufRead, Write};
use std::process::ExitCode;

struct Options {
    mode: Mode,
    config: LinkConfig,
    key: ChaosKey,
    variant: MaskVariant,
    psk: Option<[u8; 32]>,
    session: Option<(u64, [u8; 32])>,
    stream: Option<u64>,
}

fn hex32(s: &str) -> Result<[u8; 32], String> {
    let b = unhex(s)?;
    <[u8; 32]>::try_from(b.as_slice())
        .map_err(|_| format!("{s}: a key is 32 bytes (64 hex digits)"))
}

fn unhex(s: &str) -> Result<Vec<u8>, String> {
    let s = s.trim();
    if s.len() % 2 != 0 {
        return Err(format!("odd number of hex digits in {s:?}"));
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).map_err(|e| format!("{s:?}: {e}")))
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn parse(args: &[String]) -> Result<Options, String> {
    let mode: Mode = args
        .first()
        .ok_or("missing MODE")?
        .parse()
        .map_err(|e| format!("{e}"))?;
    let mut o = Options {
        mode,
        config: LinkConfig::new(NodeId(0), NodeId(1)),
        key: ChaosKey::paper(),
        variant: MaskVariant::PerSample,
        psk: None,
        session: None,
        stream: None,
    };
    let mut it = args[1..].iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--sender" => o.config.sender = NodeId(value()?.parse().map_err(|e| format!("{e}"))?),
            "--receiver" => {
                o.config.receiver = NodeId(value()?.parse().map_err(|e| format!("{e}"))?)
            }
            "--fleet" => o.config = o.config.in_fleet(value()?),
            "--masking" => {
                o.variant = match value()?.as_str() {
                    "per_sample" => MaskVariant::PerSample,
                    "per_value" => MaskVariant::PerValue,
                    v => return Err(format!("--masking {v}: per_sample or per_value")),
                }
            }
            "--chaos-key" => {
                let path = value()?;
                let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
                o.key = load_key_toml(&text).map_err(|e| format!("{path}: {e}"))?;
            }
            "--psk" => o.psk = Some(hex32(value()?)?),
            "--session" => {
                let v = value()?;
                let (id, key) = v.split_once(':').ok_or("--session ID:HEX")?;
                o.session = Some((id.parse().map_err(|e| format!("{e}"))?, hex32(key)?));
            }
            "--stream" => o.stream = Some(value()?.parse().map_err(|e| format!("{e}"))?),
            other => return Err(format!("unknown option {other}")),
        }
    }
    Ok(o)
}

fn secret(o: &Options) -> Result<LinkSecret, String> {
    let mask = ChaosMask {
        key: o.key,
        variant: o.variant,
    };
    let psk = || {
        o.psk
            .map(PresharedKey::from_bytes)
            .ok_or(format!("mode {} needs --psk", o.mode))
    };
    Ok(match o.mode {
        Mode::None => LinkSecret::Plain,
        Mode::Chaos => LinkSecret::Chaos(mask),
        Mode::Aead => LinkSecret::Aead(psk()?),
        Mode::ChaosAead => LinkSecret::ChaosAead { mask, psk: psk()? },
        Mode::Session => LinkSecret::Session,
        Mode::ChaosSession => LinkSecret::ChaosSession(mask),
    })
}

fn session(o: &Options) -> Result<Option<SessionKeys>, String> {
    match (o.mode.is_session(), o.session) {
        (true, Some((id, key))) => Ok(Some(SessionKeys::new(
            StreamId(id),
            LinkKey::from_bytes(key),
        ))),
        (true, None) => Err(format!("mode {} needs --session ID:HEX", o.mode)),
        (false, _) => Ok(None),
    }
}

fn open(o: &Options) -> Result<(), String> {
    let mut rx = Receiver::new(o.config, &secret(o)?).map_err(|e| e.to_string())?;
    if let Some(keys) = session(o)? {
        rx.install_session(&keys);
    }
    let mut out = io::stdout().lock();
    for line in io::stdin().lock().lines() {
        let line = line.map_err(|e| e.to_string())?;
        if line.trim().is_empty() {
            continue;
        }
        let bytes = unhex(&line)?;
        let text = match rx.open(&bytes) {
            Ok(a) => {
                let s = a.state;
                let mut t = format!(
                    "ok {} {} {:?} {:?} {:?} {:?}",
                    a.header.sequence,
                    a.header.timestamp_ns,
                    s.position[0],
                    s.position[1],
                    s.velocity[0],
                    s.velocity[1]
                );
                if let Some(acc) = s.acceleration {
                    t.push_str(&format!(" {:?} {:?}", acc[0], acc[1]));
                }
                t
            }
            Err(r) => format!("refused {}", r.reason().as_str()),
        };
        writeln!(out, "{text}").map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn seal(o: &Options) -> Result<(), String> {
    let secret = secret(o)?;
    let mut tx = match o.stream {
        Some(id) => Sender::with_stream(o.config, &secret, StreamId(id)),
        None => Sender::new(o.config, &secret),
    }
    .map_err(|e| e.to_string())?;
    if let Some(keys) = session(o)? {
        tx.install_session(&keys, REJECT_AFTER_FRAMES);
    }
    let mut out = io::stdout().lock();
    for line in io::stdin().lock().lines() {
        let line = line.map_err(|e| e.to_string())?;
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() {
            continue;
        }
        if f.len() != 5 && f.len() != 7 {
            return Err(format!("{line:?}: give TIMESTAMP_NS PX PY VX VY [AX AY]"));
        }
        let ts: u64 = f[0].parse().map_err(|e| format!("{line:?}: {e}"))?;
        let v: Vec<f64> = f[1..]
            .iter()
            .map(|x| x.parse::<f64>().map_err(|e| format!("{line:?}: {e}")))
            .collect::<Result<_, _>>()?;
        let state = LeaderState {
            position: [v[0], v[1]],
            velocity: [v[2], v[3]],
            acceleration: (v.len() == 6).then(|| [v[4], v[5]]),
        };
        let frame = tx.seal(&state, ts).map_err(|e| e.to_string())?;
        writeln!(out, "{}", hex(&frame)).map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("open") => parse(&args[1..]).and_then(|o| open(&o)),
        Some("seal") => parse(&args[1..]).and_then(|o| seal(&o)),
        _ => {
            Err("usage: robosync-frame-peer open|seal MODE [OPTIONS] (see the source's doc)".into())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("robosync-frame-peer: {e}");
            ExitCode::from(2)
        }
    }
}
