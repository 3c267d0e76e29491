//! Pre-shared secrets, per-link key derivation and key files.
//!
//! In the `aead` and `chaos+aead` modes every node of a deployment shares one 32-byte secret
//! ([`PresharedKey`]). The key of one direction of one link, in one start of its sender and
//! one epoch, is derived from it with HKDF-SHA256 (RFC 5869):
//!
//! ```text
//! salt = "robosync-link/v2"
//! ikm  = pre-shared secret (32 bytes)
//! info = "robosync-link/v2 chacha20poly1305" || fleet tag (32 bytes) || sender u32 LE
//!        || receiver u32 LE || stream id u64 LE || epoch u32 LE
//! key  = HKDF-Expand(HKDF-Extract(salt, ikm), info, 32)
//! fleet tag = SHA-256("robosync-fleet/v1" || fleet name)
//! ```
//!
//! so two fleets, two directions of a link, two links, two starts of a sender (each draws a
//! random 64-bit stream id, carried in the header) and two epochs never share a key, and so
//! never share a nonce under one key — two starts within one clock second included. What the
//! pre-shared secret cannot give: every holder can derive every link key, so any robot holding
//! it can impersonate the leader; use the session modes ([`crate::handshake`]) for that.
//!
//! A key file is one line of text, `robosync-psk-v1 <64 hex digits>\n`, created with mode 0600
//! on unix. [`load_key_file`] refuses files that group or others may read or write.

use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use sha2::Sha256;
use zeroize::{Zeroize, ZeroizeOnDrop};

use crate::frame::{KeyEpoch, NodeId, StreamId};
use sha2::Digest;

/// A fleet's name as 32 bytes, `SHA-256("robosync-fleet/v1" || name)`: part of every key
/// derivation and handshake, so frames of one fleet are refused by another under the same
/// secret.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct FleetTag(pub [u8; 32]);

impl FleetTag {
    /// The tag of fleet `name`.
    pub fn from_name(name: &str) -> Self {
        let mut h = Sha256::new();
        h.update(FLEET_TAG_PREFIX);
        h.update(name.as_bytes());
        Self(h.finalize().into())
    }
}

impl Default for FleetTag {
    /// The tag of the empty fleet name.
    fn default() -> Self {
        Self::from_name("")
    }
}

impl fmt::Debug for FleetTag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "FleetTag({:02x}{:02x}{:02x}{:02x}…)",
            self.0[0], self.0[1], self.0[2], self.0[3]
        )
    }
}

/// Length of the pre-shared secret and of every derived key, in bytes.
pub const KEY_LEN: usize = 32;
/// HKDF salt (domain separation from any other use of the secret).
pub const HKDF_SALT: &[u8] = b"robosync-link/v2";
/// Fixed prefix of the HKDF info string; sender, receiver and epoch follow it.
pub const HKDF_INFO_PREFIX: &[u8] = b"robosync-link/v2 chacha20poly1305";
/// Domain prefix of the fleet tag.
pub const FLEET_TAG_PREFIX: &[u8] = b"robosync-fleet/v1";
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

    /// The key of the direction `sender → receiver` of `fleet`, in the sender's start
    /// `stream` and `epoch` (see the [module docs](self)). The HKDF state is wiped before
    /// returning.
    pub fn derive_link_key(
        &self,
        fleet: &FleetTag,
        sender: NodeId,
        receiver: NodeId,
        stream: StreamId,
        epoch: KeyEpoch,
    ) -> LinkKey {
        let mut info = [0u8; HKDF_INFO_PREFIX.len() + 32 + 20];
        let (prefix, rest) = info.split_at_mut(HKDF_INFO_PREFIX.len());
        prefix.copy_from_slice(HKDF_INFO_PREFIX);
        rest[0..32].copy_from_slice(&fleet.0);
        rest[32..36].copy_from_slice(&sender.0.to_le_bytes());
        rest[36..40].copy_from_slice(&receiver.0.to_le_bytes());
        rest[40..48].copy_from_slice(&stream.0.to_le_bytes());
        rest[48..52].copy_from_slice(&epoch.0.to_le_bytes());
        LinkKey(hkdf_sha256(HKDF_SALT, &self.0, &info))
    }
}

