//! Where jobs run: as child processes of the runner (`local`), or as Slurm batch jobs on a
//! cluster (`slurm`). Chosen by the experiment file's `[executor]` table or `--executor`; the
//! jobs and their cache keys are the same either way, so both executors share artifacts.

use crate::plan::Stage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecutorKind {
    #[default]
    Local,
    Slurm,
}

impl std::str::FromStr for ExecutorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<ExecutorKind, String> {
        match s {
            "local" => Ok(ExecutorKind::Local),
            "slurm" => Ok(ExecutorKind::Slurm),
            other => Err(format!("unknown executor {other:?}: use local or slurm")),
        }
    }
}

/// How a run executes its jobs (the experiment's `[executor]` after the CLI's overrides).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Executor {
    #[default]
    Local,
    Slurm(SlurmConfig),
}

impl ExecutorConfig {
    /// This configuration with a command line's overrides (`--executor`, `--partition`,
    /// `--array-throttle`), checked: `Err` names the key, its value and the fix.
    pub fn overridden(
        &self,
        kind: Option<ExecutorKind>,
        partition: Option<&str>,
        array_throttle: Option<u32>,
    ) -> Result<Executor, String> {
        let mut config = self.clone();
        config.kind = kind.unwrap_or(config.kind);
        if let Some(p) = partition {
            config.slurm.partition = Some(p.to_string());
        }
        if let Some(t) = array_throttle {
            config.slurm.array_throttle = Some(t);
        }
        match config.slurm.invalid() {
            Some((key, value, fix)) => Err(format!("{key} = {value}: {fix}")),
            None => Ok(config.executor()),
        }
    }

    pub fn executor(&self) -> Executor {
        match self.kind {
            ExecutorKind::Local => Executor::Local,
            ExecutorKind::Slurm => Executor::Slurm(self.slurm.clone()),
        }
    }
}

/// `[executor]` of an experiment file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExecutorConfig {
    #[serde(default)]
    pub kind: ExecutorKind,
    #[serde(default)]
    pub slurm: SlurmConfig,
}

/// What a Slurm job asks for; every field left out falls back to `[executor.slurm]`, then to
/// the cluster's own defaults.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmResources {
    pub partition: Option<String>,
    /// `sbatch --time`, minutes.
    pub time_limit_min: Option<u32>,
    /// `sbatch --cpus-per-task`; also the job's OpenMP/MKL threads.
    pub cpus: Option<u32>,
    /// `sbatch --mem`, MiB.
    pub memory_mb: Option<u64>,
    /// `sbatch --gres=gpu:N`.
    pub gpus: Option<u32>,
    /// Submissions after a failed attempt (time-out, node failure, crash) before the job fails.
    pub retries: Option<u32>,
}

/// `[executor.slurm]`: defaults for every job, per-stage overrides in `[executor.slurm.stage.NAME]`.
/// The first six fields are [`SlurmResources`]'s, spelled out rather than `#[serde(flatten)]`:
/// serde cannot combine `flatten` with `deny_unknown_fields`, and a misspelt key must be an
/// error here (`as_resources` maps them back).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmConfig {
    pub partition: Option<String>,
    pub time_limit_min: Option<u32>,
    pub cpus: Option<u32>,
    pub memory_mb: Option<u64>,
    pub gpus: Option<u32>,
    pub retries: Option<u32>,
    /// Tasks of one fan-out array running at once (`--array=0-N%THROTTLE`).
    pub array_throttle: Option<u32>,
    /// How often the runner asks Slurm about its jobs.
    #[serde(default = "default_poll_ms")]
    pub poll_ms: u64,
    #[serde(default)]
    pub stage: BTreeMap<String, SlurmResources>,
}

fn default_poll_ms() -> u64 {
    1000
}

impl Default for SlurmConfig {
    fn default() -> SlurmConfig {
        SlurmConfig {
            partition: None,
            time_limit_min: None,
            cpus: None,
            memory_mb: None,
            gpus: None,
            retries: None,
            array_throttle: None,
            poll_ms: default_poll_ms(),
            stage: BTreeMap::new(),
        }
    }
}

/// What one stage's jobs are submitted with, defaults and override merged.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Resources {
    pub partition: Option<String>,
    pub time_limit_min: Option<u32>,
    pub cpus: u32,
    pub memory_mb: Option<u64>,
    pub gpus: u32,
    pub retries: u32,
}

impl SlurmConfig {
    pub fn resources(&self, stage: Stage) -> Resources {
        let o = self.stage.get(stage.name()).cloned().unwrap_or_default();
        Resources {
            partition: o.partition.or_else(|| self.partition.clone()),
            time_limit_min: o.time_limit_min.or(self.time_limit_min),
            cpus: o.cpus.or(self.cpus).unwrap_or(1),
            memory_mb: o.memory_mb.or(self.memory_mb),
            gpus: o.gpus.or(self.gpus).unwrap_or(0),
            retries: o.retries.or(self.retries).unwrap_or(0),
        }
    }

