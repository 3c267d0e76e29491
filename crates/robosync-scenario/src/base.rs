//! Partial scenarios: a file writes only what differs from its base.
//!
//! The base is the `paper` preset, or what `extends = "<preset or file>"` names (a file
//! path is relative to the folder of the file that names it, and may itself extend
//! another). The file's tree is merged over the base's, table by table:
//!
//! * a value (number, string, list) the file writes replaces the base's;
//! * a table the file writes is merged key by key, except that a table whose `kind` differs
//!   from the base's (`[trajectory]`, `[topology]`) starts empty, since its fields depend on
//!   the kind;
//! * `name` and `description` are never inherited: they describe the file;
//! * a file with a `[fleet]` and no `[[robots]]` keeps only the base's leader, so
//!   `[fleet] followers = 10` means ten followers, not ten more than the base has; the same
//!   holds when `--set fleet.…` creates the fleet of a preset or of a file that lists no
//!   robots itself (robots a file lists are kept, and the fleet follows them).

use crate::error::ScenarioError;
use crate::presets::PRESETS;
use crate::schema::{parse_toml, Scenario};
use std::path::{Path, PathBuf};

/// Bases deeper than this are refused (a file that extends itself, directly or not).
const MAX_DEPTH: usize = 8;

/// The key that names the base.
pub const EXTENDS: &str = "extends";

/// A file's tree with its base merged in.
pub(crate) struct Merged {
    pub tree: toml::Value,
    /// The file itself (not its base) writes `[[robots]]`.
    pub writes_robots: bool,
}

/// The tree of `text` with its base merged in; `dir` is where relative `extends` paths
/// start (the current folder when none).
pub(crate) fn merged_tree(text: &str, dir: Option<&Path>) -> Result<Merged, ScenarioError> {
    merged_at(text, dir, &mut Vec::new())
}

fn merged_at(
    text: &str,
    dir: Option<&Path>,
    chain: &mut Vec<PathBuf>,
) -> Result<Merged, ScenarioError> {
    let mut own = match parse_toml(text)? {
        toml::Value::Table(t) => t,
        _ => toml::Table::new(),
    };
    let base_name = match own.remove(EXTENDS) {
        None => "paper".to_string(),
        Some(toml::Value::String(s)) => s,
        Some(other) => {
            return Err(ScenarioError::Field {
                path: EXTENDS.into(),
                message: format!(
                    "{other} is not a name: write extends = \"paper\" or extends = \"other.toml\""
                ),
            })
        }
    };
    let mut base = base_table(&base_name, dir, chain)?;
    base.remove("name");
    base.remove("description");
    let writes_robots = own.contains_key("robots");
    if own.contains_key("fleet") && !writes_robots {
        keep_only_leader(&mut base);
    }
    merge_into(&mut base, own);
    Ok(Merged {
        tree: toml::Value::Table(base),
        writes_robots,
    })
}

/// Drops every robot of `tree` but its leader (a `[fleet]` that replaces inherited followers).
pub(crate) fn keep_only_leader(tree: &mut toml::Table) {
    if let Some(toml::Value::Array(robots)) = tree.get_mut("robots") {
        robots.retain(|r| r.get("role").and_then(|v| v.as_str()) == Some("leader"));
    }
}

/// The tree of the base `name`: a preset, or a file (itself merged over its own base).
fn base_table(
    name: &str,
    dir: Option<&Path>,
    chain: &mut Vec<PathBuf>,
) -> Result<toml::Table, ScenarioError> {
    let is_file = name.ends_with(".toml") || name.contains(['/', '\\']);
    if !is_file {
        return match Scenario::preset(name) {
            Ok(s) => match s.to_value()? {
                toml::Value::Table(t) => Ok(t),
                _ => Ok(toml::Table::new()),
            },
            Err(_) => Err(ScenarioError::Field {
                path: EXTENDS.into(),
                message: format!(
                    "{name:?} is neither a preset ({}) nor a file (a path ending in .toml)",
                    PRESETS.join(", ")
                ),
            }),
        };
    }
    let path = match dir {
        Some(d) => d.join(name),
        None => PathBuf::from(name),
    };
    if chain.len() >= MAX_DEPTH || chain.contains(&path) {
        return Err(ScenarioError::Field {
            path: EXTENDS.into(),
            message: format!(
                "{} extends itself through {} (a base may not extend the file that uses it)",
                path.display(),
                chain
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(" → ")
            ),
        });
    }
    let text = std::fs::read_to_string(&path).map_err(|e| ScenarioError::Field {
        path: EXTENDS.into(),
        message: format!("cannot read the base {}: {e}", path.display()),
    })?;
    chain.push(path.clone());
    let tree = merged_at(&text, path.parent(), chain)?.tree;
    chain.pop();
    Ok(match tree {
        toml::Value::Table(mut t) => {
            // The base file's own name still must not leak into the file that extends it.
            t.remove("name");
            t
        }
        _ => toml::Table::new(),
    })
}

/// Merges `own` over `base` (see the module documentation).
fn merge_into(base: &mut toml::Table, own: toml::Table) {
    for (k, v) in own {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => {
                let same_kind = match (b.get("kind"), o.get("kind")) {
                    (Some(bk), Some(ok)) => bk == ok,
                    _ => true,
                };
                if same_kind {
                    merge_into(b, o);
                } else {
                    *b = o;
                }
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}