/// HKDF-SHA256 (RFC 5869) with 32 bytes of output, every key-dependent state wiped.
///
/// The `hkdf`/`hmac`/`sha2` hashers do not wipe their internal state on drop, and with a
/// secret HMAC key that state (the hash of `K ⊕ ipad`) is key material. So HMAC is written
/// here over `sha2::compress256` with buffers this function owns and zeroises: Extract
/// `PRK = HMAC(salt, IKM)`, Expand `T(1) = HMAC(PRK, info || 0x01)`. Checked against the
/// `hkdf` crate and RFC 5869 test case 1 in the tests.
pub(crate) fn hkdf_sha256(salt: &[u8], ikm: &[u8], info: &[u8]) -> [u8; KEY_LEN] {
    let mut prk = hmac_sha256(salt, &[ikm]);
    let okm = hmac_sha256(&prk, &[info, &[1]]);
    prk.zeroize();
    okm
}

const SHA256_IV: [u32; 8] = [
    0x6a09_e667,
    0xbb67_ae85,
    0x3c6e_f372,
    0xa54f_f53a,
    0x510e_527f,
    0x9b05_688c,
    0x1f83_d9ab,
    0x5be0_cd19,
];

/// SHA-256 of the concatenation of `prefix_block` (exactly 64 bytes) and `parts`, with every
/// internal buffer wiped before returning.
fn sha256_keyed(prefix_block: &[u8; 64], parts: &[&[u8]]) -> [u8; 32] {
    use sha2::digest::generic_array::GenericArray;
    let mut state = SHA256_IV;
    let mut block = GenericArray::clone_from_slice(prefix_block);
    sha2::compress256(&mut state, core::slice::from_ref(&block));
    let mut fill = 0usize;
    let mut total: u64 = 64;
    for part in parts {
        for &byte in *part {
            block[fill] = byte;
            fill += 1;
            total += 1;
            if fill == 64 {
                sha2::compress256(&mut state, core::slice::from_ref(&block));
                fill = 0;
            }
        }
    }
    // Padding: 0x80, zeros, the length in bits (u64 BE).
    block[fill] = 0x80;
    fill += 1;
    if fill > 56 {
        block[fill..].fill(0);
        sha2::compress256(&mut state, core::slice::from_ref(&block));
        fill = 0;
    }
    block[fill..56].fill(0);
    block[56..].copy_from_slice(&(total * 8).to_be_bytes());
    sha2::compress256(&mut state, core::slice::from_ref(&block));
    let mut out = [0u8; 32];
    for (chunk, word) in out.chunks_exact_mut(4).zip(state) {
        chunk.copy_from_slice(&word.to_be_bytes());
    }
    state.zeroize();
    block.as_mut_slice().zeroize();
    out
}

