//! A scenario as commented TOML: the text of `scenarios/paper.toml` with the scenario's
//! values in it.
//!
//! `scenarios/paper.toml` is the one source of the comments: [`PAPER_TOML`] is that file,
//! and [`Scenario::to_commented_toml`] writes a scenario by putting its values into that
//! text (keeping every comment and the layout, matrices on one line). The `paper` preset
//! therefore prints as exactly that file; a value that differs from the paper's gets
//! `# paper: <value>` as its comment instead of the paper's; a field the paper does not
//! have is added at the end of its table, a table at the end of the file (before the
//! robots).

use crate::error::ScenarioError;
use crate::schema::Scenario;
use toml_edit::{ArrayOfTables, DocumentMut, InlineTable, Item, Table, Value};

/// `scenarios/paper.toml`: the `paper` preset with its comments.
pub const PAPER_TOML: &str = include_str!("../../../scenarios/paper.toml");

impl Scenario {
    /// This scenario as the commented TOML of `scenarios/paper.toml` with its values (the
    /// `paper` preset gives exactly that file).
    pub fn to_commented_toml(&self) -> Result<String, ScenarioError> {
        let mut doc: DocumentMut = PAPER_TOML
            .parse()
            .map_err(|e: toml_edit::TomlError| ScenarioError::Serialize(e.to_string()))?;
        let tree = match self.to_value()? {
            toml::Value::Table(t) => t,
            _ => toml::Table::new(),
        };
        overlay(doc.as_table_mut(), &tree, true);
        Ok(doc.to_string())
    }
}

/// Puts the values of `tree` into `doc` (see the module documentation).
fn overlay(doc: &mut Table, tree: &toml::Table, top: bool) {
    let gone: Vec<String> = doc
        .iter()
        .map(|(k, _)| k.to_string())
        .filter(|k| !tree.contains_key(k))
        .collect();
    for k in gone {
        doc.remove(&k);
    }
    // The robots stay last: new tables go before them.
    let robots = if top { doc.remove("robots") } else { None };
    for (k, v) in tree {
        if top && k == "robots" {
            continue;
        }
        match (doc.get_mut(k), v) {
            (Some(Item::Table(t)), toml::Value::Table(vt)) => {
                if kind_of(t) == vt.get("kind").and_then(|k| k.as_str()).map(str::to_owned) {
                    overlay(t, vt, false);
                } else {
                    *t = new_table(vt);
                }
            }
            (Some(Item::Value(old)), v) => {
                if value_of(old).as_ref() != Some(v) {
                    let paper = bare(old).to_string();
                    // The comment starts in the column of the paper's comment, if it had one.
                    let suffix = old.decor().suffix().and_then(|s| s.as_str()).unwrap_or("");
                    let column = suffix
                        .find('#')
                        .map(|i| k.chars().count() + 3 + paper.chars().count() + i);
                    let prefix = old.decor().prefix().cloned();
                    *old = to_value(v);
                    if let Some(p) = prefix {
                        old.decor_mut().set_prefix(p);
                    }
                    let used = k.chars().count() + 3 + bare(old).to_string().chars().count();
                    let pad = column.map_or(2, |c| c.saturating_sub(used).max(2));
                    old.decor_mut()
                        .set_suffix(format!("{}# paper: {paper}", " ".repeat(pad)));
                }
            }
            (_, toml::Value::Table(vt)) => {
                doc.insert(k, Item::Table(new_table(vt)));
            }
            (_, v) => {
                doc.insert(k, Item::Value(to_value(v)));
            }
        }
    }
    if !top {
        return;
    }
    let Some(toml::Value::Array(list)) = tree.get("robots") else {
        return;
    };
    let mut aot = match robots {
        Some(Item::ArrayOfTables(a)) => a,
        _ => ArrayOfTables::new(),
    };
    while aot.len() > list.len() {
        aot.remove(aot.len() - 1);
    }
    // New robots list their fields in the order of the paper's first robot.
    let order: Vec<String> = aot
        .get(0)
        .map(|t| t.iter().map(|(k, _)| k.to_string()).collect())
        .unwrap_or_default();
    for (i, r) in list.iter().enumerate() {
        let Some(rt) = r.as_table() else { continue };
        match aot.get_mut(i) {
            Some(t) => overlay(t, rt, false),
            None => {
                let mut t = Table::new();
                let known = order.iter().filter_map(|k| rt.get_key_value(k.as_str()));
                let rest = rt.iter().filter(|(k, _)| !order.contains(k));
                for (k, v) in known.chain(rest) {
                    match v {
                        toml::Value::Table(sub) => t.insert(k, Item::Table(new_table(sub))),
                        v => t.insert(k, Item::Value(to_value(v))),
                    };
                }
                aot.push(t);
            }
        }
    }
    doc.insert("robots", Item::ArrayOfTables(aot));
}

fn kind_of(t: &Table) -> Option<String> {
    t.get("kind")
        .and_then(|k| k.as_value())
        .and_then(|v| v.as_str())
        .map(str::to_owned)
}

/// A value without its surrounding spaces and comment.
fn bare(v: &Value) -> Value {
    let mut v = v.clone();
    v.decor_mut().clear();
    v
}

/// What a value of the document reads as.
fn value_of(v: &Value) -> Option<toml::Value> {
    format!("v = {}", bare(v))
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
}

/// A table of the document (its sub-tables as tables of their own, lists inline).
fn new_table(t: &toml::Table) -> Table {
    let mut out = Table::new();
    for (k, v) in t {
        match v {
            toml::Value::Table(sub) => {
                out.insert(k, Item::Table(new_table(sub)));
            }
            v => {
                out.insert(k, Item::Value(to_value(v)));
            }
        }
    }
    out
}

fn to_value(v: &toml::Value) -> Value {
    match v {
        toml::Value::String(s) => Value::from(s.as_str()),
        toml::Value::Integer(i) => Value::from(*i),
        toml::Value::Float(f) => Value::from(*f),
        toml::Value::Boolean(b) => Value::from(*b),
        toml::Value::Datetime(d) => Value::from(d.to_string()),
        toml::Value::Array(a) => Value::Array(a.iter().map(to_value).collect()),
        toml::Value::Table(t) => {
            let mut it = InlineTable::new();
            for (k, v) in t {
                it.insert(k, to_value(v));
            }
            Value::InlineTable(it)
        }
    }
}
