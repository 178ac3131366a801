//! What `POST /api/v1/runs` accepts: an experiment file's TOML text (as the body, or as
//! `{"toml": ...}`), or the name of one in the experiments folder (`{"experiment": "quick"}`),
//! with optional overrides of single keys (`{"overrides": {"lstm.epochs": 2}}`). The result is
//! validated exactly as `dyad queue` validates a file, before anything is queued.

use crate::error::ApiError;
use dyad_runner::Experiment;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Submission {
    experiment: Option<String>,
    toml: Option<String>,
    #[serde(default)]
    overrides: BTreeMap<String, serde_json::Value>,
}

pub struct Submitted {
    pub experiment: Experiment,
    /// The text that is stored and run (the file with the overrides applied).
    pub content: String,
    /// The file it came from (named experiments), or `request body`.
    pub file: PathBuf,
    pub overrides: BTreeMap<String, serde_json::Value>,
}

/// Where a body's experiment says it is, in error messages and relative `dataset.raw` paths
/// (which resolve against the server's working folder).
const BODY: &str = "request body";

pub fn parse(content_type: &str, body: &[u8], experiments: &Path) -> Result<Submitted, ApiError> {
    let mime = content_type
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let text = || {
        std::str::from_utf8(body)
            .map_err(|e| ApiError::bad("invalid_body", format!("the body is not UTF-8 text: {e}")))
    };
    let (text, file, overrides) = match mime.as_str() {
        "application/toml" | "text/toml" | "text/plain" => (text()?.to_string(), PathBuf::from(BODY), BTreeMap::new()),
        "application/json" => {
            let s: Submission = serde_json::from_slice(body)
                .map_err(|e| ApiError::bad("invalid_json", format!("the JSON body: {e}")))?;
            match (s.experiment, s.toml) {
                (Some(name), None) => {
                    let (text, file) = named(&name, experiments)?;
                    (text, file, s.overrides)
                }
                (None, Some(toml)) => (toml, PathBuf::from(BODY), s.overrides),
                _ => {
                    return Err(ApiError::bad(
                        "invalid_json",
                        "give exactly one of `experiment` (a name in the experiments folder) or `toml` (an experiment file's text)",
                    ))
                }
            }
        }
        _ => {
            return Err(ApiError::UnsupportedMediaType(format!(
                "Content-Type {content_type:?}: send application/json ({{\"experiment\": \"quick\"}}) or application/toml (an experiment file)"
            )))
        }
    };
    let content = if overrides.is_empty() {
        text
    } else {
        apply_overrides(&text, &file, &overrides)?
    };
    let experiment =
        Experiment::parse(&file, &content).map_err(|e| ApiError::bad("invalid_experiment", e.to_string()))?;
    Ok(Submitted {
        experiment,
        content,
        file,
        overrides,
    })
}

/// The text of `experiments/<name>.toml`; the name may only be a plain file stem.
fn named(name: &str, experiments: &Path) -> Result<(String, PathBuf), ApiError> {
    let plain = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_".contains(c));
    if !plain {
        return Err(ApiError::bad(
            "invalid_experiment",
            format!("experiment = {name:?}: use the name of a file in the experiments folder, letters, digits, '-' and '_' (e.g. \"quick\")"),
        ));
    }
    let file = experiments.join(format!("{name}.toml"));
    match std::fs::read_to_string(&file) {
        Ok(text) => Ok((text, file)),
        Err(_) => {
            let mut known: Vec<String> = std::fs::read_dir(experiments)
                .into_iter()
                .flatten()
                .flatten()
                .filter_map(|e| e.file_name().to_str()?.strip_suffix(".toml").map(String::from))
                .collect();
            known.sort();
            Err(ApiError::bad(
                "unknown_experiment",
                format!(
                    "experiment = {name:?}: no such file in the experiments folder; known: {}",
                    known.join(", ")
                ),
            ))
        }
    }
}

fn to_toml(key: &str, v: &serde_json::Value) -> Result<toml::Value, ApiError> {
    use serde_json::Value as J;
    let bad = |what: &str| {
        ApiError::bad(
            "invalid_override",
            format!("overrides.{key}: {what}; give a string, number, boolean, array or table"),
        )
    };
    Ok(match v {
        J::Null => return Err(bad("null has no TOML value")),
        J::Bool(b) => toml::Value::Boolean(*b),
        J::Number(n) => match n.as_i64() {
            Some(i) => toml::Value::Integer(i),
            None => toml::Value::Float(n.as_f64().ok_or_else(|| bad("the number is out of range"))?),
        },
        J::String(s) => toml::Value::String(s.clone()),
        J::Array(a) => toml::Value::Array(a.iter().map(|x| to_toml(key, x)).collect::<Result<_, _>>()?),
        J::Object(o) => toml::Value::Table(
            o.iter()
                .map(|(k, x)| Ok((k.clone(), to_toml(key, x)?)))
                .collect::<Result<_, ApiError>>()?,
        ),
    })
}

