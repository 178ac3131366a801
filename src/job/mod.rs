//! `dyad job SPEC.json`: one stage in its own process, as the runner starts it. Outputs go to
//! the spec's output folder; metrics are printed as JSON lines on stdout.

use anyhow::{bail, Context};
use dyad_runner::{JobSpec, Metric, Progress, Stage};
use std::path::{Path, PathBuf};

mod by_row;
mod ptff;
mod st;

pub(crate) fn input<'a>(spec: &'a JobSpec, name: &str) -> anyhow::Result<&'a PathBuf> {
    spec.inputs
        .get(name)
        .with_context(|| format!("job {} has no input `{name}`", spec.name))
}

pub(crate) fn param<T: serde::de::DeserializeOwned>(spec: &JobSpec, key: &str) -> anyhow::Result<T> {
    let v = spec
        .params
        .get(key)
        .with_context(|| format!("job {}: missing parameter `{key}`", spec.name))?;
    serde_json::from_value(v.clone()).with_context(|| format!("job {}: parameter `{key}` = {v}", spec.name))
}

pub(crate) fn emit(m: Metric) {
    println!("{}", m.line());
}

/// Progress goes to stdout as JSON lines too; the runner draws it.
pub(crate) fn progress(done: usize, total: usize, unit: &str) {
    let p = Progress {
        done: done as u64,
        total: total as u64,
        unit: unit.into(),
    };
    println!("{}", p.line());
}

