//! Replay streams a recorded session through the node's engine: one prediction per sample
//! once the window is full, scores that equal an offline batch evaluation of the same
//! windows, an MCAP of everything published, and gaps handled as the live node would.

mod common;
#[path = "common/session.rs"]
mod session;

use common::authors;
use dyad_formats::ros2::JOINT_NAMES;
use dyad_node::msg::JointState;
use dyad_node::replay::{self, Options};
use dyad_node::{Bundle, Source, Valid};
use dyad_tolerance::LSTM_OUTPUT;
use session::{patient, write_session, RATE};
use std::collections::BTreeMap;
use std::path::Path;

fn open() -> Bundle {
    Bundle::open(&Source::Model {
        path: authors().join("stacked_future_model.pt"),
        golden: None,
        target_offset: -24,
    })
    .unwrap()
}

fn valid(bundle: &Bundle, future_distance: usize) -> Valid {
    common::wide_open(bundle, future_distance)
}

/// The patient's and the therapist's streams of a recorded session, on the default topics.
fn read_session(session: &Path, joints: &[String; 4]) -> replay::Recording {
    replay::read(
        session,
        "/X2_SRA_A/joint_states",
        "/X2_SRA_B/joint_states",
        joints,
    )
    .unwrap()
}

fn opts(speed: f64, out: Option<&Path>) -> Options {
    Options {
        speed,
        out: out.map(Path::to_path_buf),
        truth_topic: "/X2_SRA_B/joint_states".into(),
    }
}

#[test]
fn replayed_scores_equal_an_offline_evaluation_of_the_same_windows() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session.mcap");
    let n = 400;
    write_session(&session, n, 0..0);
    let bundle = open();
    let v = valid(&bundle, 5);
    let layout = bundle.layout.clone();
    let rec = read_session(&session, &layout.joints);
    assert_eq!(
        (rec.input.len(), rec.truth.as_ref().unwrap().time_s.len()),
        (n, n)
    );
    let mut model = dyad_torchscript::Model::load(&bundle.model_path).unwrap();
    let offline = replay::offline_rmse(&mut model, &layout, &rec, 5, v.stale_timeout, 64)
        .unwrap()
        .unwrap();
    let out = tmp.path().join("replay.mcap");
    let r = replay::run(bundle, &v, &rec, &opts(0.0, Some(&out))).unwrap();
    assert_eq!(r.counters.predictions, (n - 49) as u64);
    assert_eq!(r.latencies_us.len(), n - 49);
    let (live, model) = (r.live.unwrap(), r.model.unwrap());
    // Horizon 5: the last 5 predictions have no recorded future yet.
    assert_eq!(
        (live.scored, model.scored, offline.scored),
        (n - 49 - 5, n - 49 - 5, n - 49 - 5)
    );
    for f in 0..8 {
        assert!(
            // |rMSE(a) − rMSE(b)| ≤ rMS(a − b) ≤ max |a − b|: the predictions' bound holds.
            (model.per_feature[f] - offline.per_feature[f]).abs() < f64::from(LSTM_OUTPUT),
            "feature {f}: replay {} vs offline {}",
            model.per_feature[f],
            offline.per_feature[f]
        );
        assert_eq!(
            live.per_feature[f], model.per_feature[f],
            "nothing clamped: live = model"
        );
        assert!(model.per_feature[f] > 0.0);
    }

    // The MCAP holds the input, every prediction, status and the therapist.
    let bytes = std::fs::read(&out).unwrap();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut first_prediction = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == "/synthetic_therapist/joint_states" && first_prediction.is_none() {
            first_prediction = Some(JointState::decode_cdr(&m.data).unwrap());
        }
    }
    assert_eq!(per_topic["/X2_SRA_A/joint_states"], n);
    assert_eq!(per_topic["/synthetic_therapist/joint_states"], n - 49);
    assert_eq!(per_topic["/X2_SRA_B/joint_states"], n);
    assert!(per_topic["/synthetic_therapist/status"] >= 2, "{per_topic:?}");
    let first = first_prediction.unwrap();
    assert_eq!(first.name, JOINT_NAMES);
    assert_eq!(
        first.header.stamp.as_nanos(),
        49 * 3003 * 1000,
        "stamped like sample 49"
    );
    assert!(!tmp.path().join("replay.mcap.partial").exists());
}

#[test]
fn a_gap_in_the_recording_goes_stale_and_refills_the_window() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("gap.mcap");
    write_session(&session, 300, 120..130);
    let bundle = open();
    let v = valid(&bundle, 1);
    let joints = bundle.layout.joints.clone();
    let rec = read_session(&session, &joints);
    let r = replay::run(bundle, &v, &rec, &opts(0.0, None)).unwrap();
    assert_eq!(r.counters.stale_events, 1);
    // Samples 49..=119 predict; after the 33 ms gap the window refills from 130 (179..=299).
    assert_eq!(r.counters.predictions, (120 - 49) + (300 - 179));
}

#[test]
fn real_time_replay_keeps_the_recordings_pace() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("short.mcap");
    write_session(&session, 150, 0..0);
    let bundle = open();
    let v = valid(&bundle, 1);
    let joints = bundle.layout.joints.clone();
    let rec = read_session(&session, &joints);
    let r = replay::run(bundle, &v, &rec, &opts(1.0, None)).unwrap();
    assert!(
        r.wall_s >= r.recording_s,
        "{} s wall for {} s recorded",
        r.wall_s,
        r.recording_s
    );
    assert!(r.recording_s > 0.44 && r.recording_s < 0.46);
    assert_eq!(r.latencies_us.len(), 101);
}

#[test]
fn a_corc_csv_replays_without_scores() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("Patient1_X2_SRA_A_01-02-2024_10-00-00.csv");
    let mut text = String::from(
        "time, JointPositions_1, JointPositions_2, JointPositions_3, JointPositions_4, \
         JointVelocities_1, JointVelocities_2, JointVelocities_3, JointVelocities_4, greenButton\n",
    );
    for i in 0..80 {
        let s = patient(i);
        let cells: Vec<String> = s.iter().map(|v| format!("{v:.6}")).collect();
        text += &format!("{:.6}, {}, 1\n", i as f64 / RATE, cells.join(", "));
    }
    std::fs::write(&csv, text).unwrap();
    let bundle = open();
    let v = valid(&bundle, 1);
    let joints = bundle.layout.joints.clone();
    let rec = replay::read(&csv, "/X2_SRA_A/joint_states", "/X2_SRA_B/joint_states", &joints).unwrap();
    assert!(rec.no_truth_reason.as_deref().unwrap().contains("own clock"));
    let r = replay::run(bundle, &v, &rec, &opts(0.0, None)).unwrap();
    assert_eq!(r.counters.predictions, 31);
    assert!(r.live.is_none() && r.model.is_none());
    let err = replay::read(&tmp.path().join("x.parquet"), "/a/b", "/c/d", &joints).unwrap_err();
    assert!(err.to_string().contains(".mcap"), "{err}");
}
