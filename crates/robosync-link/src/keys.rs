//! Pre-shared secrets, per-link key derivation and key files.
//!
//! Every node of a deployment shares one 32-byte secret ([`PresharedKey`]). The key of one
//! direction of one link in one epoch is derived from it with HKDF-SHA256 (RFC 5869):
//!
//! ```text
//! salt = "robosync-link/v1"
//! ikm  = pre-shared secret (32 bytes)
//! info = "robosync-link/v1 chacha20poly1305" || sender u32 LE || receiver u32 LE || epoch u32 LE
//! key  = HKDF-Expand(HKDF-Extract(salt, ikm), info, 32)
//! ```
//!
//! so two directions of a link, two links and two epochs never share a key (and so never share
//! a nonce under one key).
//!
//! A key file is one line of text, `robosync-psk-v1 <64 hex digits>\n`, created with mode 0600
//! on unix. [`load_key_file`] refuses files that group or others may read or write.

use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use hkdf::Hkdf;
use sha2::Sha256;
use zeroize::{Zeroize, ZeroizeOnDrop};

use crate::frame::{KeyEpoch, NodeId};

/// Length of the pre-shared secret and of every derived key, in bytes.
pub const KEY_LEN: usize = 32;
/// HKDF salt (domain separation from any other use of the secret).
pub const HKDF_SALT: &[u8] = b"robosync-link/v1";
/// Fixed prefix of the HKDF info string; sender, receiver and epoch follow it.
pub const HKDF_INFO_PREFIX: &[u8] = b"robosync-link/v1 chacha20poly1305";
/// First word of a key file line.
pub const KEY_FILE_TAG: &str = "robosync-psk-v1";
/// Key files longer than this are refused without being read further.
pub const MAX_KEY_FILE_LEN: u64 = 1024;

/// The deployment's 32-byte pre-shared secret. Wiped on drop; `Debug` does not print it.
#[derive(Clone, Zeroize, ZeroizeOnDrop)]
pub struct PresharedKey([u8; KEY_LEN]);

impl PresharedKey {
    /// Wraps raw secret bytes.
    pub fn from_bytes(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// A fresh secret from the operating system's random source.
    pub fn generate() -> Result<Self, KeyFileError> {
        let mut b = [0u8; KEY_LEN];
        getrandom::fill(&mut b).map_err(|e| KeyFileError::Random {
            reason: e.to_string(),
        })?;
        Ok(Self(b))
    }

    /// The secret bytes.
    pub fn as_bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// The key of the direction `sender → receiver` in `epoch` (see the [module docs](self)).
    pub fn derive_link_key(&self, sender: NodeId, receiver: NodeId, epoch: KeyEpoch) -> LinkKey {
        let hk = Hkdf::<Sha256>::new(Some(HKDF_SALT), &self.0);
        let mut info = [0u8; HKDF_INFO_PREFIX.len() + 12];
        let (prefix, ids) = info.split_at_mut(HKDF_INFO_PREFIX.len());
        prefix.copy_from_slice(HKDF_INFO_PREFIX);
        ids[0..4].copy_from_slice(&sender.0.to_le_bytes());
        ids[4..8].copy_from_slice(&receiver.0.to_le_bytes());
        ids[8..12].copy_from_slice(&epoch.0.to_le_bytes());
        let mut okm = [0u8; KEY_LEN];
        // 32 bytes is far below HKDF-SHA256's 255 × 32 output limit: expand cannot fail.
        if hk.expand(&info, &mut okm).is_err() {
            unreachable!("HKDF-SHA256 expand of 32 bytes")
        }
        LinkKey(okm)
    }
}

impl fmt::Debug for PresharedKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("PresharedKey(<redacted>)")
    }
}

/// A derived ChaCha20-Poly1305 key of one link direction and epoch. Wiped on drop.
#[derive(Clone, Zeroize, ZeroizeOnDrop)]
pub struct LinkKey(pub(crate) [u8; KEY_LEN]);

impl LinkKey {
    /// Wraps raw key bytes (test vectors, external key management).
    pub fn from_bytes(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// The key bytes.
    pub fn as_bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }
}

impl fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("LinkKey(<redacted>)")
    }
}

