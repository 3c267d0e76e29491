//! What is wrong with a scenario: a field, its value and the fix.

use std::fmt;

pub(crate) fn fmt_f(v: f64) -> String {
    format!("{v}")
}

/// A value as the user writes it in TOML (`[0.1, 0.1]`, `"ghost"`, `[[2.0, 0.0], [0.0, 2.0]]`);
/// numbers TOML cannot hold (NaN, ±∞) as `nan`, `inf`, `-inf`.
pub(crate) fn fmt_toml<T: serde::Serialize + ?Sized>(v: &T) -> String {
    match toml::Value::try_from(v) {
        Ok(t) => t.to_string(),
        Err(_) => "(not writable as TOML)".into(),
    }
}

/// `Some(n)` when `x = n·step` for a whole n ≥ 1 (to 1e-9 relative).
pub(crate) fn whole_multiple(x: f64, step: f64) -> Option<usize> {
    if !(x.is_finite() && step.is_finite() && step > 0.0 && x > 0.0) {
        return None;
    }
    let q = x / step;
    let n = q.round();
    (n >= 1.0 && (q - n).abs() <= 1e-9 * n.max(1.0)).then_some(n as usize)
}

/// A deserialiser's message in a user's words: on one line, without the TOML parser's own
/// "in `field`" note (the error names the field already), Rust's type names as what to
/// write ("expected usize" → "expected a whole number ≥ 0"), and a suggestion for a
/// misspelt name ([`with_suggestion`]).
pub(crate) fn user_message(raw: &str) -> String {
    let one_line = raw
        .lines()
        .map(str::trim)
        .filter(|l| {
            let path_note = l.starts_with("in `") && l.ends_with('`');
            !(l.is_empty() || path_note)
        })
        .collect::<Vec<_>>()
        .join(" ");
    let mut m = one_line;
    for (rust, words) in [
        ("usize", "a whole number ≥ 0"),
        ("u64", "a whole number ≥ 0"),
        ("u32", "a whole number ≥ 0"),
        ("u16", "a whole number ≥ 0"),
        ("u8", "a whole number ≥ 0"),
        ("i64", "a whole number"),
        ("i32", "a whole number"),
        ("f64", "a number"),
        ("f32", "a number"),
    ] {
        for (from, to) in [
            (format!("expected {rust}"), format!("expected {words}")),
            (format!("`{rust}`"), words.to_string()),
        ] {
            m = m.replace(&from, &to);
        }
    }
    with_suggestion(&m)
}

/// Serde's "unknown field `perod_s`, expected one of `period_s`, …" (or "unknown variant")
/// with "; did you mean `period_s`?" appended when one expected name is close to the
/// unknown one (an edit distance of at most a third of its length, and at least 2).
pub(crate) fn with_suggestion(message: &str) -> String {
    let Some(rest) = ["unknown field `", "unknown variant `"]
        .iter()
        .find_map(|p| message.find(p).map(|i| &message[i + p.len()..]))
    else {
        return message.to_string();
    };
    let Some((unknown, tail)) = rest.split_once('`') else {
        return message.to_string();
    };
    let expected: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
    let limit = (unknown.chars().count() / 3).max(2);
    let best = expected
        .iter()
        .map(|e| (edit_distance(unknown, e), *e))
        .filter(|(d, _)| *d <= limit)
        .min();
    match best {
        Some((_, name)) => format!("{message}; did you mean `{name}`?"),
        None => message.to_string(),
    }
}

/// Levenshtein distance in characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// One invalid field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    /// Dotted path, e.g. `robots[1].xi0_mps`.
    pub field: String,
    /// The value found.
    pub value: String,
    /// What is allowed instead, and how to fix it.
    pub allowed: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} = {}: allowed is {}",
            self.field, self.value, self.allowed
        )
    }
}

/// Why a scenario cannot run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The TOML text does not parse.
    #[error("the scenario is not valid TOML: {0}")]
    Toml(String),
    /// A field is unknown, missing or of the wrong type.
    #[error("scenario field `{path}`: {message}")]
    Field {
        /// Dotted path of the field (`.` for the top level).
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Values out of range or inconsistent.
    #[error("the scenario is invalid:\n{}", .0.iter().map(|e| format!("  - {e}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<FieldError>),
    /// No preset of this name.
    #[error("unknown preset {0:?}; the presets are: {list}", list = .1.join(", "))]
    UnknownPreset(String, &'static [&'static str]),
    /// A `--set` argument that cannot be applied.
    #[error("--set {arg}: {reason}")]
    BadSet {
        /// The argument as given.
        arg: String,
        /// Why it cannot be applied.
        reason: String,
    },
    /// The scenario could not be written as TOML.
    #[error("cannot write the scenario as TOML: {0}")]
    Serialize(String),
}
