//! A fold killed mid-training resumes from its last finished epoch, and learning works on a
//! known mapping (the target is a delayed copy of the input), with either engine; the native
//! engine's fold is the same whatever threads the runner grants it as it goes.

use dyad_lstm::{train, Engine, LstmParams, Progress, Schedule};
use dyad_stage::Threads;
use dyad_windows::{WindowParams, WindowSet};

/// One segment where the "therapist" repeats the "patient" 5 samples later, plus noise-free
/// sinusoids of different periods per feature.
fn windows() -> WindowSet {
    let rows = 3000;
    let mut series = Vec::with_capacity(rows * 16);
    let f = |c: usize, r: i64| ((r as f64) * (0.02 + 0.004 * c as f64)).sin() as f32;
    for r in 0..rows as i64 {
        for c in 0..8 {
            series.push(f(c, r));
        }
        for c in 0..8 {
            series.push(f(c, r - 5));
        }
    }
    let params = WindowParams {
        shift: 2,
        ..WindowParams::default()
    };
    WindowSet::single_segment(params, 333.0, series)
}

fn params(epochs: usize, engine: Engine) -> dyad_lstm::ValidLstmParams {
    LstmParams {
        epochs,
        batch_size: 64,
        learning_rate: 3e-3,
        seed: 3,
        patience: 0,
        schedule: Schedule::Cosine,
        normalise: true,
        device: "cpu".into(),
        engine,
        identity: false,
    }
    .validate()
    .unwrap()
}

#[test]
fn a_killed_fold_resumes_from_its_last_epoch_learns_and_scores_by_row() {
    // One thread: beside other tests on two cores, libtorch's spinning OpenMP pool made this
    // test 20x slower than alone (4 copies at once: 235 s each at 2 threads, 21 s at 1) and
    // pushed it past CI's 10-minute limit.
    tch::set_num_threads(1);
    for engine in [Engine::Native, Engine::Libtorch] {
        resumes_and_learns(engine);
    }
}

fn resumes_and_learns(engine: Engine) {
    let set = windows();
    let n = set.len();
    let (tr, va): (Vec<usize>, Vec<usize>) = (0..n).partition(|i| i % 5 != 0);
    let dir = tempfile::tempdir().unwrap();
    // "Kill" the job after its second epoch: the callback panics, the checkpoint stays.
    let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _ = train(
            &set,
            &tr,
            &va,
            &params(4, engine),
            Some(dir.path()),
            None,
            &mut |p| {
                if let Progress::Epoch(e) = p {
                    if e.epoch == 2 {
                        panic!("killed");
                    }
                }
            },
        );
    }));
    assert!(killed.is_err());
    // The checkpoint is written after the callback, so epoch 1 is the last finished one.
    let mut seen = vec![];
    let m = train(
        &set,
        &tr,
        &va,
        &params(4, engine),
        Some(dir.path()),
        None,
        &mut |p| {
            if let Progress::Epoch(e) = p {
                seen.push(e.epoch)
            }
        },
    )
    .unwrap();
    assert_eq!(m.meta.resumed_after, 1);
    assert_eq!(seen, vec![2, 3, 4]);
    assert_eq!(m.meta.epochs_run, 4);
    assert_eq!(m.meta.history.len(), 4);
    // Learning: validation loss falls well below the variance of the normalised targets.
    let first = m.meta.history[0].validation_loss;
    let last = m.meta.history[3].validation_loss;
    assert!(last < 0.5 * first, "{engine:?}: {first} -> {last}");
    // By output row: the rows pool to the whole-window rMSE, and row 0, which has seen one
    // input sample (a sinusoid's value, not whether it rises or falls), is the worst.
    let whole = m.rmse(&set, &va);
    let by_row = m.rmse_by_row(&set, &va);
    assert_eq!(by_row.len(), 50);
    for (f, w) in whole.iter().enumerate() {
        let pooled = (by_row.iter().map(|r| r[f] * r[f]).sum::<f64>() / 50.0).sqrt();
        assert!(
            (pooled - w).abs() < 1e-9 * w.max(1.0),
            "feature {f}: {pooled} vs {w}"
        );
        let late = by_row[40..].iter().map(|r| r[f]).fold(0.0, f64::max);
        assert!(
            by_row[0][f] > late,
            "feature {f}: row 0 {} vs rows 40.. {late}",
            by_row[0][f]
        );
    }
    // A fresh run with other parameters ignores the checkpoint.
    let other = train(
        &set,
        &tr,
        &va,
        &params(1, engine),
        Some(dir.path()),
        None,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(other.meta.resumed_after, 0);
}

#[test]
fn a_native_fold_granted_other_thread_counts_as_it_trains_is_the_fold_on_one_thread() {
    tch::set_num_threads(1);
    let set = windows();
    let (tr, va): (Vec<usize>, Vec<usize>) = (0..set.len()).partition(|i| i % 5 != 0);
    let fixed = train(
        &set,
        &tr,
        &va,
        &params(2, Engine::Native),
        None,
        None,
        &mut |_| {},
    )
    .unwrap();
    let threads = Threads::default();
    let mut granted = vec![];
    let moving = train(
        &set,
        &tr,
        &va,
        &params(2, Engine::Native),
        None,
        Some(&threads),
        &mut |p| {
            if let Progress::Batch { batch, .. } = p {
                // As the runner does when jobs beside this one end and start.
                threads.grant(1 + batch % 3);
                granted.push(threads.now().unwrap());
            }
        },
    )
    .unwrap();
    assert!(granted.contains(&3) && granted.contains(&1), "{granted:?}");
    let losses = |m: &dyad_lstm::TrainedLstm| -> Vec<u64> {
        m.meta
            .history
            .iter()
            .map(|e| e.validation_loss.to_bits())
            .collect()
    };
    assert_eq!(losses(&moving), losses(&fixed));
    assert!(
        moving.native_weights().unwrap() == fixed.native_weights().unwrap(),
        "the weights differ to the bit"
    );
}
