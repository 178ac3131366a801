//! An experiment file: a name, a dataset (simulated or a raw folder), and one table per stage.
//! Parsing rejects unknown keys and wrong types (with the line and column); validation then
//! checks the file as a whole (a name, one dataset, the tables a table needs) and calls each
//! stage's own range checks from `dyad-params`, the ones the stage itself runs, naming the key.
//! Both happen before anything runs.

use dyad_params::calibrate::CalibrateParams;
use dyad_params::closedloop::ClosedLoopParams;
use dyad_params::forcefield::ForcefieldParams;
use dyad_params::gmm::GmmStage;
use dyad_params::ingest::IngestParams;
use dyad_params::lstm::LstmStage;
use dyad_params::outliers::OutlierParams;
use dyad_params::package::PackageParams;
use dyad_params::segment::SegmentParams;
use dyad_params::simulate::SimulateDataset;
use dyad_params::sync::SyncParams;
use dyad_params::vae::VaeParams;
use dyad_params::windows::WindowParams;
use dyad_params::ParamError;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The experiment of a claimed run, parsed again from its stored content; relative raw paths
/// resolve against the file it was queued from (its provenance's `experiment_file`).
pub fn queued_experiment(q: &dyad_store::QueuedRun) -> Result<Experiment, ExperimentError> {
    let p: serde_json::Value = serde_json::from_str(&q.provenance).unwrap_or_default();
    let file = PathBuf::from(p["experiment_file"].as_str().unwrap_or("queued.toml"));
    Experiment::parse(&file, &q.content)
}

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("cannot read experiment file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax, unknown key or wrong type; `message` carries toml's line/column and key,
    /// `reason` the plain description alone.
    #[error("{path}: {message}")]
    Parse {
        path: PathBuf,
        message: String,
        reason: String,
    },
    #[error("{path}: `{key}` = {value}: {fix}")]
    Invalid {
        path: PathBuf,
        key: String,
        value: String,
        fix: String,
    },
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dataset {
    /// Simulator parameters, or
    pub simulate: Option<SimulateDataset>,
    /// a folder of raw CORC CSV / MCAP logs (relative to the experiment file).
    pub raw: Option<PathBuf>,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    pub name: String,
    pub dataset: Dataset,
    pub ingest: Option<IngestParams>,
    pub sync: Option<SyncParams>,
    pub segment: Option<SegmentParams>,
    pub outliers: Option<OutlierParams>,
    pub vae: Option<VaeParams>,
    pub gmm: Option<GmmStage>,
    pub forcefield: Option<ForcefieldParams>,
    pub windows: Option<WindowParams>,
    pub lstm: Option<LstmStage>,
    /// Per-patient calibration of the folds (issue 21).
    pub calibrate: Option<CalibrateParams>,
    pub package: Option<PackageParams>,
    /// Closed-loop trials on the simulated patients (issue 22).
    pub closedloop: Option<ClosedLoopParams>,
    /// Where the jobs run (default: child processes of the runner).
    #[serde(default)]
    pub executor: crate::executor::ExecutorConfig,
}

impl Experiment {
    /// Reads, parses and validates an experiment file.
    pub fn load(path: &Path) -> Result<Experiment, ExperimentError> {
        let bytes = std::fs::read(path).map_err(|source| ExperimentError::Read {
            path: path.into(),
            source,
        })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let message = not_utf8(e.as_bytes(), e.utf8_error().valid_up_to());
            ExperimentError::Parse {
                path: path.into(),
                reason: message.clone(),
                message,
            }
        })?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Experiment, ExperimentError> {
        let mut e: Experiment = toml::from_str(text).map_err(|err| {
            let reason = crate::wording::plain(err.message());
            ExperimentError::Parse {
                path: path.into(),
                message: err.to_string().replace(err.message(), &reason),
                reason,
            }
        })?;
        if let Some(raw) = &e.dataset.raw {
            if raw.is_relative() {
                e.dataset.raw = Some(path.parent().unwrap_or(Path::new(".")).join(raw));
            }
        }
        e.validate(path)?;
        Ok(e)
    }

    fn validate(&self, path: &Path) -> Result<(), ExperimentError> {
        let bad = |key: &str, value: String, fix: &str| {
            Err(ExperimentError::Invalid {
                path: path.into(),
                key: key.to_string(),
                value,
                fix: fix.to_string(),
            })
        };
        if self.name.trim().is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_".contains(c))
        {
            return bad(
                "name",
                format!("{:?}", self.name),
                "use letters, digits, '-' and '_'",
            );
        }
        match (&self.dataset.simulate, &self.dataset.raw) {
            (Some(_), Some(_)) | (None, None) => {
                return bad(
                    "dataset",
                    "…".into(),
                    "give exactly one of [dataset.simulate] or dataset.raw = \"FOLDER\"",
                )
            }
            (Some(s), None) => in_section(path, "dataset.simulate", s.check())?,
            (None, Some(raw)) => {
                if !raw.is_dir() {
                    return bad(
                        "dataset.raw",
                        raw.display().to_string(),
                        "point to an existing folder of raw logs",
                    );
                }
            }
        }
        // Each table needs the one it reads from.
        let needs: [(&str, bool, bool, &str); 10] = [
            (
                "segment",
                self.segment.is_some(),
                self.sync.is_some(),
                "add a [sync] table: strides are cut from synced data",
            ),
            (
                "outliers",
                self.outliers.is_some(),
                self.segment.is_some(),
                "add a [segment] table: outliers are removed from strides",
            ),
            (
                "vae",
                self.vae.is_some(),
                self.outliers.is_some(),
                "add [segment] and [outliers] tables: the VAE learns the kept strides",
            ),
            (
                "gmm",
                self.gmm.is_some(),
                self.vae.is_some(),
                "add a [vae] table: the mixtures are fitted on its latents",
            ),
            (
                "forcefield",
                self.forcefield.is_some(),
                self.gmm.is_some(),
                "add a [gmm] table: the field is the mixtures' regression",
            ),
            (
                "windows",
                self.windows.is_some(),
                self.sync.is_some(),
                "add a [sync] table: windows are cut from synced data",
            ),
            (
                "lstm",
                self.lstm.is_some(),
                self.windows.is_some(),
                "add a [windows] table: the folds train on its windows",
            ),
            (
                "calibrate",
                self.calibrate.is_some(),
                self.lstm.is_some(),
                "add an [lstm] table: calibration corrects its folds",
            ),
            (
                "package",
                self.package.is_some(),
                self.lstm.is_some(),
                "add an [lstm] table: the package ships one of its folds",
            ),
            (
                "closedloop",
                self.closedloop.is_some(),
                self.lstm.is_some() && self.dataset.simulate.is_some(),
                "add an [lstm] table and a [dataset.simulate] dataset: the trials walk the simulated patients with the folds' models",
            ),
        ];
        for (table, given, has_input, fix) in needs {
            if given && !has_input {
                return bad(table, format!("[{table}]"), fix);
            }
        }
        if self.lstm.is_some() && self.windows.as_ref().is_some_and(|w| w.window != 50) {
            return bad(
                "windows.window",
                "not 50".into(),
                "the LSTM bundle format is (B, 50, 8): use window = 50",
            );
        }
        let checks = [
            ("sync", self.sync.as_ref().map(|t| t.check())),
            ("segment", self.segment.as_ref().map(|t| t.check())),
            ("outliers", self.outliers.as_ref().map(|t| t.check())),
            ("vae", self.vae.as_ref().map(|t| t.check())),
            ("gmm", self.gmm.as_ref().map(|t| t.check())),
            ("forcefield", self.forcefield.as_ref().map(|t| t.check())),
            ("windows", self.windows.as_ref().map(|t| t.check())),
            ("lstm", self.lstm.as_ref().map(|t| t.check())),
            ("calibrate", self.calibrate.as_ref().map(|t| t.check())),
            ("package", self.package.as_ref().map(|t| t.check())),
            ("closedloop", self.closedloop.as_ref().map(|t| t.check())),
        ];
        for (section, checked) in checks {
            if let Some(r) = checked {
                in_section(path, section, r)?;
            }
        }
        if let (Some(p), Some(l)) = (&self.package, &self.lstm) {
            if p.fold == "identity" && !l.identity {
                return bad(
                    "package.fold",
                    "\"identity\"".into(),
                    "set lstm.identity = true: it trains fold identity",
                );
            }
            let dyads = self.dataset.simulate.as_ref().map(|s| s.dyads as usize);
            let index = |id: &str| id.strip_prefix("PT").and_then(|n| n.parse::<usize>().ok());
            for (key, id) in [
                ("package.fold", Some(&p.fold)),
                ("package.patient", p.patient.as_ref()),
            ] {
                if let (Some(k), Some(n)) = (id.and_then(|id| index(id)), dyads) {
                    if k > n {
                        return bad(
                            key,
                            format!("{:?}", id.map_or("", |s| s.as_str())),
                            &format!("the experiment simulates {n} dyads: use PT1..PT{n}"),
                        );
                    }
                }
            }
        }
        if let (Some(p), Some(c)) = (&self.package, &self.calibrate) {
            if !c.methods.contains(&p.calibration_method) {
                return bad(
                    "package.calibration_method",
                    format!("{:?}", p.calibration_method.name()),
                    "use one of calibrate.methods: the bundle carries calibrations the calibrate stage fitted",
                );
            }
            if p.fold.starts_with("PT") && !c.seconds.contains(&p.calibration_seconds) {
                return bad(
                    "package.calibration_seconds",
                    p.calibration_seconds.to_string(),
                    "use one of calibrate.seconds above 0: the held-out patient's calibration at that span goes into the bundle",
                );
            }
        }
        if let Some((key, value, fix)) = self.executor.slurm.invalid() {
            return Err(ExperimentError::Invalid {
                path: path.into(),
                key,
                value,
                fix,
            });
        }
        Ok(())
    }
}

