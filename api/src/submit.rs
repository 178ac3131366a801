//! What `POST /api/v1/runs` accepts: an experiment file's TOML text (as the body, or as
//! `{"toml": ...}`), or the name of one in the experiments folder (`{"experiment": "quick"}`),
//! with optional overrides of single keys (`{"overrides": {"lstm.epochs": 2}}`). The result is
//! validated exactly as `dyad queue` validates a file, before anything is queued.
//!
//! A raw dataset named over HTTP (`[dataset] raw = "..."`, in the file or as an override) must
//! lie under one of the server's `--data-root` folders or its artifact store, checked on the
//! canonical path (no `..` or symlink leads out), before the experiment is validated: a token
//! holder cannot make the server read, or even probe for, folders outside them.

use crate::error::ApiError;
use dyad_runner::{Experiment, OverrideError};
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
    /// The runs of the file's `[sweep]` (issue 25), each checked as `experiment` is.
    pub sweep: Option<dyad_runner::Sweep>,
}

/// Where a body's experiment says it is, in error messages and relative `dataset.raw` paths
/// (which resolve against the server's working folder).
const BODY: &str = "request body";

/// Where HTTP submissions may read raw data from: the `--data-root` folders and the artifact
/// store, all canonical.
#[derive(Clone, Debug, Default)]
pub struct DataRoots {
    pub roots: Vec<PathBuf>,
    pub artifacts: Option<PathBuf>,
}

impl DataRoots {
    /// The server's roots (canonical already, see `ApiConfig::data_roots`) and its artifact store.
    pub fn of(c: &crate::state::ApiConfig) -> DataRoots {
        DataRoots {
            roots: c.data_roots.clone(),
            artifacts: Some(resolve(&absolute(&c.artifacts))),
        }
    }

    fn allowed(&self) -> impl Iterator<Item = &PathBuf> {
        self.roots.iter().chain(self.artifacts.iter())
    }

