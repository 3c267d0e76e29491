//! Robot identities (static X25519 key pairs) and the fleet roster.
//!
//! Every robot has its own static key pair. `robosync keygen --node ID --out DIR` writes
//!
//! ```text
//! DIR/ID.key   robosync-x25519-private-v1 <64 hex digits>   mode 0600, never overwritten
//! DIR/ID.pub   robosync-x25519-public-v1 <64 hex digits>
//! ```
//!
//! and the roster — one TOML file, shared by the whole fleet and referenced from the
//! scenario (`[security] roster = "…"`) — names the fleet and each robot's public key:
//!
//! ```toml
//! fleet = "paper"
//! [robots]
//! leader = "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a"
//! follower = "de9edb7d7b7dc1b4d35b61c2ece435373f8343c85b78674dadfc7e146f882b4f"
//! ```
//!
//! Who may send its state to whom is the scenario's coupling graph; the roster only says who
//! is who. Files are opened the way OpenSSH's StrictModes checks them: without following a
//! symbolic link and without blocking on a FIFO (`O_NOFOLLOW | O_NONBLOCK`), then refused
//! unless they are regular files owned by the user running robosync (or root), not writable
//! by group or others, and — private keys — not readable by them either. A roster holds only
//! public keys, so group or others may read it; they may not change it, since whoever edits
//! the roster decides who the leader is.
//!
//! The file alone is not enough: whoever can write to a directory on its path can put
//! another file in its place. So, as OpenSSH's StrictModes does, every directory from the
//! file's up to `/` (symbolic links resolved) must be owned by the user or root and not
//! writable by group or others — except a root-owned directory with the sticky bit (`/tmp`),
//! where nobody can rename or remove another user's files. A refusal names the directory and
//! the fix (`chmod go-w DIR`).
//!
//! # Low-order keys
//!
//! Curve25519 has a handful of points of small order (the all-zero key among them, each with
//! a second, non-canonical encoding). X25519 with one of them gives a shared secret that does
//! not depend on the other side's private key, so such a "public key" is nobody's identity:
//! the roster, a public key file and the handshake's ephemerals refuse them
//! ([`PublicKey::is_low_order`]).

use std::collections::BTreeMap;
use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use zeroize::{Zeroize, ZeroizeOnDrop};

/// First word of a private key file.
pub const PRIVATE_KEY_TAG: &str = "robosync-x25519-private-v1";
/// First word of a public key file.
pub const PUBLIC_KEY_TAG: &str = "robosync-x25519-public-v1";
/// Longest key or roster file read (a roster of ~1000 robots fits).
pub const MAX_FILE_LEN: u64 = 128 * 1024;

/// An X25519 public key: who a robot is.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PublicKey(pub [u8; 32]);

impl PublicKey {
    /// Lower-case hex, 64 digits.
    pub fn to_hex(&self) -> String {
        hex(&self.0)
    }

    /// Parses 64 hex digits.
    pub fn from_hex(s: &str) -> Option<Self> {
        unhex32(s).map(PublicKey)
    }

    /// True for a point of small order on Curve25519 or its twist, in any of its encodings
    /// (the all-zero key, u = 1, u = p − 1, the two points of order 8, and the same plus 2²⁵⁵
    /// or p): eight times it is the identity, so X25519 with it yields a secret an attacker
    /// knows. libsodium's `has_small_order` lists the same keys.
    pub fn is_low_order(&self) -> bool {
        let eight = [true, false, false, false];
        curve25519_dalek::MontgomeryPoint(self.0)
            .mul_bits_be(eight.into_iter())
            .to_bytes()
            == [0u8; 32]
    }
}

impl fmt::Debug for PublicKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "PublicKey({})", self.to_hex())
    }
}

impl fmt::Display for PublicKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_hex())
    }
}

/// A robot's static X25519 key pair. The private half is wiped on drop and never printed.
#[derive(Clone, Zeroize, ZeroizeOnDrop)]
pub struct StaticKeypair {
    private: [u8; 32],
    #[zeroize(skip)]
    public: PublicKey,
}

impl StaticKeypair {
    /// A fresh key pair from the operating system's random source.
    pub fn generate() -> Result<Self, IdentityError> {
        let mut private = [0u8; 32];
        getrandom::fill(&mut private).map_err(|e| IdentityError::Random(e.to_string()))?;
        let kp = Self::from_private(private);
        private.zeroize();
        Ok(kp)
    }

