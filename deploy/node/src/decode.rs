//! From an incoming `JointState` to the 8 model features in the bundle's joint order.
//! Joints are found by name; exactly four unnamed joints are taken in CORC order (as the
//! ingest stage reads recordings). Non-finite values are not a decoding error: the safety
//! guard handles them.

use crate::msg::JointState;

/// Positions of the 4 joints (rad) then their velocities (rad/s), in the bundle's joint order.
pub type Features64 = [f64; 8];

#[derive(Clone, Debug)]
pub struct JointMap {
    joints: [String; 4],
}

impl JointMap {
    pub fn new(joints: [String; 4]) -> JointMap {
        JointMap { joints }
    }

    /// The features, or why the message cannot be used.
    pub fn features(&self, msg: &JointState) -> Result<Features64, String> {
        let columns: [usize; 4] = if msg.name.is_empty() {
            if msg.position.len() != 4 {
                return Err(format!(
                    "no joint names and {} positions (unnamed joints are read only as exactly 4 in order {:?})",
                    msg.position.len(),
                    self.joints
                ));
            }
            [0, 1, 2, 3]
        } else {
            let mut cols = [0; 4];
            for (c, joint) in cols.iter_mut().zip(&self.joints) {
                let mut found = msg.name.iter().enumerate().filter(|(_, n)| *n == joint);
                *c = found
                    .next()
                    .ok_or_else(|| format!("joint `{joint}` missing (names {:?})", msg.name))?
                    .0;
                if found.next().is_some() {
                    return Err(format!("joint `{joint}` named twice"));
                }
            }
            cols
        };
        let need = columns.iter().max().map_or(0, |m| m + 1);
        for (field, len) in [("position", msg.position.len()), ("velocity", msg.velocity.len())] {
            if len < need || (!msg.name.is_empty() && len != msg.name.len()) {
                return Err(format!(
                    "{field} has {len} values for {} names",
                    msg.name.len().max(4)
                ));
            }
        }
        let mut out = [0.0; 8];
        for (j, &c) in columns.iter().enumerate() {
            out[j] = msg.position[c];
            out[4 + j] = msg.velocity[c];
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_formats::ros2::JOINT_NAMES;

    fn map() -> JointMap {
        JointMap::new(JOINT_NAMES.map(String::from))
    }

    fn msg(names: &[&str], pos: &[f64], vel: &[f64]) -> JointState {
        JointState {
            name: names.iter().map(|s| s.to_string()).collect(),
            position: pos.to_vec(),
            velocity: vel.to_vec(),
            ..JointState::default()
        }
    }

    #[test]
    fn joints_are_found_by_name_in_any_order() {
        let m = msg(
            &["right_knee", "ankle", "left_hip", "right_hip", "left_knee"],
            &[4.0, 9.0, 1.0, 3.0, 2.0],
            &[40.0, 90.0, 10.0, 30.0, 20.0],
        );
        assert_eq!(
            map().features(&m).unwrap(),
            [1.0, 2.0, 3.0, 4.0, 10.0, 20.0, 30.0, 40.0]
        );
    }

    #[test]
    fn four_unnamed_joints_are_in_order() {
        let m = msg(&[], &[1.0, 2.0, 3.0, 4.0], &[5.0, 6.0, 7.0, 8.0]);
        assert_eq!(
            map().features(&m).unwrap(),
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
        );
    }

    #[test]
    fn unusable_messages_say_why() {
        let names = ["left_hip", "left_knee", "right_hip", "right_knee"];
        let cases = [
            (msg(&names[..3], &[0.0; 3], &[0.0; 3]), "right_knee` missing"),
            (msg(&names, &[0.0; 4], &[]), "velocity has 0 values"),
            (msg(&names, &[0.0; 3], &[0.0; 4]), "position has 3 values"),
            (msg(&[], &[0.0; 5], &[0.0; 5]), "no joint names and 5 positions"),
            (
                msg(
                    &["left_hip", "left_hip", "left_knee", "right_hip", "right_knee"],
                    &[0.0; 5],
                    &[0.0; 5],
                ),
                "named twice",
            ),
        ];
        for (m, want) in cases {
            let err = map().features(&m).unwrap_err();
            assert!(err.contains(want), "{err} should contain {want}");
        }
        // NaN is the guard's business, not a decoding error.
        assert!(map().features(&msg(&names, &[f64::NAN; 4], &[0.0; 4])).is_ok());
    }
}
