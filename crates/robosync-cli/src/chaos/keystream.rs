//! `robosync chaos keystream`: the unscaled keystream, as text or JSON.

use super::{KeyArgs, MAX_KEYSTREAM_COUNT};
use crate::ui::{emit, usage};
use clap::Args;
use robosync_chaos::{ChaosKey, Keystream};
use std::io::{self, Write};

/// Arguments of `robosync chaos keystream`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:\n  robosync chaos keystream --count 10\n  \
robosync chaos keystream --count 64 --bits          with the f64 bit patterns\n  \
robosync chaos keystream --key my-key.toml --count 1000 --json")]
pub struct KeystreamArgs {
    #[command(flatten)]
    pub key: KeyArgs,
    /// Number of samples, s(0) … s(COUNT−1) (at most 10⁷).
    #[arg(long, value_name = "COUNT")]
    pub count: u64,
    /// Also print each sample's IEEE-754 bit pattern (f64::to_bits, hex).
    #[arg(long)]
    pub bits: bool,
    /// Print JSON: {"keystream": [s(0), …]} (and "bits": ["0x…", …] with --bits).
    #[arg(long)]
    pub json: bool,
}

/// `s(0) … s(count−1)`.
pub fn keystream_values(key: &ChaosKey, count: u64) -> anyhow::Result<Vec<f64>> {
    let mut ks = Keystream::new(key, 0);
    let mut out = Vec::with_capacity(usize::try_from(count).unwrap_or(0));
    for k in 0..count {
        out.push(ks.sample(k).map_err(|e| usage(e.to_string()))?);
    }
    Ok(out)
}

pub(super) fn keystream(a: &KeystreamArgs) -> anyhow::Result<()> {
    if a.count == 0 || a.count > MAX_KEYSTREAM_COUNT {
        return Err(usage(format!(
            "--count {} is out of range: give 1 … {MAX_KEYSTREAM_COUNT} samples (10⁷ samples are \
             already ~250 MB of JSON; the keystream is a pure function of the key, so compute a \
             window in the library with Keystream::sample if you need more)",
            a.count
        )));
    }
    let key = a.key.load()?;
    let values = keystream_values(&key, a.count)?;
    emit(|w| {
        if a.json {
            w.write_all(b"{\n  \"keystream\": [")?;
            write_json_list(w, values.iter().map(serde_json::to_string))?;
            if a.bits {
                w.write_all(b"],\n  \"bits\": [")?;
                write_json_list(
                    w,
                    values
                        .iter()
                        .map(|v| Ok(format!("\"{:#018x}\"", v.to_bits()))),
                )?;
            }
            w.write_all(b"]\n}\n")
        } else {
            for (k, v) in values.iter().enumerate() {
                if a.bits {
                    writeln!(w, "{k}\t{:#018x}\t{v:?}", v.to_bits())?;
                } else {
                    writeln!(w, "{k}\t{v:?}")?;
                }
            }
            Ok(())
        }
    })
}

fn write_json_list(
    w: &mut dyn Write,
    items: impl Iterator<Item = serde_json::Result<String>>,
) -> io::Result<()> {
    for (i, item) in items.enumerate() {
        let text = item.map_err(io::Error::other)?;
        w.write_all(if i == 0 { b"\n    " } else { b",\n    " })?;
        w.write_all(text.as_bytes())?;
    }
    w.write_all(b"\n  ")
}
