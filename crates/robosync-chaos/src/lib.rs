//! The paper's discrete 4-D hyperchaotic map, used as an additive mask for the leader's state.
//!
//! # Concept
//!
//! Two coupled 2-D maps (the paper's (31)–(34), docs/design.md §2) form one 4-D system
//!
//! ```text
//! x_a(k+1) = [sin(x_a2(k)), b·x_a2(k)] + C·u₁(k),   u₁ = c·(η·x_a(k) + x_b(k))
//! x_b(k+1) = [sin(x_b2(k)), b·x_b2(k)] + C·u₂(k),   u₂ = c·(η·x_b(k) + x_a(k))
//! ```
//!
//! with `C = [[0, 0], [1, 0]]` (the paper leaves C open; this is the single-entry choice that keeps
//! the printed parameters bounded). Transmitter and receiver run identical copies from the same
//! secret [`ChaosKey`]; the keystream `s(k)` is one state component (`x_a1` by default) after `k`
//! iterations, and a frame with sequence number `k` is sent as `x̃ = x + A·s(k)` and recovered as
//! `x̂ = x̃ − A·s(k)`. The paper lists `A = 2000` without saying where it enters; this crate reads it
//! as the mask amplitude ([`ChaosKey::amplitude`]).
//!
//! # Design choices
//!
//! - **The index is the frame number, never a clock.** [`Keystream::sample`] seeks forward in
//!   O(Δk) map steps and keeps a bounded ring of earlier samples, so a late frame still decrypts;
//!   a frame older than the ring is refused with [`KeystreamError::TooOld`] — never decrypted
//!   with a wrong keystream.
//! - **Bit-identical on every platform.** The map uses one software sine (`libm::sin`), no fused
//!   multiply-add (`f64::mul_add` is banned in `clippy.toml`) and a fixed evaluation order; the
//!   first 64 samples of the paper key are pinned as bit patterns (`tests/golden.rs`, and
//!   `docs/chaos.md`).
//! - **`no_std` + `alloc`.** The ring cache and the analysis results allocate; nothing does I/O.
//!   Feature `std` adds `std::error::Error` impls, `serde` adds Serialize/Deserialize, `keyfile`
//!   adds TOML key files ([`load_key_toml`], [`key_to_toml`]).
//! - **Not cryptography.** This mask is the paper's scheme, reproduced faithfully. It has no
//!   integrity and no freshness, and a few known plaintexts reveal the state. The project's
//!   deployment default is an authenticated channel (robosync-link).
//!
//! # Example
//!
//! ```
//! use robosync_chaos::{ChaosKey, Keystream};
//! let key = ChaosKey::paper();
//! key.validate()?;
//! let mut ks = Keystream::new(&key, 64);
//! assert_eq!(ks.sample(0)?, 1.0);           // s(0) = x_a1(0)
//! let s10 = ks.sample(10)?;                 // seeks forward 10 steps
//! assert_eq!(ks.sample(10)?, s10);          // cached
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![no_std]
#![deny(missing_docs)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod analysis;
mod key;
#[cfg(feature = "keyfile")]
mod keyfile;
mod keystream;
mod map;
mod mask;

pub use analysis::{
    bifurcation_report, key_sensitivity, key_sensitivity_horizon, lyapunov_spectrum,
    mean_log_abs_det_jacobian, BifurcationParam, BifurcationReport, KeySensitivity,
    KEY_SENSITIVITY_MAX_ITERATIONS,
};
pub use key::{
    ChaosKey, KeyError, MaskedComponent, DIVERGENCE_BOUND, VALIDATION_WARMUP_ITERATIONS,
};
#[cfg(feature = "keyfile")]
pub use keyfile::{key_to_toml, load_key_toml, KeyFields, KeyFileError};
pub use keystream::{Keystream, KeystreamError};
pub use map::{jacobian, step, ChaosState, MapParams};
pub use mask::{MaskVariant, Masker, DEFAULT_CACHE_FRAMES};
