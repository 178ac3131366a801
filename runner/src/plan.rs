//! The DAG of an experiment: one job per stage (and later per fold), each with a cache key.
//!
//! Cache key = sha256 of (stage name, stage version, canonical params, the keys of the jobs it
//! reads, the content hash of external inputs). Equal keys mean equal outputs, so a job whose
//! key is already in the artifact store is not run again; changing one stage's parameters
//! changes its key and the keys of everything downstream, and nothing else.

use crate::experiment::Experiment;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Simulate,
    Ingest,
    Sync,
    Segment,
    Outliers,
    Vae,
    Gmm,
    Forcefield,
    Windows,
    Lstm,
    Calibrate,
    Evaluate,
    Package,
    ClosedLoop,
}

impl Stage {
    pub const ALL: [Stage; 14] = [
        Stage::Simulate,
        Stage::Ingest,
        Stage::Sync,
        Stage::Segment,
        Stage::Outliers,
        Stage::Vae,
        Stage::Gmm,
        Stage::Forcefield,
        Stage::Windows,
        Stage::Lstm,
        Stage::Calibrate,
        Stage::Evaluate,
        Stage::Package,
        Stage::ClosedLoop,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Simulate => "simulate",
            Stage::Ingest => "ingest",
            Stage::Sync => "sync",
            Stage::Segment => "segment",
            Stage::Outliers => "outliers",
            Stage::Vae => "vae",
            Stage::Gmm => "gmm",
            Stage::Forcefield => "forcefield",
            Stage::Windows => "windows",
            Stage::Lstm => "lstm",
            Stage::Calibrate => "calibrate",
            Stage::Evaluate => "evaluate",
            Stage::Package => "package",
            Stage::ClosedLoop => "closedloop",
        }
    }

    /// Bumped whenever a stage's output for the same inputs changes, so old cache entries die.
    pub fn version(self) -> u32 {
        match self {
            // 2: the table gained the baseline rows.
            // 3: plus the rMSE by output row (rmse_by_row.csv, `st_rmse_rows`).
            Stage::Evaluate => 3,
            // 2: our own EM from one k-means run (was linfa's, from ten).
            Stage::Gmm => 2,
            // 2: the module is the unrolled grouped recurrence (same numbers, faster at batch 1).
            // 3: plus one row module per horizon (rows/row_RR.pt) for the node.
            // 4: plus the weights for the node's native kernel (lstm.safetensors).
            // 5: manifest.json's `libtorch` is the linked library's version ("2.13.0"), read
            //    from its header, not the typed-in "2.13.0 (tch 0.26)".
            Stage::Package => 5,
            // 2: the settling time reads the gait deviation, not the torque.
            // 3: plus the figures (closedloop_PTk.png/.svg) and the gait-cycle curves.
            // 4: the exoskeleton renders the anchor through its actuators (actuator_bandwidth_hz);
            //    the settling time reads the transient after a change (the next 2.5 s against the
            //    block's steady level), not the last excursion of the strides.
            Stage::ClosedLoop => 4,
            _ => 1,
        }
    }
}

/// A 64-hex-digit sha256.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct ContentHash(pub String);

impl ContentHash {
    pub fn of(bytes: &[u8]) -> ContentHash {
        ContentHash(dyad_files::sha256_hex(bytes))
    }
    pub fn short(&self) -> &str {
        &self.0[..12]
    }
}

#[derive(Clone, Debug)]
pub struct PlannedJob {
    pub name: String,
    pub stage: Stage,
    /// Canonical parameters (serde_json objects keep keys sorted).
    pub params: serde_json::Value,
    /// Indices of the jobs whose outputs this one reads, with the input name.
    pub deps: Vec<(String, usize)>,
    /// A raw folder read directly (dataset = raw), with its content hash.
    pub raw_input: Option<(PathBuf, ContentHash)>,
    pub key: ContentHash,
}

impl PlannedJob {
    /// Whether the job's output is the same whatever number of threads it runs on, so that the
    /// local executor may give it the cores no other job can use (`local.rs`): the stages whose
    /// threads share out independent pieces and put the results together in order (the
    /// simulator's sessions, the calibrate and evaluate stages' folds, the native engine's LSTMs), as
    /// `tests/threads.rs` checks. Not libtorch's training or tracing, whose sums may be split
    /// differently across more threads; not ingest, whose Parquet files came out encoded
    /// differently on two threads (in the test build); nor a stage not checked for it.
    pub fn same_on_any_threads(&self) -> bool {
        match self.stage {
            Stage::Simulate | Stage::Sync | Stage::Windows | Stage::Calibrate | Stage::Evaluate => true,
            Stage::Lstm => self.params.get("engine").and_then(|e| e.as_str()) == Some("native"),
            _ => false,
        }
    }
}