    /// The key pair of a private key (X25519: public = clamp(private) · basepoint).
    pub fn from_private(private: [u8; 32]) -> Self {
        let public = curve25519_dalek::MontgomeryPoint::mul_base_clamped(private).to_bytes();
        Self {
            private,
            public: PublicKey(public),
        }
    }

    /// The public half.
    pub fn public(&self) -> PublicKey {
        self.public
    }

    /// The private half (for the Noise handshake).
    pub fn private_bytes(&self) -> &[u8; 32] {
        &self.private
    }
}

impl fmt::Debug for StaticKeypair {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "StaticKeypair(public {}, private <redacted>)",
            self.public
        )
    }
}

/// The fleet: its name and every robot's public key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Roster {
    /// Fleet name (the second chunk of every key expression, part of every key derivation).
    pub fleet: String,
    /// Public key of each robot id.
    pub robots: BTreeMap<String, PublicKey>,
}

#[derive(serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
struct RosterFile {
    fleet: String,
    robots: BTreeMap<String, String>,
}

impl Roster {
    /// The public key of robot `id` (never a low-order one).
    pub fn key_of(&self, id: &str) -> Result<PublicKey, IdentityError> {
        let key = self
            .robots
            .get(id)
            .copied()
            .ok_or_else(|| IdentityError::NotInRoster {
                id: id.into(),
                known: self.robots.keys().cloned().collect::<Vec<_>>().join(", "),
            })?;
        if key.is_low_order() {
            return Err(IdentityError::LowOrderKey { id: id.into(), key });
        }
        Ok(key)
    }

    /// The roster as TOML (the layout in the [module docs](self)).
    pub fn to_toml(&self) -> String {
        let mut s = format!(
            "# robosync roster: the fleet and every robot's X25519 public key\nfleet = {:?}\n\n[robots]\n",
            self.fleet
        );
        for (id, key) in &self.robots {
            s.push_str(&format!("{id:?} = \"{key}\"\n"));
        }
        s
    }

    /// Parses roster TOML; `path` only names the file in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, IdentityError> {
        let bad = |reason: String| IdentityError::BadRoster {
            path: path.to_owned(),
            reason,
        };
        let file: RosterFile = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        if file.fleet.is_empty() {
            return Err(bad(
                "`fleet` is empty; name the fleet, e.g. fleet = \"paper\"".into(),
            ));
        }
        let mut robots = BTreeMap::new();
        let mut seen = BTreeMap::new();
        for (id, hex) in file.robots {
            let key = PublicKey::from_hex(&hex).ok_or_else(|| {
                bad(format!(
                    "`robots.{id}` = {hex:?} is not 64 hex digits; copy the key from {id}.pub (written by `robosync keygen --node {id}`)"
                ))
            })?;
            if key.is_low_order() {
                return Err(bad(format!(
                    "`robots.{id}` = {hex:?} is a low-order point of Curve25519, not a robot's key (with it every shared secret is known to an attacker); run `robosync keygen --node {id}` and copy {id}.pub here"
                )));
            }
            if let Some(other) = seen.insert(key, id.clone()) {
                return Err(bad(format!(
                    "`robots.{id}` and `robots.{other}` have the same public key; every robot needs its own (`robosync keygen --node {id}`)"
                )));
            }
            robots.insert(id, key);
        }
        if robots.is_empty() {
            return Err(bad("`[robots]` lists no robot".into()));
        }
        Ok(Self {
            fleet: file.fleet,
            robots,
        })
    }
}