/// Why a key file could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KeyFileError {
    /// The operating system's random source failed.
    #[error("could not draw a random key from the operating system: {reason}")]
    Random {
        /// The error reported.
        reason: String,
    },
    /// `generate_key_file` never overwrites a key.
    #[error("key file {p} already exists; remove it first or choose another path (a key is never overwritten)", p = .path.display())]
    AlreadyExists {
        /// The path given.
        path: PathBuf,
    },
    /// Group or others may access the file.
    #[error("key file {p} has mode {mode:04o}, so group or others can access it; run `chmod 600 {p}`", p = .path.display())]
    TooPermissive {
        /// The path given.
        path: PathBuf,
        /// The permission bits found.
        mode: u32,
    },
    /// The path is a directory, socket, ….
    #[error("key file {p} is not a regular file; give the path of a file written by `robosync keygen`", p = .path.display())]
    NotAFile {
        /// The path given.
        path: PathBuf,
    },
    /// Longer than any key file.
    #[error("key file {p} is {len} bytes, a key file is at most {MAX_KEY_FILE_LEN}; is this the right file?", p = .path.display())]
    TooLarge {
        /// The path given.
        path: PathBuf,
        /// Its length in bytes.
        len: u64,
    },
    /// Content is not `robosync-psk-v1 <64 hex digits>`.
    #[error("key file {p}: {reason}; expected one line `{KEY_FILE_TAG} <64 hex digits>` as written by `robosync keygen`", p = .path.display())]
    BadFormat {
        /// The path given.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Reading or writing failed.
    #[error("key file {p}: {source}", p = .path.display())]
    Io {
        /// The path given.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> KeyFileError + '_ {
    move |source| KeyFileError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Encodes `key` as the text of a key file.
pub fn key_file_text(key: &PresharedKey) -> String {
    let mut s = String::with_capacity(KEY_FILE_TAG.len() + 2 + 2 * KEY_LEN);
    s.push_str(KEY_FILE_TAG);
    s.push(' ');
    for b in key.as_bytes() {
        s.push(char::from(HEX[usize::from(b >> 4)]));
        s.push(char::from(HEX[usize::from(b & 0xf)]));
    }
    s.push('\n');
    s
}

const HEX: &[u8; 16] = b"0123456789abcdef";

fn hex_val(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Parses the text of a key file (see [`key_file_text`]); `path` only names the file in errors.
pub fn parse_key_file_text(text: &str, path: &Path) -> Result<PresharedKey, KeyFileError> {
    let bad = |reason: String| KeyFileError::BadFormat {
        path: path.to_owned(),
        reason,
    };
    let line = text.trim_end_matches(['\n', '\r']);
    if line.contains('\n') {
        return Err(bad("more than one line".into()));
    }
    let Some(hex) = line
        .strip_prefix(KEY_FILE_TAG)
        .and_then(|r| r.strip_prefix(' '))
    else {
        return Err(bad(format!("does not start with `{KEY_FILE_TAG} `")));
    };
    if hex.len() != 2 * KEY_LEN {
        return Err(bad(format!(
            "key has {} characters, expected {}",
            hex.len(),
            2 * KEY_LEN
        )));
    }
    let mut out = [0u8; KEY_LEN];
    for (slot, pair) in out.iter_mut().zip(hex.as_bytes().chunks_exact(2)) {
        match (hex_val(pair[0]), hex_val(pair[1])) {
            (Some(h), Some(l)) => *slot = (h << 4) | l,
            _ => {
                return Err(bad(
                    "key contains a character that is not a hex digit".into()
                ))
            }
        }
    }
    let key = PresharedKey(out);
    out.zeroize();
    Ok(key)
}

/// Writes a new random key to `path`, readable and writable by its owner only (0600 on unix),
/// and returns it. Refuses to overwrite an existing file.
pub fn generate_key_file(path: &Path) -> Result<PresharedKey, KeyFileError> {
    let key = PresharedKey::generate()?;
    write_key_file(path, &key)?;
    Ok(key)
}

/// Writes `key` to a new file at `path` with owner-only permissions. Refuses to overwrite.
pub fn write_key_file(path: &Path, key: &PresharedKey) -> Result<(), KeyFileError> {
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let mut file = opts.open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            KeyFileError::AlreadyExists {
                path: path.to_owned(),
            }
        } else {
            io_err(path)(e)
        }
    })?;
    // The umask can only remove bits from 0600; set them explicitly all the same.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        file.set_permissions(std::fs::Permissions::from_mode(0o600))
            .map_err(io_err(path))?;
    }
    let mut text = key_file_text(key);
    let written = file
        .write_all(text.as_bytes())
        .and_then(|()| file.sync_all());
    text.zeroize();
    written.map_err(io_err(path))
}

