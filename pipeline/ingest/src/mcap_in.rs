//! ROS 2 MCAP logs: `sensor_msgs/msg/JointState` on `/<robot>/joint_states` (joint names
//! `left_hip left_knee right_hip right_knee`, or exactly four unnamed joints in CORC order),
//! optionally `dyad_msgs/msg/CorcState` on `/<robot>/corc_state` with the other CORC columns
//! (matched by header stamp). Robot `X2_SRA_A` is the patient, `X2_SRA_B` the therapist.

use crate::error::IngestError;
use crate::mcap_frame::check_framing;
use crate::rows::RowStats;
use crate::schema::{field_index, FIELDS};
use crate::sink::ParquetSink;
use dyad_formats::ros2::{AnyJointState, CorcState, JOINT_NAMES};
use dyad_formats::Role;
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The messages of one robot in one MCAP file.
#[derive(Default)]
pub struct RobotMessages {
    pub joints: Vec<AnyJointState>,
    pub corc: Vec<CorcState>,
}

pub struct McapContents {
    pub sha256: String,
    pub robots: BTreeMap<Role, RobotMessages>,
    pub ignored_topics: Vec<String>,
}

pub fn role_of_robot(robot: &str) -> Option<Role> {
    match robot {
        "X2_SRA_A" => Some(Role::Patient),
        "X2_SRA_B" => Some(Role::Therapist),
        _ => None,
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, IngestError> {
    std::fs::read(path).map_err(|source| IngestError::Read {
        path: path.into(),
        source,
    })
}

fn mcap_error(path: &Path, message: String) -> IngestError {
    IngestError::Mcap {
        file: path.into(),
        message,
    }
}

/// `roles`, or the error of a file with no robot's joint states, listing the channels it has
/// (`channels`: "topic (schema)"), so a misnamed one can be found.
fn some_robot(
    path: &Path,
    roles: BTreeSet<Role>,
    channels: &BTreeSet<String>,
) -> Result<BTreeSet<Role>, IngestError> {
    if roles.is_empty() {
        let found = match channels.len() {
            0 => "the file has no channels".to_string(),
            _ => format!(
                "the file's channels: {}",
                channels.iter().cloned().collect::<Vec<_>>().join(", ")
            ),
        };
        return Err(mcap_error(
            path,
            format!(
                "no sensor_msgs/msg/JointState on /X2_SRA_A/joint_states or /X2_SRA_B/joint_states; {found}"
            ),
        ));
    }
    Ok(roles)
}

fn channel_name(topic: &str, schema: &str) -> String {
    format!("{topic} ({schema})")
}

/// The robot of a `/<robot>/<leaf>` channel whose schema is one of `schemas`.
fn robot_of(topic: &str, schema: &str, leaf: &str, schemas: &[&str]) -> Option<Role> {
    let mut parts = topic.trim_start_matches('/').splitn(2, '/');
    let (robot, rest) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    role_of_robot(robot).filter(|_| rest == leaf && schemas.contains(&schema))
}

/// The robot whose joint states a channel carries, if any; the one test both the summary and
/// the reader use, so they agree on which robots a file holds.
fn joint_states_role(topic: &str, schema: &str) -> Option<Role> {
    robot_of(
        topic,
        schema,
        "joint_states",
        &["sensor_msgs/msg/JointState", "sensor_msgs/JointState"],
    )
}

/// The robots whose joint states a session MCAP holds, known before any data is read: from
/// the summary section at the end of the file (its channels and their message counts). A
/// file without one (an unfinished recording) is scanned instead, without decoding messages.
pub fn robots_in(path: &Path) -> Result<BTreeSet<Role>, IngestError> {
    if let Some(summary) = read_summary(path)? {
        if !summary.channels.is_empty() {
            // Counts per channel, where the writer kept them; a channel with none is assumed used.
            let counts = summary
                .stats
                .as_ref()
                .map(|s| &s.channel_message_counts)
                .filter(|c| !c.is_empty());
            let roles: BTreeSet<Role> = summary
                .channels
                .iter()
                .filter(|(id, _)| counts.is_none_or(|c| c.get(id).is_some_and(|&n| n > 0)))
                .filter_map(|(_, ch)| {
                    let schema = ch.schema.as_ref().map_or("", |s| s.name.as_str());
                    joint_states_role(&ch.topic, schema)
                })
                .collect();
            let channels = summary
                .channels
                .values()
                .map(|ch| channel_name(&ch.topic, ch.schema.as_ref().map_or("", |s| s.name.as_str())))
                .collect();
            return some_robot(path, roles, &channels);
        }
    }
    let bytes = read_bytes(path)?;
    check_framing(&bytes).map_err(|m| mcap_error(path, m))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| mcap_error(path, e.to_string()))?;
    let (mut roles, mut channels, mut ids) = (BTreeSet::new(), BTreeSet::new(), BTreeSet::new());
    for (index, message) in stream.enumerate() {
        let message = message.map_err(|e| mcap_error(path, format!("{e} (after {index} messages)")))?;
        let schema = message.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        roles.extend(joint_states_role(&message.channel.topic, schema));
        if ids.insert(message.channel.id) {
            channels.insert(channel_name(&message.channel.topic, schema));
        }
    }
    some_robot(path, roles, &channels)
}

/// The summary section, read by seeking to the footer; None where the file has none or it
/// cannot be read (the scan then reports what is wrong).
fn read_summary(path: &Path) -> Result<Option<mcap::Summary>, IngestError> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read, Seek};
    let read_err = |source| IngestError::Read {
        path: path.into(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(read_err)?;
    let size = file.metadata().map_err(read_err)?.len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(usize::try_from(size).unwrap_or(usize::MAX)),
    );
    while let Some(event) = reader.next_event() {
        match event {
            Ok(SummaryReadEvent::ReadRequest(n)) => match file.read(reader.insert(n)) {
                Ok(read) => reader.notify_read(read),
                Err(_) => return Ok(None),
            },
            Ok(SummaryReadEvent::SeekRequest(to)) => match file.seek(to) {
                Ok(pos) => reader.notify_seeked(pos),
                Err(_) => return Ok(None),
            },
            Err(_) => return Ok(None),
        }
    }
    Ok(reader.finish())
}

