//! Single keys of an experiment file set to other values (`lstm.epochs = 2`): what an HTTP
//! submission's `overrides` and each run of a sweep apply to the file's text before it is
//! validated as any file is. Missing tables are created; the result is the file as TOML.

use std::collections::BTreeMap;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OverrideError {
    /// The text is not a TOML document.
    #[error("{0}")]
    NotToml(String),
    /// `key` has an empty part (`lstm..epochs`, `.epochs`).
    #[error("{key:?}: use dotted keys of the experiment file, e.g. \"lstm.epochs\"")]
    EmptyPart { key: String },
    /// A part of `key` before its last names a value, not a table.
    #[error("{key:?}: `{value}` is a value, not a table")]
    NotATable { key: String, value: String },
}

/// `text` with each dotted key of `values` set (creating the tables it needs).
pub fn set_keys(text: &str, values: &BTreeMap<String, toml::Value>) -> Result<String, OverrideError> {
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| OverrideError::NotToml(e.to_string()))?;
    for (key, value) in values {
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(OverrideError::EmptyPart { key: key.clone() });
        }
        let (last, tables) = parts.split_last().expect("split yields one part at least");
        let mut table = &mut doc;
        for (i, part) in tables.iter().enumerate() {
            let entry = table
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = entry.as_table_mut().ok_or_else(|| OverrideError::NotATable {
                key: key.clone(),
                value: parts[..=i].join("."),
            })?;
        }
        table.insert(last.to_string(), value.clone());
    }
    Ok(toml::to_string(&doc).expect("a TOML table always writes as TOML"))
}

/// The value at dotted `key` of the file `text`, as TOML writes it, if it has one.
pub fn file_value(text: &str, key: &str) -> Option<String> {
    let doc: toml::Table = toml::from_str(text).ok()?;
    let mut parts = key.split('.');
    let mut v = doc.get(parts.next()?)?;
    for p in parts {
        v = v.as_table()?.get(p)?;
    }
    Some(v.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_set_and_missing_tables_made() {
        let text = "name = \"q\"\n[lstm]\nepochs = 8\n";
        let values = BTreeMap::from([
            ("lstm.epochs".to_string(), toml::Value::Integer(2)),
            ("windows.shift".to_string(), toml::Value::Integer(20)),
        ]);
        let out = set_keys(text, &values).unwrap();
        assert_eq!(file_value(&out, "lstm.epochs").as_deref(), Some("2"));
        assert_eq!(file_value(&out, "windows.shift").as_deref(), Some("20"));
        assert_eq!(file_value(&out, "name").as_deref(), Some("\"q\""));
    }

    #[test]
    fn a_key_through_a_value_or_with_an_empty_part_is_refused() {
        let text = "name = \"q\"\n";
        let through = BTreeMap::from([("name.first".to_string(), toml::Value::Integer(1))]);
        assert_eq!(
            set_keys(text, &through),
            Err(OverrideError::NotATable {
                key: "name.first".into(),
                value: "name".into()
            })
        );
        let empty = BTreeMap::from([("lstm..epochs".to_string(), toml::Value::Integer(1))]);
        assert!(matches!(
            set_keys(text, &empty),
            Err(OverrideError::EmptyPart { .. })
        ));
    }
}