/// Where a file stops being UTF-8 (`bad` is the first byte that is not), as toml says where.
fn not_utf8(bytes: &[u8], bad: usize) -> String {
    let before = std::str::from_utf8(&bytes[..bad]).expect("valid up to `bad`");
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().unwrap_or("").chars().count() + 1;
    format!("line {line}, column {column} (byte {bad}) is not UTF-8 text; save the file as UTF-8")
}

/// A stage's range error as the experiment file's `section.key`.
fn in_section(path: &Path, section: &str, r: Result<(), ParamError>) -> Result<(), ExperimentError> {
    r.map_err(|e| ExperimentError::Invalid {
        path: path.into(),
        key: e.key_in(section),
        value: e.value,
        fix: e.fix,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    #[test]
    fn a_file_that_is_not_utf8_is_refused_naming_the_line_and_column() {
        let dir = std::env::temp_dir().join(format!("dyad-experiment-utf8-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.toml");
        std::fs::write(&path, b"name = \"q\"\n[lstm]\nepo\xffchs = 5\n").unwrap();
        let err = Experiment::load(&path).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(
            err.starts_with(&format!("{}: line 3, column 4 (byte 21)", path.display())),
            "{err}"
        );
    }

    #[test]
    fn shipped_experiments_validate() {
        for name in ["quick", "paper"] {
            let e = Experiment::load(&root().join(format!("experiments/{name}.toml"))).unwrap();
            assert_eq!(e.name, name);
            assert!(e.sync.is_some() && e.ingest.is_some());
        }
        let paper = Experiment::load(&root().join("experiments/paper.toml")).unwrap();
        let sim = paper.dataset.simulate.unwrap();
        assert_eq!((sim.dyads, sim.sessions, sim.minutes), (8, 3, 10.0));
    }

    fn err(text: &str) -> String {
        Experiment::parse(Path::new("exp.toml"), text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_the_file_and_key() {
        let base = "name = \"x\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 2.0\n";
        let unknown = err(&format!("{base}[sync]\nrate = 3\n"));
        assert!(
            unknown.contains("exp.toml") && unknown.contains("rate") && unknown.contains("line 7"),
            "{unknown}"
        );
        let wrong_type = err(&format!("{base}[sync]\nrate_hz = \"fast\"\n"));
        assert!(
            wrong_type.contains("rate_hz") && wrong_type.contains("line 7"),
            "{wrong_type}"
        );
        let range = err(&format!("{base}[sync]\nrate_hz = 5.0\n"));
        assert!(
            range.contains("`sync.rate_hz` = 5") && range.contains("use 10..=2000"),
            "{range}"
        );
        let dyads = err("name = \"x\"\n[dataset.simulate]\ndyads = 0\nsessions = 1\nminutes = 2.0\n");
        assert!(dyads.contains("dataset.simulate.dyads"), "{dyads}");
        let both = err("name = \"x\"\n[dataset]\nraw = \".\"\n[dataset.simulate]\ndyads = 1\nsessions = 1\nminutes = 2.0\n");
        assert!(both.contains("exactly one"), "{both}");
        let seg = err(&format!(
            "{base}[sync]\n[segment]\nmin_stride_s = 3.0\nmax_stride_s = 2.0\n"
        ));
        assert!(seg.contains("`segment.max_stride_s` = 2"), "{seg}");
        let no_sync = err(&format!("{base}[segment]\n"));
        assert!(no_sync.contains("add a [sync] table"), "{no_sync}");
        let pct = err(&format!(
            "{base}[sync]\n[segment]\n[outliers]\npercentile = 20.0\n"
        ));
        assert!(pct.contains("outliers.percentile"), "{pct}");
        let source = err(&format!("{base}[sync]\n[segment]\nheel_strikes = \"magic\"\n"));
        assert!(
            source.contains("heel_strikes") || source.contains("magic"),
            "{source}"
        );
        let missing = err("name = \"x\"\n");
        assert!(missing.contains("dataset"), "{missing}");
    }

    #[test]
    fn an_identity_package_needs_the_identity_fold_and_a_patient_of_the_experiment() {
        let st = "name = \"x\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 2.0\n\
                  [ingest]\n[sync]\n[windows]\n[calibrate]\n";
        let no_fold = err(&format!(
            "{st}[lstm]\n[package]\nfold = \"identity\"\npatient = \"PT1\"\n"
        ));
        assert!(
            no_fold.contains("`package.fold`") && no_fold.contains("lstm.identity = true"),
            "{no_fold}"
        );
        let far = err(&format!(
            "{st}[lstm]\nidentity = true\n[package]\nfold = \"identity\"\npatient = \"PT3\"\n"
        ));
        assert!(
            far.contains("`package.patient`") && far.contains("PT1..PT2"),
            "{far}"
        );
        let text =
            format!("{st}[lstm]\nidentity = true\n[package]\nfold = \"identity\"\npatient = \"PT2\"\n");
        Experiment::parse(Path::new("exp.toml"), &text).unwrap();
    }
}
