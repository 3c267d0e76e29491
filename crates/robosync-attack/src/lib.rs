//! # robosync-attack: the attack lab
//!
//! The paper calls its chaotic mask "virtually impossible to crack". This crate measures what
//! an attacker actually achieves against every channel mode of `robosync-link` (`none`,
//! `chaos`, `aead`, `chaos+aead`, `session`, `chaos+session`; the session modes' leader and
//! follower shake hands in memory between two generated identities), on the paper preset by
//! default:
//!
//! * passive (the eavesdropper sees every frame): [`attacks::filtering`] (moving average and a
//!   Kalman/RTS smoother of the ciphertext), [`attacks::differential`] (`x̃ − ỹ = x − y` with
//!   per_sample masking), the known-plaintext state recovery of [`recover`] (with b, c, η known
//!   and unknown) and the [`attacks::key_space`] row;
//! * active (the attacker can publish): [`attacks::malleability_row`] (δ added to a chaos
//!   ciphertext steers a follower by δ, in a closed loop), injection with a recovered or a
//!   guessed key, replay (re-stamped, verbatim, to a restarted follower), reordering, and one
//!   far-ahead frame that makes a chaos receiver iterate its keystream (denial of service);
//! * attacks on a link's life ([`lifecycle`]): two leader starts with the same clock (nonce
//!   reuse), replay to a restarted follower, another fleet's frames, a stolen follower posing
//!   as the leader, a replayed handshake;
//! * [`report::run_report`] runs them all and gives one [`attacks::Row`] per attack with a
//!   [`attacks::Cell`] per mode: the outcome and its measured figure;
//! * `netattack` (feature `network`, on by default): the same injection over a real network
//!   (any `robosync_net::Transport`, Zenoh in `robosync attacker`);
//! * `node_lab` (feature `network`): attacks run against the real node loop (leader and
//!   follower nodes on a lockstep clock, the attacker on path between them), reporting what
//!   the follower did: one far-ahead frame, a relay of the previous start's frames.
//!
//! Design choice: every attack runs against the real `robosync-link` `Sender`/`Receiver` of the
//! mode (no model of them), and the closed loop uses `robosync-core`'s controller, so a verdict
//! here is a verdict on the code that ships. Nothing reads a clock except the denial-of-service
//! row, which reports a cost ratio measured in the same run.
#![deny(missing_docs)]

pub mod attacks;
pub mod filter;
pub mod lab;
pub mod lifecycle;
#[cfg(feature = "network")]
pub mod netattack;
#[cfg(feature = "network")]
pub mod node_lab;
pub mod recover;
pub mod report;

pub use attacks::{Cell, Row};
pub use lab::{LabConfig, MODES};
pub use report::{run_report, Report, Selection};

/// Why the lab could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LabError {
    /// A size or setting the lab cannot use.
    #[error("attack lab setting `{field}` = {value} is not usable: {fix}")]
    Config {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What to do instead.
        fix: &'static str,
    },
    /// The chaos key is not usable.
    #[error("chaos key: {0}")]
    Key(String),
    /// The link refused to set up or seal.
    #[error("link: {0}")]
    Link(String),
}
