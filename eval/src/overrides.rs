//! `key=value` overrides of a campaign config's TOML text: what `flapfarm campaign fork
//! --set nsga.mutation_eta=30` and `extend` (which raises `nsga.generations`) apply
//! before the result is validated as a whole, as any submitted config is.
//!
//! A key is a dotted path of TOML keys (`nsga.mutation_eta`, `seed`,
//! `problem.sim.cycles`); missing tables on the way are created. A value is parsed as a
//! TOML value (`30`, `true`, `"fork"`, `[1.1, 1.1]`); a bare word that is not one is
//! taken as a string (`name=fork`), so a shell user need not quote twice.

use crate::{Error, Result};

/// One parsed override.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The dotted key's parts.
    pub path: Vec<String>,
    /// The value.
    pub value: toml::Value,
}

impl std::str::FromStr for Override {
    type Err = Error;

    fn from_str(s: &str) -> Result<Override> {
        let (key, value) = s.split_once('=').ok_or_else(|| {
            Error::invalid(
                "override",
                format!("{s:?} is not key=value (e.g. nsga.mutation_eta=30)"),
            )
        })?;
        let path: Vec<String> = key
            .trim()
            .split('.')
            .map(|p| p.trim().to_string())
            .collect();
        if path.iter().any(String::is_empty) {
            return Err(Error::invalid(
                "override",
                format!("{key:?} is not a dotted key (e.g. nsga.mutation_eta)"),
            ));
        }
        Ok(Override {
            path,
            value: parse_value(value.trim()),
        })
    }
}

/// A TOML value, or the text itself as a string when it is not one.
fn parse_value(text: &str) -> toml::Value {
    format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

/// `text` (a TOML document) with every override applied in order, as TOML text. Only
/// the syntax is checked here; the caller validates the result as a campaign config.
pub fn apply(text: &str, overrides: &[Override]) -> Result<String> {
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| Error::invalid("campaign config", e.message().to_string()))?;
    for o in overrides {
        set(&mut doc, o)?;
    }
    toml::to_string(&doc)
        .map_err(|e| Error::invalid("campaign config", format!("cannot be written back: {e}")))
}

/// Parse every `key=value` of `sets` and apply them to `text` ([`apply`]).
pub fn apply_strs(text: &str, sets: &[String]) -> Result<String> {
    let overrides = sets
        .iter()
        .map(|s| s.parse())
        .collect::<Result<Vec<Override>>>()?;
    apply(text, &overrides)
}

fn set(doc: &mut toml::Table, o: &Override) -> Result<()> {
    let (last, tables) = o
        .path
        .split_last()
        .ok_or_else(|| Error::invalid("override", "has an empty key"))?;
    let mut table = doc;
    for (depth, part) in tables.iter().enumerate() {
        let entry = table
            .entry(part.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = entry.as_table_mut().ok_or_else(|| {
            Error::invalid(
                "override",
                format!(
                    "{} is a value, not a table, so {} cannot be set",
                    o.path[..=depth].join("."),
                    o.path.join(".")
                ),
            )
        })?;
    }
    table.insert(last.clone(), o.value.clone());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONFIG: &str =
        "name = \"z\" # a comment\nseed = 1\n[problem]\ntype = \"test\"\nname = \"zdt1\"\n";

    #[test]
    fn values_are_toml_or_strings_and_tables_are_created() {
        let out = apply_strs(
            CONFIG,
            &[
                "nsga.generations=20".into(),
                "seed = 7".into(),
                "name=fork".into(),
                "nsga.eliminate_duplicates=false".into(),
            ],
        )
        .expect("applies");
        let t: toml::Table = out.parse().expect("TOML");
        assert_eq!(t["nsga"]["generations"].as_integer(), Some(20));
        assert_eq!(t["seed"].as_integer(), Some(7));
        assert_eq!(t["name"].as_str(), Some("fork"));
        assert_eq!(t["nsga"]["eliminate_duplicates"].as_bool(), Some(false));
        assert_eq!(t["problem"]["name"].as_str(), Some("zdt1"));
    }

    #[test]
    fn malformed_overrides_are_refused_with_the_key() {
        let e = apply_strs(CONFIG, &["seed".into()]).expect_err("no =");
        assert!(e.to_string().contains("key=value"), "{e}");
        let e = apply_strs(CONFIG, &["nsga..x=1".into()]).expect_err("empty part");
        assert!(e.to_string().contains("dotted key"), "{e}");
        let e = apply_strs(CONFIG, &["seed.x=1".into()]).expect_err("not a table");
        assert!(e.to_string().contains("seed is a value"), "{e}");
    }
}