/// Why an identity or roster file could not be written or used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IdentityError {
    /// The operating system's random source failed.
    #[error("could not draw a random key from the operating system: {0}")]
    Random(String),
    /// A key is never overwritten.
    #[error("{p} already exists; remove it first or choose another directory (a key is never overwritten)", p = .path.display())]
    AlreadyExists {
        /// The path.
        path: PathBuf,
    },
    /// The path is a symbolic link.
    #[error("{p} is a symbolic link; give the path of the file itself (links are not followed, so nobody can point robosync at another file)", p = .path.display())]
    Symlink {
        /// The path.
        path: PathBuf,
    },
    /// Not a regular file (a FIFO, a directory, a device …).
    #[error("{p} is not a regular file ({kind}); give the path of a file written by `robosync keygen`", p = .path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// Owned by another user.
    #[error("{p} is owned by uid {owner}, not by you (uid {me}) or root; run `chown {me} {p}` if it is yours", p = .path.display())]
    WrongOwner {
        /// The path.
        path: PathBuf,
        /// The file's owner.
        owner: u32,
        /// The user running robosync.
        me: u32,
    },
    /// Group or others may read (private key) or write (any file).
    #[error("{p} has mode {mode:04o}: {what}; run `chmod {fix:o} {p}`", p = .path.display())]
    TooPermissive {
        /// The path.
        path: PathBuf,
        /// The permission bits found.
        mode: u32,
        /// Who may do what.
        what: &'static str,
        /// The mode to set.
        fix: u32,
    },
    /// Larger than any key or roster.
    #[error("{p} is {len} bytes, more than the {MAX_FILE_LEN} of any key or roster file; is this the right file?", p = .path.display())]
    TooLarge {
        /// The path.
        path: PathBuf,
        /// Its length.
        len: u64,
    },
    /// A key file's content is wrong.
    #[error("{p}: {reason}; expected one line `{tag} <64 hex digits>` as written by `robosync keygen --node ID`", p = .path.display())]
    BadKeyFile {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        reason: String,
        /// The tag expected.
        tag: &'static str,
    },
    /// The roster's content is wrong.
    #[error("roster {p}: {reason}", p = .path.display())]
    BadRoster {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A robot the roster does not name.
    #[error("robot {id:?} is not in the roster (it lists {known}); add `{id} = \"<its public key>\"` under [robots]")]
    NotInRoster {
        /// The robot id.
        id: String,
        /// The ids the roster has.
        known: String,
    },
    /// A roster entry is a low-order point of Curve25519 (see the [module docs](self)).
    #[error("the roster's key for robot {id:?} ({key}) is a low-order point of Curve25519, not a robot's key; run `robosync keygen --node {id}` and put its {id}.pub in the roster")]
    LowOrderKey {
        /// The robot id.
        id: String,
        /// The key found.
        key: PublicKey,
    },
    /// A directory on the path of a key or roster file lets others swap the file.
    #[error("{p}: the directory {d} {reason}, so someone else could put another file in its place; run `{fix}`", p = .path.display(), d = .dir.display())]
    UnsafeDirectory {
        /// The file.
        path: PathBuf,
        /// The directory.
        dir: PathBuf,
        /// What is wrong with it.
        reason: String,
        /// The command that fixes it.
        fix: String,
    },
    /// The private key does not belong to the roster's entry.
    #[error("the private key {p} is not robot {id:?}'s: its public key is {found}, the roster says {expected}; use {id}.key, or update the roster", p = .path.display())]
    KeyMismatch {
        /// The private key file.
        path: PathBuf,
        /// The robot id.
        id: String,
        /// Public key of the file.
        found: PublicKey,
        /// Public key in the roster.
        expected: PublicKey,
    },
    /// Reading or writing failed.
    #[error("{p}: {source}", p = .path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> IdentityError + '_ {
    move |source| {
        if source.raw_os_error() == Some(rustix::io::Errno::LOOP.raw_os_error()) {
            IdentityError::Symlink {
                path: path.to_owned(),
            }
        } else {
            IdentityError::Io {
                path: path.to_owned(),
                source,
            }
        }
    }
}

/// What is wrong with a directory on a key file's path, as `(reason, fix)`: owned by
/// `owner` with permission bits `mode`, looked at by user `me` (see the [module docs](self)).
pub fn directory_verdict(
    dir: &Path,
    owner: u32,
    mode: u32,
    me: u32,
) -> Result<(), (String, String)> {
    let d = dir.display();
    if owner != me && owner != 0 {
        return Err((
            format!("is owned by uid {owner}, not by you (uid {me}) or root"),
            format!("chown {me} {d}"),
        ));
    }
    let sticky_root = owner == 0 && mode & 0o1000 != 0;
    if mode & 0o022 != 0 && !sticky_root {
        return Err((
            format!(
                "has mode {:04o}: group or others can write to it",
                mode & 0o7777
            ),
            format!("chmod go-w {d}"),
        ));
    }
    Ok(())
}

