//! `robosync keygen`: a new pre-shared secret for the authenticated link modes.

use crate::chaos::{emit, with_usage_errors, UsageError};
use clap::Args;
use robosync_link::{generate_key_file, KeyFileError};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Long help of `robosync keygen`.
pub const LONG_ABOUT: &str = "Writes a new pre-shared secret: 32 bytes from the operating system's random \
source, as one line `robosync-psk-v1 <64 hex digits>`, in a new file readable and writable by \
its owner only (mode 0600).\n\n\
Every robot of a deployment holds the same file. The aead and chaos+aead link modes derive a \
separate ChaCha20-Poly1305 key for each direction of each link and each key epoch from it \
(HKDF-SHA256, see docs/frame-format.md). A key file that group or others can read is refused \
when it is loaded.\n\n\
An existing file is never overwritten: to rotate the secret, write a new file and distribute it.\n\n\
This is not the chaos key of the paper's mask; that one is a TOML file of map parameters and \
initial state (crates/robosync-chaos/keys/paper.toml) used by `robosync chaos --key`.";

/// Arguments of `robosync keygen`.
#[derive(Args, Debug)]
#[command(after_help = "Example:\n  robosync keygen --out secrets/fleet.key")]
pub struct KeygenArgs {
    /// Path of the new key file (must not exist; its folder must).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Print {"path": …, "mode": "0600", "format": "robosync-psk-v1"} instead of the text (never the secret).
    #[arg(long)]
    pub json: bool,
}

/// `robosync keygen`.
pub fn keygen(a: KeygenArgs) -> anyhow::Result<ExitCode> {
    with_usage_errors(|| {
        match generate_key_file(&a.out) {
            Ok(_key) => {}
            Err(
                e @ (KeyFileError::AlreadyExists { .. }
                | KeyFileError::NotAFile { .. }
                | KeyFileError::Io { .. }),
            ) => return Err(anyhow::Error::new(UsageError(e.to_string()))),
            Err(e) => return Err(e.into()),
        }
        let path = a.out.display().to_string();
        if a.json {
            let doc = json!({ "path": path, "mode": "0600", "format": robosync_link::keys::KEY_FILE_TAG });
            emit(|w| writeln!(w, "{doc:#}"))
        } else {
            emit(|w| {
                writeln!(
                    w,
                    "wrote a new 256-bit pre-shared secret to {path} (mode 0600: only you can read it)"
                )?;
                writeln!(
                    w,
                    "  copy it to every robot over a secure channel and keep it at mode 0600 there \
                     (`chmod 600 {path}`);"
                )?;
                writeln!(
                    w,
                    "  the aead and chaos+aead link modes derive one key per link direction and epoch from it."
                )?;
                writeln!(
                    w,
                    "  it is never overwritten: to rotate, write a new file and distribute that one."
                )
            })
        }
    })
}