/// Content hash of a folder of raw logs: names, sizes and bytes of its files, sorted by name.
pub fn hash_folder(dir: &Path) -> std::io::Result<ContentHash> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    entries.sort();
    let mut h = dyad_files::Sha256Writer::default();
    for p in entries {
        let mut file = std::fs::File::open(&p)?;
        h.write_all(p.file_name().unwrap_or_default().to_string_lossy().as_bytes())?;
        h.write_all(&[0])?;
        h.write_all(&file.metadata()?.len().to_le_bytes())?;
        std::io::copy(&mut file, &mut h)?;
    }
    Ok(ContentHash(h.finish().0))
}

fn key_of(stage: Stage, params: &serde_json::Value, inputs: &[&ContentHash]) -> ContentHash {
    let doc = serde_json::json!({
        "stage": stage.name(),
        "version": stage.version(),
        "params": params,
        "inputs": inputs.iter().map(|h| h.0.as_str()).collect::<Vec<_>>(),
    });
    ContentHash::of(doc.to_string().as_bytes())
}

/// The jobs of an experiment in dependency order.
pub fn plan(e: &Experiment) -> std::io::Result<Vec<PlannedJob>> {
    let mut jobs: Vec<PlannedJob> = Vec::new();
    let source = if let Some(sim) = &e.dataset.simulate {
        let params = serde_json::json!({"dyads": sim.dyads, "sessions": sim.sessions, "minutes": sim.minutes, "seed": sim.seed});
        let key = key_of(Stage::Simulate, &params, &[]);
        jobs.push(PlannedJob {
            name: "simulate".into(),
            stage: Stage::Simulate,
            params,
            deps: vec![],
            raw_input: None,
            key,
        });
        Some(0)
    } else {
        None
    };
    let ingest = e.ingest.clone().unwrap_or_default();
    let params = serde_json::json!({"keep_going": ingest.keep_going});
    let (deps, raw_input, key) = match (source, &e.dataset.raw) {
        (Some(i), _) => (
            vec![("raw".to_string(), i)],
            None,
            key_of(Stage::Ingest, &params, &[&jobs[i].key]),
        ),
        (None, Some(raw)) => {
            let h = hash_folder(raw)?;
            let key = key_of(Stage::Ingest, &params, &[&h]);
            (vec![], Some((raw.clone(), h)), key)
        }
        (None, None) => unreachable!("validated: a dataset is simulated or raw"),
    };
    jobs.push(PlannedJob {
        name: "ingest".into(),
        stage: Stage::Ingest,
        params,
        deps,
        raw_input,
        key,
    });
    if let Some(sync) = &e.sync {
        let params = serde_json::json!({"rate_hz": sync.rate_hz, "max_gap_ms": sync.max_gap_ms, "min_episode_s": sync.min_episode_s});
        let i = jobs.len() - 1;
        let key = key_of(Stage::Sync, &params, &[&jobs[i].key]);
        jobs.push(PlannedJob {
            name: "sync".into(),
            stage: Stage::Sync,
            params,
            deps: vec![("data".into(), i)],
            raw_input: None,
            key,
        });
    }
    let mut chain = |stage: Stage, input: &str, params: serde_json::Value| {
        let i = jobs.len() - 1;
        let key = key_of(stage, &params, &[&jobs[i].key]);
        jobs.push(PlannedJob {
            name: stage.name().into(),
            stage,
            params,
            deps: vec![(input.into(), i)],
            raw_input: None,
            key,
        });
    };
    if let Some(g) = &e.segment {
        chain(
            Stage::Segment,
            "synced",
            serde_json::json!({
                "heel_strikes": g.heel_strikes, "min_contact_s": g.min_contact_s, "min_swing_s": g.min_swing_s,
                "min_stride_s": g.min_stride_s, "max_stride_s": g.max_stride_s,
            }),
        );
    }
    if let Some(o) = &e.outliers {
        chain(
            Stage::Outliers,
            "strides",
            serde_json::json!({"percentile": o.percentile}),
        );
        // On simulated data the truth tells which strides were abnormal: the stage reports recall.
        if let Some(sim) = source {
            let last = jobs.len() - 1;
            jobs[last].deps.push(("truth".into(), sim));
            jobs[last].key = key_of(
                Stage::Outliers,
                &jobs[last].params,
                &[&jobs[last - 1].key, &jobs[sim].key],
            );
        }
    }
    let after =
        |jobs: &mut Vec<PlannedJob>, stage: Stage, params: serde_json::Value, inputs: &[(&str, Stage)]| {
            let deps: Vec<(String, usize)> = inputs
                .iter()
                .map(|(name, s)| {
                    let i = jobs
                        .iter()
                        .position(|j| j.stage == *s)
                        .expect("validated: the input stage is planned");
                    (name.to_string(), i)
                })
                .collect();
            push_job(jobs, stage, params, deps);
        };
    if let Some(v) = &e.vae {
        let params = serde_json::to_value(v).expect("vae params serialise");
        after(&mut jobs, Stage::Vae, params, &[("strides", Stage::Outliers)]);
    }
    if let Some(g) = &e.gmm {
        let params = serde_json::to_value(g).expect("gmm params serialise");
        after(&mut jobs, Stage::Gmm, params, &[("vae", Stage::Vae)]);
    }
    if let Some(f) = &e.forcefield {
        let params = serde_json::to_value(f).expect("forcefield params serialise");
        after(
            &mut jobs,
            Stage::Forcefield,
            params,
            &[("vae", Stage::Vae), ("gmm", Stage::Gmm)],
        );
    }
    if let Some(w) = &e.windows {
        let params = serde_json::to_value(w).expect("windows params serialise");
        after(&mut jobs, Stage::Windows, params, &[("synced", Stage::Sync)]);
    }
    if let Some(l) = &e.lstm {
        let windows = jobs
            .iter()
            .position(|j| j.stage == Stage::Windows)
            .expect("validated: lstm needs windows");
        let dyads = match (&e.dataset.simulate, &e.dataset.raw) {
            (Some(sim), _) => dyad_formats::dyad_ids(sim.dyads as usize),
            (None, Some(raw)) => dyad_formats::dyads_in_folder(raw)?,
            (None, None) => vec![],
        };
        // The all-dyads model, then one leave-one-dyad-out fold per dyad (PT1..PTn in dyad order).
        let mut folds = vec![("all".to_string(), serde_json::Value::from("all"))];
        if l.leave_one_out {
            folds.extend(
                dyads
                    .iter()
                    .enumerate()
                    .map(|(i, d)| (format!("PT{}", i + 1), serde_json::Value::from(*d))),
            );
        }
        // The all-dyads model with the patient's identity, last: the other folds' parameters
        // (and keys) are the same with or without it.
        if l.identity {
            folds.push(("identity".to_string(), serde_json::Value::from("identity")));
        }
        let mut fold_jobs = Vec::new();
        for (name, fold) in folds {
            let mut params = serde_json::to_value(l).expect("lstm params serialise");
            let o = params.as_object_mut().expect("an object");
            o.remove("leave_one_out");
            // The engine in use, so a fold trained by one is never a cache hit for the other.
            o.insert(
                "engine".into(),
                serde_json::to_value(l.engine()).expect("engine serialises"),
            );
            if name != "identity" {
                o.remove("identity");
            }
            o.insert("fold".into(), fold);
            o.insert("fold_name".into(), serde_json::Value::from(name.clone()));
            let key = key_of(Stage::Lstm, &params, &[&jobs[windows].key]);
            fold_jobs.push((name.clone(), jobs.len()));
            jobs.push(PlannedJob {
                name: format!("lstm_{name}"),
                stage: Stage::Lstm,
                params,
                deps: vec![("windows".into(), windows)],
                raw_input: None,
                key,
            });
        }
        let mut deps: Vec<(String, usize)> =
            fold_jobs.iter().map(|(n, i)| (format!("fold_{n}"), *i)).collect();
        // The windows too: the baselines are scored on each fold's own test windows.
        deps.push(("windows".into(), windows));
        if let Some(c) = &e.calibrate {
            let mut params = serde_json::to_value(c).expect("calibrate params serialise");
            params
                .as_object_mut()
                .expect("an object")
                .insert("dyads".into(), serde_json::json!(dyads));
            let calibrate = push_job(&mut jobs, Stage::Calibrate, params, deps.clone());
            deps.push(("calibrate".into(), calibrate));
        }
        if let Some(sim) = source {
            deps.push(("truth".into(), sim));
        }
        let params = serde_json::json!({"dyads": dyads});
        let evaluate = push_job(&mut jobs, Stage::Evaluate, params, deps);
        if let Some(p) = &e.package {
            let model = jobs
                .iter()
                .position(|j| j.name == format!("lstm_{}", p.fold))
                .ok_or_else(|| {
                    std::io::Error::other(format!(
                        "package.fold = {:?}: no such fold in this experiment",
                        p.fold
                    ))
                })?;
            let params = serde_json::to_value(p).expect("package params serialise");
            let mut deps = vec![
                ("model".into(), model),
                ("windows".into(), windows),
                ("evaluate".into(), evaluate),
            ];
            // The per-patient calibrations, when the experiment fits them.
            if let Some(c) = jobs.iter().position(|j| j.stage == Stage::Calibrate) {
                deps.push(("calibrate".into(), c));
            }
            push_job(&mut jobs, Stage::Package, params, deps);
        }
        if let (Some(c), Some(sim)) = (&e.closedloop, &e.dataset.simulate) {
            let package = e.package.clone().unwrap_or_default();
            let mut params = serde_json::to_value(c).expect("closedloop params serialise");
            let o = params.as_object_mut().expect("an object");
            o.insert(
                "simulate".into(),
                serde_json::to_value(sim).expect("simulate params serialise"),
            );
            o.insert("dyads".into(), serde_json::json!(dyads));
            o.insert(
                "calibration_method".into(),
                serde_json::json!(package.calibration_method),
            );
            o.insert(
                "calibration_seconds".into(),
                serde_json::json!(package.calibration_seconds),
            );
            // Every fold but identity (its model is for one patient's bundle), the windows
            // (the model's rate and rows), the calibrations; after the package stage, which
            // checks what the robot would run.
            let mut deps: Vec<(String, usize)> = fold_jobs
                .iter()
                .filter(|(n, _)| n != "identity")
                .map(|(n, i)| (format!("fold_{n}"), *i))
                .collect();
            deps.push(("windows".into(), windows));
            for (name, stage) in [("calibrate", Stage::Calibrate), ("package", Stage::Package)] {
                if let Some(i) = jobs.iter().position(|j| j.stage == stage) {
                    deps.push((name.into(), i));
                }
            }
            push_job(&mut jobs, Stage::ClosedLoop, params, deps);
        }
    }
    Ok(jobs)
}

