//! The ROS 2 messages the node exchanges, as serde structs whose field order is the CDR
//! layout (ros2-client serialises them), plus the same encoding through `dyad_formats::cdr`
//! for MCAP recordings, so one definition serves the wire and the log.
//!
//! - `sensor_msgs/msg/JointState`: patient input, predicted therapist state, interaction torque.
//! - `diagnostic_msgs/msg/DiagnosticStatus`: the node's status (a standard type, so
//!   `ros2 topic echo` and any controller read it without our own message package).
//! - `diagnostic_msgs/msg/DiagnosticArray`: the same status on `/diagnostics`, for the
//!   diagnostic aggregator and rqt_robot_monitor.
//! - `trajectory_msgs/msg/JointTrajectory`: the predicted window, for a joint_trajectory_controller.
//! - `rosgraph_msgs/msg/Clock`: `/clock`, read under `use_sim_time`.

use dyad_formats::cdr::{CdrError, CdrReader, CdrWriter};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`; `level` is OK 0, WARN 1, ERROR 2, STALE 3.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RosDuration {
    pub sec: i32,
    pub nanosec: u32,
}

impl RosDuration {
    pub fn from_nanos(nanos: i64) -> RosDuration {
        let t = Time::from_nanos(nanos);
        RosDuration {
            sec: t.sec,
            nanosec: t.nanosec,
        }
    }

    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub effort: Vec<f64>,
    pub time_from_start: RosDuration,
}

/// `trajectory_msgs/msg/JointTrajectory`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`: what `/diagnostics` carries (the aggregator, rqt).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// `rosgraph_msgs/msg/Clock`: simulated time on `/clock`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

pub const JOINT_STATE_TYPE: (&str, &str) = ("sensor_msgs", "JointState");
pub const DIAGNOSTIC_STATUS_TYPE: (&str, &str) = ("diagnostic_msgs", "DiagnosticStatus");
pub const DIAGNOSTIC_ARRAY_TYPE: (&str, &str) = ("diagnostic_msgs", "DiagnosticArray");
pub const JOINT_TRAJECTORY_TYPE: (&str, &str) = ("trajectory_msgs", "JointTrajectory");
pub const CLOCK_TYPE: (&str, &str) = ("rosgraph_msgs", "Clock");

/// `ros2msg` schema of `diagnostic_msgs/msg/DiagnosticStatus` for MCAP channels.
pub fn diagnostic_status_schema() -> &'static str {
    "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\n\
     string hardware_id\nKeyValue[] values\n\n\
     ================================================================================\n\
     MSG: diagnostic_msgs/KeyValue\nstring key\nstring value\n"
}

/// `ros2msg` schema of `diagnostic_msgs/msg/DiagnosticArray` for MCAP channels.
pub fn diagnostic_array_schema() -> String {
    format!(
        "std_msgs/Header header\nDiagnosticStatus[] status\n\n\
         ================================================================================\n\
         MSG: diagnostic_msgs/DiagnosticStatus\n{}\n\n{}",
        diagnostic_status_schema().trim_end(),
        dyad_formats::ros2::HEADER_DEPS
    )
}

/// `ros2msg` schema of `trajectory_msgs/msg/JointTrajectory` for MCAP channels.
pub fn joint_trajectory_schema() -> String {
    format!(
        "std_msgs/Header header\nstring[] joint_names\nJointTrajectoryPoint[] points\n\n\
         ================================================================================\n\
         MSG: trajectory_msgs/JointTrajectoryPoint\nfloat64[] positions\nfloat64[] velocities\n\
         float64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start\n\n\
         ================================================================================\n\
         MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n\n{}",
        dyad_formats::ros2::HEADER_DEPS
    )
}

impl Time {
    pub fn from_nanos(nanos: i64) -> Time {
        Time {
            sec: nanos.div_euclid(1_000_000_000) as i32,
            nanosec: nanos.rem_euclid(1_000_000_000) as u32,
        }
    }

    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

fn write_header(w: &mut CdrWriter, h: &Header) {
    w.i32(h.stamp.sec);
    w.u32(h.stamp.nanosec);
    w.string(&h.frame_id);
}

impl JointState {
    pub fn encode_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        write_header(&mut w, &self.header);
        let names: Vec<&str> = self.name.iter().map(String::as_str).collect();
        w.string_seq(&names);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
        w.finish()
    }

    pub fn decode_cdr(payload: &[u8]) -> Result<JointState, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(JointState {
            header: Header {
                stamp: Time {
                    sec: r.i32()?,
                    nanosec: r.u32()?,
                },
                frame_id: r.string()?,
            },
            name: r.string_seq()?,
            position: r.f64_seq()?,
            velocity: r.f64_seq()?,
            effort: r.f64_seq()?,
        })
    }
}

impl JointTrajectory {
    pub fn encode_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        write_header(&mut w, &self.header);
        let names: Vec<&str> = self.joint_names.iter().map(String::as_str).collect();
        w.string_seq(&names);
        w.u32(self.points.len() as u32);
        for p in &self.points {
            w.f64_seq(&p.positions);
            w.f64_seq(&p.velocities);
            w.f64_seq(&p.accelerations);
            w.f64_seq(&p.effort);
            w.i32(p.time_from_start.sec);
            w.u32(p.time_from_start.nanosec);
        }
        w.finish()
    }
}

