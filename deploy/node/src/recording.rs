//! Recorded sessions to replay: a ROS 2 MCAP (the patient's joint states drive the node; the
//! therapist's, when recorded, are the truth the predictions are scored against) or a CORC
//! CSV of the patient's exoskeleton (no truth: two CORC files are on unsynchronised clocks).

use crate::decode::JointMap;
use crate::error::NodeError;
use crate::msg::{Header, JointState, Time};
use dyad_formats::ros2::JOINT_NAMES;
use std::path::{Path, PathBuf};

/// A therapist trajectory on the recording's clock, in the bundle's output feature order.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub time_s: Vec<f64>,
    pub states: Vec<[f64; 8]>,
}

impl Series {
    /// Linear interpolation at `t`; `None` outside the record or across a gap longer than
    /// `max_gap_s` (never invent the therapist's motion through a dropout).
    pub fn at(&self, t: f64, max_gap_s: f64) -> Option<[f64; 8]> {
        let i = self.time_s.partition_point(|&x| x <= t);
        if i == 0 {
            return None;
        }
        let (t0, s0) = (self.time_s[i - 1], &self.states[i - 1]);
        if t == t0 {
            return Some(*s0);
        }
        let (t1, s1) = (*self.time_s.get(i)?, &self.states[i]);
        if t1 - t0 > max_gap_s {
            return None;
        }
        let w = (t - t0) / (t1 - t0);
        Some(std::array::from_fn(|f| s0[f] + w * (s1[f] - s0[f])))
    }
}

/// One session ready to stream.
#[derive(Clone, Debug)]
pub struct Recording {
    pub path: PathBuf,
    /// The patient's messages with their time on the recording clock (s), in order.
    pub input: Vec<(f64, JointState)>,
    /// The recorded input payloads (MCAP only), re-logged unchanged.
    pub input_cdr: Option<Vec<Vec<u8>>>,
    pub truth: Option<Series>,
    /// Therapist messages that could not be used as truth.
    pub truth_skipped: usize,
    /// Why there is no truth, when there is none.
    pub no_truth_reason: Option<String>,
}

/// Reads a session; `joints` are the bundle's joint names (therapist truth is matched by name).
pub fn read(
    path: &Path,
    input_topic: &str,
    truth_topic: &str,
    joints: &[String; 4],
) -> Result<Recording, NodeError> {
    let joints = &JointMap::new(joints.clone());
    match path.extension().and_then(|e| e.to_str()) {
        Some("mcap") => read_mcap(path, input_topic, truth_topic, joints),
        Some("csv") => read_corc_csv(path),
        _ => Err(NodeError::Replay {
            path: path.into(),
            message: "expected a .mcap (ROS 2 recording) or a .csv (CORC log of the patient's exoskeleton)"
                .into(),
        }),
    }
}

fn read_mcap(
    path: &Path,
    input_topic: &str,
    truth_topic: &str,
    joints: &JointMap,
) -> Result<Recording, NodeError> {
    let bad = |message: String| NodeError::Replay {
        path: path.into(),
        message,
    };
    let bytes = std::fs::read(path).map_err(NodeError::io(path))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| bad(e.to_string()))?;
    let mut input = Vec::new();
    let mut input_cdr = Vec::new();
    let mut truth = Series::default();
    let mut truth_skipped = 0;
    let mut truth_seen = false;
    for (n, message) in stream.enumerate() {
        let message = message.map_err(|e| bad(format!("{e} (after {n} messages)")))?;
        let topic = message.channel.topic.as_str();
        if topic != input_topic && topic != truth_topic {
            continue;
        }
        if message.channel.message_encoding != "cdr" {
            return Err(bad(format!(
                "topic {topic} is encoded {:?}; replay reads ROS 2 CDR",
                message.channel.message_encoding
            )));
        }
        let t = message.log_time as f64 / 1e9;
        let decoded = JointState::decode_cdr(&message.data);
        if topic == input_topic {
            // Undecodable input stays in the stream as an empty message: the node counts it
            // as malformed exactly as it would live.
            input.push((t, decoded.unwrap_or_default()));
            input_cdr.push(message.data.to_vec());
        } else {
            truth_seen = true;
            match decoded
                .map_err(|e| e.to_string())
                .and_then(|m| joints.features(&m))
            {
                Ok(s) if truth.time_s.last().is_none_or(|&last| t > last) => {
                    truth.time_s.push(t);
                    truth.states.push(s);
                }
                _ => truth_skipped += 1,
            }
        }
    }
    if input.is_empty() {
        return Err(bad(format!("no messages on {input_topic} (pass --input-topic)")));
    }
    let no_truth_reason = (truth.time_s.is_empty()).then(|| {
        if truth_seen {
            format!("no usable therapist messages on {truth_topic}")
        } else {
            format!("no therapist messages on {truth_topic}")
        }
    });
    Ok(Recording {
        path: path.into(),
        input,
        input_cdr: Some(input_cdr),
        truth: (!truth.time_s.is_empty()).then_some(truth),
        truth_skipped,
        no_truth_reason,
    })
}

fn read_corc_csv(path: &Path) -> Result<Recording, NodeError> {
    let bad = |message: String| NodeError::Replay {
        path: path.into(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(NodeError::io(path))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
    let col = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            bad(format!(
                "no column `{name}` (a CORC CSV has time, JointPositions_1..4, JointVelocities_1..4)"
            ))
        })
    };
    let time = col("time")?;
    let pos: Vec<usize> = (1..=4)
        .map(|j| col(&format!("JointPositions_{j}")))
        .collect::<Result<_, _>>()?;
    let vel: Vec<usize> = (1..=4)
        .map(|j| col(&format!("JointVelocities_{j}")))
        .collect::<Result<_, _>>()?;
    let mut input = Vec::new();
    for (row, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |c: usize| -> Result<f64, NodeError> {
            cells
                .get(c)
                .and_then(|s| s.parse::<f64>().ok())
                .ok_or_else(|| bad(format!("row {} column {}: not a number", row + 2, header[c])))
        };
        let t = num(time)?;
        let msg = JointState {
            header: Header {
                stamp: Time::from_nanos((t * 1e9).round() as i64),
                frame_id: String::new(),
            },
            name: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            position: pos.iter().map(|&c| num(c)).collect::<Result<_, _>>()?,
            velocity: vel.iter().map(|&c| num(c)).collect::<Result<_, _>>()?,
            effort: Vec::new(),
        };
        input.push((t, msg));
    }
    if input.is_empty() {
        return Err(bad("no data rows".into()));
    }
    Ok(Recording {
        path: path.into(),
        input,
        input_cdr: None,
        truth: None,
        truth_skipped: 0,
        no_truth_reason: Some(
            "a CORC CSV holds one exoskeleton on its own clock; replay the session's MCAP for scores".into(),
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_inside_and_refuses_gaps_and_edges() {
        let s = Series {
            time_s: vec![0.0, 0.003, 0.006, 0.1],
            states: vec![[0.0; 8], [3.0; 8], [6.0; 8], [100.0; 8]],
        };
        assert_eq!(s.at(0.003, 0.0045), Some([3.0; 8]));
        let mid = s.at(0.0045, 0.0045).unwrap();
        assert!((mid[0] - 4.5).abs() < 1e-9);
        assert_eq!(s.at(-0.001, 0.0045), None);
        assert_eq!(s.at(0.05, 0.0045), None, "across a 94 ms gap");
        assert_eq!(s.at(0.2, 0.0045), None);
    }
}
