//! Signatures with a robot's X25519 identity: XEdDSA (Trevor Perrin, "The XEdDSA and VXEdDSA
//! Signature Schemes", Signal, 2016), the scheme Signal signs with the same X25519 keys it
//! runs Diffie–Hellman on.
//!
//! A robot's roster entry is its X25519 public key `u` (the Montgomery u-coordinate). XEdDSA
//! maps it to the Edwards point `A` with sign bit 0 (the birational map, [`VerifyingKey`]),
//! and signs so that the signature is an ordinary **Ed25519** signature under `A`: the
//! private scalar `a` is `±k` (`k` the clamped X25519 private key, negated when `k·B` has
//! sign bit 1), `r = SHA-512(0xFE ‖ 0xFF·31 ‖ a ‖ M ‖ Z) mod q` with 64 fresh random bytes
//! `Z`, `R = r·B`, `h = SHA-512(R ‖ A ‖ M) mod q`, `s = r + h·a mod q`, signature `R ‖ s`.
//!
//! Design choices: everything is curve25519-dalek's arithmetic (the audited crate the X25519
//! keys already come from: constant-time scalars and points for signing, its variable-time
//! double-base multiplication for verifying a public signature); verification is RFC 8032's
//! cofactorless Ed25519 check on `A` (a non-canonical `s` refused, `R = s·B − h·A` compared
//! on the encodings). No roster entry changes: the key a robot runs its Noise handshakes with
//! is the key its signatures verify under (as Signal does with XEdDSA).

use crate::identity::{PublicKey, StaticKeypair};
use curve25519_dalek::edwards::CompressedEdwardsY;
use curve25519_dalek::{EdwardsPoint, MontgomeryPoint, Scalar};
use sha2::{Digest, Sha512};
use zeroize::Zeroize;

/// Length of a signature, bytes (`R ‖ s`).
pub const SIGNATURE_LEN: usize = 64;

/// Why a signature could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SignError {
    /// The operating system's random source failed (the nonce's `Z`).
    #[error("random source: {0}")]
    Random(String),
}

/// A robot's X25519 key pair as a signing key (see the module docs).
pub struct SigningKey {
    /// `a = ±k mod q`.
    a: Scalar,
    /// `A`, compressed (sign bit 0).
    public: [u8; 32],
}

impl Drop for SigningKey {
    fn drop(&mut self) {
        self.a.zeroize();
    }
}

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SigningKey")
            .field("public", &VerifyingKey(self.public))
            .finish_non_exhaustive()
    }
}

impl SigningKey {
    /// The signing key of an X25519 key pair (XEdDSA's `calculate_key_pair`).
    pub fn of(keypair: &StaticKeypair) -> Self {
        let mut clamped = curve25519_dalek::scalar::clamp_integer(*keypair.private_bytes());
        let mut k = Scalar::from_bytes_mod_order(clamped);
        clamped.zeroize();
        let e = EdwardsPoint::mul_base(&k).compress().to_bytes();
        let negative = e[31] >> 7 == 1;
        let a = if negative { -k } else { k };
        k.zeroize();
        let mut public = e;
        public[31] &= 0x7f;
        Self { a, public }
    }

    /// The key its signatures verify under (the same as [`VerifyingKey::of`] of the pair's
    /// public half).
    pub fn verifying_key(&self) -> VerifyingKey {
        VerifyingKey(self.public)
    }

    /// Signs `message` (XEdDSA, a fresh random `Z` per signature).
    pub fn sign(&self, message: &[u8]) -> Result<[u8; SIGNATURE_LEN], SignError> {
        let mut z = [0u8; 64];
        getrandom::fill(&mut z).map_err(|e| SignError::Random(e.to_string()))?;
        let mut prefix = [0xffu8; 32];
        prefix[0] = 0xfe;
        let mut h1 = Sha512::new();
        h1.update(prefix);
        h1.update(self.a.as_bytes());
        h1.update(message);
        h1.update(z);
        z.zeroize();
        let mut r = wide(h1);
        let big_r = EdwardsPoint::mul_base(&r).compress().to_bytes();
        let mut h = Sha512::new();
        h.update(big_r);
        h.update(self.public);
        h.update(message);
        let h = wide(h);
        let s = r + h * self.a;
        r.zeroize();
        let mut sig = [0u8; SIGNATURE_LEN];
        sig[..32].copy_from_slice(&big_r);
        sig[32..].copy_from_slice(s.as_bytes());
        Ok(sig)
    }
}

/// A SHA-512 digest as a scalar mod q.
fn wide(digest: Sha512) -> Scalar {
    let mut bytes: [u8; 64] = digest.finalize().into();
    let s = Scalar::from_bytes_mod_order_wide(&bytes);
    bytes.zeroize();
    s
}

/// The Ed25519 public key `A` of a robot's X25519 public key (see the module docs).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct VerifyingKey([u8; 32]);

impl std::fmt::Debug for VerifyingKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "VerifyingKey(")?;
        for b in &self.0[..4] {
            write!(f, "{b:02x}")?;
        }
        write!(f, "…)")
    }
}