/// Reads a key file written by [`generate_key_file`]. On unix, refuses a file whose mode
/// gives group or others any access, with a message that says `chmod 600 <path>`.
pub fn load_key_file(path: &Path) -> Result<PresharedKey, KeyFileError> {
    let file = std::fs::File::open(path).map_err(io_err(path))?;
    let meta = file.metadata().map_err(io_err(path))?;
    if !meta.is_file() {
        return Err(KeyFileError::NotAFile {
            path: path.to_owned(),
        });
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(KeyFileError::TooPermissive {
                path: path.to_owned(),
                mode,
            });
        }
    }
    if meta.len() > MAX_KEY_FILE_LEN {
        return Err(KeyFileError::TooLarge {
            path: path.to_owned(),
            len: meta.len(),
        });
    }
    let mut buf = Vec::with_capacity(256);
    file.take(MAX_KEY_FILE_LEN + 1)
        .read_to_end(&mut buf)
        .map_err(io_err(path))?;
    let result = match std::str::from_utf8(&buf) {
        Ok(text) => parse_key_file_text(text, path),
        Err(_) => Err(KeyFileError::BadFormat {
            path: path.to_owned(),
            reason: "not UTF-8 text".into(),
        }),
    };
    buf.zeroize();
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent computation of the key schedule (Python `hmac`/`hashlib`, RFC 5869 by hand):
    /// psk = 00 01 .. 1f, sender 1, receiver 2, epoch 3.
    #[test]
    fn hkdf_golden_vector() {
        let psk = PresharedKey::from_bytes(core::array::from_fn(|i| i as u8));
        let k = psk.derive_link_key(NodeId(1), NodeId(2), KeyEpoch(3));
        let hex: String = k.as_bytes().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "a0e1d72d88a68ab5f9faf8b12a2ae56307863fdbcfa28a61ac2a098dbabb13f2"
        );
    }

    #[test]
    fn keys_differ_by_direction_link_and_epoch() {
        let psk = PresharedKey::from_bytes([7; KEY_LEN]);
        let base = psk.derive_link_key(NodeId(1), NodeId(2), KeyEpoch(0));
        for other in [
            psk.derive_link_key(NodeId(2), NodeId(1), KeyEpoch(0)),
            psk.derive_link_key(NodeId(1), NodeId(3), KeyEpoch(0)),
            psk.derive_link_key(NodeId(1), NodeId(2), KeyEpoch(1)),
        ] {
            assert_ne!(base.as_bytes(), other.as_bytes());
        }
    }

    #[test]
    fn debug_does_not_print_secrets() {
        let psk = PresharedKey::from_bytes([0xab; KEY_LEN]);
        assert_eq!(format!("{psk:?}"), "PresharedKey(<redacted>)");
        let k = psk.derive_link_key(NodeId(0), NodeId(1), KeyEpoch(0));
        assert!(!format!("{k:?}").contains("ab"));
    }

    #[test]
    fn text_round_trip_and_format_errors() {
        let psk = PresharedKey::from_bytes(core::array::from_fn(|i| (i * 9) as u8));
        let text = key_file_text(&psk);
        assert!(text.starts_with("robosync-psk-v1 0009121b"));
        let p = Path::new("k");
        let back = parse_key_file_text(&text, p).unwrap();
        assert_eq!(back.as_bytes(), psk.as_bytes());
        for bad in [
            "",
            "robosync-psk-v1",
            "robosync-psk-v2 00",
            &text[..text.len() - 2],
            &text.replace('0', "g"),
            &format!("{text}{text}"),
        ] {
            let e = parse_key_file_text(bad, p).unwrap_err();
            assert!(matches!(e, KeyFileError::BadFormat { .. }), "{bad:?}: {e}");
        }
    }

    #[test]
    fn generate_then_load() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("link.key");
        let k = generate_key_file(&path).unwrap();
        let back = load_key_file(&path).unwrap();
        assert_eq!(k.as_bytes(), back.as_bytes());
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600);
        }
        let again = generate_key_file(&path).unwrap_err();
        assert!(matches!(again, KeyFileError::AlreadyExists { .. }));
        // The key was not replaced.
        assert_eq!(load_key_file(&path).unwrap().as_bytes(), k.as_bytes());
    }

    #[test]
    fn two_generated_keys_differ() {
        let a = PresharedKey::generate().unwrap();
        let b = PresharedKey::generate().unwrap();
        assert_ne!(a.as_bytes(), b.as_bytes());
    }

    #[cfg(unix)]
    #[test]
    fn group_or_other_access_refused_with_chmod_hint() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("open.key");
        generate_key_file(&path).unwrap();
        for mode in [0o644, 0o640, 0o604, 0o620, 0o602, 0o660] {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
            let e = load_key_file(&path).unwrap_err();
            let msg = e.to_string();
            assert!(matches!(e, KeyFileError::TooPermissive { .. }), "{mode:o}");
            assert!(
                msg.contains(&format!("chmod 600 {}", path.display())),
                "{msg}"
            );
            assert!(msg.contains(&format!("{mode:04o}")), "{msg}");
        }
        for mode in [0o600, 0o400] {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
            assert!(load_key_file(&path).is_ok(), "{mode:o}");
        }
    }

    #[test]
    fn not_a_file_too_large_and_missing() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            load_key_file(dir.path()).unwrap_err(),
            KeyFileError::NotAFile { .. } | KeyFileError::TooPermissive { .. }
        ));
        let big = dir.path().join("big.key");
        std::fs::write(&big, vec![b'a'; 5000]).unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&big, std::fs::Permissions::from_mode(0o600)).unwrap();
        }
        assert!(matches!(
            load_key_file(&big).unwrap_err(),
            KeyFileError::TooLarge { len: 5000, .. }
        ));
        assert!(matches!(
            load_key_file(&dir.path().join("none")).unwrap_err(),
            KeyFileError::Io { .. }
        ));
    }
}
