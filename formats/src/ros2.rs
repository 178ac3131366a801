//! ROS 2 messages and MCAP topics used for exoskeleton recordings.
//!
//! Per exoskeleton (namespace `/X2_SRA_A` for the patient, `/X2_SRA_B` for the therapist):
//! - `<ns>/joint_states`: `sensor_msgs/msg/JointState`; names `left_hip`, `left_knee`,
//!   `right_hip`, `right_knee` (CORC joints 1..4); `position` rad, `velocity` rad/s,
//!   `effort` = `JointTorques` Nm; `header.stamp` = the exoskeleton's own controller clock
//!   (the CSV `time` column).
//! - `<ns>/corc_state`: `dyad_msgs/msg/CorcState` (definition in [`CORC_STATE_SCHEMA`]): the
//!   other CORC columns of the same controller tick, with the same stamp.
//!
//! MCAP profile `ros2`, schema encoding `ros2msg`, message encoding `cdr`.

use crate::cdr::{CdrError, CdrReader, CdrWriter};

pub const PROFILE: &str = "ros2";
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";

pub const JOINT_STATE_TYPE: &str = "sensor_msgs/msg/JointState";
pub const CORC_STATE_TYPE: &str = "dyad_msgs/msg/CorcState";

pub const JOINT_NAMES: [&str; 4] = ["left_hip", "left_knee", "right_hip", "right_knee"];

/// The `ros2msg` definitions a message with a `std_msgs/Header` appends after its own fields.
pub const HEADER_DEPS: &str =
    "================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

/// `ros2msg` schema text of `sensor_msgs/msg/JointState` with its dependencies appended, as
/// `ros2 bag record` writes it.
pub fn joint_state_schema() -> String {
    format!(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\n{HEADER_DEPS}"
    )
}

/// Field list of `dyad_msgs/msg/CorcState`.
pub const CORC_STATE_SCHEMA: &str = "std_msgs/Header header
float64 stance_interpolation_factor
float64 backpack_angle
float64 backpack_angular_velocity
uint8 green_button
float64 time_interaction_subscription
float64[4] dyadic_joint_stiffness
float64[4] dyadic_joint_damping
float64[5] interaction_forces
float64[5] desired_interaction_forces
uint8[2] ankle_position_actual
";

pub fn corc_state_schema() -> String {
    format!("{CORC_STATE_SCHEMA}\n{HEADER_DEPS}")
}

pub fn joint_states_topic(namespace: &str) -> String {
    format!("{namespace}/joint_states")
}

pub fn corc_state_topic(namespace: &str) -> String {
    format!("{namespace}/corc_state")
}

/// `builtin_interfaces/msg/Time` from a clock reading in whole microseconds.
pub fn stamp_from_micros(micros: i64) -> (i32, u32) {
    let sec = micros.div_euclid(1_000_000);
    let nanos = micros.rem_euclid(1_000_000) * 1000;
    (sec as i32, nanos as u32)
}

fn header(w: &mut CdrWriter, stamp: (i32, u32), frame_id: &str) {
    w.i32(stamp.0);
    w.u32(stamp.1);
    w.string(frame_id);
}

fn read_header(r: &mut CdrReader) -> Result<(i32, u32), CdrError> {
    let stamp = (r.i32()?, r.u32()?);
    r.string()?;
    Ok(stamp)
}

/// A decoded `sensor_msgs/msg/JointState` with any number of joints.
#[derive(Clone, Debug, PartialEq)]
pub struct AnyJointState {
    pub stamp: (i32, u32),
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl AnyJointState {
    pub fn decode(payload: &[u8]) -> Result<AnyJointState, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(AnyJointState {
            stamp: read_header(&mut r)?,
            name: r.string_seq()?,
            position: r.f64_seq()?,
            velocity: r.f64_seq()?,
            effort: r.f64_seq()?,
        })
    }

