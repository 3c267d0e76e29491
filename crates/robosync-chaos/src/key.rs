//! The shared secret of the paper's scheme and its validation.

use crate::map::{step, ChaosState, MapParams};

/// Which state component is the keystream. Default `Xa1` (the paper masks with `x_a1`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum MaskedComponent {
    /// `x_a1` (state index 0).
    #[default]
    Xa1,
    /// `x_a2` (state index 1).
    Xa2,
    /// `x_b1` (state index 2).
    Xb1,
    /// `x_b2` (state index 3).
    Xb2,
}

impl MaskedComponent {
    /// All components, in state order.
    pub const ALL: [Self; 4] = [Self::Xa1, Self::Xa2, Self::Xb1, Self::Xb2];

    /// Index of this component in [`ChaosState`]'s array.
    pub const fn index(self) -> usize {
        match self {
            Self::Xa1 => ChaosState::XA1,
            Self::Xa2 => ChaosState::XA2,
            Self::Xb1 => ChaosState::XB1,
            Self::Xb2 => ChaosState::XB2,
        }
    }

    /// The key-file spelling: `"xa1"`, `"xa2"`, `"xb1"` or `"xb2"`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Xa1 => "xa1",
            Self::Xa2 => "xa2",
            Self::Xb1 => "xb1",
            Self::Xb2 => "xb2",
        }
    }

    /// The component of `s` this selects.
    #[inline]
    pub const fn of(self, s: &ChaosState) -> f64 {
        s.0[self.index()]
    }
}

/// Number of warm-up iterations [`ChaosKey::validate`] runs.
pub const VALIDATION_WARMUP_ITERATIONS: u64 = 10_000;
/// A state component larger than this (in absolute value) during the warm-up counts as divergence.
pub const DIVERGENCE_BOUND: f64 = 1e6;

/// The shared secret of the paper's scheme.
///
/// Paper key: `x_a(0) = (1, 2π)`, `x_b(0) = (1.1, 2π·1.1)`, `b = -0.5`, `c = 4`, `η = -0.5`,
/// C = [[0, 0], [1, 0]], masked component `x_a1`, amplitude `A = 2000` (the paper lists `A = 2000`
/// without saying where it enters; the project reads it as the mask amplitude `x̃ = x + A·s(k)`).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChaosKey {
    /// Map parameters.
    pub params: MapParams,
    /// Initial state `[x_a1(0), x_a2(0), x_b1(0), x_b2(0)]`.
    pub initial: ChaosState,
    /// Which component is the keystream `s(k)`.
    pub masked: MaskedComponent,
    /// Mask amplitude A: `x̃ = x + A·s(k)`.
    pub amplitude: f64,
}

/// Why a key was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KeyError {
    /// A field is NaN or ±∞.
    #[error("key field `{field}` is {value}: every key field must be a finite number")]
    NonFinite {
        /// Field name as in the key file (`b`, `c`, `eta`, `coupling[r][c]`, `x_a[i]`, `x_b[i]`, `amplitude`).
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A field has a finite value the scheme cannot use.
    #[error("key field `{field}` = {value} is not allowed: {fix}")]
    Invalid {
        /// Field name as in the key file.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What to do instead.
        fix: &'static str,
    },
    /// The orbit left the bound `|x| ≤ 1e6` (or became non-finite) during the warm-up.
    #[error(
        "the key's orbit diverges: |{component}| = {value:e} exceeds {bound:e} after {iteration} iterations \
         (warm-up of {warmup}); suspect field `{field}`: {fix}"
    )]
    Diverges {
        /// Iteration at which the bound was first exceeded.
        iteration: u64,
        /// The state component that exceeded it (`x_a1` … `x_b2`).
        component: &'static str,
        /// Its value (may be ±∞ or NaN).
        value: f64,
        /// The bound ([`DIVERGENCE_BOUND`]).
        bound: f64,
        /// The warm-up length ([`VALIDATION_WARMUP_ITERATIONS`]).
        warmup: u64,
        /// The field most likely responsible.
        field: &'static str,
        /// What to change.
        fix: &'static str,
    },
}

