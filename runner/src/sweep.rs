//! A sweep in an experiment file (issue 25): `[sweep]` lists dotted keys of the file with the
//! values to try, and the file stands for one run per combination.
//!
//! ```toml
//! [sweep]
//! mode = "grid"                               # every combination (default); "zip": the i-th of each
//! seed = [1, 2]                               # optional repeats: lstm.seed of each combination
//! "lstm.learning_rate" = [1e-3, 3e-3, 1e-2]
//! windows.shift = [10, 20]                    # a dotted key without quotes is the same key
//! ```
//!
//! Expanding checks everything before anything runs: the mode, that each key has a list of one
//! value or more, that each value alone makes a valid file (so an unknown key, or a value out of
//! its stage's range, is named with the stage's own fix), the size against the limit, then every
//! combination as a whole. Each run is the file without `[sweep]` and with the combination's
//! values set ([`set_keys`]): an ordinary experiment with its own cache keys, so the stages the
//! combinations share run once.

use crate::experiment::{Experiment, ExperimentError};
use crate::overrides::{file_value, set_keys};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The most runs one sweep may make unless the caller sets another limit.
pub const SWEEP_MAX_RUNS: usize = 64;

/// The key a `seed` list sets: the Synthetic Therapist's training seed (the data stay the same,
/// so repeats share every stage before the LSTM folds).
pub const SWEEP_SEED_KEY: &str = "lstm.seed";

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// What is wrong with `sweep.<key>` and how to mend it.
    #[error("{path}: `sweep.{key}` {problem}")]
    Key {
        path: PathBuf,
        key: String,
        problem: String,
    },
    /// What is wrong with the `[sweep]` table as a whole.
    #[error("{path}: `[sweep]` {problem}")]
    Table { path: PathBuf, problem: String },
    #[error(
        "{path}: the sweep makes {runs} runs, over the limit of {limit}: list fewer keys or fewer values"
    )]
    TooLarge { path: PathBuf, runs: u128, limit: usize },
    /// A combination whose values are each valid but not together.
    #[error("{path}: the sweep's combination {combination} is not a valid experiment: {reason}")]
    Combination {
        path: PathBuf,
        combination: String,
        reason: String,
    },
}

/// Grid (every combination) or zip (the i-th value of each key together).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepMode {
    Grid,
    Zip,
}

impl SweepMode {
    /// `grid` or `zip`, as the file writes it.
    pub fn name(self) -> &'static str {
        match self {
            SweepMode::Grid => "grid",
            SweepMode::Zip => "zip",
        }
    }
}

/// One run of a sweep: its swept values (key → value, as TOML writes it), the file it runs
/// (without `[sweep]`) and that file validated.
#[derive(Clone, Debug)]
pub struct SweepRun {
    pub values: BTreeMap<String, toml::Value>,
    pub text: String,
    pub experiment: Experiment,
}

/// The runs a file's `[sweep]` stands for, in order (the first key varies slowest); `None` for
/// a file without `[sweep]`.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The experiment's name (every run has it).
    pub name: String,
    pub mode: SweepMode,
    /// The swept keys and their values, `lstm.seed` last when the sweep repeats.
    pub keys: Vec<(String, Vec<toml::Value>)>,
    pub runs: Vec<SweepRun>,
}

/// The experiment file at `path` and its sweep, if it has `[sweep]`; `None` as well for a file
/// that cannot be read or is not TOML, whose error [`Experiment::load`] then says best.
pub fn sweep_in(path: &Path, max_runs: usize) -> Result<Option<(String, Sweep)>, SweepError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(None);
    };
    if text.parse::<toml::Table>().is_err() {
        return Ok(None);
    }
    Ok(sweep_of(path, &text, max_runs)?.map(|s| (text, s)))
}

