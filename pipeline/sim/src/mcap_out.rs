//! ROS 2 MCAP writer: one file per session with both exoskeletons (topics and message types
//! in [`dyad_formats::ros2`]). Values are quantised exactly as the CSV prints them, so the
//! decoded messages equal the parsed CSV rows.

use crate::error::SimError;
use crate::record::{
    Row, C_ANKLE, C_BACKPACK, C_BACKPACK_VEL, C_DAMP, C_DESIRED, C_FORCE, C_GREEN, C_POS, C_SIF, C_STIFF,
    C_TIME, C_TIS, C_TORQUE, C_VEL,
};
use dyad_formats::fixed::quantize;
use dyad_formats::ros2::{self, CorcState, JointState};
use dyad_formats::{Role, COLUMNS};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

pub struct McapSession<'a> {
    pub dyad: u32,
    pub session: u32,
    /// Wall-clock seconds since 1970 of true time 0 (used for MCAP log times).
    pub wall_origin_s: i64,
    pub patient: &'a [(f64, Row)],
    pub therapist: &'a [(f64, Row)],
}

fn q(row: &Row, c: usize) -> f64 {
    quantize(row[c], COLUMNS[c].decimals)
}

fn arr<const N: usize>(row: &Row, first: usize) -> [f64; N] {
    std::array::from_fn(|i| q(row, first + i))
}

pub fn write_mcap(path: &Path, s: &McapSession) -> Result<u64, SimError> {
    let err = |e: mcap::McapError| SimError::Mcap {
        path: path.into(),
        message: e.to_string(),
    };
    let file = File::create(path).map_err(SimError::io(path))?;
    let mut w = mcap::WriteOptions::new()
        .profile(ros2::PROFILE)
        .library(concat!("dyad-sim ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(3)
        // Single-threaded compression keeps the bytes identical on every machine.
        .compression_threads(0)
        .create(BufWriter::with_capacity(1 << 20, file))
        .map_err(err)?;
    let js = w
        .add_schema(
            ros2::JOINT_STATE_TYPE,
            ros2::SCHEMA_ENCODING,
            ros2::joint_state_schema().as_bytes(),
        )
        .map_err(err)?;
    let cs = w
        .add_schema(
            ros2::CORC_STATE_TYPE,
            ros2::SCHEMA_ENCODING,
            ros2::corc_state_schema().as_bytes(),
        )
        .map_err(err)?;
    let mut channels = [[0u16; 2]; 2];
    for (r, role) in Role::ALL.iter().enumerate() {
        let ns = role.robot_namespace();
        let meta = BTreeMap::from([("role".to_string(), role.as_str().to_string())]);
        channels[r][0] = w
            .add_channel(js, &ros2::joint_states_topic(&ns), ros2::MESSAGE_ENCODING, &meta)
            .map_err(err)?;
        channels[r][1] = w
            .add_channel(cs, &ros2::corc_state_topic(&ns), ros2::MESSAGE_ENCODING, &meta)
            .map_err(err)?;
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "dyad".into(),
        metadata: BTreeMap::from([
            ("dyad".to_string(), s.dyad.to_string()),
            ("session".to_string(), s.session.to_string()),
            ("generator".to_string(), "dyad-sim".to_string()),
        ]),
    })
    .map_err(err)?;

    let (mut i, mut j) = (0usize, 0usize);
    let mut seq = [0u32; 2];
    while i < s.patient.len() || j < s.therapist.len() {
        let take_patient =
            j >= s.therapist.len() || (i < s.patient.len() && s.patient[i].0 <= s.therapist[j].0);
        let (r, (tau, row)) = if take_patient {
            i += 1;
            (0, &s.patient[i - 1])
        } else {
            j += 1;
            (1, &s.therapist[j - 1])
        };
        let micros = (q(row, C_TIME) * 1e6).round() as i64;
        let stamp = ros2::stamp_from_micros(micros);
        let log_time = s.wall_origin_s as u64 * 1_000_000_000 + (tau * 1e9).round() as u64;
        let publish_time = (micros.max(0) as u64) * 1000;
        let joint = JointState {
            stamp,
            position: arr(row, C_POS),
            velocity: arr(row, C_VEL),
            effort: arr(row, C_TORQUE),
        };
        let corc = CorcState {
            stamp,
            stance_interpolation_factor: q(row, C_SIF),
            backpack_angle: q(row, C_BACKPACK),
            backpack_angular_velocity: q(row, C_BACKPACK_VEL),
            green_button: q(row, C_GREEN) as u8,
            time_interaction_subscription: q(row, C_TIS),
            dyadic_joint_stiffness: arr(row, C_STIFF),
            dyadic_joint_damping: arr(row, C_DAMP),
            interaction_forces: arr(row, C_FORCE),
            desired_interaction_forces: arr(row, C_DESIRED),
            ankle_position_actual: [q(row, C_ANKLE) as u8, q(row, C_ANKLE + 1) as u8],
        };
        for (c, data) in [(0, joint.encode()), (1, corc.encode())] {
            let header = mcap::records::MessageHeader {
                channel_id: channels[r][c],
                sequence: seq[r],
                log_time,
                publish_time,
            };
            w.write_to_known_channel(&header, &data).map_err(err)?;
        }
        seq[r] += 1;
    }
    w.finish().map_err(err)?;
    let file = w.into_inner().into_inner().map_err(|e| SimError::Io {
        path: path.into(),
        source: e.into_error(),
    })?;
    file.sync_all().map_err(SimError::io(path))?;
    let bytes = std::fs::metadata(path).map_err(SimError::io(path))?.len();
    Ok(bytes)
}