const STATE_NAMES: [&str; 4] = ["x_a1", "x_a2", "x_b1", "x_b2"];
const INITIAL_FIELDS: [&str; 4] = ["x_a[0]", "x_a[1]", "x_b[0]", "x_b[1]"];
const COUPLING_FIELDS: [[&str; 2]; 2] = [
    ["coupling[0][0]", "coupling[0][1]"],
    ["coupling[1][0]", "coupling[1][1]"],
];

impl ChaosKey {
    /// The paper's key (seed §5): `x_a(0) = (1, 2π)`, `x_b(0) = (1.1, 2π·1.1)`, `b = -0.5`,
    /// `c = 4`, `η = -0.5`, C = [[0, 0], [1, 0]], `s = x_a1`, `A = 2000`.
    ///
    /// `x_b2(0)` is computed as `TAU * 1.1` (bits `0x401ba5614317cb35`), literally the paper's `2π·1.1`.
    pub fn paper() -> Self {
        let two_pi = core::f64::consts::TAU;
        Self {
            params: MapParams::paper(),
            initial: ChaosState([1.0, two_pi, 1.1, two_pi * 1.1]),
            masked: MaskedComponent::Xa1,
            amplitude: 2000.0,
        }
    }

    /// Refuses non-finite fields, `c = 0`, a zero amplitude, and orbits that diverge
    /// (`|state| > 1e6` or non-finite within [`VALIDATION_WARMUP_ITERATIONS`] = 10⁴ iterations).
    pub fn validate(&self) -> Result<(), KeyError> {
        let p = &self.params;
        let scalars: [(&'static str, f64); 4] = [
            ("b", p.b),
            ("c", p.c),
            ("eta", p.eta),
            ("amplitude", self.amplitude),
        ];
        for (field, value) in scalars {
            finite(field, value)?;
        }
        for (r, row) in p.coupling.iter().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                finite(COUPLING_FIELDS[r][c], v)?;
            }
        }
        for (i, &v) in self.initial.0.iter().enumerate() {
            finite(INITIAL_FIELDS[i], v)?;
        }
        if p.c == 0.0 {
            return Err(KeyError::Invalid {
                field: "c",
                value: p.c,
                fix: "the coupling strength must be non-zero (c = 0 decouples the two maps; paper: c = 4)",
            });
        }
        if self.amplitude == 0.0 {
            return Err(KeyError::Invalid {
                field: "amplitude",
                value: self.amplitude,
                fix:
                    "a zero amplitude sends the plaintext unmasked; use a non-zero A (paper: 2000)",
            });
        }
        let mut s = self.initial;
        for k in 1..=VALIDATION_WARMUP_ITERATIONS {
            s = step(p, &s);
            for (i, &v) in s.0.iter().enumerate() {
                if v.is_nan() || libm::fabs(v) > DIVERGENCE_BOUND {
                    let (field, fix) = self.divergence_suspect();
                    return Err(KeyError::Diverges {
                        iteration: k,
                        component: STATE_NAMES[i],
                        value: v,
                        bound: DIVERGENCE_BOUND,
                        warmup: VALIDATION_WARMUP_ITERATIONS,
                        field,
                        fix,
                    });
                }
            }
        }
        Ok(())
    }

    /// The field most likely responsible for a divergent orbit, and the fix.
    fn divergence_suspect(&self) -> (&'static str, &'static str) {
        if libm::fabs(self.params.b) >= 1.0 {
            (
                "b",
                "|b| >= 1 makes the x_2 recursion x2' = b*x2 + ... expanding; choose |b| < 1 (paper: b = -0.5)",
            )
        } else if self.params.coupling != MapParams::PAPER_COUPLING {
            (
                "coupling",
                "only C = [[0.0, 0.0], [1.0, 0.0]] is known to keep the paper's parameters bounded",
            )
        } else {
            ("c", "reduce |c| or |eta| (paper: c = 4, eta = -0.5)")
        }
    }

    /// The same key with `x_a1(0)` multiplied by `(1 + rel)` — a "wrong key" for demonstrations.
    pub fn with_perturbed_xa1(&self, rel: f64) -> Self {
        let mut k = *self;
        k.initial.0[ChaosState::XA1] *= 1.0 + rel;
        k
    }

    /// The same key with `x_a1(0)` moved up by `ulps` units in the last place (towards +∞).
    pub fn with_xa1_ulps_up(&self, ulps: u32) -> Self {
        let mut k = *self;
        let x = &mut k.initial.0[ChaosState::XA1];
        for _ in 0..ulps {
            *x = next_up(*x);
        }
        k
    }
}

