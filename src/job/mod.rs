//! `dyad job SPEC.json`: one stage in its own process, as the runner starts it. This module
//! only dispatches: it reads the spec, decodes and validates the stage's parameters, and calls
//! the stage's function in its crate with the folders and a sink that prints metrics and
//! progress as JSON lines on stdout (what the runner reads).

use anyhow::Context;
use dyad_runner::{JobSpec, Stage};
use dyad_stage::{Folders, Sink, Threads, ToRunner};
use serde::de::DeserializeOwned;
use std::path::Path;

mod robot;

/// Decodes the job's parameters as the stage's table, validates them and runs the stage.
fn call<T: DeserializeOwned, V, R, E1, E2>(
    spec: &JobSpec,
    validate: impl FnOnce(T) -> Result<V, E1>,
    stage: impl FnOnce(&V, &Folders, &mut dyn Sink) -> Result<R, E2>,
) -> anyhow::Result<()>
where
    E1: std::error::Error + Send + Sync + 'static,
    E2: std::error::Error + Send + Sync + 'static,
{
    let io = spec.folders();
    let what = || {
        format!(
            "job {}: {} parameters {}",
            spec.name,
            spec.stage.name(),
            spec.params
        )
    };
    let table: T = serde_json::from_value(spec.params.clone()).with_context(what)?;
    let params = validate(table).with_context(what)?;
    // The runner reads stdout line by line and, where it says so, sends grants on stdin.
    let threads = std::env::var_os(dyad_stage::GRANTS_ON_STDIN).map(|_| {
        let threads = Threads::default();
        threads.follow_in_background(std::io::BufReader::new(std::io::stdin()));
        threads
    });
    stage(&params, &io, &mut ToRunner::new(std::io::stdout(), threads))?;
    Ok(())
}

pub fn run(spec_path: &Path) -> anyhow::Result<()> {
    // Before any other thread exists; why: dyad_lstm::keep_freed_memory.
    dyad_lstm::keep_freed_memory();
    let text =
        std::fs::read(spec_path).with_context(|| format!("reading job spec {}", spec_path.display()))?;
    let spec: JobSpec =
        serde_json::from_slice(&text).with_context(|| format!("parsing job spec {}", spec_path.display()))?;
    use dyad_params::{forcefield::ForcefieldParams, gmm::GmmStage, package::PackageParams};
    use dyad_params::{simulate::SimulateDataset, sync::SyncParams};
    match spec.stage {
        Stage::Simulate => call(&spec, SimulateDataset::validate, dyad_sim::simulate_stage),
        Stage::Ingest => call(
            &spec,
            Ok::<_, std::convert::Infallible>,
            dyad_ingest::ingest_stage,
        ),
        Stage::Sync => call(&spec, SyncParams::validate, dyad_ingest::sync_stage),
        Stage::Segment => call(
            &spec,
            dyad_strides::SegmentParams::validate,
            dyad_strides::segment_stage,
        ),
        Stage::Outliers => call(
            &spec,
            dyad_strides::OutlierParams::validate,
            dyad_strides::outliers_stage,
        ),
        Stage::Vae => call(&spec, dyad_vae::VaeParams::validate, dyad_vae::vae_stage),
        Stage::Gmm => call(&spec, GmmStage::validate, dyad_gmm::gmm_stage),
        Stage::Forcefield => call(
            &spec,
            ForcefieldParams::validate,
            dyad_forcefield::forcefield_stage,
        ),
        Stage::Windows => call(
            &spec,
            dyad_windows::WindowParams::validate,
            dyad_windows::windows_stage,
        ),
        Stage::Lstm => call(&spec, dyad_lstm::LstmJob::validate, dyad_lstm::lstm_stage),
        Stage::Calibrate => call(
            &spec,
            dyad_calibrate::CalibrateJob::validate,
            dyad_calibrate::calibrate_stage,
        ),
        Stage::Evaluate => call(
            &spec,
            dyad_evaluate::EvaluateParams::validate,
            dyad_evaluate::evaluate_stage,
        ),
        Stage::Package => call(&spec, PackageParams::validate, |p, io, sink| {
            dyad_package::package_stage(p, io, &robot::Node, sink)
        }),
        Stage::ClosedLoop => call(
            &spec,
            dyad_closedloop::ClosedLoopJob::validate,
            dyad_closedloop::closedloop_stage,
        ),
    }
}
