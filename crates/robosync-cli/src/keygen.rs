//! `robosync keygen`: a new pre-shared secret for the authenticated link modes, or robots'
//! key pairs and the fleet's roster for the session modes.

use crate::ui::{emit, with_usage_errors, UsageError};
use clap::Args;
use robosync_link::identity::{
    generate_identity, identity_paths, write_roster, IdentityError, Roster,
};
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
initial state (crates/robosync-chaos/keys/paper.toml) used by `robosync chaos --key`.\n\n\
Session modes (link.cipher = \"session\" or \"chaos+session\"): every robot has its own static \
X25519 key pair and the fleet shares a roster of the public keys. Each follower runs a Noise KK \
handshake with the leader (both ends authenticated by their keys) and the leader seals that \
link's frames under the session's fresh key. `--node ID --out DIR` writes DIR/ID.key (mode 0600, \
the private key: it stays on that robot) and DIR/ID.pub; `--fleet NAME --nodes a,b,c --out DIR` \
writes every robot's pair and DIR/roster.toml. Give each robot the roster and its own ID.key: \
`robosync leader --roster DIR/roster.toml --identity DIR/leader.key`. Nothing is ever \
overwritten (exit 2).";

/// Arguments of `robosync keygen`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:\n  \
robosync keygen --out secrets/fleet.key                          pre-shared secret (aead modes)\n  \
robosync keygen --fleet paper --nodes leader,follower --out keys  key pairs + keys/roster.toml (session modes)\n  \
robosync keygen --node follower2 --out keys                      one more robot's key pair")]
pub struct KeygenArgs {
    /// The new pre-shared secret file (must not exist; its folder must); with --node or
    /// --fleet the folder of the key pairs (created if missing).
    #[arg(long, value_name = "FILE|DIR")]
    pub out: PathBuf,
    /// Session modes: write this robot's key pair, OUT/ID.key (0600) and OUT/ID.pub.
    #[arg(long, value_name = "ID", conflicts_with_all = ["fleet", "nodes"])]
    pub node: Option<String>,
    /// Session modes: the fleet of the roster OUT/roster.toml (with --nodes).
    #[arg(long, value_name = "NAME", requires = "nodes")]
    pub fleet: Option<String>,
    /// Session modes: the robots (comma-separated) whose key pairs and roster entries to write.
    #[arg(
        long,
        value_name = "ID,ID,...",
        value_delimiter = ',',
        requires = "fleet"
    )]
    pub nodes: Vec<String>,
    /// Print {"path": …, "mode": "0600", "format": "robosync-psk-v1"} instead of the text (never the secret).
    #[arg(long)]
    pub json: bool,
}

/// `robosync keygen`.
pub fn keygen(a: KeygenArgs) -> anyhow::Result<ExitCode> {
    if let Some(id) = &a.node {
        return identities(&a, None, std::slice::from_ref(id));
    }
    if let Some(fleet) = &a.fleet {
        return identities(&a, Some(fleet), &a.nodes);
    }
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

fn usage_error(e: IdentityError) -> anyhow::Error {
    anyhow::Error::new(UsageError(e.to_string()))
}

fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// `robosync keygen --node ID` and `--fleet NAME --nodes …`.
fn identities(a: &KeygenArgs, fleet: Option<&String>, ids: &[String]) -> anyhow::Result<ExitCode> {
    with_usage_errors(|| {
        for id in ids.iter().chain(fleet) {
            if !valid_id(id) {
                return Err(anyhow::Error::new(UsageError(format!(
                    "{id:?} cannot be a robot id or fleet name; use letters, digits, '-', '_' and '.' only"
                ))));
            }
        }
        let roster_path = a.out.join("roster.toml");
        // Refuse before writing anything: no key and no roster is ever overwritten.
        let mut existing: Vec<PathBuf> = ids
            .iter()
            .flat_map(|id| {
                let (k, p) = identity_paths(&a.out, id);
                [k, p]
            })
            .collect();
        if fleet.is_some() {
            existing.push(roster_path.clone());
        }
        if let Some(p) = existing.iter().find(|p| p.symlink_metadata().is_ok()) {
            return Err(usage_error(IdentityError::AlreadyExists {
                path: p.clone(),
            }));
        }
        let mut roster = Roster {
            fleet: fleet.cloned().unwrap_or_default(),
            robots: Default::default(),
        };
        for id in ids {
            let kp = generate_identity(&a.out, id).map_err(usage_error)?;
            roster.robots.insert(id.clone(), kp.public());
        }
        if fleet.is_some() {
            write_roster(&roster_path, &roster).map_err(usage_error)?;
        }
        let dir = a.out.display().to_string();
        if a.json {
            let keys: serde_json::Map<String, serde_json::Value> = roster
                .robots
                .iter()
                .map(|(id, pk)| {
                    let (k, p) = identity_paths(&a.out, id);
                    let v = json!({"private": k, "public": p, "public_key": pk.to_hex()});
                    (id.clone(), v)
                })
                .collect();
            let doc = json!({
                "dir": dir,
                "robots": keys,
                "roster": fleet.map(|_| roster_path.clone()),
                "format": robosync_link::identity::PRIVATE_KEY_TAG,
            });
            emit(|w| writeln!(w, "{doc:#}"))
        } else {
            emit(|w| {
                for (id, pk) in &roster.robots {
                    writeln!(
                        w,
                        "wrote {dir}/{id}.key (mode 0600, private: copy it to robot {id} only) and {dir}/{id}.pub ({pk})"
                    )?;
                }
                if let Some(f) = fleet {
                    writeln!(
                        w,
                        "wrote {} (fleet {f}): give it to every robot; it says who is who",
                        roster_path.display()
                    )?;
                    writeln!(
                        w,
                        "  run e.g. `robosync leader --set 'link.cipher=\"session\"' --fleet {f} --roster {} --identity {dir}/<id>.key`",
                        roster_path.display()
                    )?;
                } else {
                    writeln!(
                        w,
                        "  add `{} = \"<the key in {dir}/{}.pub>\"` under [robots] in the fleet's roster",
                        ids[0], ids[0]
                    )?;
                }
                Ok(())
            })
        }
    })
}
