//! The typed stream schema every ingested exoskeleton log gets, whatever its source format.

/// Physical storage of a column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    F64,
    /// Small codes (greenButton 0/1, foot-plate state 0..3).
    U8,
}

/// One output column: its Parquet name (unit in the name), the CORC CSV header it comes from,
/// its unit, and whether a log without it is rejected.
#[derive(Clone, Copy, Debug)]
pub struct Field {
    pub name: &'static str,
    pub corc: &'static str,
    pub unit: &'static str,
    pub kind: Kind,
    pub required: bool,
}

const fn f(name: &'static str, corc: &'static str, unit: &'static str, required: bool) -> Field {
    Field {
        name,
        corc,
        unit,
        kind: Kind::F64,
        required,
    }
}

const fn code(name: &'static str, corc: &'static str) -> Field {
    Field {
        name,
        corc,
        unit: "1",
        kind: Kind::U8,
        required: false,
    }
}

/// Output columns in order. Joint order is CORC's: 1 left hip, 2 left knee, 3 right hip, 4 right knee.
pub const FIELDS: &[Field] = &[
    f("time_s", "time", "s", true),
    f("position_left_hip_rad", "JointPositions_1", "rad", true),
    f("position_left_knee_rad", "JointPositions_2", "rad", true),
    f("position_right_hip_rad", "JointPositions_3", "rad", true),
    f("position_right_knee_rad", "JointPositions_4", "rad", true),
    f("velocity_left_hip_rad_s", "JointVelocities_1", "rad/s", true),
    f("velocity_left_knee_rad_s", "JointVelocities_2", "rad/s", true),
    f("velocity_right_hip_rad_s", "JointVelocities_3", "rad/s", true),
    f("velocity_right_knee_rad_s", "JointVelocities_4", "rad/s", true),
    f("torque_left_hip_nm", "JointTorques_1", "Nm", false),
    f("torque_left_knee_nm", "JointTorques_2", "Nm", false),
    f("torque_right_hip_nm", "JointTorques_3", "Nm", false),
    f("torque_right_knee_nm", "JointTorques_4", "Nm", false),
    f(
        "stance_interpolation_factor",
        "StanceInterpolationFactor",
        "1",
        false,
    ),
    f("backpack_angle_rad", "BackPackAngle", "rad", false),
    f(
        "backpack_angular_velocity_rad_s",
        "BackPackAngularVelocity",
        "rad/s",
        false,
    ),
    code("green_button", "greenButton"),
    f(
        "partner_time_s",
        "TimeInteractionSubscription",
        "s (partner clock)",
        false,
    ),
    f(
        "stiffness_left_hip_nm_per_rad",
        "DyadicJointStiffness_1",
        "Nm/rad",
        false,
    ),
    f(
        "stiffness_left_knee_nm_per_rad",
        "DyadicJointStiffness_2",
        "Nm/rad",
        false,
    ),
    f(
        "stiffness_right_hip_nm_per_rad",
        "DyadicJointStiffness_3",
        "Nm/rad",
        false,
    ),
    f(
        "stiffness_right_knee_nm_per_rad",
        "DyadicJointStiffness_4",
        "Nm/rad",
        false,
    ),
    f(
        "damping_left_hip_nms_per_rad",
        "DyadicJointDamping_1",
        "Nm*s/rad",
        false,
    ),
    f(
        "damping_left_knee_nms_per_rad",
        "DyadicJointDamping_2",
        "Nm*s/rad",
        false,
    ),
    f(
        "damping_right_hip_nms_per_rad",
        "DyadicJointDamping_3",
        "Nm*s/rad",
        false,
    ),
    f(
        "damping_right_knee_nms_per_rad",
        "DyadicJointDamping_4",
        "Nm*s/rad",
        false,
    ),
    f("interaction_backpack_nm", "InteractionForces_1", "Nm", false),
    f("interaction_left_hip_nm", "InteractionForces_2", "Nm", false),
    f("interaction_left_knee_nm", "InteractionForces_3", "Nm", false),
    f("interaction_right_hip_nm", "InteractionForces_4", "Nm", false),
    f("interaction_right_knee_nm", "InteractionForces_5", "Nm", false),
    f(
        "desired_interaction_backpack_nm",
        "DesiredInteractionForces_1",
        "Nm",
        false,
    ),
    f(
        "desired_interaction_left_hip_nm",
        "DesiredInteractionForces_2",
        "Nm",
        false,
    ),
    f(
        "desired_interaction_left_knee_nm",
        "DesiredInteractionForces_3",
        "Nm",
        false,
    ),
    f(
        "desired_interaction_right_hip_nm",
        "DesiredInteractionForces_4",
        "Nm",
        false,
    ),
    f(
        "desired_interaction_right_knee_nm",
        "DesiredInteractionForces_5",
        "Nm",
        false,
    ),
    code("foot_state_left", "AnklePositionActual_1"),
    code("foot_state_right", "AnklePositionActual_2"),
];

pub const TIME: usize = 0;

pub fn field_index(name: &str) -> Option<usize> {
    FIELDS.iter().position(|f| f.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_simulator_column_has_a_field() {
        for c in dyad_formats::COLUMNS {
            assert!(FIELDS.iter().any(|f| f.corc == c.name), "{} has no field", c.name);
        }
        assert_eq!(FIELDS.len(), dyad_formats::COLUMNS.len());
    }
}