/// The sweep of the experiment file `text` (read from `path`), at most `max_runs` runs.
pub fn sweep_of(path: &Path, text: &str, max_runs: usize) -> Result<Option<Sweep>, SweepError> {
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| SweepError::Parse {
        path: path.into(),
        message: crate::wording::plain(&e.to_string()),
    })?;
    let Some(spec) = doc.remove("sweep") else {
        return Ok(None);
    };
    let key_error = |key: &str, problem: String| SweepError::Key {
        path: path.into(),
        key: key.to_string(),
        problem,
    };
    let table_error = |problem: &str| SweepError::Table {
        path: path.into(),
        problem: problem.to_string(),
    };
    let toml::Value::Table(mut spec) = spec else {
        return Err(table_error(
            "must be a table: write `[sweep]` and one key a line under it",
        ));
    };
    let base = toml::to_string(&doc).expect("a TOML table always writes as TOML");
    let mode = mode_of(spec.remove("mode"), &key_error)?;
    let seeds = spec.remove("seed");
    let mut keys: Vec<(String, Vec<toml::Value>)> = Vec::new();
    flatten("", spec, &mut keys);
    for (key, values) in &keys {
        if values.is_empty() {
            return Err(key_error(&quoted(key), "= []: give one value or more".into()));
        }
    }
    if let Some(seeds) = seeds {
        if keys.iter().any(|(k, _)| k == SWEEP_SEED_KEY) {
            return Err(key_error(
                "seed",
                format!("repeats {SWEEP_SEED_KEY}, which the sweep also lists: keep one of them"),
            ));
        }
        keys.push((SWEEP_SEED_KEY.to_string(), seed_list(seeds, &key_error)?));
    }
    if keys.is_empty() {
        return Err(table_error(
            "lists no key: add one, e.g. \"lstm.learning_rate\" = [1e-3, 3e-3]",
        ));
    }
    if mode == SweepMode::Zip {
        zip_lengths(&keys, &key_error)?;
    }
    let runs = run_count(mode, &keys);
    if runs > max_runs as u128 {
        return Err(SweepError::TooLarge {
            path: path.into(),
            runs,
            limit: max_runs,
        });
    }
    for (key, values) in &keys {
        for v in values {
            check_alone(path, &base, key, v, &key_error)?;
        }
    }
    let runs = combinations(mode, &keys)
        .into_iter()
        .map(|values| {
            let text = set_keys(&base, &values).map_err(|e| table_error(&e.to_string()))?;
            let experiment = Experiment::parse(path, &text).map_err(|e| SweepError::Combination {
                path: path.into(),
                combination: combination_text(&values),
                reason: reason(&e),
            })?;
            Ok(SweepRun {
                values,
                text,
                experiment,
            })
        })
        .collect::<Result<Vec<_>, SweepError>>()?;
    let name = runs[0].experiment.name.clone();
    Ok(Some(Sweep {
        name,
        mode,
        keys,
        runs,
    }))
}

fn mode_of(
    v: Option<toml::Value>,
    key_error: &dyn Fn(&str, String) -> SweepError,
) -> Result<SweepMode, SweepError> {
    match v.as_ref().map(|v| v.as_str()) {
        None => Ok(SweepMode::Grid),
        Some(Some("grid")) => Ok(SweepMode::Grid),
        Some(Some("zip")) => Ok(SweepMode::Zip),
        _ => Err(key_error(
            "mode",
            format!(
                "= {}: use \"grid\" (every combination) or \"zip\" (the i-th value of each key together)",
                v.map(|v| v.to_string()).unwrap_or_default()
            ),
        )),
    }
}

fn seed_list(
    v: toml::Value,
    key_error: &dyn Fn(&str, String) -> SweepError,
) -> Result<Vec<toml::Value>, SweepError> {
    let bad = || {
        key_error(
            "seed",
            format!("= {v}: give a list of one whole number or more, e.g. seed = [1, 2, 3]"),
        )
    };
    match &v {
        toml::Value::Array(a)
            if !a.is_empty() && a.iter().all(|s| s.as_integer().is_some_and(|s| s >= 0)) =>
        {
            Ok(a.clone())
        }
        _ => Err(bad()),
    }
}

/// The sweep's keys with their lists, dotted (`windows.shift` and `"windows.shift"` alike), in
/// key order; a value that is not a list is a list of one.
fn flatten(prefix: &str, t: toml::Table, out: &mut Vec<(String, Vec<toml::Value>)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(inner) => flatten(&key, inner, out),
            toml::Value::Array(values) => out.push((key, values)),
            one => out.push((key, vec![one])),
        }
    }
}