fn finite(field: &'static str, value: f64) -> Result<(), KeyError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(KeyError::NonFinite { field, value })
    }
}

/// The next representable f64 towards +∞ (`f64::next_up`, which is newer than this crate's MSRV).
pub(crate) fn next_up(x: f64) -> f64 {
    if x.is_nan() || x == f64::INFINITY {
        return x;
    }
    if x == 0.0 {
        return f64::from_bits(1);
    }
    let bits = x.to_bits();
    if x > 0.0 {
        f64::from_bits(bits + 1)
    } else {
        f64::from_bits(bits - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::string::ToString;

    #[test]
    fn paper_key_is_valid_and_pinned() {
        let k = ChaosKey::paper();
        assert_eq!(k.validate(), Ok(()));
        assert_eq!(k.initial.0[3].to_bits(), 0x401b_a561_4317_cb35);
        assert_eq!(k.initial.0[1], core::f64::consts::TAU);
    }

    #[test]
    fn refuses_non_finite_fields_by_name() {
        type Case = (&'static str, fn(&mut ChaosKey));
        let cases: [Case; 6] = [
            ("b", |k| k.params.b = f64::NAN),
            ("eta", |k| k.params.eta = f64::INFINITY),
            ("amplitude", |k| k.amplitude = f64::NEG_INFINITY),
            ("coupling[1][0]", |k| k.params.coupling[1][0] = f64::NAN),
            ("x_a[1]", |k| k.initial.0[1] = f64::NAN),
            ("x_b[0]", |k| k.initial.0[2] = f64::INFINITY),
        ];
        for (name, mutate) in cases {
            let mut k = ChaosKey::paper();
            mutate(&mut k);
            match k.validate() {
                Err(KeyError::NonFinite { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: expected NonFinite, got {other:?}"),
            }
            assert!(k.validate().unwrap_err().to_string().contains(name));
        }
    }

    #[test]
    fn refuses_diverging_b_naming_the_field() {
        let mut k = ChaosKey::paper();
        k.params.b = 1.5;
        let err = k.validate().unwrap_err();
        match &err {
            KeyError::Diverges {
                field, iteration, ..
            } => {
                assert_eq!(*field, "b");
                assert!(*iteration < VALIDATION_WARMUP_ITERATIONS);
            }
            other => panic!("expected Diverges, got {other:?}"),
        }
        let msg = err.to_string();
        assert!(msg.contains("`b`") && msg.contains("|b| < 1"), "{msg}");
    }

    #[test]
    fn refuses_zero_coupling_strength_and_amplitude() {
        let mut k = ChaosKey::paper();
        k.params.c = 0.0;
        assert!(matches!(
            k.validate(),
            Err(KeyError::Invalid { field: "c", .. })
        ));
        let mut k = ChaosKey::paper();
        k.amplitude = 0.0;
        assert!(matches!(
            k.validate(),
            Err(KeyError::Invalid {
                field: "amplitude",
                ..
            })
        ));
    }

    #[test]
    fn perturbations() {
        let k = ChaosKey::paper();
        let w = k.with_perturbed_xa1(1e-3);
        assert_eq!(w.initial.0[0], 1.001);
        assert_eq!(w.initial.0[1..], k.initial.0[1..]);
        let u = k.with_xa1_ulps_up(1);
        assert_eq!(u.initial.0[0].to_bits(), 1.0f64.to_bits() + 1);
        assert_eq!(next_up(-1.0).to_bits(), (-1.0f64).to_bits() - 1);
        assert_eq!(next_up(-0.0), f64::from_bits(1));
    }
}