/// Checks every directory from `path`'s up to `/`, symbolic links resolved, with
/// [`directory_verdict`].
pub fn check_directories(path: &Path) -> Result<(), IdentityError> {
    use std::os::unix::fs::MetadataExt;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let real = std::fs::canonicalize(parent).map_err(io_err(parent))?;
    let me = rustix::process::geteuid().as_raw();
    for dir in real.ancestors() {
        let meta = std::fs::metadata(dir).map_err(io_err(dir))?;
        directory_verdict(dir, meta.uid(), meta.mode(), me).map_err(|(reason, fix)| {
            IdentityError::UnsafeDirectory {
                path: path.to_owned(),
                dir: dir.to_owned(),
                reason,
                fix,
            }
        })?;
    }
    Ok(())
}

/// Reads a file with the checks of the [module docs](self) (the file, then every directory
/// above it); `private` also refuses group and other read access.
pub fn read_checked(path: &Path, private: bool) -> Result<String, IdentityError> {
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    let flags = rustix::fs::OFlags::NOFOLLOW | rustix::fs::OFlags::NONBLOCK;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(flags.bits() as i32)
        .open(path)
        .map_err(io_err(path))?;
    let meta = file.metadata().map_err(io_err(path))?;
    let ft = meta.file_type();
    if !ft.is_file() {
        use std::os::unix::fs::FileTypeExt;
        let kind = if ft.is_dir() {
            "a directory"
        } else if ft.is_fifo() {
            "a FIFO"
        } else if ft.is_socket() {
            "a socket"
        } else if ft.is_block_device() || ft.is_char_device() {
            "a device"
        } else {
            "not a regular file"
        };
        return Err(IdentityError::NotAFile {
            path: path.to_owned(),
            kind,
        });
    }
    let me = rustix::process::geteuid().as_raw();
    if meta.uid() != me && meta.uid() != 0 {
        return Err(IdentityError::WrongOwner {
            path: path.to_owned(),
            owner: meta.uid(),
            me,
        });
    }
    let mode = meta.mode() & 0o7777;
    if private && mode & 0o077 != 0 {
        return Err(IdentityError::TooPermissive {
            path: path.to_owned(),
            mode,
            what: "group or others can access this private key",
            fix: 0o600,
        });
    }
    if mode & 0o022 != 0 {
        return Err(IdentityError::TooPermissive {
            path: path.to_owned(),
            mode,
            what: "group or others can change it",
            fix: mode & !0o022,
        });
    }
    if meta.len() > MAX_FILE_LEN {
        return Err(IdentityError::TooLarge {
            path: path.to_owned(),
            len: meta.len(),
        });
    }
    check_directories(path)?;
    let mut buf = Vec::with_capacity(meta.len() as usize);
    file.take(MAX_FILE_LEN + 1)
        .read_to_end(&mut buf)
        .map_err(io_err(path))?;
    match String::from_utf8(buf) {
        Ok(s) => Ok(s),
        Err(e) => {
            let mut b = e.into_bytes();
            b.zeroize();
            Err(IdentityError::BadRoster {
                path: path.to_owned(),
                reason: "not UTF-8 text".into(),
            })
        }
    }
}

fn write_new(path: &Path, text: &str, mode: u32) -> Result<(), IdentityError> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                IdentityError::AlreadyExists {
                    path: path.to_owned(),
                }
            } else {
                io_err(path)(e)
            }
        })?;
    file.set_permissions(std::fs::Permissions::from_mode(mode))
        .map_err(io_err(path))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .map_err(io_err(path))
}

/// Paths of robot `id`'s key files in `dir`: `(ID.key, ID.pub)`.
pub fn identity_paths(dir: &Path, id: &str) -> (PathBuf, PathBuf) {
    (dir.join(format!("{id}.key")), dir.join(format!("{id}.pub")))
}

/// Writes a new key pair for robot `id` into `dir` (created if missing): `ID.key` (0600) and
/// `ID.pub` (0644). Refuses to overwrite either.
pub fn generate_identity(dir: &Path, id: &str) -> Result<StaticKeypair, IdentityError> {
    use std::os::unix::fs::DirBuilderExt;
    // 0755 whatever the umask allows more of: the directory check refuses a writable one.
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o755)
        .create(dir)
        .map_err(io_err(dir))?;
    let (private_path, public_path) = identity_paths(dir, id);
    for p in [&private_path, &public_path] {
        if p.symlink_metadata().is_ok() {
            return Err(IdentityError::AlreadyExists { path: p.clone() });
        }
    }
    let kp = StaticKeypair::generate()?;
    let mut text = format!("{PRIVATE_KEY_TAG} {}\n", hex(kp.private_bytes()));
    let written = write_new(&private_path, &text, 0o600);
    text.zeroize();
    written?;
    write_new(
        &public_path,
        &format!("{PUBLIC_KEY_TAG} {}\n", kp.public()),
        0o644,
    )?;
    Ok(kp)
}