pub fn run(spec_path: &Path) -> anyhow::Result<()> {
    // libtorch allocates and frees megabyte tensors every step; glibc would hand each one back
    // to the kernel (mmap/munmap, page faults): a third of an LSTM job's time went there.
    // SAFETY: mallopt only tunes the allocator, before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
    let text =
        std::fs::read(spec_path).with_context(|| format!("reading job spec {}", spec_path.display()))?;
    let spec: JobSpec =
        serde_json::from_slice(&text).with_context(|| format!("parsing job spec {}", spec_path.display()))?;
    match spec.stage {
        Stage::Simulate => {
            let params = dyad_sim::SimParams {
                dyads: param(&spec, "dyads")?,
                sessions: param(&spec, "sessions")?,
                minutes: param(&spec, "minutes")?,
                seed: param(&spec, "seed")?,
                format: dyad_sim::OutputFormat::Csv,
            }
            .validate()?;
            let summary = dyad_sim::simulate(&params, &spec.output, false, &|p| {
                progress(p.done, p.total, "sessions")
            })?;
            emit(Metric::new("rows", summary.patient_rows as f64).label("role", "patient"));
            emit(Metric::new("rows", summary.therapist_rows as f64).label("role", "therapist"));
            for (j, (p, v)) in summary
                .noise_floor
                .position_rad
                .iter()
                .zip(&summary.noise_floor.velocity_rad_s)
                .enumerate()
            {
                emit(
                    Metric::new("noise_floor", *p)
                        .label("joint", j + 1)
                        .label("unit", "rad"),
                );
                emit(
                    Metric::new("noise_floor", *v)
                        .label("joint", j + 1)
                        .label("unit", "rad/s"),
                );
            }
        }
        Stage::Ingest => {
            let opts = dyad_ingest::IngestOptions {
                keep_going: param(&spec, "keep_going")?,
            };
            let m = dyad_ingest::ingest(input(&spec, "raw")?, &spec.output, &opts, &|p| {
                progress(p.done, p.total, "files")
            })?;
            for s in &m.streams {
                emit(
                    Metric::new("rows_kept", s.stats.rows_kept as f64)
                        .label("dyad", s.dyad)
                        .label("session", s.session)
                        .label("role", s.role),
                );
            }
            emit(Metric::new("failed_files", m.failures.len() as f64));
        }
        Stage::Sync => {
            let table: dyad_params::sync::SyncParams =
                serde_json::from_value(spec.params.clone()).context("sync parameters")?;
            let table = table.validate()?;
            let opts = dyad_ingest::sync::SyncOptions {
                rate_hz: table.rate_hz,
                max_gap_s: table.max_gap_ms / 1000.0,
                min_episode_s: table.min_episode_s,
                ..Default::default()
            };
            let r = dyad_ingest::sync::sync(input(&spec, "data")?, &spec.output, &opts, &|done, total| {
                progress(done, total, "sessions")
            })?;
            if r.sessions.is_empty() {
                bail!("no session could be synced: {}", r.skipped.join("; "));
            }
            for s in &r.sessions {
                let m = |k: &str, v: f64| {
                    Metric::new(k, v)
                        .label("dyad", s.dyad)
                        .label("session", s.session)
                };
                emit(m("clock_offset_s", s.offset_s));
                emit(m("clock_drift_ppm", s.drift_ppm));
                emit(m("rows_kept", s.rows_kept as f64));
                emit(m("episodes", s.episodes.len() as f64));
            }
        }
        Stage::Segment => {
            let params: dyad_strides::SegmentParams =
                serde_json::from_value(spec.params.clone()).context("segment parameters")?;
            let r = dyad_strides::segment(input(&spec, "synced")?, &spec.output, &params.validate()?)?;
            for l in &r.legs {
                let m = |k: &str, v: usize| {
                    Metric::new(k, v as f64)
                        .label("dyad", l.dyad)
                        .label("session", l.session)
                        .label("leg", l.leg.name())
                };
                emit(m("heel_strikes", l.heel_strikes_s.len()));
                emit(m("strides", l.strides));
                emit(m("rejected_gap", l.rejected_gap));
                emit(m("rejected_duration", l.rejected_duration));
            }
            emit(Metric::new("pairs", r.pairs as f64));
            if r.pairs == 0 {
                bail!("no stride found in any session: check the foot sensors or set segment.heel_strikes = \"kinematics\"");
            }
        }
        Stage::Outliers => {
            let params: dyad_strides::OutlierParams =
                serde_json::from_value(spec.params.clone()).context("outliers parameters")?;
            let strides_dir = input(&spec, "strides")?;
            let r = dyad_strides::remove_outliers(strides_dir, &spec.output, &params.validate()?)?;
            for g in &r.groups {
                let m = |k: &str, v: usize| {
                    Metric::new(k, v as f64)
                        .label("dyad", g.dyad)
                        .label("leg", g.leg.name())
                };
                emit(m("pairs_kept", g.kept));
                emit(m("pairs_removed", g.removed));
            }
            if let Some(truth) = spec.inputs.get("truth") {
                let known = known_abnormal(&truth.join(dyad_sim::TRUTH_FILE))?;
                let segmented = dyad_strides::read_strides(&strides_dir.join(dyad_strides::STRIDES_FILE))?;
                let (found, removed) = dyad_strides::abnormal_recall(&segmented, &r, &known, 0.02);
                emit(Metric::new("abnormal_strides_found", found as f64));
                emit(Metric::new("abnormal_strides_removed", removed as f64));
                if found > 0 {
                    emit(Metric::new("abnormal_recall", removed as f64 / found as f64));
                }
            }
        }
        Stage::Vae => ptff::vae(&spec)?,
        Stage::Gmm => ptff::gmm(&spec)?,
        Stage::Forcefield => ptff::forcefield(&spec)?,
        Stage::Windows => st::windows(&spec)?,
        Stage::Lstm => st::lstm(&spec)?,
        Stage::Evaluate => st::evaluate(&spec)?,
        Stage::Package => st::package(&spec)?,
    }
    Ok(())
}

/// The simulator's abnormal strides from truth.json.
fn known_abnormal(path: &Path) -> anyhow::Result<Vec<dyad_strides::KnownAbnormal>> {
    let text = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let truth: serde_json::Value =
        serde_json::from_slice(&text).with_context(|| format!("parsing {}", path.display()))?;
    let mut out = Vec::new();
    for d in truth["dyads"].as_array().into_iter().flatten() {
        for s in d["sessions"].as_array().into_iter().flatten() {
            for a in s["abnormal_strides"].as_array().into_iter().flatten() {
                out.push(dyad_strides::KnownAbnormal {
                    dyad: d["dyad"].as_u64().unwrap_or(0) as u32,
                    session: s["session"].as_u64().unwrap_or(0) as u32,
                    leg: if a["leg"] == "left" {
                        dyad_strides::Leg::Left
                    } else {
                        dyad_strides::Leg::Right
                    },
                    start_s: a["start_s"].as_f64().unwrap_or(f64::NAN),
                });
            }
        }
    }
    Ok(out)
}
