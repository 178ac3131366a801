//! Wire compatibility with ROS 2's own type definitions (issue 20.5): `rosbags` (PyPI), a ROS 2
//! bag reader that shares no code with ours and takes its message types from each MCAP's own
//! schemas, reads every topic of the MCAPs that `dyad simulate` and `dyad replay --out` write,
//! and every value it decodes equals our decoding of the same message, bit for bit.

mod common;

use common::*;
use dyad_formats::cdr::CdrReader;
use dyad_formats::ros2::{AnyJointState, CorcState};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// An MCAP as read: each topic's type, and each message as `(topic, log time, fields)`.
type Read = (BTreeMap<String, String>, Vec<(String, u64, Value)>);

/// What `tests/python/check_rosbags.py` read, in log order (its floats as Python's exact repr
/// text).
fn rosbags(mcap: &Path) -> Read {
    let text = python_check("check_rosbags.py", &[mcap]);
    let v: Value = serde_json::from_str(&text).expect("check_rosbags.py prints JSON");
    let topics = serde_json::from_value(v["topics"].clone()).unwrap();
    let messages = serde_json::from_value(v["messages"].clone()).unwrap();
    (topics, messages)
}

fn header(stamp: (i32, u32)) -> Value {
    json!({"stamp": {"sec": stamp.0, "nanosec": stamp.1}, "frame_id": ""})
}

fn joint_state(payload: &[u8]) -> Value {
    let m = AnyJointState::decode(payload).unwrap();
    json!({"header": header(m.stamp), "name": m.name, "position": m.position,
           "velocity": m.velocity, "effort": m.effort})
}

fn corc_state(payload: &[u8]) -> Value {
    let m = CorcState::decode(payload).unwrap();
    json!({"header": header(m.stamp),
           "stance_interpolation_factor": m.stance_interpolation_factor,
           "backpack_angle": m.backpack_angle,
           "backpack_angular_velocity": m.backpack_angular_velocity,
           "green_button": m.green_button,
           "time_interaction_subscription": m.time_interaction_subscription,
           "dyadic_joint_stiffness": m.dyadic_joint_stiffness,
           "dyadic_joint_damping": m.dyadic_joint_damping,
           "interaction_forces": m.interaction_forces,
           "desired_interaction_forces": m.desired_interaction_forces,
           "ankle_position_actual": m.ankle_position_actual})
}

/// `diagnostic_msgs/msg/DiagnosticStatus`, read field by field as its `.msg` lays it out.
fn diagnostic_status(payload: &[u8]) -> Value {
    read_status(&mut CdrReader::new(payload).unwrap())
}

fn read_header(r: &mut CdrReader) -> Value {
    let stamp = (r.i32().unwrap(), r.u32().unwrap());
    json!({"stamp": {"sec": stamp.0, "nanosec": stamp.1}, "frame_id": r.string().unwrap()})
}

fn diagnostic_array(payload: &[u8]) -> Value {
    let mut r = CdrReader::new(payload).unwrap();
    let header = read_header(&mut r);
    let status: Vec<Value> = (0..r.u32().unwrap()).map(|_| read_status(&mut r)).collect();
    json!({"header": header, "status": status})
}

fn joint_trajectory(payload: &[u8]) -> Value {
    let mut r = CdrReader::new(payload).unwrap();
    let header = read_header(&mut r);
    let joint_names = r.string_seq().unwrap();
    let points: Vec<Value> = (0..r.u32().unwrap())
        .map(|_| {
            let (positions, velocities) = (r.f64_seq().unwrap(), r.f64_seq().unwrap());
            let (accelerations, effort) = (r.f64_seq().unwrap(), r.f64_seq().unwrap());
            let t = (r.i32().unwrap(), r.u32().unwrap());
            json!({"positions": positions, "velocities": velocities, "accelerations": accelerations,
                   "effort": effort, "time_from_start": {"sec": t.0, "nanosec": t.1}})
        })
        .collect();
    json!({"header": header, "joint_names": joint_names, "points": points})
}

fn read_status(r: &mut CdrReader) -> Value {
    let level = r.u8().unwrap();
    let (name, message, hardware_id) = (r.string().unwrap(), r.string().unwrap(), r.string().unwrap());
    let values: Vec<Value> = (0..r.u32().unwrap())
        .map(|_| json!({"key": r.string().unwrap(), "value": r.string().unwrap()}))
        .collect();
    json!({"level": level, "name": name, "message": message, "hardware_id": hardware_id, "values": values})
}