    /// The stamp in seconds, as the nearest double to the exact decimal (so a stamp made from
    /// a CSV time with microsecond resolution gives back that CSV time exactly).
    pub fn stamp_s(&self) -> f64 {
        (self.stamp.0 as i64 * 1_000_000_000 + self.stamp.1 as i64) as f64 / 1e9
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    pub stamp: (i32, u32),
    pub position: [f64; 4],
    pub velocity: [f64; 4],
    pub effort: [f64; 4],
}

impl JointState {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        header(&mut w, self.stamp, "");
        w.string_seq(&JOINT_NAMES);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
        w.finish()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct CorcState {
    pub stamp: (i32, u32),
    pub stance_interpolation_factor: f64,
    pub backpack_angle: f64,
    pub backpack_angular_velocity: f64,
    pub green_button: u8,
    pub time_interaction_subscription: f64,
    pub dyadic_joint_stiffness: [f64; 4],
    pub dyadic_joint_damping: [f64; 4],
    pub interaction_forces: [f64; 5],
    pub desired_interaction_forces: [f64; 5],
    pub ankle_position_actual: [u8; 2],
}

impl CorcState {
    pub fn decode(payload: &[u8]) -> Result<CorcState, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(CorcState {
            stamp: read_header(&mut r)?,
            stance_interpolation_factor: r.f64()?,
            backpack_angle: r.f64()?,
            backpack_angular_velocity: r.f64()?,
            green_button: r.u8()?,
            time_interaction_subscription: r.f64()?,
            dyadic_joint_stiffness: r.f64_array()?,
            dyadic_joint_damping: r.f64_array()?,
            interaction_forces: r.f64_array()?,
            desired_interaction_forces: r.f64_array()?,
            ankle_position_actual: r.u8_array()?,
        })
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        header(&mut w, self.stamp, "");
        w.f64(self.stance_interpolation_factor);
        w.f64(self.backpack_angle);
        w.f64(self.backpack_angular_velocity);
        w.u8(self.green_button);
        w.f64(self.time_interaction_subscription);
        w.f64_array(&self.dyadic_joint_stiffness);
        w.f64_array(&self.dyadic_joint_damping);
        w.f64_array(&self.interaction_forces);
        w.f64_array(&self.desired_interaction_forces);
        w.u8_array(&self.ankle_position_actual);
        w.finish()
    }
}

/// `Dyad{N}_Session{S}_{DD-MM-YYYY}_{HH-MM-SS}.mcap`: one session of both exoskeletons.
pub fn mcap_file_name(dyad: u32, session: u32, date: (u32, u32, u32), time: (u32, u32, u32)) -> String {
    let (y, mo, d) = date;
    let (h, mi, s) = time;
    format!("Dyad{dyad}_Session{session}_{d:02}-{mo:02}-{y:04}_{h:02}-{mi:02}-{s:02}.mcap")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip() {
        let js = JointState {
            stamp: (5, 7),
            position: [0.1, 0.2, 0.3, 0.4],
            velocity: [1.0; 4],
            effort: [2.0; 4],
        };
        let back = AnyJointState::decode(&js.encode()).unwrap();
        assert_eq!(back.name, JOINT_NAMES);
        assert_eq!((back.stamp, back.position.as_slice()), ((5, 7), &js.position[..]));
        let cs = CorcState {
            stamp: (1, 2),
            stance_interpolation_factor: 0.5,
            backpack_angle: 0.1,
            backpack_angular_velocity: -0.2,
            green_button: 1,
            time_interaction_subscription: 3.25,
            dyadic_joint_stiffness: [10.0, 7.0, 10.0, 7.0],
            dyadic_joint_damping: [0.5; 4],
            interaction_forces: [0.0, 1.0, 2.0, 3.0, 4.0],
            desired_interaction_forces: [0.0; 5],
            ankle_position_actual: [2, 0],
        };
        assert_eq!(CorcState::decode(&cs.encode()).unwrap(), cs);
    }

    #[test]
    fn stamp_splits_micros() {
        assert_eq!(stamp_from_micros(12_345_678), (12, 345_678_000));
        assert_eq!(stamp_from_micros(0), (0, 0));
    }

    #[test]
    fn joint_state_layout() {
        let msg = JointState {
            stamp: (1, 2),
            position: [0.5; 4],
            velocity: [0.0; 4],
            effort: [0.0; 4],
        };
        let bytes = msg.encode();
        // header: sec, nanosec, frame_id "" (len 1 + NUL) -> 13 bytes, then pad to 16.
        assert_eq!(&bytes[4..8], &1i32.to_le_bytes());
        assert_eq!(&bytes[12..16], &1u32.to_le_bytes());
        assert_eq!(&bytes[16..17], &[0]);
        assert_eq!(&bytes[20..24], &4u32.to_le_bytes());
    }
}
