//! The VAE keeps no checkpoint: a vae job killed part way is started again from the beginning
//! (issue 19.2). That is exact only if nothing of the killed attempt leaks into the next one —
//! in particular torch's global random generator, which the reparameterisation draws from at
//! every batch: training reseeds it, so an attempt stopped after some epochs, followed by a
//! whole one, ends bit for bit where a whole one alone ends.

use dyad_vae::{train, TrainedVae, VaeParams, STRIDE_SAMPLES};

/// Hip-like strides: one harmonic plus a second whose amplitude and phase vary by stride.
fn strides(n: usize, offset: usize) -> Vec<Vec<f64>> {
    (0..n)
        .map(|i| {
            let k = (i + offset) as f64;
            (0..STRIDE_SAMPLES as usize)
                .map(|t| {
                    let w = 2.0 * std::f64::consts::PI * t as f64 / STRIDE_SAMPLES as f64;
                    0.4 * w.sin() + 0.1 * (1.0 + 0.3 * (k * 0.7).sin()) * (2.0 * w + 0.2 * k).cos()
                })
                .collect()
        })
        .collect()
}

fn trained(stop_at: Option<usize>) -> Option<TrainedVae> {
    let params = VaeParams {
        max_epochs: 5,
        patience: 2,
        batch_size: 16,
        seed: 3,
        ..VaeParams::default()
    }
    .validate()
    .unwrap();
    let (tr, va) = (strides(48, 0), strides(16, 48));
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        train(&tr, &va, &params, &mut |e| {
            if Some(e.epoch) == stop_at {
                panic!("stopped at epoch {}", e.epoch);
            }
        })
        .unwrap()
    }))
    .ok()
}

fn weight_bits(m: &TrainedVae) -> Vec<(String, Vec<u32>)> {
    let dir = tempfile::tempdir().unwrap();
    m.save(dir.path(), "vae").unwrap();
    let mut t = tch::Tensor::read_safetensors(dir.path().join("vae.safetensors")).unwrap();
    t.sort_by(|a, b| a.0.cmp(&b.0));
    t.into_iter()
        .map(|(n, t)| {
            let v = Vec::<f32>::try_from(t.flatten(0, -1)).unwrap();
            (n, v.into_iter().map(f32::to_bits).collect())
        })
        .collect()
}

#[test]
fn a_vae_started_again_after_a_stopped_attempt_ends_where_a_whole_run_ends() {
    let whole = trained(None).unwrap();
    assert!(trained(Some(3)).is_none(), "the attempt stops at epoch 3");
    let again = trained(None).unwrap();
    assert_eq!(weight_bits(&whole), weight_bits(&again));
    assert_eq!(
        (
            whole.meta.epochs_run,
            whole.meta.best_epoch,
            whole.meta.best_validation_loss.to_bits()
        ),
        (
            again.meta.epochs_run,
            again.meta.best_epoch,
            again.meta.best_validation_loss.to_bits()
        )
    );
}