impl VerifyingKey {
    /// `A` of the X25519 public key `u` (sign bit 0); `None` for a `u` that is not on the
    /// curve's birational image (`u = −1`), or of low order.
    pub fn of(public: &PublicKey) -> Option<Self> {
        if public.is_low_order() {
            return None;
        }
        let a = MontgomeryPoint(public.0).to_edwards(0)?;
        Some(Self(a.compress().to_bytes()))
    }

    /// The compressed point (an Ed25519 public key).
    pub fn to_bytes(&self) -> [u8; 32] {
        self.0
    }

    /// True when `signature` is a valid Ed25519 signature of `message` under this key:
    /// `s` canonical (below q) and `R = s·B − h·A` on the encodings, `h = SHA-512(R ‖ A ‖ M)`
    /// (RFC 8032's cofactorless check).
    pub fn verify(&self, message: &[u8], signature: &[u8]) -> bool {
        let Some((r, s)) = signature
            .split_first_chunk::<32>()
            .and_then(|(r, rest)| Some((r, <[u8; 32]>::try_from(rest).ok()?)))
        else {
            return false;
        };
        let Some(s) = Option::<Scalar>::from(Scalar::from_canonical_bytes(s)) else {
            return false;
        };
        let Some(a) = CompressedEdwardsY(self.0).decompress() else {
            return false;
        };
        let mut h = Sha512::new();
        h.update(r);
        h.update(self.0);
        h.update(message);
        let h = wide(h);
        let check = EdwardsPoint::vartime_double_scalar_mul_basepoint(&h, &(-a), &s);
        check.compress().to_bytes() == *r
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
    use super::*;

    #[test]
    fn a_signature_verifies_under_the_roster_key_and_nothing_else() {
        for _ in 0..32 {
            let kp = StaticKeypair::generate().unwrap();
            let key = SigningKey::of(&kp);
            let vk = VerifyingKey::of(&kp.public()).unwrap();
            assert_eq!(key.verifying_key(), vk);
            let sig = key.sign(b"pose 1").unwrap();
            assert!(vk.verify(b"pose 1", &sig));
            assert!(!vk.verify(b"pose 2", &sig));
            let other = VerifyingKey::of(&StaticKeypair::generate().unwrap().public()).unwrap();
            assert!(!other.verify(b"pose 1", &sig));
            for i in [0, 31, 32, 63] {
                let mut bad = sig;
                bad[i] ^= 1;
                assert!(!vk.verify(b"pose 1", &bad), "bit flipped in byte {i}");
            }
            assert!(!vk.verify(b"pose 1", &sig[..63]));
            // Two signatures of one message differ (fresh Z) and both verify.
            let again = key.sign(b"pose 1").unwrap();
            assert_ne!(sig, again);
            assert!(vk.verify(b"pose 1", &again));
        }
    }

    #[test]
    fn signatures_satisfy_the_ed25519_equation_and_a_non_canonical_s_is_refused() {
        let kp = StaticKeypair::generate().unwrap();
        let key = SigningKey::of(&kp);
        let vk = VerifyingKey::of(&kp.public()).unwrap();
        let m = b"the equation";
        let sig = key.sign(m).unwrap();
        // s·B = R + h·A, with curve25519-dalek alone.
        let a = CompressedEdwardsY(vk.to_bytes()).decompress().unwrap();
        let r = CompressedEdwardsY(sig[..32].try_into().unwrap())
            .decompress()
            .unwrap();
        let s = Scalar::from_canonical_bytes(sig[32..].try_into().unwrap()).unwrap();
        let mut h = Sha512::new();
        h.update(&sig[..32]);
        h.update(vk.to_bytes());
        h.update(m);
        let h = wide(h);
        assert_eq!(EdwardsPoint::mul_base(&s), r + h * a);
        // The Montgomery form of A is the roster key.
        assert_eq!(a.to_montgomery().to_bytes(), kp.public().0);
        // s + q encodes the same scalar non-canonically: refused.
        let q: [u8; 32] = [
            0xed, 0xd3, 0xf5, 0x5c, 0x1a, 0x63, 0x12, 0x58, 0xd6, 0x9c, 0xf7, 0xa2, 0xde, 0xf9,
            0xde, 0x14, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x10,
        ];
        let mut big = [0u8; 32];
        let mut carry = 0u16;
        for i in 0..32 {
            let v = u16::from(sig[32 + i]) + u16::from(q[i]) + carry;
            big[i] = v as u8;
            carry = v >> 8;
        }
        let mut bad = sig;
        bad[32..].copy_from_slice(&big);
        assert!(!vk.verify(m, &bad));
    }

    #[test]
    fn low_order_roster_keys_have_no_verifying_key() {
        assert!(VerifyingKey::of(&PublicKey([0; 32])).is_none());
        let mut one = [0u8; 32];
        one[0] = 1;
        assert!(VerifyingKey::of(&PublicKey(one)).is_none());
    }
}