/// Plans a job named after its stage that reads the jobs `deps` (input name, job index): its
/// key is [`key_of`] the stage, the parameters and the dependencies' keys in `deps`'s order.
/// Returns its index.
fn push_job(
    jobs: &mut Vec<PlannedJob>,
    stage: Stage,
    params: serde_json::Value,
    deps: Vec<(String, usize)>,
) -> usize {
    let keys: Vec<&ContentHash> = deps.iter().map(|(_, i)| &jobs[*i].key).collect();
    let key = key_of(stage, &params, &keys);
    jobs.push(PlannedJob {
        name: stage.name().into(),
        stage,
        params,
        deps,
        raw_input: None,
        key,
    });
    jobs.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planned(lstm: &str) -> Vec<PlannedJob> {
        let text = format!(
            "name = \"t\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\nseed = 1\n[ingest]\n[sync]\n[windows]\n\
             [lstm]\nepochs = 2\n{lstm}\n[calibrate]\n"
        );
        plan(&Experiment::parse(Path::new("t.toml"), &text).unwrap()).unwrap()
    }

    #[test]
    fn identity_adds_one_fold_and_leaves_the_other_jobs_keys_alone() {
        let without = planned("");
        let with = planned("identity = true");
        let lstm = |jobs: &[PlannedJob]| -> Vec<(String, ContentHash)> {
            jobs.iter()
                .filter(|j| j.stage == Stage::Lstm)
                .map(|j| (j.name.clone(), j.key.clone()))
                .collect()
        };
        let (a, b) = (lstm(&without), lstm(&with));
        assert_eq!(b.len(), a.len() + 1);
        assert_eq!(b[..a.len()], a[..], "all, PT1, PT2 unchanged");
        let identity = with.iter().find(|j| j.name == "lstm_identity").unwrap();
        assert_eq!(
            (&identity.params["fold"], &identity.params["identity"]),
            (&serde_json::json!("identity"), &serde_json::json!(true))
        );
        assert!(with
            .iter()
            .filter(|j| j.stage == Stage::Lstm && j.name != "lstm_identity")
            .all(|j| j.params.get("identity").is_none()));
        // The calibrate and evaluate stages read it too.
        for stage in [Stage::Calibrate, Stage::Evaluate] {
            let job = with.iter().find(|j| j.stage == stage).unwrap();
            assert!(job.deps.iter().any(|(n, _)| n == "fold_identity"), "{stage:?}");
        }
    }

    /// The folds may take every free core with the native engine only: libtorch's training
    /// may sum differently on more threads.
    #[test]
    fn only_stages_that_compute_the_same_on_any_threads_say_so() {
        let any = |jobs: &[PlannedJob], stage: Stage| -> Vec<bool> {
            jobs.iter()
                .filter(|j| j.stage == stage)
                .map(PlannedJob::same_on_any_threads)
                .collect()
        };
        let native = planned("engine = \"native\"");
        let libtorch = planned("engine = \"libtorch\"");
        assert_eq!(any(&native, Stage::Lstm), [true; 3]);
        assert_eq!(any(&libtorch, Stage::Lstm), [false; 3]);
        for stage in [
            Stage::Simulate,
            Stage::Sync,
            Stage::Windows,
            Stage::Calibrate,
            Stage::Evaluate,
        ] {
            assert_eq!(any(&libtorch, stage), [true], "{stage:?}");
        }
        assert_eq!(any(&libtorch, Stage::Ingest), [false]);
    }
}