pub fn read_mcap(path: &Path) -> Result<McapContents, IngestError> {
    let bytes = read_bytes(path)?;
    let sha256 = Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let bad = |message: String| mcap_error(path, message);
    check_framing(&bytes).map_err(bad)?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| bad(e.to_string()))?;
    let mut robots: BTreeMap<Role, RobotMessages> = BTreeMap::new();
    let (mut ignored, mut channels, mut ids) = (BTreeSet::new(), BTreeSet::new(), BTreeSet::new());
    for (index, message) in stream.enumerate() {
        let message = message.map_err(|e| bad(format!("{e} (after {index} messages)")))?;
        let topic = &message.channel.topic;
        let schema = message
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.as_str())
            .unwrap_or("");
        if ids.insert(message.channel.id) {
            channels.insert(channel_name(topic, schema));
        }
        let msg_err = |m: String| IngestError::Message {
            file: path.into(),
            topic: topic.clone(),
            index: index as u64,
            message: m,
        };
        let corc_role = robot_of(topic, schema, "corc_state", &["dyad_msgs/msg/CorcState"]);
        match (joint_states_role(topic, schema), corc_role) {
            (Some(role), _) => {
                let js = AnyJointState::decode(&message.data).map_err(|e| msg_err(e.to_string()))?;
                robots.entry(role).or_default().joints.push(js);
            }
            (None, Some(role)) => {
                let cs = CorcState::decode(&message.data).map_err(|e| msg_err(e.to_string()))?;
                robots.entry(role).or_default().corc.push(cs);
            }
            _ => {
                ignored.insert(topic.clone());
            }
        }
    }
    robots.retain(|_, m| !m.joints.is_empty());
    some_robot(path, robots.keys().copied().collect(), &channels)?;
    Ok(McapContents {
        sha256,
        robots,
        ignored_topics: ignored.into_iter().collect(),
    })
}

/// Which fields a robot's messages provide.
pub fn present_fields(m: &RobotMessages) -> Vec<bool> {
    let has_torque = m.joints.iter().all(|j| j.effort.len() == 4);
    FIELDS
        .iter()
        .map(|f| match f.corc {
            c if c.starts_with("JointTorques") => has_torque,
            "time" => true,
            c if c.starts_with("JointPositions") || c.starts_with("JointVelocities") => true,
            _ => !m.corc.is_empty(),
        })
        .collect()
}

/// Column of each joint in a JointState, from its names (or CORC order for 4 unnamed joints).
fn joint_order(
    file: &Path,
    topic: &str,
    index: usize,
    js: &AnyJointState,
) -> Result<[usize; 4], IngestError> {
    let err = |message: String| IngestError::Message {
        file: file.into(),
        topic: topic.into(),
        index: index as u64,
        message,
    };
    if js.position.len() < 4 || js.velocity.len() < 4 {
        return Err(err(format!(
            "{} positions and {} velocities; expected the 4 joints {}",
            js.position.len(),
            js.velocity.len(),
            JOINT_NAMES.join(" ")
        )));
    }
    if js.name.is_empty() && js.position.len() == 4 {
        return Ok([0, 1, 2, 3]);
    }
    let mut order = [0; 4];
    for (k, want) in JOINT_NAMES.iter().enumerate() {
        order[k] = js
            .name
            .iter()
            .position(|n| n == want)
            .ok_or_else(|| err(format!("joint `{want}` missing from names {:?}", js.name)))?;
    }
    Ok(order)
}