fn parse_line<'a>(text: &'a str, tag: &'static str, path: &Path) -> Result<&'a str, IdentityError> {
    let bad = |reason: &str| IdentityError::BadKeyFile {
        path: path.to_owned(),
        reason: reason.into(),
        tag,
    };
    let line = text.trim_end_matches(['\n', '\r']);
    if line.contains('\n') {
        return Err(bad("more than one line"));
    }
    line.strip_prefix(tag)
        .and_then(|r| r.strip_prefix(' '))
        .ok_or_else(|| bad("wrong first word"))
}

/// Reads a private key file (checked as in the [module docs](self)).
pub fn load_identity(path: &Path) -> Result<StaticKeypair, IdentityError> {
    let mut text = read_checked(path, true)?;
    let result = parse_line(&text, PRIVATE_KEY_TAG, path).and_then(|h| {
        unhex32(h).ok_or_else(|| IdentityError::BadKeyFile {
            path: path.to_owned(),
            reason: "the key is not 64 hex digits".into(),
            tag: PRIVATE_KEY_TAG,
        })
    });
    text.zeroize();
    let mut private = result?;
    let kp = StaticKeypair::from_private(private);
    private.zeroize();
    Ok(kp)
}

/// Reads a public key file.
pub fn load_public_key(path: &Path) -> Result<PublicKey, IdentityError> {
    let text = read_checked(path, false)?;
    let h = parse_line(&text, PUBLIC_KEY_TAG, path)?;
    let bad = |reason: &str| IdentityError::BadKeyFile {
        path: path.to_owned(),
        reason: reason.into(),
        tag: PUBLIC_KEY_TAG,
    };
    let key = PublicKey::from_hex(h).ok_or_else(|| bad("the key is not 64 hex digits"))?;
    if key.is_low_order() {
        return Err(bad(
            "the key is a low-order point of Curve25519, nobody's public key; write a new one with `robosync keygen --node ID`",
        ));
    }
    Ok(key)
}

/// Reads a roster (checked as in the [module docs](self)).
pub fn load_roster(path: &Path) -> Result<Roster, IdentityError> {
    let text = read_checked(path, false)?;
    Roster::from_toml(&text, path)
}

/// Writes a roster to a new file (0644). Refuses to overwrite.
pub fn write_roster(path: &Path, roster: &Roster) -> Result<(), IdentityError> {
    write_new(path, &roster.to_toml(), 0o644)
}

/// Loads robot `id`'s private key and checks it against the roster.
pub fn load_identity_for(
    path: &Path,
    roster: &Roster,
    id: &str,
) -> Result<StaticKeypair, IdentityError> {
    let expected = roster.key_of(id)?;
    let kp = load_identity(path)?;
    if kp.public() != expected {
        return Err(IdentityError::KeyMismatch {
            path: path.to_owned(),
            id: id.into(),
            found: kp.public(),
            expected,
        });
    }
    Ok(kp)
}

const HEX: &[u8; 16] = b"0123456789abcdef";

fn hex(b: &[u8]) -> String {
    let mut s = String::with_capacity(2 * b.len());
    for x in b {
        s.push(char::from(HEX[usize::from(x >> 4)]));
        s.push(char::from(HEX[usize::from(x & 0xf)]));
    }
    s
}