/// HMAC-SHA256 (RFC 2104) of the concatenation of `parts` under `key` (at most 64 bytes,
/// which covers every use here), all key-dependent buffers wiped.
pub(crate) fn hmac_sha256(key: &[u8], parts: &[&[u8]]) -> [u8; 32] {
    let mut k = [0u8; 64];
    if key.len() <= 64 {
        k[..key.len()].copy_from_slice(key);
    } else {
        let mut hashed = sha256_keyed(&[0u8; 64], &[]);
        // Keys longer than a block are hashed first (not used by robosync, kept exact).
        hashed = {
            use sha2::Digest;
            let mut h = Sha256::new();
            h.update(key);
            let d: [u8; 32] = h.finalize().into();
            hashed.zeroize();
            d
        };
        k[..32].copy_from_slice(&hashed);
        hashed.zeroize();
    }
    let mut ipad = [0u8; 64];
    let mut opad = [0u8; 64];
    for i in 0..64 {
        ipad[i] = k[i] ^ 0x36;
        opad[i] = k[i] ^ 0x5c;
    }
    let mut inner = sha256_keyed(&ipad, parts);
    let out = sha256_keyed(&opad, &[&inner]);
    k.zeroize();
    ipad.zeroize();
    opad.zeroize();
    inner.zeroize();
    out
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
    /// A directory on the key file's path lets others swap the file (see
    /// [`crate::identity`]).
    #[error("key file {p}: the directory {d} {reason}, so someone else could put another key in its place; run `{fix}`", p = .path.display(), d = .dir.display())]
    UnsafeDirectory {
        /// The path given.
        path: PathBuf,
        /// The directory.
        dir: PathBuf,
        /// What is wrong with it.
        reason: String,
        /// The command that fixes it.
        fix: String,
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
/// gives group or others any access, with a message that says `chmod 600 <path>`, and a
/// directory above it that others could write to
/// ([`check_directories`](crate::identity::check_directories)).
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
    #[cfg(unix)]
    crate::identity::check_directories(path).map_err(|e| match e {
        crate::identity::IdentityError::UnsafeDirectory {
            path,
            dir,
            reason,
            fix,
        } => KeyFileError::UnsafeDirectory {
            path,
            dir,
            reason,
            fix,
        },
        other => KeyFileError::Io {
            path: path.to_owned(),
            source: std::io::Error::other(other.to_string()),
        },
    })?;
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

    fn hex(b: &[u8]) -> String {
        b.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// RFC 5869 appendix A.1 (SHA-256, test case 1): the first 32 bytes of its OKM.
    #[test]
    fn hkdf_rfc5869_case_1() {
        let ikm = [0x0b; 22];
        let salt: Vec<u8> = (0x00..=0x0c).collect();
        let info: Vec<u8> = (0xf0..=0xf9).collect();
        assert_eq!(
            hex(&hkdf_sha256(&salt, &ikm, &info)),
            "3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf"
        );
    }

    /// The wiping HKDF equals the `hkdf` crate's on inputs of every length around the
    /// SHA-256 block boundaries.
    #[test]
    fn hkdf_matches_the_hkdf_crate() {
        for n in [0usize, 1, 31, 55, 56, 63, 64, 65, 119, 120, 200] {
            let ikm: Vec<u8> = (0..n).map(|i| (i * 7 + 3) as u8).collect();
            let info: Vec<u8> = (0..(n + 13)).map(|i| (i * 5) as u8).collect();
            let mut want = [0u8; 32];
            hkdf::Hkdf::<Sha256>::new(Some(HKDF_SALT), &ikm)
                .expand(&info, &mut want)
                .unwrap();
            assert_eq!(hkdf_sha256(HKDF_SALT, &ikm, &info), want, "n = {n}");
        }
    }

    /// Independent computation of the key schedule (Python `hmac`/`hashlib`, RFC 5869 by hand,
    /// see docs/frame-format.md): psk = 00 01 .. 1f, fleet "paper", sender 1, receiver 2,
    /// stream 0x0102030405060708, epoch 3.
    #[test]
    fn hkdf_golden_vector() {
        let psk = PresharedKey::from_bytes(core::array::from_fn(|i| i as u8));
        let k = psk.derive_link_key(
            &FleetTag::from_name("paper"),
            NodeId(1),
            NodeId(2),
            StreamId(0x0102_0304_0506_0708),
            KeyEpoch(3),
        );
        assert_eq!(hex(k.as_bytes()), GOLDEN_LINK_KEY);
    }

    const GOLDEN_LINK_KEY: &str =
        "7e0f9960dedac6a2022640b11dd7e29ce362d51d79a8029a26daf76459e4fad8";

    #[test]
    fn keys_differ_by_direction_link_and_epoch() {
        let psk = PresharedKey::from_bytes([7; KEY_LEN]);
        let f = FleetTag::from_name("a");
        let s0 = StreamId(0);
        let base = psk.derive_link_key(&f, NodeId(1), NodeId(2), s0, KeyEpoch(0));
        for other in [
            psk.derive_link_key(&f, NodeId(2), NodeId(1), s0, KeyEpoch(0)),
            psk.derive_link_key(&f, NodeId(1), NodeId(3), s0, KeyEpoch(0)),
            psk.derive_link_key(&f, NodeId(1), NodeId(2), s0, KeyEpoch(1)),
            psk.derive_link_key(&f, NodeId(1), NodeId(2), StreamId(1), KeyEpoch(0)),
            psk.derive_link_key(
                &FleetTag::from_name("b"),
                NodeId(1),
                NodeId(2),
                s0,
                KeyEpoch(0),
            ),
        ] {
            assert_ne!(base.as_bytes(), other.as_bytes());
        }
    }

    #[test]
    fn debug_does_not_print_secrets() {
        let psk = PresharedKey::from_bytes([0xab; KEY_LEN]);
        assert_eq!(format!("{psk:?}"), "PresharedKey(<redacted>)");
        let k = psk.derive_link_key(
            &FleetTag::default(),
            NodeId(0),
            NodeId(1),
            StreamId(0),
            KeyEpoch(0),
        );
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
