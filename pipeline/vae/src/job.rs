//! The vae stage as the runner starts it: the kept strides in, the hip and knee models and the
//! latent table out.

use crate::{run_vae_stage, StrideInput, VaeError, ValidVaeParams, JOINTS};
use dyad_stage::{Folders, Metric, Sink};

/// Trains the hip and knee VAEs on the `strides` input (the outliers stage's kept strides);
/// writes `vae_{hip,knee}.*` and the latent table.
pub fn vae_stage(params: &ValidVaeParams, io: &Folders, sink: &mut dyn Sink) -> Result<(), VaeError> {
    let strides_dir = io.input("strides")?;
    let strides = dyad_strides::read_strides(&strides_dir.join(dyad_strides::KEPT_FILE))?;
    let inputs: Vec<StrideInput> = strides
        .iter()
        .map(|s| StrideInput {
            dyad: s.dyad,
            leg: s.leg.name().into(),
            owner: s.owner.name().into(),
            pair: s.pair,
            hip_rad: s.hip_rad.clone(),
            knee_rad: s.knee_rad.clone(),
        })
        .collect();
    let max_epochs = params.get().max_epochs;
    let mut done = 0usize;
    let out = run_vae_stage(&inputs, params, &mut |joint, e| {
        for (key, v) in [
            ("vae_train_loss", e.train_loss),
            ("vae_validation_loss", e.validation_loss),
        ] {
            sink.metric(Metric::new(key, v).label("joint", joint).at_step(e.epoch as i64));
        }
        done += 1;
        sink.progress(done, 2 * max_epochs, &format!("epochs ({joint}, early stopping)"));
    })?;
    std::fs::create_dir_all(&io.output).map_err(|e| VaeError::Io {
        path: io.output.clone(),
        message: e.to_string(),
    })?;
    for (model, joint) in out.models.iter().zip(JOINTS) {
        model.save(&io.output, &format!("vae_{joint}"))?;
    }
    let latents = io.output.join(dyad_strides::LATENTS_FILE);
    dyad_strides::write_latents(&latents, &strides, &out.latents, &out.validation)?;
    for m in out.metrics {
        let mut metric = Metric::new(&m.key, m.value);
        metric.labels = m.labels;
        sink.metric(metric);
    }
    Ok(())
}
