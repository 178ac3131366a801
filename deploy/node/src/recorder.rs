//! An MCAP log of a replay (ROS 2 profile, CDR messages, viewable in Foxglove): the inputs as
//! streamed, the published predictions, trajectories, torque, status and `/diagnostics`, and the
//! recorded therapist.
//! Written to a temporary name and renamed when complete, so a crash never leaves a
//! half-written file that looks finished.

use crate::error::NodeError;
use crate::msg::{self, DiagnosticArray, DiagnosticStatus, JointState};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub struct Recorder {
    path: PathBuf,
    tmp: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, u16>,
    joint_state_schema: u16,
    status_schema: u16,
    array_schema: u16,
    trajectory_schema: u16,
    sequence: u32,
}

impl Recorder {
    pub fn create(path: &Path) -> Result<Recorder, NodeError> {
        let tmp = path.with_extension("mcap.partial");
        let file = File::create(&tmp).map_err(NodeError::io(&tmp))?;
        let err = record_err(path);
        let mut writer = mcap::WriteOptions::new()
            .profile(dyad_formats::ros2::PROFILE)
            .library(concat!("dyad-node ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(err)?;
        let joint_state_schema = writer
            .add_schema(
                dyad_formats::ros2::JOINT_STATE_TYPE,
                dyad_formats::ros2::SCHEMA_ENCODING,
                dyad_formats::ros2::joint_state_schema().as_bytes(),
            )
            .map_err(record_err(path))?;
        let status_schema = writer
            .add_schema(
                "diagnostic_msgs/msg/DiagnosticStatus",
                dyad_formats::ros2::SCHEMA_ENCODING,
                msg::diagnostic_status_schema().as_bytes(),
            )
            .map_err(record_err(path))?;
        let array_schema = writer
            .add_schema(
                "diagnostic_msgs/msg/DiagnosticArray",
                dyad_formats::ros2::SCHEMA_ENCODING,
                msg::diagnostic_array_schema().as_bytes(),
            )
            .map_err(record_err(path))?;
        let trajectory_schema = writer
            .add_schema(
                "trajectory_msgs/msg/JointTrajectory",
                dyad_formats::ros2::SCHEMA_ENCODING,
                msg::joint_trajectory_schema().as_bytes(),
            )
            .map_err(record_err(path))?;
        Ok(Recorder {
            path: path.into(),
            tmp,
            writer,
            channels: BTreeMap::new(),
            joint_state_schema,
            status_schema,
            array_schema,
            trajectory_schema,
            sequence: 0,
        })
    }

    fn channel(&mut self, topic: &str, schema: u16) -> Result<u16, NodeError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let id = self
            .writer
            .add_channel(
                schema,
                topic,
                dyad_formats::ros2::MESSAGE_ENCODING,
                &BTreeMap::new(),
            )
            .map_err(record_err(&self.path))?;
        self.channels.insert(topic.into(), id);
        Ok(id)
    }

    pub fn raw(&mut self, topic: &str, log_time_ns: u64, cdr: &[u8]) -> Result<(), NodeError> {
        let channel_id = self.channel(topic, self.joint_state_schema)?;
        self.write(channel_id, log_time_ns, cdr)
    }

    pub fn joint_state(&mut self, topic: &str, log_time_ns: u64, m: &JointState) -> Result<(), NodeError> {
        self.raw(topic, log_time_ns, &m.encode_cdr())
    }

    pub fn status(&mut self, topic: &str, log_time_ns: u64, s: &DiagnosticStatus) -> Result<(), NodeError> {
        let channel_id = self.channel(topic, self.status_schema)?;
        self.write(channel_id, log_time_ns, &s.encode_cdr())
    }

    pub fn diagnostics(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        a: &DiagnosticArray,
    ) -> Result<(), NodeError> {
        let channel_id = self.channel(topic, self.array_schema)?;
        self.write(channel_id, log_time_ns, &a.encode_cdr())
    }

    /// A `trajectory_msgs/msg/JointTrajectory` already encoded (as published).
    pub fn trajectory(&mut self, topic: &str, log_time_ns: u64, cdr: &[u8]) -> Result<(), NodeError> {
        let channel_id = self.channel(topic, self.trajectory_schema)?;
        self.write(channel_id, log_time_ns, cdr)
    }

    fn write(&mut self, channel_id: u16, log_time_ns: u64, data: &[u8]) -> Result<(), NodeError> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(record_err(&self.path))
    }

    pub fn finish(mut self) -> Result<PathBuf, NodeError> {
        self.writer.finish().map_err(record_err(&self.path))?;
        let file = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| NodeError::io(&self.tmp)(e.into_error()))?;
        file.sync_all().map_err(NodeError::io(&self.tmp))?;
        std::fs::rename(&self.tmp, &self.path).map_err(NodeError::io(&self.path))?;
        Ok(self.path)
    }
}

fn record_err(path: &Path) -> impl FnOnce(mcap::McapError) -> NodeError + '_ {
    move |e| NodeError::Record {
        path: path.into(),
        message: e.to_string(),
    }
}
