//! TOML key files (feature `keyfile`). Layout (see `docs/chaos.md`):
//!
//! ```toml
//! b = -0.5
//! c = 4.0
//! eta = -0.5
//! coupling = [[0.0, 0.0], [1.0, 0.0]]
//! x_a = [1.0, 6.283185307179586]
//! x_b = [1.1, 6.911503837897546]
//! masked = "xa1"          # optional, default "xa1"
//! amplitude = 2000.0
//! ```

use alloc::format;
use alloc::string::{String, ToString};

use crate::key::{ChaosKey, KeyError, MaskedComponent};
use crate::map::{ChaosState, MapParams};

/// The on-disk form of a key: flat, one TOML key per field. Public so that other formats
/// (a scenario's `[link.key]` table) embed exactly the layout of a key file.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyFields {
    /// Map parameter b.
    pub b: f64,
    /// Coupling strength c.
    pub c: f64,
    /// Bifurcation parameter η.
    pub eta: f64,
    /// Coupling matrix C, row-major.
    pub coupling: [[f64; 2]; 2],
    /// x_a(0).
    pub x_a: [f64; 2],
    /// x_b(0).
    pub x_b: [f64; 2],
    /// The state component used as keystream.
    #[serde(default)]
    pub masked: MaskedComponent,
    /// Mask amplitude A.
    pub amplitude: f64,
}

impl From<KeyFields> for ChaosKey {
    fn from(f: KeyFields) -> Self {
        ChaosKey {
            params: MapParams {
                b: f.b,
                c: f.c,
                eta: f.eta,
                coupling: f.coupling,
            },
            initial: ChaosState([f.x_a[0], f.x_a[1], f.x_b[0], f.x_b[1]]),
            masked: f.masked,
            amplitude: f.amplitude,
        }
    }
}

impl From<&ChaosKey> for KeyFields {
    fn from(k: &ChaosKey) -> Self {
        let [xa1, xa2, xb1, xb2] = k.initial.0;
        KeyFields {
            b: k.params.b,
            c: k.params.c,
            eta: k.params.eta,
            coupling: k.params.coupling,
            x_a: [xa1, xa2],
            x_b: [xb1, xb2],
            masked: k.masked,
            amplitude: k.amplitude,
        }
    }
}

/// Why a key file was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KeyFileError {
    /// Not valid TOML, a field is missing, unknown, or has the wrong type.
    #[error(
        "key file: {message}\n\
         expected the fields b, c, eta (numbers), coupling ([[c00, c01], [c10, c11]]), \
         x_a and x_b ([x1, x2]), amplitude (number) and optionally masked (\"xa1\" | \"xa2\" | \"xb1\" | \"xb2\"); \
         see docs/chaos.md or keys/paper.toml"
    )]
    Parse {
        /// The TOML parser's message (names the field and the line).
        message: String,
    },
    /// Well-formed, but the key itself is refused by [`ChaosKey::validate`].
    #[error("key file: {0}")]
    Invalid(#[from] KeyError),
}

/// Parses and validates a TOML key file.
pub fn load_key_toml(text: &str) -> Result<ChaosKey, KeyFileError> {
    let f: KeyFields = toml::from_str(text).map_err(|e| KeyFileError::Parse {
        message: e.to_string().trim_end().into(),
    })?;
    let key = ChaosKey::from(f);
    key.validate()?;
    Ok(key)
}

/// Writes a key in the layout [`load_key_toml`] reads. Every f64 is written in Rust's
/// shortest round-trip form, so loading the text gives back the same bits.
pub fn key_to_toml(key: &ChaosKey) -> String {
    let [xa1, xa2, xb1, xb2] = key.initial.0;
    let p = &key.params;
    let [[c00, c01], [c10, c11]] = p.coupling;
    // Written by hand (not through serde) to keep a fixed, commented, diff-friendly layout.
    format!(
        "# robosync-chaos key: the secret initial state and parameters of the chaotic map that masks\n\
         # the leader's state on the link. Keep it secret: anyone holding it can unmask the stream.\n\
         b = {}\n\
         c = {}\n\
         eta = {}\n\
         coupling = [[{}, {}], [{}, {}]]\n\
         x_a = [{}, {}]\n\
         x_b = [{}, {}]\n\
         masked = \"{}\"\n\
         amplitude = {}\n",
        f(p.b),
        f(p.c),
        f(p.eta),
        f(c00),
        f(c01),
        f(c10),
        f(c11),
        f(xa1),
        f(xa2),
        f(xb1),
        f(xb2),
        key.masked.name(),
        f(key.amplitude),
    )
}