fn unhex32(s: &str) -> Option<[u8; 32]> {
    let b = s.as_bytes();
    if b.len() != 64 {
        return None;
    }
    let val = |c: u8| match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    };
    let mut out = [0u8; 32];
    for (slot, pair) in out.iter_mut().zip(b.chunks_exact(2)) {
        *slot = (val(pair[0])? << 4) | val(pair[1])?;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// RFC 7748 §6.1: Alice's private and public key.
    #[test]
    fn x25519_public_key_rfc7748() {
        let private =
            unhex32("77076d0a7318a57d3c16c17251b26645df4c2f87ebc0992ab177fba51db92c2a").unwrap();
        let kp = StaticKeypair::from_private(private);
        assert_eq!(
            kp.public().to_hex(),
            "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a"
        );
        assert!(!format!("{kp:?}").contains("77076d0a"));
    }

    #[test]
    fn keygen_load_roster_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let a = generate_identity(dir.path(), "leader").unwrap();
        let b = generate_identity(dir.path(), "f1").unwrap();
        let (kp, pubp) = identity_paths(dir.path(), "leader");
        assert_eq!(
            std::fs::metadata(&kp).unwrap().permissions().mode() & 0o777,
            0o600
        );
        assert_eq!(load_public_key(&pubp).unwrap(), a.public());
        assert!(matches!(
            generate_identity(dir.path(), "leader").unwrap_err(),
            IdentityError::AlreadyExists { .. }
        ));
        let roster = Roster {
            fleet: "paper".into(),
            robots: [
                ("leader".to_string(), a.public()),
                ("f1".to_string(), b.public()),
            ]
            .into(),
        };
        let rp = dir.path().join("roster.toml");
        write_roster(&rp, &roster).unwrap();
        let back = load_roster(&rp).unwrap();
        assert_eq!(back, roster);
        assert_eq!(
            load_identity_for(&kp, &back, "leader").unwrap().public(),
            a.public()
        );
        let e = load_identity_for(&kp, &back, "f1").unwrap_err();
        assert!(matches!(e, IdentityError::KeyMismatch { .. }), "{e}");
        let e = load_identity_for(&kp, &back, "f9").unwrap_err();
        assert!(e.to_string().contains("add `f9 = "), "{e}");
    }

    #[test]
    fn unsafe_files_refused_with_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        generate_identity(dir.path(), "r").unwrap();
        let (kp, pubp) = identity_paths(dir.path(), "r");
        // Private key readable by others.
        std::fs::set_permissions(&kp, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = load_identity(&kp).unwrap_err();
        assert!(e.to_string().contains("chmod 600"), "{e}");
        std::fs::set_permissions(&kp, std::fs::Permissions::from_mode(0o600)).unwrap();
        // World-writable public key.
        std::fs::set_permissions(&pubp, std::fs::Permissions::from_mode(0o666)).unwrap();
        let e = load_public_key(&pubp).unwrap_err();
        assert!(e.to_string().contains("chmod 644"), "{e}");
        // A symlink, even to the right file.
        let link = dir.path().join("link.key");
        std::os::unix::fs::symlink(&kp, &link).unwrap();
        assert!(matches!(
            load_identity(&link).unwrap_err(),
            IdentityError::Symlink { .. }
        ));
        // A FIFO: refused without blocking.
        let fifo = dir.path().join("fifo.key");
        rustix::fs::mknodat(
            rustix::fs::CWD,
            &fifo,
            rustix::fs::FileType::Fifo,
            rustix::fs::Mode::from_raw_mode(0o600),
            0,
        )
        .unwrap();
        assert!(matches!(
            load_identity(&fifo).unwrap_err(),
            IdentityError::NotAFile { kind: "a FIFO", .. }
        ));
        // Missing.
        assert!(matches!(
            load_roster(&dir.path().join("none.toml")).unwrap_err(),
            IdentityError::Io { .. }
        ));
        // A directory.
        assert!(matches!(
            load_roster(dir.path()).unwrap_err(),
            IdentityError::NotAFile { .. } | IdentityError::Io { .. }
        ));
    }

    #[test]
    fn roster_errors_name_the_field() {
        let p = Path::new("roster.toml");
        for (text, needle) in [
            (
                "fleet = \"x\"\n[robots]\nleader = \"zz\"\n",
                "robots.leader",
            ),
            ("fleet = \"\"\n[robots]\n", "fleet"),
            ("fleet = \"x\"\nrobot = 1\n", "unknown field"),
            ("fleet = \"x\"\n[robots]\n", "lists no robot"),
        ] {
            let e = Roster::from_toml(text, p).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
        let k = "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a";
        let dup = format!("fleet = \"x\"\n[robots]\na = \"{k}\"\nb = \"{k}\"\n");
        assert!(Roster::from_toml(&dup, p)
            .unwrap_err()
            .to_string()
            .contains("same public key"));
    }
}