    /// The first out-of-range value as (key, value, fix).
    pub fn invalid(&self) -> Option<(String, String, String)> {
        let known = Stage::ALL.iter().map(|s| s.name()).collect::<Vec<_>>();
        for name in self.stage.keys() {
            if !known.contains(&name.as_str()) {
                return Some((
                    format!("executor.slurm.stage.{name}"),
                    format!("{name:?}"),
                    format!("name a stage: {}", known.join(", ")),
                ));
            }
        }
        let tables = std::iter::once(("executor.slurm".to_string(), self.as_resources())).chain(
            self.stage
                .iter()
                .map(|(n, r)| (format!("executor.slurm.stage.{n}"), r.clone())),
        );
        for (table, r) in tables {
            if let Some((key, value, fix)) = r.invalid() {
                return Some((format!("{table}.{key}"), value, fix));
            }
        }
        if self.array_throttle == Some(0) {
            return Some((
                "executor.slurm.array_throttle".into(),
                "0".into(),
                "use 1 or more tasks at once, or leave it out for no limit".into(),
            ));
        }
        if !(100..=600_000).contains(&self.poll_ms) {
            return Some((
                "executor.slurm.poll_ms".into(),
                self.poll_ms.to_string(),
                "use 100..=600000".into(),
            ));
        }
        None
    }

    fn as_resources(&self) -> SlurmResources {
        SlurmResources {
            partition: self.partition.clone(),
            time_limit_min: self.time_limit_min,
            cpus: self.cpus,
            memory_mb: self.memory_mb,
            gpus: self.gpus,
            retries: self.retries,
        }
    }
}

impl SlurmResources {
    fn invalid(&self) -> Option<(&'static str, String, String)> {
        if let Some(p) = &self.partition {
            if p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
                return Some((
                    "partition",
                    format!("{p:?}"),
                    "name a partition (see `sinfo`)".into(),
                ));
            }
        }
        let range = |key, v: Option<u64>, lo: u64, hi: u64| {
            v.filter(|v| !(lo..=hi).contains(v))
                .map(|v| (key, v.to_string(), format!("use {lo}..={hi}")))
        };
        range("time_limit_min", self.time_limit_min.map(u64::from), 1, 525_600)
            .or_else(|| range("cpus", self.cpus.map(u64::from), 1, 1024))
            .or_else(|| range("memory_mb", self.memory_mb, 1, 16 << 20))
            .or_else(|| range("gpus", self.gpus.map(u64::from), 0, 64))
            .or_else(|| range("retries", self.retries.map(u64::from), 0, 10))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> ExecutorConfig {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn stage_overrides_fall_back_to_the_defaults_then_to_the_cluster() {
        let c = parse(
            "kind = \"slurm\"\n[slurm]\npartition = \"debug\"\ncpus = 2\nretries = 1\n\
             [slurm.stage.lstm]\ngpus = 1\ntime_limit_min = 240\n",
        );
        assert_eq!(c.kind, ExecutorKind::Slurm);
        let lstm = c.slurm.resources(Stage::Lstm);
        assert_eq!(
            lstm,
            Resources {
                partition: Some("debug".into()),
                time_limit_min: Some(240),
                cpus: 2,
                memory_mb: None,
                gpus: 1,
                retries: 1,
            }
        );
        assert_eq!(c.slurm.resources(Stage::Sync).gpus, 0);
        assert_eq!(c.slurm.resources(Stage::Sync).time_limit_min, None);
        assert_eq!(c.slurm.invalid(), None);
        assert_eq!(ExecutorConfig::default().slurm.resources(Stage::Vae).cpus, 1);
    }

    #[test]
    fn bad_values_name_the_key_and_the_fix() {
        let c = parse("[slurm.stage.lsmt]\ncpus = 2\n");
        let (key, _, fix) = c.slurm.invalid().unwrap();
        assert_eq!(key, "executor.slurm.stage.lsmt");
        assert!(fix.contains("lstm"), "{fix}");
        let c = parse("[slurm.stage.lstm]\ncpus = 0\n");
        assert_eq!(c.slurm.invalid().unwrap().0, "executor.slurm.stage.lstm.cpus");
        let c = parse("[slurm]\npartition = \"a b\"\n");
        assert_eq!(c.slurm.invalid().unwrap().0, "executor.slurm.partition");
        let c = parse("[slurm]\narray_throttle = 0\n");
        assert_eq!(c.slurm.invalid().unwrap().0, "executor.slurm.array_throttle");
        assert!(toml::from_str::<ExecutorConfig>("kind = \"pbs\"\n").is_err());
        assert!("slurm".parse::<ExecutorKind>().is_ok() && "pbs".parse::<ExecutorKind>().is_err());
    }
}
