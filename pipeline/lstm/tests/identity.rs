//! The patient's identity as an input: two dyads with the same patient, whose "therapists"
//! differ by an offset, which no model of the patient's kinematics alone can tell apart.

use dyad_lstm::{train, Engine, LstmParams, Schedule, TrainedLstm};
use dyad_windows::{fold_split, Fold, WindowParams, WindowSet};

const ROWS: usize = 1500;
/// Each dyad's therapist: a tenth of the patient 5 samples later plus this offset (rad).
const OFFSETS: [f32; 2] = [0.5, -0.5];

fn windows() -> WindowSet {
    let f = |c: usize, r: i64| ((r as f64) * (0.02 + 0.004 * c as f64)).sin() as f32;
    let params = WindowParams {
        shift: 5,
        ..WindowParams::default()
    };
    let dyads = OFFSETS
        .iter()
        .enumerate()
        .map(|(d, offset)| {
            let series = (0..ROWS as i64)
                .flat_map(|r| {
                    (0..8)
                        .map(move |c| f(c, r))
                        .chain((0..8).map(move |c| 0.1 * f(c, r - 5) + offset))
                })
                .collect();
            (d as u32 + 1, series)
        })
        .collect();
    WindowSet::of_dyads(params, 333.0, dyads)
}

fn trained(set: &WindowSet, fold: Fold, engine: Engine) -> TrainedLstm {
    let split = fold_split(set, fold);
    let params = LstmParams {
        epochs: 6,
        batch_size: 32,
        learning_rate: 1e-2,
        seed: 3,
        patience: 0,
        schedule: Schedule::Cosine,
        normalise: true,
        device: "cpu".into(),
        engine,
        identity: fold == Fold::Identity,
    }
    .validate()
    .unwrap();
    train(
        set,
        &split.train,
        &split.validation,
        &params,
        None,
        None,
        &mut |_| {},
    )
    .unwrap()
}

fn position_rmse(m: &TrainedLstm, set: &WindowSet, idx: &[usize]) -> f64 {
    m.rmse(set, idx)[..4].iter().sum::<f64>() / 4.0
}

#[test]
fn the_identity_tells_apart_what_the_kinematics_cannot_and_folds_into_a_plain_model() {
    tch::set_num_threads(1);
    for engine in [Engine::Native, Engine::Libtorch] {
        tells_apart_and_folds(engine);
    }
}

fn tells_apart_and_folds(engine: Engine) {
    let set = windows();
    let test = fold_split(&set, Fold::Identity).test;
    let without = trained(&set, Fold::AllDyads, engine);
    let with = trained(&set, Fold::Identity, engine);
    assert_eq!(with.meta.patients, [1, 2]);
    assert!(without.meta.patients.is_empty());
    // Without identity the best is the mean of the two offsets: 0.5 rad off for both dyads.
    let (w, wo) = (
        position_rmse(&with, &set, &test),
        position_rmse(&without, &set, &test),
    );
    assert!(wo > 0.4, "{engine:?}: without identity {wo} rad");
    assert!(
        w < 0.4 * wo,
        "{engine:?}: with identity {w} rad, without {wo} rad"
    );

    // Per patient the learnt biases fold into b_ih and head_b: a plain model, saved and loaded
    // as any other, that predicts what the identity model predicts for that patient.
    let dir = tempfile::tempdir().unwrap();
    for dyad in [1u32, 2] {
        let mine: Vec<usize> = test
            .iter()
            .copied()
            .filter(|&i| set.window_dyad[i] == dyad)
            .collect();
        let out = dir.path().join(dyad.to_string());
        std::fs::create_dir_all(&out).unwrap();
        with.for_patient(dyad).save(&out).unwrap();
        let folded = TrainedLstm::load(&out).unwrap();
        assert!(folded.meta.patients.is_empty() && !folded.meta.params.identity);
        let (want, _) = with.predict_windows(&set, &mine);
        let (got, _) = folded.predict_windows(&set, &mine);
        let d = (want - got).abs().max().double_value(&[]);
        assert!(
            d < f64::from(dyad_tolerance::LSTM_OUTPUT),
            "dyad {dyad}: max |diff| {d}"
        );
    }
    // A dyad the model does not know gets no identity: the model's own prediction without.
    let (x, _) = dyad_lstm::raw_batch(&set, &test[..3]);
    let unknown = with.for_patient(9).predict_windows(&set, &test[..3]).0;
    let d = (with.predict_raw(&x) - unknown).abs().max().double_value(&[]);
    assert!(d < f64::from(dyad_tolerance::LSTM_OUTPUT), "max |diff| {d}");
}