/// Sets each dotted key (`sync.rate_hz`) in the file's tables, creating missing tables.
fn apply_overrides(
    text: &str,
    file: &Path,
    overrides: &BTreeMap<String, serde_json::Value>,
) -> Result<String, ApiError> {
    let mut doc: toml::Table = toml::from_str(text)
        .map_err(|e| ApiError::bad("invalid_experiment", format!("{}: {e}", file.display())))?;
    for (key, value) in overrides {
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(ApiError::bad(
                "invalid_override",
                format!(
                    "overrides key {key:?}: use dotted keys of the experiment file, e.g. \"lstm.epochs\""
                ),
            ));
        }
        let (last, tables) = parts.split_last().expect("split yields one part at least");
        let mut table = &mut doc;
        for (i, part) in tables.iter().enumerate() {
            let entry = table
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = entry.as_table_mut().ok_or_else(|| {
                ApiError::bad(
                    "invalid_override",
                    format!(
                        "overrides key {key:?}: `{}` is a value, not a table",
                        parts[..=i].join(".")
                    ),
                )
            })?;
        }
        table.insert(last.to_string(), to_toml(key, value)?);
    }
    toml::to_string(&doc).map_err(|e| ApiError::Internal(format!("writing the overridden experiment: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str =
        "name = \"tiny\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n[ingest]\n[sync]\n";

    fn dir() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("tiny.toml"), TINY).unwrap();
        d
    }

    fn err(content_type: &str, body: &str) -> ApiError {
        parse(content_type, body.as_bytes(), dir().path())
            .err()
            .expect("an error")
    }

    #[test]
    fn names_bodies_and_overrides() {
        let d = dir();
        let named = parse("application/json", br#"{"experiment": "tiny"}"#, d.path()).unwrap();
        assert_eq!(
            (named.experiment.name.as_str(), named.content.as_str()),
            ("tiny", TINY)
        );
        assert_eq!(named.file, d.path().join("tiny.toml"));
        let body = parse("application/toml; charset=utf-8", TINY.as_bytes(), d.path()).unwrap();
        assert_eq!(body.file, PathBuf::from(BODY));
        let o = parse(
            "application/json",
            br#"{"experiment": "tiny", "overrides": {"sync.rate_hz": 250, "dataset.simulate.dyads": 3, "windows.shift": 25}}"#,
            d.path(),
        )
        .unwrap();
        assert_eq!(o.experiment.sync.unwrap().rate_hz, 250.0);
        assert_eq!(o.experiment.dataset.simulate.unwrap().dyads, 3);
        assert_eq!(o.experiment.windows.unwrap().shift, 25);
        assert_eq!(o.overrides.len(), 3);
    }

    #[test]
    fn bad_submissions_name_the_key() {
        let range = err(
            "application/json",
            r#"{"experiment": "tiny", "overrides": {"sync.rate_hz": 5}}"#,
        );
        assert_eq!(range.code(), "invalid_experiment");
        assert!(range.to_string().contains("sync.rate_hz"), "{range}");
        let unknown = err("application/toml", &format!("{TINY}rate = 3\n"));
        assert!(
            unknown.to_string().contains("rate") && unknown.to_string().contains(BODY),
            "{unknown}"
        );
        let syntax = err("application/toml", "name = ");
        assert_eq!(syntax.code(), "invalid_experiment");
        let traversal = err("application/json", r#"{"experiment": "../secrets"}"#);
        assert_eq!(traversal.code(), "invalid_experiment");
        let missing = err("application/json", r#"{"experiment": "nope"}"#);
        assert!(
            missing.code() == "unknown_experiment" && missing.to_string().contains("tiny"),
            "{missing}"
        );
        let both = err(
            "application/json",
            &format!(r#"{{"experiment": "tiny", "toml": {:?}}}"#, TINY),
        );
        assert!(both.to_string().contains("exactly one"), "{both}");
        let typo = err("application/json", r#"{"experiment": "tiny", "overide": {}}"#);
        assert!(
            typo.code() == "invalid_json" && typo.to_string().contains("overide"),
            "{typo}"
        );
        let not_table = err(
            "application/json",
            r#"{"experiment": "tiny", "overrides": {"name.x": 1}}"#,
        );
        assert!(not_table.to_string().contains("`name` is a value"), "{not_table}");
        let null = err(
            "application/json",
            r#"{"experiment": "tiny", "overrides": {"sync.rate_hz": null}}"#,
        );
        assert_eq!(null.code(), "invalid_override");
        assert_eq!(err("application/json", "{not json").code(), "invalid_json");
        assert_eq!(err("image/png", "x").code(), "unsupported_media_type");
        let binary = parse("application/toml", &[0xff, 0xfe], dir().path())
            .err()
            .unwrap();
        assert_eq!(binary.code(), "invalid_body");
    }
}
