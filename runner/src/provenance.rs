//! What a run records about where it came from: the code (git commit and version of the
//! binary that queued or ran it), the host, the experiment file, seeds. Shared by `dyad run`,
//! `dyad queue` and the HTTP API, so every way in records the same fields.

use crate::experiment::Experiment;
use dyad_store::Provenance;
use std::path::Path;

/// The binary's build, which only the binary knows (its build script sets the commit).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BuildInfo {
    pub git_commit: String,
    pub dyad_version: String,
}

/// The provenance of a run of `experiment`, read from `experiment_file` and run as `content`
/// (the file's text, with any overrides applied); `extra` keys (e.g. who submitted it over
/// HTTP, parameter overrides) are added to the details.
pub fn provenance(
    experiment_file: &Path,
    experiment: &Experiment,
    content: &str,
    build: &BuildInfo,
    extra: &[(&str, serde_json::Value)],
) -> Provenance {
    let host = std::fs::read_to_string("/etc/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    let file = std::fs::canonicalize(experiment_file).unwrap_or_else(|_| experiment_file.into());
    let mut details = serde_json::json!({
        "experiment_file": file.display().to_string(),
        "seed": experiment.dataset.simulate.as_ref().map(|s| s.seed),
        "raw_dataset": experiment.dataset.raw.as_ref().map(|r| r.display().to_string()),
        "dyad_version": build.dyad_version,
    });
    for (k, v) in extra {
        details[*k] = v.clone();
    }
    Provenance {
        git_commit: build.git_commit.clone(),
        host,
        details: details.to_string(),
        params: experiment_params(content),
    }
}

/// Every key the experiment's text sets, by its dotted path (`lstm.epochs`,
/// `dataset.simulate.dyads`), with its value as JSON; tables are walked, arrays are values.
/// Keys in the order of their paths; a text that does not parse has none (it never runs).
pub fn experiment_params(content: &str) -> Vec<(String, String)> {
    let Ok(table) = content.parse::<toml::Table>() else {
        return vec![];
    };
    let mut out: Vec<(String, String)> = dotted_keys(&table)
        .into_iter()
        .map(|(k, v)| (k, json_of(&v).to_string()))
        .collect();
    out.sort();
    out
}

/// Every leaf of `table` by its dotted path, with its value (tables are walked, arrays are
/// values), in the table's order.
pub fn dotted_keys(table: &toml::Table) -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (key, value) in table {
            let path = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match value {
                toml::Value::Table(t) => walk(&path, t, out),
                v => out.push((path, v.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk("", table, &mut out);
    out
}

fn json_of(v: &toml::Value) -> serde_json::Value {
    use serde_json::Value as J;
    match v {
        toml::Value::String(s) => J::from(s.as_str()),
        toml::Value::Integer(i) => J::from(*i),
        toml::Value::Float(f) => {
            serde_json::Number::from_f64(*f).map_or_else(|| J::from(f.to_string()), J::Number)
        }
        toml::Value::Boolean(b) => J::from(*b),
        toml::Value::Datetime(d) => J::from(d.to_string()),
        toml::Value::Array(a) => J::Array(a.iter().map(json_of).collect()),
        toml::Value::Table(t) => J::Object(t.iter().map(|(k, v)| (k.clone(), json_of(v))).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::experiment_params;

    #[test]
    fn the_experiments_own_keys_become_dotted_params() {
        let p = experiment_params(
            "name = \"q\"\n[dataset.simulate]\ndyads = 2\n[lstm]\nepochs = 5\nlearning_rate = 3e-3\n\
             schedule = \"cosine\"\n[calibrate]\nseconds = [0.0, 10.0]\n",
        );
        let p: Vec<(&str, &str)> = p.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        assert_eq!(
            p,
            [
                ("calibrate.seconds", "[0.0,10.0]"),
                ("dataset.simulate.dyads", "2"),
                ("lstm.epochs", "5"),
                ("lstm.learning_rate", "0.003"),
                ("lstm.schedule", "\"cosine\""),
                ("name", "\"q\""),
            ]
        );
        assert!(experiment_params("[lstm\nepochs = ").is_empty());
    }
}
