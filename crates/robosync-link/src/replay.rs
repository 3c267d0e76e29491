//! Sliding anti-replay window over 64-bit sequence numbers (RFC 6479 style).
//!
//! The window remembers the highest accepted sequence number `top` and, in a ring of 64-bit
//! words, one bit for each of the `size` sequence numbers `top - size + 1 ..= top`. The ring has
//! one word more than the window needs (RFC 6479's redundant block), so sliding right only
//! clears whole words and never shifts bits. Acceptance is exact:
//!
//! * `seq > top`: new, accepted; the window slides right (a jump of more than the ring clears it);
//! * `top - size < seq <= top`: accepted once, then a duplicate ([`ReplayRefusal::Duplicate`]);
//! * `seq <= top - size`: left of the window ([`ReplayRefusal::TooOld`]).
//!
//! Sequence numbers do not wrap: a sender stops at `u64::MAX` (see [`crate::SealError`]), so a
//! frame numbered 0 after `u64::MAX` is simply too old.

/// Default window size in sequence numbers.
pub const DEFAULT_REPLAY_WINDOW: usize = 1024;
/// Largest accepted window size (1 Mi sequence numbers = 16 KiB of bitmap).
pub const MAX_REPLAY_WINDOW: usize = 1 << 20;

const WORD_BITS: u64 = 64;

/// Why the replay window refused a sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayRefusal {
    /// Already accepted once.
    #[error("sequence number {sequence} was already accepted (replay or duplicate)")]
    Duplicate {
        /// The refused sequence number.
        sequence: u64,
    },
    /// Left of the window: too old to tell whether it was seen.
    #[error("sequence number {sequence} is left of the replay window (oldest acceptable {oldest_acceptable})")]
    TooOld {
        /// The refused sequence number.
        sequence: u64,
        /// The oldest sequence number the window still accepts.
        oldest_acceptable: u64,
    },
}

/// A window size that is not a multiple of 64 in `64..=MAX_REPLAY_WINDOW`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("replay_window is {found}; use a multiple of 64 between 64 and {MAX_REPLAY_WINDOW} (default {DEFAULT_REPLAY_WINDOW})")]
pub struct WindowSizeError {
    /// The size given.
    pub found: usize,
}

/// The anti-replay window of one receiver.
#[derive(Clone, Debug)]
pub struct ReplayWindow {
    size: u64,
    top: Option<u64>,
    ring: Vec<u64>,
}

impl Default for ReplayWindow {
    fn default() -> Self {
        Self {
            size: DEFAULT_REPLAY_WINDOW as u64,
            top: None,
            ring: vec![0; DEFAULT_REPLAY_WINDOW / 64 + 1],
        }
    }
}

impl ReplayWindow {
    /// A window of `size` sequence numbers (a multiple of 64 in `64..=MAX_REPLAY_WINDOW`).
    pub fn new(size: usize) -> Result<Self, WindowSizeError> {
        if size == 0 || size % 64 != 0 || size > MAX_REPLAY_WINDOW {
            return Err(WindowSizeError { found: size });
        }
        Ok(Self {
            size: size as u64,
            top: None,
            ring: vec![0; size / 64 + 1],
        })
    }

    /// The window size in sequence numbers.
    pub fn size(&self) -> usize {
        self.size as usize
    }

    /// The highest accepted sequence number, `None` before the first.
    pub fn top(&self) -> Option<u64> {
        self.top
    }

    fn slot(&self, seq: u64) -> (usize, u64) {
        let word = (seq / WORD_BITS) % self.ring.len() as u64;
        (word as usize, 1u64 << (seq % WORD_BITS))
    }

    /// Whether `seq` would be accepted, without recording it.
    pub fn check(&self, seq: u64) -> Result<(), ReplayRefusal> {
        let Some(top) = self.top else { return Ok(()) };
        if seq > top {
            return Ok(());
        }
        if top - seq >= self.size {
            return Err(ReplayRefusal::TooOld {
                sequence: seq,
                oldest_acceptable: top - (self.size - 1),
            });
        }
        let (word, bit) = self.slot(seq);
        if self.ring[word] & bit != 0 {
            return Err(ReplayRefusal::Duplicate { sequence: seq });
        }
        Ok(())
    }

