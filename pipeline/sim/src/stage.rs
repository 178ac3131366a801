//! The simulate stage as the runner starts it: the dataset of `[dataset.simulate]` as CORC CSV
//! in the output folder, with its size and the noise floor as metrics.

use crate::{simulate, OutputFormat, SimError, SimParams, Summary};
use dyad_params::{simulate::SimulateDataset, Valid};
use dyad_stage::{Folders, Metric, Shared, Sink};

/// CSV, the lab's recording format: the ingest stage after it reads either.
pub fn simulate_stage(
    dataset: &Valid<SimulateDataset>,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<Summary, SimError> {
    let d = dataset.get();
    let params = SimParams {
        dyads: d.dyads,
        sessions: d.sessions,
        minutes: d.minutes,
        seed: d.seed,
        format: OutputFormat::Csv,
        therapist: d.therapist,
    }
    .validate()?;
    let summary = {
        // Sessions are simulated on several threads; each reports when it is done.
        let shared = Shared::new(&mut *sink);
        simulate(&params, &io.output, false, &|p| {
            shared.progress(p.done, p.total, "sessions")
        })?
    };
    sink.metric(Metric::new("rows", summary.patient_rows as f64).label("role", "patient"));
    sink.metric(Metric::new("rows", summary.therapist_rows as f64).label("role", "therapist"));
    let floor = &summary.noise_floor;
    for (j, (p, v)) in floor.position_rad.iter().zip(&floor.velocity_rad_s).enumerate() {
        sink.metric(
            Metric::new("noise_floor", *p)
                .label("joint", j + 1)
                .label("unit", "rad"),
        );
        sink.metric(
            Metric::new("noise_floor", *v)
                .label("joint", j + 1)
                .label("unit", "rad/s"),
        );
    }
    Ok(summary)
}