/// A TOML float literal: Rust's shortest round-trip `Debug` form always has a `.` or an exponent.
/// Non-finite values (refused by the loader anyway) use TOML's `nan` / `inf`.
fn f(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{x:?}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER_TOML: &str = include_str!("../keys/paper.toml");

    #[test]
    fn shipped_paper_key_equals_chaos_key_paper() {
        let key = load_key_toml(PAPER_TOML).unwrap();
        let paper = ChaosKey::paper();
        assert_eq!(key, paper);
        for i in 0..4 {
            assert_eq!(key.initial.0[i].to_bits(), paper.initial.0[i].to_bits());
        }
        assert_eq!(key_to_toml(&paper), PAPER_TOML);
    }

    #[test]
    fn round_trip_keeps_bits() {
        let mut key = ChaosKey::paper().with_perturbed_xa1(1e-9);
        key.masked = MaskedComponent::Xb2;
        key.params.coupling[0][1] = 1e-300;
        key.amplitude = 1.0 / 3.0;
        let back = load_key_toml(&key_to_toml(&key)).unwrap();
        assert_eq!(back, key);
    }

    #[test]
    fn serde_names_follow_the_api() {
        #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
        struct W {
            variant: crate::MaskVariant,
            masked: MaskedComponent,
            key: ChaosKey,
        }
        let w = W {
            variant: crate::MaskVariant::PerValue,
            masked: MaskedComponent::Xb2,
            key: ChaosKey::paper(),
        };
        let text = toml::to_string(&w).unwrap();
        assert!(text.contains("variant = \"per_value\""), "{text}");
        assert!(text.contains("masked = \"xb2\""), "{text}");
        assert!(
            text.contains("[key.params]") && text.contains("eta = -0.5"),
            "{text}"
        );
        assert!(text.contains("initial = [1.0, 6.283185307179586"), "{text}");
        assert_eq!(toml::from_str::<W>(&text).unwrap(), w);
    }

    #[test]
    fn masked_defaults_to_xa1() {
        let text = PAPER_TOML.replace("masked = \"xa1\"\n", "");
        assert_eq!(load_key_toml(&text).unwrap().masked, MaskedComponent::Xa1);
    }

    #[test]
    fn errors_name_the_field() {
        let missing = PAPER_TOML.replace("eta = -0.5\n", "");
        let e = load_key_toml(&missing).unwrap_err().to_string();
        assert!(e.contains("eta"), "{e}");

        let unknown = format!("{PAPER_TOML}etta = 1.0\n");
        let e = load_key_toml(&unknown).unwrap_err().to_string();
        assert!(e.contains("etta"), "{e}");

        let wrong_type = PAPER_TOML.replace("c = 4.0", "c = \"four\"");
        let e = load_key_toml(&wrong_type).unwrap_err().to_string();
        assert!(e.contains('c') && e.contains("four"), "{e}");

        let bad_masked = PAPER_TOML.replace("\"xa1\"", "\"xc1\"");
        let e = load_key_toml(&bad_masked).unwrap_err().to_string();
        assert!(e.contains("xc1") && e.contains("masked"), "{e}");

        let nan = PAPER_TOML.replace("b = -0.5", "b = nan");
        let e = load_key_toml(&nan).unwrap_err();
        assert!(
            matches!(
                e,
                KeyFileError::Invalid(KeyError::NonFinite { field: "b", .. })
            ),
            "{e:?}"
        );

        let diverging = PAPER_TOML.replace("b = -0.5", "b = 1.5");
        let e = load_key_toml(&diverging).unwrap_err().to_string();
        assert!(e.contains("`b`") && e.contains("diverges"), "{e}");
    }
}
