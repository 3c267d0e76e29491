//! Where a scenario comes from (a preset or TOML text) and `--set dotted.key=value`
//! overrides applied to its tree before it is read.

use crate::error::ScenarioError;
use crate::schema::Scenario;

/// Applies one `dotted.key=value` override to a scenario tree. Path segments are table keys
/// or array indices (`robots.1.theta_rad`); the value is read as TOML (`0.5`, `"chain"`,
/// `[0.1, 0.2]`, `true`) and, failing that, as a string (`--set topology.kind=chain`).
pub fn apply_set(tree: &mut toml::Value, arg: &str) -> Result<(), ScenarioError> {
    let bad = |reason: String| ScenarioError::BadSet {
        arg: arg.to_string(),
        reason,
    };
    let (path, raw) = arg
        .split_once('=')
        .ok_or_else(|| bad("expected dotted.key=value, e.g. --set link.period_s=0.05".into()))?;
    let path = path.trim();
    if path.is_empty() {
        return Err(bad("the key is empty".into()));
    }
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.trim().to_string()),
    };
    let segments: Vec<&str> = path.split('.').collect();
    let mut node = tree;
    let mut walked = String::new();
    for (k, seg) in segments.iter().enumerate() {
        let last = k + 1 == segments.len();
        let here = if walked.is_empty() {
            seg.to_string()
        } else {
            format!("{walked}.{seg}")
        };
        node = match node {
            toml::Value::Table(t) => {
                if last {
                    t.insert(seg.to_string(), value);
                    return Ok(());
                }
                t.entry(seg.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            }
            toml::Value::Array(a) => {
                let idx: usize = seg.parse().map_err(|_| {
                    bad(format!(
                        "`{walked}` is a list; use a number to index it, e.g. {walked}.0"
                    ))
                })?;
                let len = a.len();
                let slot = a.get_mut(idx).ok_or_else(|| {
                    bad(format!(
                        "`{walked}` has {len} entries (0..{len}); index {idx} does not exist"
                    ))
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(bad(format!(
                    "`{walked}` is a value, not a table; `{here}` cannot be set"
                )))
            }
        };
        walked = here;
    }
    Ok(())
}

/// Where a scenario comes from.
#[derive(Clone, Debug)]
pub enum Source {
    /// A built-in preset by name.
    Preset(String),
    /// TOML text; an `extends = "file.toml"` in it is relative to the current folder.
    Toml {
        /// The text.
        text: String,
    },
    /// The text of a scenario file; an `extends = "file.toml"` in it is relative to the
    /// file's folder.
    File {
        /// Where the text was read from.
        path: std::path::PathBuf,
        /// The text.
        text: String,
    },
}

/// Reads a source with `--set` overrides applied: a file is merged over its base
/// (`extends`, by default the `paper` preset; see [`crate::base`]). A `[fleet]` is not
/// expanded yet and nothing is validated: [`resolve`] does both.
pub fn load(source: &Source, sets: &[String]) -> Result<Scenario, ScenarioError> {
    let crate::base::Merged {
        mut tree,
        writes_robots,
    } = match source {
        Source::Preset(name) => crate::base::Merged {
            tree: Scenario::preset(name)?.to_value()?,
            writes_robots: false,
        },
        Source::Toml { text } => crate::base::merged_tree(text, None)?,
        Source::File { path, text } => crate::base::merged_tree(text, path.parent())?,
    };
    let had_fleet = tree.get("fleet").is_some();
    for s in sets {
        apply_set(&mut tree, s)?;
    }
    // A fleet made by `--set` replaces the followers the source inherited (see crate::base).
    let sets_robots = sets.iter().any(|s| s.starts_with("robots"));
    if !had_fleet && tree.get("fleet").is_some() && !writes_robots && !sets_robots {
        if let toml::Value::Table(t) = &mut tree {
            crate::base::keep_only_leader(t);
        }
    }
    Scenario::from_value(tree)
}

/// Builds a validated scenario from a source and `--set` overrides: [`load`], the
/// `[fleet]` expanded into `robots`, every field validated.
pub fn resolve(source: &Source, sets: &[String]) -> Result<Scenario, ScenarioError> {
    let mut sc = load(source, sets)?;
    sc.expand_fleet()?;
    sc.validate()?;
    Ok(sc)
}

/// [`resolve`], validated with [`Scenario::validate_like`] against `checked` (a scenario that
/// passed validation, such as a sweep's base): the same scenario and the same verdict, without
/// repeating the whole-run checks whose inputs are `checked`'s.
pub fn resolve_like(
    source: &Source,
    sets: &[String],
    checked: &Scenario,
) -> Result<Scenario, ScenarioError> {
    let mut sc = load(source, sets)?;
    sc.expand_fleet()?;
    sc.validate_like(checked)?;
    Ok(sc)
}