fn zip_lengths(
    keys: &[(String, Vec<toml::Value>)],
    key_error: &dyn Fn(&str, String) -> SweepError,
) -> Result<(), SweepError> {
    let (first, n) = (&keys[0].0, keys[0].1.len());
    match keys.iter().find(|(_, v)| v.len() != n) {
        Some((key, v)) => Err(key_error(
            &quoted(key),
            format!(
                "has {} and {} has {}: mode = \"zip\" pairs the i-th values, so give every key as many",
                values(v.len()),
                quoted(first),
                values(n)
            ),
        )),
        None => Ok(()),
    }
}

/// `1 value`, `3 values`.
fn values(n: usize) -> String {
    if n == 1 {
        "1 value".into()
    } else {
        format!("{n} values")
    }
}

/// How many runs the sweep makes (without building them: a grid can be huge).
fn run_count(mode: SweepMode, keys: &[(String, Vec<toml::Value>)]) -> u128 {
    match mode {
        SweepMode::Zip => keys[0].1.len() as u128,
        SweepMode::Grid => keys
            .iter()
            .try_fold(1u128, |n, (_, v)| n.checked_mul(v.len() as u128))
            .unwrap_or(u128::MAX),
    }
}

fn combinations(mode: SweepMode, keys: &[(String, Vec<toml::Value>)]) -> Vec<BTreeMap<String, toml::Value>> {
    match mode {
        SweepMode::Zip => (0..keys[0].1.len())
            .map(|i| keys.iter().map(|(k, v)| (k.clone(), v[i].clone())).collect())
            .collect(),
        SweepMode::Grid => {
            let mut out = vec![BTreeMap::new()];
            for (k, values) in keys {
                out = out
                    .into_iter()
                    .flat_map(|c| {
                        values.iter().map(move |v| {
                            let mut c = c.clone();
                            c.insert(k.clone(), v.clone());
                            c
                        })
                    })
                    .collect();
            }
            out
        }
    }
}

/// `value` alone at `key` must make a valid file: an unknown key, a wrong type or a value out
/// of its stage's range is the key's fault, said with the check's own fix.
fn check_alone(
    path: &Path,
    base: &str,
    key: &str,
    value: &toml::Value,
    key_error: &dyn Fn(&str, String) -> SweepError,
) -> Result<(), SweepError> {
    let one = BTreeMap::from([(key.to_string(), value.clone())]);
    let text = set_keys(base, &one).map_err(|e| key_error(&quoted(key), e.to_string()))?;
    match Experiment::parse(path, &text) {
        Ok(_) => Ok(()),
        Err(e) => {
            let had = file_value(base, key).map_or(String::new(), |v| format!(" (the file has {v})"));
            // The stage's own check names the key and value again: its fix is what is new.
            let why = match &e {
                ExperimentError::Invalid { key: k, fix, .. } if k == key => fix.clone(),
                other => reason(other),
            };
            Err(key_error(&quoted(key), format!("= {value}: {why}{had}")))
        }
    }
}

/// What the experiment's check said, without the file's name or line (the text checked is the
/// file with one value set, not the file as written).
fn reason(e: &ExperimentError) -> String {
    match e {
        ExperimentError::Parse { reason, .. } => reason.clone(),
        ExperimentError::Invalid { key, value, fix, .. } => format!("`{key}` = {value}: {fix}"),
        other => other.to_string(),
    }
}

/// `"lstm.learning_rate"` as the key is written under `[sweep]`.
fn quoted(key: &str) -> String {
    if key.contains('.') {
        format!("{key:?}")
    } else {
        key.to_string()
    }
}

