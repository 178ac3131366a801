//! An experiment file: a name, a dataset (simulated or a raw folder), and one table per stage.
//! Parsing rejects unknown keys and wrong types (with the line and column); validation then
//! checks ranges and names the key. Both happen before anything runs.

use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("cannot read experiment file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax, unknown key or wrong type; `message` carries toml's line/column and key.
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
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
pub struct SimulateDataset {
    pub dyads: i64,
    pub sessions: i64,
    pub minutes: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_seed() -> u64 {
    7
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
pub struct IngestStage {
    #[serde(default)]
    pub keep_going: bool,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyncStage {
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    #[serde(default = "default_gap")]
    pub max_gap_ms: f64,
    #[serde(default = "default_episode")]
    pub min_episode_s: f64,
}

fn default_rate() -> f64 {
    333.0
}
fn default_gap() -> f64 {
    10.0
}
fn default_episode() -> f64 {
    2.0
}

/// Where heel strikes come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StrikeSource {
    Auto,
    FootSensor,
    Kinematics,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentStage {
    #[serde(default = "default_source")]
    pub heel_strikes: StrikeSource,
    #[serde(default = "default_tenth")]
    pub min_contact_s: f64,
    #[serde(default = "default_tenth")]
    pub min_swing_s: f64,
    #[serde(default = "default_min_stride")]
    pub min_stride_s: f64,
    #[serde(default = "default_max_stride")]
    pub max_stride_s: f64,
}

fn default_source() -> StrikeSource {
    StrikeSource::Auto
}
fn default_tenth() -> f64 {
    0.1
}
fn default_min_stride() -> f64 {
    0.5
}
fn default_max_stride() -> f64 {
    4.0
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutliersStage {
    #[serde(default = "default_percentile")]
    pub percentile: f64,
}

fn default_percentile() -> f64 {
    90.0
}

/// The per-joint stride VAE (the paper: batch 256, up to 1000 epochs, patience 20, 70/30 split).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct VaeStage {
    #[serde(default = "default_harmonics")]
    pub harmonics: usize,
    #[serde(default = "default_hidden")]
    pub hidden: usize,
    #[serde(default = "default_kl")]
    pub kl_weight: f64,
    #[serde(default = "default_vae_lr")]
    pub learning_rate: f64,
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    #[serde(default = "default_vae_epochs")]
    pub max_epochs: usize,
    #[serde(default = "default_patience")]
    pub patience: usize,
    #[serde(default = "default_validation_fraction")]
    pub validation_fraction: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_harmonics() -> usize {
    8
}
fn default_hidden() -> usize {
    64
}
fn default_kl() -> f64 {
    1e-3
}
fn default_vae_lr() -> f64 {
    1e-3
}
fn default_batch() -> usize {
    256
}
fn default_vae_epochs() -> usize {
    1000
}
fn default_patience() -> usize {
    20
}
fn default_validation_fraction() -> f64 {
    0.3
}

/// The force-field mixtures: full covariance on [z, F], per joint and owner.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GmmStage {
    #[serde(default = "default_components")]
    pub components: usize,
    /// When given, the number of components is chosen among these by validation
    /// log-likelihood (and `components` is ignored).
    #[serde(default)]
    pub candidates: Vec<usize>,
    #[serde(default = "default_gmm_iter")]
    pub max_iter: u64,
    #[serde(default = "default_gmm_tol")]
    pub tolerance: f64,
    #[serde(default = "default_reg_covar")]
    pub reg_covar: f64,
    #[serde(default = "default_n_init")]
    pub n_init: u64,
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_components() -> usize {
    10
}
fn default_gmm_iter() -> u64 {
    200
}
fn default_gmm_tol() -> f64 {
    1e-4
}
fn default_reg_covar() -> f64 {
    1e-6
}
fn default_n_init() -> u64 {
    1
}

/// The force-field grid and the plots.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForcefieldStage {
    /// Grid points per axis for E[F|z].
    #[serde(default = "default_grid")]
    pub grid_points: usize,
    /// Decoded stride glyphs per axis.
    #[serde(default = "default_glyphs")]
    pub glyph_points: usize,
}

fn default_grid() -> usize {
    20
}
fn default_glyphs() -> usize {
    5
}

/// Synthetic Therapist windows (the paper: 50 samples, shift 10, targets t-24..t+25).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct WindowsStage {
    #[serde(default = "default_window")]
    pub window: usize,
    #[serde(default = "default_shift")]
    pub shift: usize,
    #[serde(default = "default_target_offset")]
    pub target_offset: i64,
}

fn default_window() -> usize {
    50
}
fn default_shift() -> usize {
    10
}
fn default_target_offset() -> i64 {
    -24
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    Constant,
    Cosine,
}

/// The LSTM folds: the all-dyads model and one leave-one-dyad-out model per dyad.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LstmStage {
    #[serde(default = "default_lstm_epochs")]
    pub epochs: usize,
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    #[serde(default = "default_lstm_lr")]
    pub learning_rate: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// 0: no early stopping (the paper).
    #[serde(default)]
    pub patience: usize,
    #[serde(default = "default_schedule")]
    pub schedule: LrSchedule,
    #[serde(default)]
    pub normalise: bool,
    #[serde(default = "default_device")]
    pub device: String,
    /// Train the leave-one-dyad-out folds as well as the all-dyads model.
    #[serde(default = "default_true")]
    pub leave_one_out: bool,
}

fn default_lstm_epochs() -> usize {
    150
}
fn default_lstm_lr() -> f64 {
    1e-5
}
fn default_schedule() -> LrSchedule {
    LrSchedule::Constant
}
fn default_device() -> String {
    "cpu".into()
}
fn default_true() -> bool {
    true
}

/// The model shipped to the robot.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PackageStage {
    /// "all" (the all-dyads model) or "PT1".."PT8".
    #[serde(default = "default_fold")]
    pub fold: String,
}

fn default_fold() -> String {
    "all".into()
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    pub name: String,
    pub dataset: Dataset,
    pub ingest: Option<IngestStage>,
    pub sync: Option<SyncStage>,
    pub segment: Option<SegmentStage>,
    pub outliers: Option<OutliersStage>,
    pub vae: Option<VaeStage>,
    pub gmm: Option<GmmStage>,
    pub forcefield: Option<ForcefieldStage>,
    pub windows: Option<WindowsStage>,
    pub lstm: Option<LstmStage>,
    pub package: Option<PackageStage>,
    /// Where the jobs run (default: child processes of the runner).
    #[serde(default)]
    pub executor: crate::executor::ExecutorConfig,
}

impl Experiment {
    /// Reads, parses and validates an experiment file.
    pub fn load(path: &Path) -> Result<Experiment, ExperimentError> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Read {
            path: path.into(),
            source,
        })?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Experiment, ExperimentError> {
        let mut e: Experiment = toml::from_str(text).map_err(|err| ExperimentError::Parse {
            path: path.into(),
            message: err.to_string(),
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
        let bad = |key: &'static str, value: String, fix: &str| {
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
            (Some(s), None) => {
                if !(1..=64).contains(&s.dyads) {
                    return bad("dataset.simulate.dyads", s.dyads.to_string(), "use 1..=64");
                }
                if !(1..=20).contains(&s.sessions) {
                    return bad("dataset.simulate.sessions", s.sessions.to_string(), "use 1..=20");
                }
                if !s.minutes.is_finite() || !(1.0..=120.0).contains(&s.minutes) {
                    return bad("dataset.simulate.minutes", s.minutes.to_string(), "use 1..=120");
                }
            }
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
        if let Some(s) = &self.sync {
            if !s.rate_hz.is_finite() || !(10.0..=2000.0).contains(&s.rate_hz) {
                return bad(
                    "sync.rate_hz",
                    s.rate_hz.to_string(),
                    "use 10..=2000 (the logs are ~333 Hz)",
                );
            }
            if !s.max_gap_ms.is_finite() || !(1.0..=1000.0).contains(&s.max_gap_ms) {
                return bad("sync.max_gap_ms", s.max_gap_ms.to_string(), "use 1..=1000");
            }
            if !s.min_episode_s.is_finite() || !(0.0..=600.0).contains(&s.min_episode_s) {
                return bad("sync.min_episode_s", s.min_episode_s.to_string(), "use 0..=600");
            }
        }
        if let Some(g) = &self.segment {
            if self.sync.is_none() {
                return bad(
                    "segment",
                    "[segment]".into(),
                    "add a [sync] table: strides are cut from synced data",
                );
            }
            for (key, v, lo, hi) in [
                ("segment.min_contact_s", g.min_contact_s, 0.0, 1.0),
                ("segment.min_swing_s", g.min_swing_s, 0.0, 1.0),
                ("segment.min_stride_s", g.min_stride_s, 0.05, 10.0),
                ("segment.max_stride_s", g.max_stride_s, 0.05, 20.0),
            ] {
                if !v.is_finite() || !(lo..=hi).contains(&v) {
                    return bad(key, v.to_string(), &format!("use {lo}..={hi} seconds"));
                }
            }
            if g.max_stride_s <= g.min_stride_s {
                return bad(
                    "segment.max_stride_s",
                    g.max_stride_s.to_string(),
                    "must be above segment.min_stride_s",
                );
            }
        }
        if let Some(o) = &self.outliers {
            if self.segment.is_none() {
                return bad(
                    "outliers",
                    "[outliers]".into(),
                    "add a [segment] table: outliers are removed from strides",
                );
            }
            if !o.percentile.is_finite() || !(50.0..=100.0).contains(&o.percentile) {
                return bad(
                    "outliers.percentile",
                    o.percentile.to_string(),
                    "use 50..=100 (the paper: 90)",
                );
            }
        }
        if let Some(v) = &self.vae {
            if self.outliers.is_none() {
                return bad(
                    "vae",
                    "[vae]".into(),
                    "add [segment] and [outliers] tables: the VAE learns the kept strides",
                );
            }
            if !(1..=49).contains(&v.harmonics) {
                return bad(
                    "vae.harmonics",
                    v.harmonics.to_string(),
                    "use 1..=49 (100 samples per stride)",
                );
            }
            if !(4..=4096).contains(&v.hidden) {
                return bad("vae.hidden", v.hidden.to_string(), "use 4..=4096");
            }
            if !(v.kl_weight.is_finite() && v.kl_weight >= 0.0) {
                return bad(
                    "vae.kl_weight",
                    v.kl_weight.to_string(),
                    "use 0 or a small positive weight (1e-3)",
                );
            }
            if !(v.learning_rate.is_finite() && v.learning_rate > 0.0 && v.learning_rate < 1.0) {
                return bad(
                    "vae.learning_rate",
                    v.learning_rate.to_string(),
                    "use a value in (0, 1), e.g. 1e-3",
                );
            }
            for (key, n) in [
                ("vae.batch_size", v.batch_size),
                ("vae.max_epochs", v.max_epochs),
                ("vae.patience", v.patience),
            ] {
                if n == 0 {
                    return bad(key, "0".into(), "use 1 or more");
                }
            }
            if !(v.validation_fraction > 0.0 && v.validation_fraction < 1.0) {
                return bad(
                    "vae.validation_fraction",
                    v.validation_fraction.to_string(),
                    "use a fraction in (0, 1) (the paper: 0.3)",
                );
            }
        }
        if let Some(g) = &self.gmm {
            if self.vae.is_none() {
                return bad(
                    "gmm",
                    "[gmm]".into(),
                    "add a [vae] table: the mixtures are fitted on its latents",
                );
            }
            if !(1..=100).contains(&g.components) {
                return bad(
                    "gmm.components",
                    g.components.to_string(),
                    "use 1..=100 (the paper: 10)",
                );
            }
            if let Some(k) = g.candidates.iter().find(|k| !(1..=100).contains(*k)) {
                return bad(
                    "gmm.candidates",
                    k.to_string(),
                    "list numbers of components in 1..=100, e.g. [4, 6, 8, 10, 12]",
                );
            }
            if g.max_iter == 0 || g.n_init == 0 {
                return bad(
                    "gmm.max_iter",
                    g.max_iter.to_string(),
                    "max_iter and n_init must be 1 or more",
                );
            }
            if !(g.tolerance.is_finite() && g.tolerance > 0.0) {
                return bad(
                    "gmm.tolerance",
                    g.tolerance.to_string(),
                    "use a value above 0 (1e-4)",
                );
            }
            if !(g.reg_covar.is_finite() && g.reg_covar >= 0.0) {
                return bad("gmm.reg_covar", g.reg_covar.to_string(), "use 0 or more (1e-6)");
            }
        }
        if let Some(f) = &self.forcefield {
            if self.gmm.is_none() {
                return bad(
                    "forcefield",
                    "[forcefield]".into(),
                    "add a [gmm] table: the field is the mixtures' regression",
                );
            }
            if !(3..=200).contains(&f.grid_points) {
                return bad(
                    "forcefield.grid_points",
                    f.grid_points.to_string(),
                    "use 3..=200 (20 is readable)",
                );
            }
            if !(2..=20).contains(&f.glyph_points) {
                return bad(
                    "forcefield.glyph_points",
                    f.glyph_points.to_string(),
                    "use 2..=20 (5 is readable)",
                );
            }
        }
        if let Some(w) = &self.windows {
            if self.sync.is_none() {
                return bad(
                    "windows",
                    "[windows]".into(),
                    "add a [sync] table: windows are cut from synced data",
                );
            }
            if !(2..=1000).contains(&w.window) {
                return bad(
                    "windows.window",
                    w.window.to_string(),
                    "use 2..=1000 samples (the paper: 50)",
                );
            }
            if !(1..=1000).contains(&w.shift) {
                return bad(
                    "windows.shift",
                    w.shift.to_string(),
                    "use 1..=1000 samples (the paper: 10)",
                );
            }
            if w.target_offset < 1 - w.window as i64 || w.target_offset > 100 {
                return bad(
                    "windows.target_offset",
                    w.target_offset.to_string(),
                    "use -(window - 1)..=100 (the paper: -24, targets t-24..t+25)",
                );
            }
        }
        if let Some(l) = &self.lstm {
            if self.windows.is_none() {
                return bad(
                    "lstm",
                    "[lstm]".into(),
                    "add a [windows] table: the folds train on its windows",
                );
            }
            if self.windows.as_ref().is_some_and(|w| w.window != 50) {
                return bad(
                    "windows.window",
                    "not 50".into(),
                    "the LSTM bundle format is (B, 50, 8): use window = 50",
                );
            }
            for (key, n) in [("lstm.epochs", l.epochs), ("lstm.batch_size", l.batch_size)] {
                if n == 0 {
                    return bad(key, "0".into(), "use 1 or more");
                }
            }
            if !(l.learning_rate.is_finite() && l.learning_rate > 0.0 && l.learning_rate < 1.0) {
                return bad(
                    "lstm.learning_rate",
                    l.learning_rate.to_string(),
                    "use a value in (0, 1) (the paper: 1e-5)",
                );
            }
            if !["cpu", "cuda"].contains(&l.device.as_str()) {
                return bad(
                    "lstm.device",
                    format!("{:?}", l.device),
                    "use \"cpu\" or \"cuda\"",
                );
            }
        }
        if let Some(p) = &self.package {
            if self.lstm.is_none() {
                return bad(
                    "package",
                    "[package]".into(),
                    "add an [lstm] table: the package ships one of its folds",
                );
            }
            let ok = p.fold == "all"
                || p.fold
                    .strip_prefix("PT")
                    .and_then(|n| n.parse::<usize>().ok())
                    .is_some_and(|n| n >= 1);
            if !ok {
                return bad(
                    "package.fold",
                    format!("{:?}", p.fold),
                    "use \"all\" or \"PT1\"..\"PT8\"",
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

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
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
}