/// Our reading of every message of `mcap`, by its schema's type, in log order.
fn ours(mcap: &Path) -> Read {
    let bytes = std::fs::read(mcap).unwrap();
    let (mut topics, mut messages) = (BTreeMap::new(), Vec::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let kind = m.channel.schema.as_ref().unwrap().name.clone();
        let fields = match kind.as_str() {
            "sensor_msgs/msg/JointState" => joint_state(&m.data),
            "dyad_msgs/msg/CorcState" => corc_state(&m.data),
            "diagnostic_msgs/msg/DiagnosticStatus" => diagnostic_status(&m.data),
            "diagnostic_msgs/msg/DiagnosticArray" => diagnostic_array(&m.data),
            "trajectory_msgs/msg/JointTrajectory" => joint_trajectory(&m.data),
            other => panic!(
                "{}: no decoder here for {other} on {}",
                mcap.display(),
                m.channel.topic
            ),
        };
        topics.insert(m.channel.topic.clone(), kind);
        messages.push((m.channel.topic.clone(), m.log_time, fields));
    }
    (topics, messages)
}

/// Equal values, a float compared by its bits with rosbags' exact decimal text.
fn same(theirs: &Value, ours: &Value) -> bool {
    match (theirs, ours) {
        (Value::String(t), Value::Number(n)) if n.is_f64() => t
            .parse::<f64>()
            .is_ok_and(|t| t.to_bits() == n.as_f64().unwrap().to_bits()),
        (Value::Array(t), Value::Array(o)) => t.len() == o.len() && t.iter().zip(o).all(|(t, o)| same(t, o)),
        (Value::Object(t), Value::Object(o)) => {
            t.len() == o.len() && t.iter().all(|(k, t)| o.get(k).is_some_and(|o| same(t, o)))
        }
        _ => theirs == ours,
    }
}

/// rosbags and we read `mcap` alike: the same topics and types, every message equal. Returns
/// the messages per topic.
fn read_alike(mcap: &Path) -> BTreeMap<String, usize> {
    let (their_topics, mut theirs) = rosbags(mcap);
    let (our_topics, mut ours) = ours(mcap);
    // rosbags yields messages in log-time order, the file holds them as written: compare each
    // topic's messages in time order (a stable sort keeps a topic's ties as written).
    theirs.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
    ours.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
    assert_eq!(their_topics, our_topics, "{}", mcap.display());
    assert_eq!(theirs.len(), ours.len(), "{}: message count", mcap.display());
    let mut per_topic = BTreeMap::new();
    for (i, (t, o)) in theirs.iter().zip(&ours).enumerate() {
        assert!(
            t.0 == o.0 && t.1 == o.1 && same(&t.2, &o.2),
            "{}: message {i} differs:\nrosbags {t:?}\nours    {o:?}",
            mcap.display()
        );
        *per_topic.entry(o.0.clone()).or_insert(0) += 1;
    }
    per_topic
}

fn only_mcap(dir: &Path) -> PathBuf {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found.remove(0)
}

#[test]
fn rosbags_reads_simulated_and_replayed_mcaps_as_we_do() {
    let tmp = tempfile::tempdir().unwrap();
    let sim = tmp.path().join("sim");
    let o = simulate(&sim, "--dyads 1 --sessions 1 --minutes 1 --format mcap");
    assert!(o.status.success(), "{}", stderr(&o));
    let session = only_mcap(&sim);
    let simulated = read_alike(&session);
    assert_eq!(
        simulated.len(),
        4,
        "patient and therapist joint states and CORC states: {simulated:?}"
    );

    let replayed = tmp.path().join("replay.mcap");
    let model = authors().join("stacked_future_model.pt");
    let o = dyad(&[
        "replay",
        session.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--target-offset",
        "-24",
        "--speed",
        "0",
        // Six trajectory points per output (rows 44..=49) instead of 25 at the default horizon:
        // the same message type, a quarter of the values to compare (25 points took 150 s).
        "--future-distance",
        "20",
        "--out",
        replayed.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    let per_topic = read_alike(&replayed);
    for topic in [
        "/X2_SRA_A/joint_states",
        "/synthetic_therapist/joint_states",
        "/synthetic_therapist/status",
        "/synthetic_therapist_controller/joint_trajectory",
        "/diagnostics",
    ] {
        assert!(
            per_topic.get(topic).is_some_and(|&n| n > 0),
            "{topic}: {per_topic:?}"
        );
    }
}
