//! ChaCha20-Poly1305 (RFC 8439) through the RustCrypto `aead` traits, and the nonce layout.
//!
//! ```text
//! pre-shared-key modes: nonce (96 bit) = key epoch u32 LE (4 bytes) || sequence u64 LE (8 bytes)
//! session modes:        nonce (96 bit) = 0u32 (4 bytes)             || sequence u64 LE (8 bytes)
//! ```
//!
//! In the pre-shared-key modes the key depends on the sender's random per-start stream id and
//! on the epoch (see [`crate::keys`]); the epoch in the nonce costs nothing and keeps nonces
//! unique even if one key were (wrongly) used for two epochs. In the session modes the key is
//! one direction of a Noise handshake's split and the nonce is the Noise ChaChaPoly nonce of
//! the counter (so a Noise library's cipher state opens the frames too). The sequence number
//! never repeats within a stream, and a stream's key is never used by another stream, so no
//! (key, nonce) pair is ever used twice — whatever any clock does.

use chacha20poly1305::aead::{AeadInPlace, KeyInit};
use chacha20poly1305::{ChaCha20Poly1305, Key, Nonce, Tag};

use crate::frame::{KeyEpoch, TAG_LEN};
use crate::keys::LinkKey;

/// Length of the nonce in bytes.
pub const NONCE_LEN: usize = 12;

/// The opaque authentication failure: wrong key, forged or corrupted header, payload or tag.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("authentication failed")]
pub struct AuthError;

/// The nonce of frame `sequence` in `epoch`.
pub fn nonce(epoch: KeyEpoch, sequence: u64) -> [u8; NONCE_LEN] {
    let mut n = [0u8; NONCE_LEN];
    n[0..4].copy_from_slice(&epoch.0.to_le_bytes());
    n[4..12].copy_from_slice(&sequence.to_le_bytes());
    n
}

/// The nonce of frame `sequence` of a session (the Noise ChaChaPoly nonce of counter
/// `sequence`).
pub fn session_nonce(sequence: u64) -> [u8; NONCE_LEN] {
    let mut n = [0u8; NONCE_LEN];
    n[4..12].copy_from_slice(&sequence.to_le_bytes());
    n
}

/// A keyed ChaCha20-Poly1305 instance.
#[derive(Clone)]
pub struct Cipher(ChaCha20Poly1305);

impl core::fmt::Debug for Cipher {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Cipher(<redacted>)")
    }
}

impl Cipher {
    /// A cipher under `key`.
    pub fn new(key: &LinkKey) -> Self {
        Self(ChaCha20Poly1305::new(Key::from_slice(key.as_bytes())))
    }

    /// Encrypts `buffer` in place and returns the tag over `aad` and the ciphertext.
    pub fn seal_in_place(
        &self,
        nonce: &[u8; NONCE_LEN],
        aad: &[u8],
        buffer: &mut [u8],
    ) -> [u8; TAG_LEN] {
        match self
            .0
            .encrypt_in_place_detached(Nonce::from_slice(nonce), aad, buffer)
        {
            Ok(tag) => tag.into(),
            // Only messages beyond ChaCha20's 256 GiB per nonce are refused; frames are ≤ 48 B.
            Err(_) => unreachable!("ChaCha20-Poly1305 refuses only messages over 256 GiB"),
        }
    }

    /// Checks the tag and decrypts `buffer` in place. On failure `buffer` is left unspecified
    /// and must be discarded.
    pub fn open_in_place(
        &self,
        nonce: &[u8; NONCE_LEN],
        aad: &[u8],
        buffer: &mut [u8],
        tag: &[u8; TAG_LEN],
    ) -> Result<(), AuthError> {
        self.0
            .decrypt_in_place_detached(Nonce::from_slice(nonce), aad, buffer, Tag::from_slice(tag))
            .map_err(|_| AuthError)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unhex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// RFC 8439 §2.8.2: the AEAD_CHACHA20_POLY1305 test vector, through `Cipher`.
    #[test]
    fn rfc8439_2_8_2() {
        let key: [u8; 32] = core::array::from_fn(|i| 0x80 + i as u8);
        let nonce: [u8; 12] = unhex("07 00 00 00 40 41 42 43 44 45 46 47")
            .try_into()
            .unwrap();
        let aad = unhex("50 51 52 53 c0 c1 c2 c3 c4 c5 c6 c7");
        let plaintext = b"Ladies and Gentlemen of the class of '99: If I could offer you only one tip for the future, sunscreen would be it.";
        let ciphertext = unhex(
            "d3 1a 8d 34 64 8e 60 db 7b 86 af bc 53 ef 7e c2
             a4 ad ed 51 29 6e 08 fe a9 e2 b5 a7 36 ee 62 d6
             3d be a4 5e 8c a9 67 12 82 fa fb 69 da 92 72 8b
             1a 71 de 0a 9e 06 0b 29 05 d6 a5 b6 7e cd 3b 36
             92 dd bd 7f 2d 77 8b 8c 98 03 ae e3 28 09 1b 58
             fa b3 24 e4 fa d6 75 94 55 85 80 8b 48 31 d7 bc
             3f f4 de f0 8e 4b 7a 9d e5 76 d2 65 86 ce c6 4b
             61 16",
        );
        let tag: [u8; 16] = unhex("1a e1 0b 59 4f 09 e2 6a 7e 90 2e cb d0 60 06 91")
            .try_into()
            .unwrap();

        let cipher = Cipher::new(&LinkKey::from_bytes(key));
        let mut buf = plaintext.to_vec();
        let got_tag = cipher.seal_in_place(&nonce, &aad, &mut buf);
        assert_eq!(buf, ciphertext);
        assert_eq!(got_tag, tag);

        cipher.open_in_place(&nonce, &aad, &mut buf, &tag).unwrap();
        assert_eq!(&buf[..], &plaintext[..]);

        let mut bad = ciphertext.clone();
        let mut bad_tag = tag;
        bad_tag[15] ^= 1;
        assert_eq!(
            cipher.open_in_place(&nonce, &aad, &mut bad, &bad_tag),
            Err(AuthError)
        );
    }

    #[test]
    fn nonce_layout() {
        assert_eq!(
            nonce(KeyEpoch(0x0403_0201), 0x0c0b_0a09_0807_0605),
            [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
        );
    }
}