pub fn write_robot(
    path: &Path,
    role: Role,
    m: &RobotMessages,
    sink: &mut ParquetSink,
) -> Result<RowStats, IngestError> {
    let topic = format!("{}/joint_states", role.robot_namespace());
    let idx = |name: &str| field_index(name).expect("schema field");
    let (pos, vel, torque) = (
        idx("position_left_hip_rad"),
        idx("velocity_left_hip_rad_s"),
        idx("torque_left_hip_nm"),
    );
    let mut stats = RowStats::default();
    let mut row = vec![f64::NAN; FIELDS.len()];
    let mut p = 0usize;
    for (i, js) in m.joints.iter().enumerate() {
        let order = joint_order(path, &topic, i, js)?;
        let t = js.stamp_s();
        for k in 0..4 {
            row[pos + k] = js.position[order[k]];
            row[vel + k] = js.velocity[order[k]];
            row[torque + k] = js.effort.get(order[k]).copied().unwrap_or(f64::NAN);
            for (v, name) in [(row[pos + k], "position"), (row[vel + k], "velocity")] {
                if !v.is_finite() {
                    return Err(IngestError::Message {
                        file: path.into(),
                        topic: topic.clone(),
                        index: i as u64,
                        message: format!(
                            "{name} of {} is {v}; required values must be finite",
                            JOINT_NAMES[k]
                        ),
                    });
                }
            }
        }
        row[0] = t;
        while p < m.corc.len() && m.corc[p].stamp < js.stamp {
            p += 1;
        }
        match m.corc.get(p).filter(|c| c.stamp == js.stamp) {
            Some(c) => fill_corc(&mut row, c),
            None => row[torque + 4..].iter_mut().for_each(|v| *v = f64::NAN),
        }
        if stats.accept(path, i as u64 + 1, t)? {
            sink.push(&row)?;
        }
    }
    Ok(stats)
}

fn fill_corc(row: &mut [f64], c: &CorcState) {
    let set = |row: &mut [f64], name: &str, v: f64| row[field_index(name).expect("schema field")] = v;
    set(row, "stance_interpolation_factor", c.stance_interpolation_factor);
    set(row, "backpack_angle_rad", c.backpack_angle);
    set(
        row,
        "backpack_angular_velocity_rad_s",
        c.backpack_angular_velocity,
    );
    set(row, "green_button", c.green_button as f64);
    set(row, "partner_time_s", c.time_interaction_subscription);
    let groups: [(&str, &[f64]); 4] = [
        ("stiffness_left_hip_nm_per_rad", &c.dyadic_joint_stiffness),
        ("damping_left_hip_nms_per_rad", &c.dyadic_joint_damping),
        ("interaction_backpack_nm", &c.interaction_forces),
        ("desired_interaction_backpack_nm", &c.desired_interaction_forces),
    ];
    for (first, values) in groups {
        let start = field_index(first).expect("schema field");
        row[start..start + values.len()].copy_from_slice(values);
    }
    set(row, "foot_state_left", c.ankle_position_actual[0] as f64);
    set(row, "foot_state_right", c.ankle_position_actual[1] as f64);
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_formats::ros2::{self, JointState};

    /// An MCAP whose only channel carries joint states on a misspelt topic.
    fn misnamed(path: &Path) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .profile(ros2::PROFILE)
            .create(file)
            .unwrap();
        let schema = w
            .add_schema(
                ros2::JOINT_STATE_TYPE,
                ros2::SCHEMA_ENCODING,
                ros2::joint_state_schema().as_bytes(),
            )
            .unwrap();
        let channel = w
            .add_channel(
                schema,
                "/X2_SRA_A/joint_stbtes",
                ros2::MESSAGE_ENCODING,
                &BTreeMap::new(),
            )
            .unwrap();
        let data = JointState {
            stamp: ros2::stamp_from_micros(0),
            position: [0.0; 4],
            velocity: [0.0; 4],
            effort: [0.0; 4],
        }
        .encode();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&header, &data).unwrap();
        w.finish().unwrap();
    }

    #[test]
    fn a_file_without_joint_states_is_refused_listing_its_channels() {
        let dir = std::env::temp_dir().join(format!("dyad-ingest-channels-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("Dyad1_Session1_04-03-2024_09-05-19.mcap");
        misnamed(&path);
        let errors = [
            robots_in(&path).err().unwrap().to_string(),
            read_mcap(&path).err().unwrap().to_string(),
        ];
        std::fs::remove_dir_all(&dir).unwrap();
        for err in errors {
            assert!(
                err.ends_with("the file's channels: /X2_SRA_A/joint_stbtes (sensor_msgs/msg/JointState)"),
                "{err}"
            );
        }
    }
}