impl DiagnosticArray {
    pub fn encode_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        write_header(&mut w, &self.header);
        w.u32(self.status.len() as u32);
        for s in &self.status {
            s.write(&mut w);
        }
        w.finish()
    }
}

impl DiagnosticStatus {
    pub fn encode_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write(&mut w);
        w.finish()
    }

    fn write(&self, w: &mut CdrWriter) {
        w.u8(self.level);
        w.string(&self.name);
        w.string(&self.message);
        w.string(&self.hardware_id);
        w.u32(self.values.len() as u32);
        for kv in &self.values {
            w.string(&kv.key);
            w.string(&kv.value);
        }
    }

    pub fn get(&self, key: &str) -> Option<&str> {
        self.values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    }
}

/// A message handed to the DDS writer by reference count instead of by value: the writer
/// serialises it inside `publish` and drops its handle, so the node updates the same
/// allocation in place for the next sample (no allocation per message). It serialises as `M`.
#[derive(Debug)]
pub struct Shared<M>(pub Arc<M>);

impl<M> Clone for Shared<M> {
    fn clone(&self) -> Self {
        Shared(Arc::clone(&self.0))
    }
}

impl<M: Serialize> Serialize for Shared<M> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        (*self.0).serialize(serializer)
    }
}

/// `frame_id` of a published prediction that republishes an earlier output (a hold): a
/// consumer tells a held output from a fresh one without the status topic.
pub const HELD_FRAME_ID: &str = "held";

/// The predicted therapist state: joints named, positions and velocities, no effort. The
/// stamp is the input sample's, so a consumer can pair them; the horizon is in the status.
/// A held output says so in `frame_id` ([`HELD_FRAME_ID`]).
pub fn prediction_msg(stamp: Time, joints: &[String; 4], state: &[f64; 8]) -> JointState {
    JointState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        name: joints.to_vec(),
        position: state[..4].to_vec(),
        velocity: state[4..].to_vec(),
        effort: Vec::new(),
    }
}

/// [`prediction_msg`] for `out`, written into `msg` (made by [`prediction_msg`] once) in place.
pub fn set_prediction(msg: &mut JointState, stamp: Time, out: &crate::guard::Output) {
    msg.header.stamp = stamp;
    msg.header.frame_id.clear();
    if out.held {
        msg.header.frame_id.push_str(HELD_FRAME_ID);
    }
    msg.position.clear();
    msg.position.extend_from_slice(&out.state[..4]);
    msg.velocity.clear();
    msg.velocity.extend_from_slice(&out.state[4..]);
}

/// [`torque_msg`] written into `msg` (made by [`torque_msg`] once) in place.
pub fn set_torque(msg: &mut JointState, stamp: Time, torque_nm: &[f64; 4]) {
    msg.header.stamp = stamp;
    msg.effort.clear();
    msg.effort.extend_from_slice(torque_nm);
}

/// Interaction torque on the patient's joints as `effort` (Nm).
pub fn torque_msg(stamp: Time, joints: &[String; 4], torque_nm: &[f64; 4]) -> JointState {
    JointState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        name: joints.to_vec(),
        position: Vec::new(),
        velocity: Vec::new(),
        effort: torque_nm.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_state_round_trips_through_cdr() {
        let js = JointState {
            header: Header {
                stamp: Time::from_nanos(1_500_000_123),
                frame_id: "x".into(),
            },
            name: vec!["left_hip".into(), "left_knee".into()],
            position: vec![0.25, -1.0],
            velocity: vec![2.0, 3.0],
            effort: vec![],
        };
        assert_eq!(
            js.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_123
            }
        );
        assert_eq!(JointState::decode_cdr(&js.encode_cdr()).unwrap(), js);
    }

    #[test]
    fn our_joint_state_bytes_equal_dyad_formats() {
        // dyad-formats' encoder has been compared byte for byte with three Python serialisers.
        let theirs = dyad_formats::ros2::JointState {
            stamp: (3, 4),
            position: [0.1, 0.2, 0.3, 0.4],
            velocity: [1.0, 2.0, 3.0, 4.0],
            effort: [5.0, 6.0, 7.0, 8.0],
        };
        let ours = JointState {
            header: Header {
                stamp: Time { sec: 3, nanosec: 4 },
                frame_id: String::new(),
            },
            name: dyad_formats::ros2::JOINT_NAMES
                .iter()
                .map(|s| s.to_string())
                .collect(),
            position: theirs.position.to_vec(),
            velocity: theirs.velocity.to_vec(),
            effort: theirs.effort.to_vec(),
        };
        assert_eq!(ours.encode_cdr(), theirs.encode());
    }

    #[test]
    fn negative_stamps_split_like_ros() {
        assert_eq!(
            Time::from_nanos(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
        assert_eq!(Time::from_nanos(-1).as_nanos(), -1);
    }
}