/// A combination as `lstm.learning_rate = 0.003, windows.shift = 20`.
pub fn combination_text(values: &BTreeMap<String, toml::Value>) -> String {
    values
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "name = \"q\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 2.0\n\
                        [ingest]\n[sync]\n[windows]\n[lstm]\nepochs = 2\n";

    fn sweep(spec: &str) -> Result<Option<Sweep>, SweepError> {
        sweep_of(
            Path::new("s.toml"),
            &format!("{BASE}[sweep]\n{spec}"),
            SWEEP_MAX_RUNS,
        )
    }

    fn err(spec: &str) -> String {
        sweep(spec)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_else(|| format!("accepted: {spec}"))
    }

    #[test]
    fn a_grid_is_every_combination_the_first_key_slowest() {
        let s = sweep("\"lstm.learning_rate\" = [1e-3, 3e-3, 1e-2]\nwindows.shift = [10, 20]\n")
            .unwrap()
            .unwrap();
        assert_eq!(s.runs.len(), 6);
        let shown: Vec<String> = s.runs.iter().map(|r| combination_text(&r.values)).collect();
        assert_eq!(shown[0], "lstm.learning_rate = 0.001, windows.shift = 10");
        assert_eq!(shown[1], "lstm.learning_rate = 0.001, windows.shift = 20");
        assert_eq!(shown[5], "lstm.learning_rate = 0.01, windows.shift = 20");
        let third = &s.runs[2].experiment;
        assert_eq!(third.windows.as_ref().unwrap().shift, 10);
        assert!(!s.runs[0].text.contains("[sweep]"), "{}", s.runs[0].text);
        assert!(
            sweep_of(Path::new("s.toml"), BASE, 64).unwrap().is_none(),
            "no [sweep], no sweep"
        );
    }

    #[test]
    fn zip_pairs_the_values_and_seeds_repeat_each() {
        let s =
            sweep("mode = \"zip\"\nseed = [1, 2]\n\"lstm.epochs\" = [1, 3]\n\"windows.shift\" = [10, 20]\n")
                .unwrap()
                .unwrap();
        let shown: Vec<String> = s.runs.iter().map(|r| combination_text(&r.values)).collect();
        assert_eq!(
            shown,
            [
                "lstm.epochs = 1, lstm.seed = 1, windows.shift = 10",
                "lstm.epochs = 3, lstm.seed = 2, windows.shift = 20",
            ],
            "zip pairs seeds like any key"
        );
        let grid = sweep("seed = [1, 2, 3]\n\"lstm.epochs\" = [1, 3]\n")
            .unwrap()
            .unwrap();
        assert_eq!(grid.runs.len(), 6);
        assert_eq!(grid.keys.last().unwrap().0, SWEEP_SEED_KEY);
    }

    #[test]
    fn a_bad_sweep_is_refused_naming_the_key_and_the_fix() {
        let unknown = err("\"lstm.learning_rte\" = [1e-3]\n");
        assert!(
            unknown.contains("`sweep.\"lstm.learning_rte\"`") && unknown.contains("learning_rte"),
            "{unknown}"
        );
        let empty = err("\"lstm.epochs\" = []\n");
        assert!(
            empty.contains("`sweep.\"lstm.epochs\"` = []: give one value or more"),
            "{empty}"
        );
        let range = err("\"windows.shift\" = [10, 0]\n");
        assert!(
            range.contains("`sweep.\"windows.shift\"` = 0: use 1..=1000"),
            "{range}"
        );
        let mode = err("mode = \"random\"\n\"lstm.epochs\" = [1]\n");
        assert!(mode.contains("`sweep.mode` = \"random\": use \"grid\""), "{mode}");
        let zip = err("mode = \"zip\"\n\"lstm.epochs\" = [1, 2]\n\"windows.shift\" = [10]\n");
        assert!(
            zip.contains("has 1 value and \"lstm.epochs\" has 2 values"),
            "{zip}"
        );
        let seeds = err("seed = [\"one\"]\n");
        assert!(
            seeds.contains("`sweep.seed`") && seeds.contains("whole number"),
            "{seeds}"
        );
        let none = err("");
        assert!(none.contains("`[sweep]` lists no key"), "{none}");
    }

    #[test]
    fn a_sweep_over_the_limit_is_refused_with_its_count_before_it_is_built() {
        let big = err(
            "\"lstm.epochs\" = [1, 2, 3, 4, 5, 6, 7, 8, 9]\n\"windows.shift\" = [1, 2, 3, 4, 5, 6, 7, 8]\n",
        );
        assert!(big.contains("makes 72 runs, over the limit of 64"), "{big}");
        let huge: String = (0..40)
            .map(|i| format!("\"k{i}.x\" = [1, 2, 3, 4, 5, 6, 7, 8]\n"))
            .collect();
        assert!(err(&huge).contains("over the limit of 64"));
    }
}