    fn describe(&self) -> String {
        let roots = if self.roots.is_empty() {
            "no --data-root is set, so HTTP runs may use [dataset.simulate] or data already in the artifact store".to_string()
        } else {
            format!(
                "the server's --data-root folders are {}",
                self.roots
                    .iter()
                    .map(|r| format!("{:?}", r.display().to_string()))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        match &self.artifacts {
            Some(a) => format!("{roots} (and the artifact store {:?})", a.display().to_string()),
            None => roots,
        }
    }

    /// Refuses `raw` (as the experiment gives it; relative to `file`'s folder) unless its
    /// canonical path lies under an allowed root. A path that does not exist is judged by its
    /// lexically normalised form, and gets the same answer as an existing folder outside the
    /// roots would: the reply says nothing about what exists outside them.
    pub fn check(&self, file: &Path, raw: &Path) -> Result<(), ApiError> {
        let joined = if raw.is_relative() {
            file.parent().unwrap_or(Path::new(".")).join(raw)
        } else {
            raw.to_path_buf()
        };
        let resolved = resolve(&absolute(&joined));
        if self.allowed().any(|root| resolved.starts_with(root)) {
            return Ok(());
        }
        Err(ApiError::bad(
            "raw_path_not_allowed",
            format!(
                "dataset.raw = {:?}: experiments submitted over HTTP may read raw data only under the server's data roots; {}. Ask the server's operator to start `dyad serve --data-root FOLDER`, or use [dataset.simulate]",
                raw.display().to_string(),
                self.describe()
            ),
        ))
    }
}

/// `path` against the working folder when relative (as the runner resolves it).
fn absolute(path: &Path) -> PathBuf {
    if path.is_relative() {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    } else {
        path.to_path_buf()
    }
}

/// The canonical form of a root for `--data-root`: it must be an existing folder.
pub fn data_root(path: &Path) -> Result<PathBuf, String> {
    let real = std::fs::canonicalize(path).map_err(|e| format!("--data-root {}: {e}", path.display()))?;
    if real.is_dir() {
        Ok(real)
    } else {
        Err(format!("--data-root {}: not a folder", path.display()))
    }
}

/// The canonical form of an absolute path as the OS resolves it: its longest prefix that exists
/// canonicalised (every symlink and `..` in it followed), the rest, which does not exist and so
/// holds no symlink, normalised lexically.
fn resolve(path: &Path) -> PathBuf {
    let parts: Vec<_> = path.components().collect();
    for k in (1..=parts.len()).rev() {
        let prefix: PathBuf = parts[..k].iter().collect();
        if let Ok(real) = std::fs::canonicalize(&prefix) {
            let rest: PathBuf = parts[k..].iter().collect();
            return normalise(&real.join(rest));
        }
    }
    normalise(path)
}

/// `.` and `..` taken out without touching the file system (`..` above the root stays at it).
fn normalise(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// `dataset.raw` of the experiment text, when it is a string (anything else is left for the
/// experiment's own validation to refuse).
fn raw_of(text: &str) -> Option<PathBuf> {
    let doc: toml::Table = toml::from_str(text).ok()?;
    doc.get("dataset")?
        .as_table()?
        .get("raw")?
        .as_str()
        .map(PathBuf::from)
}

pub fn parse(
    content_type: &str,
    body: &[u8],
    experiments: &Path,
    roots: &DataRoots,
) -> Result<Submitted, ApiError> {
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
        "application/toml" | "text/toml" => (text()?.to_string(), PathBuf::from(BODY), BTreeMap::new()),
        "application/json" => {
            let s: Submission = serde_json::from_slice(body)
                .map_err(|e| ApiError::bad("invalid_json", crate::error::json_wording(&e.to_string())))?;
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
        text.clone()
    } else {
        apply_overrides(&text, &file, &overrides)?
    };
    if let Some(raw) = raw_of(&content) {
        roots.check(&file, &raw)?;
    }
    if !overrides.is_empty() {
        // A sweep's file with the overrides but no [sweep] must hold on its own, so a bad
        // override is blamed on itself rather than on the first swept key checked after it.
        if let (Some(text), Some(content)) = (without_sweep(&text), without_sweep(&content)) {
            Experiment::parse(&file, &content).map_err(|e| blame(&text, &file, &overrides, e))?;
        }
    }
    if let Some(sweep) = sweep_of(&file, &content)? {
        for run in &sweep.runs {
            if let Some(raw) = raw_of(&run.text) {
                roots.check(&file, &raw)?;
            }
        }
        return Ok(Submitted {
            experiment: sweep.runs[0].experiment.clone(),
            content,
            file,
            overrides,
            sweep: Some(sweep),
        });
    }
    let experiment = Experiment::parse(&file, &content).map_err(|e| {
        if overrides.is_empty() {
            ApiError::bad("invalid_experiment", e.to_string())
        } else {
            blame(&text, &file, &overrides, e)
        }
    })?;
    Ok(Submitted {
        experiment,
        content,
        file,
        overrides,
        sweep: None,
    })
}

/// The file's text without its `[sweep]` table; `None` for a file without one (or not TOML).
fn without_sweep(text: &str) -> Option<String> {
    let mut doc: toml::Table = text.parse().ok()?;
    doc.remove("sweep")?;
    Some(toml::to_string(&doc).expect("a TOML table always writes as TOML"))
}

/// The file's sweep, refused whole (`invalid_sweep`, naming the key and the fix) when bad or
/// over [`dyad_runner::SWEEP_MAX_RUNS`] runs; `None` without `[sweep]` (or when the text is not
/// TOML, which the experiment's own check then says).
fn sweep_of(file: &Path, content: &str) -> Result<Option<dyad_runner::Sweep>, ApiError> {
    let has_sweep = content
        .parse::<toml::Table>()
        .is_ok_and(|t| t.contains_key("sweep"));
    if !has_sweep {
        return Ok(None);
    }
    dyad_runner::sweep_of(file, content, dyad_runner::SWEEP_MAX_RUNS)
        .map_err(|e| ApiError::bad("invalid_sweep", e.to_string()))
}

/// The names `{"experiment": NAME}` may give: the `.toml` files of the experiments folder, sorted.
pub(crate) fn known_experiments(experiments: &Path) -> Vec<String> {
    let mut known: Vec<String> = std::fs::read_dir(experiments)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.strip_suffix(".toml").map(String::from))
        .collect();
    known.sort();
    known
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
        Err(_) => Err(ApiError::bad(
            "unknown_experiment",
            format!(
                "experiment = {name:?}: no such file in the experiments folder; known: {}",
                known_experiments(experiments).join(", ")
            ),
        )),
    }
}

fn to_toml(key: &str, v: &serde_json::Value) -> Result<toml::Value, ApiError> {
    use serde_json::Value as J;
    let bad = |what: &str| {
        ApiError::bad(
            "invalid_override",
            format!("overrides.\"{key}\": {what}; give a string, number, boolean, array or table"),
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

/// An experiment that the overrides made invalid, blamed on the first override that alone makes
/// the file invalid (`overrides."lstm.epochs" = "two": use a whole number …`), else on them all.
fn blame(
    text: &str,
    file: &Path,
    overrides: &BTreeMap<String, serde_json::Value>,
    all: dyad_runner::ExperimentError,
) -> ApiError {
    if Experiment::parse(file, text).is_err() {
        return ApiError::bad("invalid_experiment", all.to_string());
    }
    for (key, value) in overrides {
        let one = BTreeMap::from([(key.clone(), value.clone())]);
        let Ok(content) = apply_overrides(text, file, &one) else {
            continue;
        };
        if let Err(e) = Experiment::parse(file, &content) {
            return ApiError::bad("invalid_override", override_message(text, key, value, &e));
        }
    }
    let keys: Vec<String> = overrides.keys().map(|k| format!("{k:?}")).collect();
    ApiError::bad(
        "invalid_override",
        format!("overrides {} together: {}", keys.join(", "), reason(&all)),
    )
}

/// What the experiment's check said, without the file's name or line (the override's text is
/// not the file's).
fn reason(e: &dyad_runner::ExperimentError) -> String {
    match e {
        dyad_runner::ExperimentError::Parse { reason, .. } => reason.clone(),
        dyad_runner::ExperimentError::Invalid { key, value, fix, .. } => format!("`{key}` = {value}: {fix}"),
        other => other.to_string(),
    }
}

fn override_message(
    text: &str,
    key: &str,
    value: &serde_json::Value,
    e: &dyad_runner::ExperimentError,
) -> String {
    let shown = value.to_string();
    let why = match e {
        dyad_runner::ExperimentError::Invalid { fix, .. } => fix.clone(),
        other => {
            let r = reason(other);
            r.strip_prefix(&format!("{shown}: "))
                .map(String::from)
                .unwrap_or(r)
        }
    };
    let had = dyad_runner::file_value(text, key).map_or(String::new(), |v| format!(" (the file has {v})"));
    format!("overrides.\"{key}\" = {shown}: {why}{had}")
}

/// Sets each dotted key (`sync.rate_hz`) in the file's tables, creating missing tables
/// (`dyad_runner::set_keys`, which a sweep's runs use too).
fn apply_overrides(
    text: &str,
    file: &Path,
    overrides: &BTreeMap<String, serde_json::Value>,
) -> Result<String, ApiError> {
    let values = overrides
        .iter()
        .map(|(key, value)| Ok((key.clone(), to_toml(key, value)?)))
        .collect::<Result<BTreeMap<String, toml::Value>, ApiError>>()?;
    dyad_runner::set_keys(text, &values).map_err(|e| match e {
        OverrideError::NotToml(why) => {
            ApiError::bad("invalid_experiment", format!("{}: {why}", file.display()))
        }
        other => ApiError::bad("invalid_override", format!("overrides.{other}")),
    })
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
        parse(content_type, body.as_bytes(), dir().path(), &DataRoots::default())
            .err()
            .expect("an error")
    }

    #[test]
    fn names_bodies_and_overrides() {
        let d = dir();
        let none = DataRoots::default();
        let named = parse("application/json", br#"{"experiment": "tiny"}"#, d.path(), &none).unwrap();
        assert_eq!(
            (named.experiment.name.as_str(), named.content.as_str()),
            ("tiny", TINY)
        );
        assert_eq!(named.file, d.path().join("tiny.toml"));
        let body = parse(
            "application/toml; charset=utf-8",
            TINY.as_bytes(),
            d.path(),
            &none,
        )
        .unwrap();
        assert_eq!(body.file, PathBuf::from(BODY));
        let o = parse(
            "application/json",
            br#"{"experiment": "tiny", "overrides": {"sync.rate_hz": 250, "dataset.simulate.dyads": 3, "windows.shift": 25}}"#,
            d.path(),
            &none,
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
        // The override is what is wrong, and it is named as sent.
        assert_eq!(range.code(), "invalid_override");
        assert!(
            range.to_string().contains("overrides.\"sync.rate_hz\" = 5"),
            "{range}"
        );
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
        let binary = parse(
            "application/toml",
            &[0xff, 0xfe],
            dir().path(),
            &DataRoots::default(),
        )
        .err()
        .unwrap();
        assert_eq!(binary.code(), "invalid_body");
    }

    /// Issue 19.9: before, `[dataset] raw = "/etc"` over HTTP was queued.
    #[test]
    fn raw_data_only_under_the_data_roots() {
        let d = dir();
        let root = d.path().join("lab-data");
        std::fs::create_dir_all(root.join("session1")).unwrap();
        std::fs::create_dir_all(d.path().join("outside")).unwrap();
        std::os::unix::fs::symlink(d.path().join("outside"), root.join("escape")).unwrap();
        let artifacts = d.path().join("artifacts");
        std::fs::create_dir_all(artifacts.join("objects/abc")).unwrap();
        let roots = DataRoots {
            roots: vec![data_root(&root).unwrap()],
            artifacts: Some(resolve(&artifacts)),
        };
        let body = |raw: &str| format!("name = \"r\"\n[dataset]\nraw = {raw:?}\n[ingest]\n");
        let submit =
            |raw: &str, roots: &DataRoots| parse("application/toml", body(raw).as_bytes(), d.path(), roots);
        let refused = |raw: &str, roots: &DataRoots| {
            let e = submit(raw, roots)
                .err()
                .unwrap_or_else(|| panic!("{raw} was accepted"));
            assert_eq!(e.code(), "raw_path_not_allowed", "{raw}: {e}");
            let m = e.to_string();
            assert!(
                m.contains("dataset.raw") && m.contains(&format!("{raw:?}")),
                "{m}"
            );
            m
        };
        let inside = root.join("session1").display().to_string();
        let ok = submit(&inside, &roots).unwrap();
        assert_eq!(ok.experiment.dataset.raw.unwrap(), root.join("session1"));
        submit(&artifacts.join("objects/abc").display().to_string(), &roots).unwrap();
        let m = refused("/etc", &roots);
        assert!(m.contains(&root.display().to_string()), "names the roots: {m}");
        refused(&format!("{}/../outside", root.display()), &roots);
        refused(&format!("{}/escape", root.display()), &roots);
        refused(&format!("{}/escape/nope/..", root.display()), &roots);
        // A folder that does not exist is refused alike: no probing outside the roots.
        refused("/no/such/folder", &roots);
        // No roots: only the artifact store (and simulated data).
        let none = DataRoots::default();
        let m = refused(&inside, &none);
        assert!(m.contains("no --data-root"), "{m}");
        parse("application/toml", TINY.as_bytes(), d.path(), &none).unwrap();
        // An override cannot smuggle a path in either.
        let o = parse(
            "application/json",
            br#"{"experiment": "tiny", "overrides": {"dataset.raw": "/etc"}}"#,
            d.path(),
            &roots,
        )
        .err()
        .unwrap();
        assert_eq!(o.code(), "raw_path_not_allowed", "{o}");
        // Inside a root but missing: the experiment's own check speaks.
        let missing = submit(&root.join("nope").display().to_string(), &roots)
            .err()
            .unwrap();
        assert_eq!(missing.code(), "invalid_experiment", "{missing}");
    }

    /// Issue 26.1–2: every key of the demo's experiment, sent a wrong type and a value out of
    /// its range as an override, is refused with a message that names the override and says
    /// what to send, in words (no Rust type names, no line of a file the user never wrote).
    #[test]
    fn every_override_of_the_quick_experiment_is_blamed_on_itself() {
        let experiments = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments");
        let text = std::fs::read_to_string(experiments.join("quick.toml")).unwrap();
        let keys = dyad_runner::dotted_keys(&toml::from_str(&text).unwrap());
        assert!(keys.len() > 40, "{} keys", keys.len());
        let mut wrong = Vec::new();
        for (key, value) in &keys {
            let bad_type = match value {
                toml::Value::String(_) => serde_json::json!(5),
                toml::Value::Boolean(_) => serde_json::json!("yes"),
                toml::Value::Array(_) => serde_json::json!(5),
                _ => serde_json::json!("two"),
            };
            let out_of_range = match value {
                toml::Value::Integer(_) => Some(serde_json::json!(-1_000_000_000)),
                toml::Value::Float(_) => Some(serde_json::json!(-1e9)),
                toml::Value::String(_) => Some(serde_json::json!("no such value!")),
                toml::Value::Array(_) => Some(serde_json::json!(["no such value!"])),
                _ => None,
            };
            for v in std::iter::once(bad_type).chain(out_of_range) {
                let body = serde_json::json!({"experiment": "quick", "overrides": {key.as_str(): v}});
                let got = parse(
                    "application/json",
                    body.to_string().as_bytes(),
                    &experiments,
                    &DataRoots::default(),
                );
                let message = match got {
                    Ok(_) => "accepted".to_string(),
                    Err(e) => e.to_string(),
                };
                let names = message.contains(&format!("overrides.\"{key}\""));
                let says = message.contains("use ") || message.contains("give ");
                let internal = [
                    "usize",
                    "u64",
                    "i64",
                    "f64",
                    "Number(",
                    "Text(",
                    "TOML parse error",
                    "quick.toml",
                ]
                .iter()
                .any(|w| message.contains(w));
                if !names || !says || internal {
                    wrong.push(format!("{key} = {v}: {message}"));
                }
            }
        }
        assert!(
            wrong.is_empty(),
            "{} of {} overrides:\n{}",
            wrong.len(),
            2 * keys.len(),
            wrong.join("\n")
        );
    }
}