    /// Records `seq` as accepted if [`check`](Self::check) allows it.
    pub fn accept(&mut self, seq: u64) -> Result<(), ReplayRefusal> {
        self.check(seq)?;
        match self.top {
            Some(top) if seq <= top => {}
            Some(top) => {
                let old_word = top / WORD_BITS;
                let new_word = seq / WORD_BITS;
                let steps = (new_word - old_word).min(self.ring.len() as u64);
                for i in 1..=steps {
                    let (w, _) = self.slot((old_word + i) * WORD_BITS);
                    self.ring[w] = 0;
                }
                // A jump past the whole ring wraps `old_word + i` onto words that may still hold
                // bits; clearing `ring.len()` consecutive words clears every word exactly once.
                self.top = Some(seq);
            }
            None => {
                self.ring.iter_mut().for_each(|w| *w = 0);
                self.top = Some(seq);
            }
        }
        let (word, bit) = self.slot(seq);
        self.ring[word] |= bit;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dup(s: u64) -> Result<(), ReplayRefusal> {
        Err(ReplayRefusal::Duplicate { sequence: s })
    }

    #[test]
    fn window_sizes() {
        assert!(ReplayWindow::new(0).is_err());
        assert!(ReplayWindow::new(100).is_err());
        assert!(ReplayWindow::new(MAX_REPLAY_WINDOW + 64).is_err());
        assert_eq!(ReplayWindow::new(64).unwrap().size(), 64);
        assert_eq!(ReplayWindow::default().size(), DEFAULT_REPLAY_WINDOW);
        let msg = ReplayWindow::new(100).unwrap_err().to_string();
        assert!(msg.contains("replay_window is 100") && msg.contains("multiple of 64"));
    }

    /// (sequence number, expected outcome) tables, applied in order to a fresh window of 128.
    #[test]
    fn tables() {
        type Row = (u64, Result<(), ReplayRefusal>);
        let too_old = |s: u64, o: u64| {
            Err(ReplayRefusal::TooOld {
                sequence: s,
                oldest_acceptable: o,
            })
        };
        let tables: Vec<(&str, Vec<Row>)> = vec![
            (
                "duplicates inside the window",
                vec![
                    (0, Ok(())),
                    (1, Ok(())),
                    (1, dup(1)),
                    (0, dup(0)),
                    (5, Ok(())),
                    (3, Ok(())),
                    (3, dup(3)),
                    (5, dup(5)),
                    (2, Ok(())),
                ],
            ),
            (
                "left edge of the window",
                vec![
                    (200, Ok(())),
                    (73, Ok(())),
                    (72, too_old(72, 73)),
                    (73, dup(73)),
                    (0, too_old(0, 73)),
                    (199, Ok(())),
                ],
            ),
            (
                "far right jump clears the window",
                vec![
                    (10, Ok(())),
                    (11, Ok(())),
                    (1_000_000, Ok(())),
                    (11, too_old(11, 999_873)),
                    (999_873, Ok(())),
                    (999_872, too_old(999_872, 999_873)),
                    (1_000_000, dup(1_000_000)),
                ],
            ),
            (
                "jump of exactly the window size",
                vec![
                    (64, Ok(())),
                    (192, Ok(())),
                    (64, too_old(64, 65)),
                    (65, Ok(())),
                    (65, dup(65)),
                ],
            ),
            (
                "jump by whole ring lengths reuses words cleanly",
                vec![
                    (0, Ok(())),
                    (192, Ok(())),
                    (384, Ok(())),
                    (576, Ok(())),
                    (576 - 127, Ok(())),
                    (576 - 127, dup(449)),
                    (576 - 128, too_old(448, 449)),
                ],
            ),
            (
                "u64 upper edge",
                vec![
                    (u64::MAX - 1, Ok(())),
                    (u64::MAX, Ok(())),
                    (u64::MAX, dup(u64::MAX)),
                    (u64::MAX - 1, dup(u64::MAX - 1)),
                    (u64::MAX - 127, Ok(())),
                    (u64::MAX - 128, too_old(u64::MAX - 128, u64::MAX - 127)),
                    (0, too_old(0, u64::MAX - 127)),
                ],
            ),
            (
                "first frame far from zero, then near zero",
                vec![(u64::MAX / 2, Ok(())), (3, too_old(3, u64::MAX / 2 - 127))],
            ),
        ];
        for (name, rows) in tables {
            let mut w = ReplayWindow::new(128).unwrap();
            for (i, (seq, want)) in rows.into_iter().enumerate() {
                assert_eq!(w.accept(seq), want, "table {name:?}, row {i} (seq {seq})");
            }
        }
    }

    #[test]
    fn check_does_not_record() {
        let mut w = ReplayWindow::new(64).unwrap();
        assert_eq!(w.check(5), Ok(()));
        assert_eq!(w.check(5), Ok(()));
        assert_eq!(w.accept(5), Ok(()));
        assert_eq!(w.check(5), dup(5));
    }

    /// Brute-force model: the set of accepted numbers and the exact window rule.
    #[test]
    fn matches_model_on_a_dense_walk() {
        let mut w = ReplayWindow::new(64).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        let mut top: Option<u64> = None;
        let mut x: u64 = 12345;
        for _ in 0..20_000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let base = top.unwrap_or(0);
            let seq = (base + 40).saturating_sub((x >> 33) % 150);
            let want = match top {
                Some(t) if seq <= t && t - seq >= 64 => "old",
                _ if seen.contains(&seq) => "dup",
                _ => "ok",
            };
            let got = match w.accept(seq) {
                Ok(()) => "ok",
                Err(ReplayRefusal::Duplicate { .. }) => "dup",
                Err(ReplayRefusal::TooOld { .. }) => "old",
            };
            assert_eq!(got, want, "seq {seq}, top {top:?}");
            if got == "ok" {
                seen.insert(seq);
                top = Some(top.map_or(seq, |t| t.max(seq)));
            }
        }
    }
}
