//! A recorded session for the node's tests: a ROS 2 MCAP with both exoskeletons' joint states
//! at 333 Hz, made from two closed-form strides (so each test knows every sample).
#![allow(dead_code)]

use dyad_formats::ros2::JointState as CorcJointState;
use std::collections::BTreeMap;
use std::path::Path;

pub const RATE: f64 = 333.0;

pub fn patient(i: usize) -> [f64; 8] {
    let t = i as f64 / RATE;
    let w = 2.0 * std::f64::consts::PI / 1.25;
    let ph = [0.0, 1.1, std::f64::consts::PI, std::f64::consts::PI + 1.1];
    let (amp, mid) = ([0.4, 0.5, 0.4, 0.5], [0.3, -0.6, 0.3, -0.6]);
    std::array::from_fn(|f| {
        let j = f % 4;
        if f < 4 {
            mid[j] + amp[j] * (w * t + ph[j]).sin()
        } else {
            amp[j] * w * (w * t + ph[j]).cos()
        }
    })
}

/// The therapist mirrors the patient's legs a little later and larger.
pub fn therapist(i: usize) -> [f64; 8] {
    let p = patient(i.saturating_sub(4));
    let m = [2, 3, 0, 1];
    std::array::from_fn(|f| {
        if f < 4 {
            1.1 * p[m[f]]
        } else {
            1.1 * p[4 + m[f - 4]]
        }
    })
}

/// A ROS 2 MCAP with both exoskeletons at 333 Hz (log time = the recorder's clock); samples in
/// `skip` are left out of the patient's stream.
pub fn write_session(path: &Path, n: usize, skip: std::ops::Range<usize>) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("ros2").create(file).unwrap();
    let schema = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            dyad_formats::ros2::joint_state_schema().as_bytes(),
        )
        .unwrap();
    let meta = BTreeMap::new();
    let a = w
        .add_channel(schema, "/X2_SRA_A/joint_states", "cdr", &meta)
        .unwrap();
    let b = w
        .add_channel(schema, "/X2_SRA_B/joint_states", "cdr", &meta)
        .unwrap();
    for i in 0..n {
        let log_time = 1_700_000_000_000_000_000 + (i as f64 * 1e9 / RATE).round() as u64;
        for (channel, s) in [(a, patient(i)), (b, therapist(i))] {
            if channel == a && skip.contains(&i) {
                continue;
            }
            let msg = CorcJointState {
                stamp: dyad_formats::ros2::stamp_from_micros(i as i64 * 3003),
                position: s[..4].try_into().unwrap(),
                velocity: s[4..].try_into().unwrap(),
                effort: [0.0; 4],
            };
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time,
                publish_time: log_time,
            };
            w.write_to_known_channel(&header, &msg.encode()).unwrap();
        }
    }
    w.finish().unwrap();
}
