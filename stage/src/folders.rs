//! The folders of one stage run: named inputs (upstream artifacts or a raw folder), the empty
//! output folder, and a scratch folder that survives retries.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq)]
pub struct Folders {
    /// The job's name, for messages (`lstm_PT3`).
    pub job: String,
    pub inputs: BTreeMap<String, PathBuf>,
    pub output: PathBuf,
    pub scratch: Option<PathBuf>,
}

/// A stage asked for an input its job was not given: a planning bug, or a hand-written spec.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("job {job} has no input `{name}` (it has: {have}); the runner's plan gives every stage its inputs, so check a hand-written job spec")]
pub struct MissingInput {
    pub job: String,
    pub name: String,
    pub have: String,
}

impl Folders {
    pub fn input(&self, name: &str) -> Result<&Path, MissingInput> {
        self.inputs
            .get(name)
            .map(PathBuf::as_path)
            .ok_or_else(|| MissingInput {
                job: self.job.clone(),
                name: name.into(),
                have: self.inputs.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }

    /// An input the stage can do without (`truth` exists for simulated data only).
    pub fn optional(&self, name: &str) -> Option<&Path> {
        self.inputs.get(name).map(PathBuf::as_path)
    }

    /// Inputs whose names start with `prefix`, with the prefix removed (`fold_PT1` -> `PT1`).
    pub fn with_prefix<'a>(&'a self, prefix: &'a str) -> impl Iterator<Item = (&'a str, &'a Path)> + 'a {
        self.inputs
            .iter()
            .filter_map(move |(n, p)| Some((n.strip_prefix(prefix)?, p.as_path())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folders() -> Folders {
        Folders {
            job: "evaluate".into(),
            inputs: [("fold_PT1", "/a"), ("fold_all", "/b"), ("windows", "/w")]
                .into_iter()
                .map(|(n, p)| (n.to_string(), PathBuf::from(p)))
                .collect(),
            output: "/out".into(),
            scratch: None,
        }
    }

    #[test]
    fn a_missing_input_names_the_job_the_input_and_what_it_has() {
        let f = folders();
        assert_eq!(f.input("windows").unwrap(), Path::new("/w"));
        let e = f.input("truth").unwrap_err().to_string();
        assert!(e.contains("job evaluate has no input `truth`"), "{e}");
        assert!(e.contains("fold_PT1, fold_all, windows"), "{e}");
        assert_eq!(f.optional("truth"), None);
    }

    #[test]
    fn prefixed_inputs_come_sorted_without_their_prefix() {
        let f = folders();
        let names: Vec<&str> = f.with_prefix("fold_").map(|(n, _)| n).collect();
        assert_eq!(names, ["PT1", "all"]);
    }
}
