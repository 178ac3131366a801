//! The paper's virtual spring–damper between the exoskeletons, from the patient's side:
//! `tau_p[j] = K[j] (q_t[m(j)] - q_p[j]) + B[j] (qdot_t[m(j)] - qdot_p[j])`, where `m(j)` is the
//! therapist joint mirrored onto patient joint `j` (the legs face each other).

use crate::guard::State8;

/// The paper's mirroring: patient joint 1 (left hip) couples to therapist joint 3 (right hip),
/// 2 to 4, 3 to 1, 4 to 2 (zero-based here).
pub const PAPER_MIRROR: [usize; 4] = [2, 3, 0, 1];

#[derive(Clone, Debug, PartialEq)]
pub struct SpringDamper {
    pub stiffness_nm_per_rad: [f64; 4],
    pub damping_nm_s_per_rad: [f64; 4],
    /// Therapist joint (0-based) coupled to each patient joint.
    pub mirror: [usize; 4],
}

impl SpringDamper {
    /// Torque on each patient joint (Nm) from the patient's state (positions then velocities,
    /// patient numbering) and the therapist's (therapist numbering).
    pub fn patient_torque_nm(&self, patient: &[f64; 8], therapist: &State8) -> [f64; 4] {
        std::array::from_fn(|j| {
            let m = self.mirror[j];
            self.stiffness_nm_per_rad[j] * (therapist[m] - patient[j])
                + self.damping_nm_s_per_rad[j] * (therapist[4 + m] - patient[4 + j])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn couples_mirrored_joints() {
        let law = SpringDamper {
            stiffness_nm_per_rad: [10.0, 20.0, 30.0, 40.0],
            damping_nm_s_per_rad: [1.0, 2.0, 3.0, 4.0],
            mirror: PAPER_MIRROR,
        };
        let patient = [0.1, -0.2, 0.3, -0.4, 1.0, 0.0, 0.0, 0.0];
        // Therapist right hip (joint 3) = 0.5 pulls the patient's left hip (joint 1).
        let therapist = [0.0, 0.0, 0.5, -0.2, 0.0, 0.0, 3.0, 0.0];
        let tau = law.patient_torque_nm(&patient, &therapist);
        let expected = [
            10.0 * (0.5 - 0.1) + 1.0 * (3.0 - 1.0),
            20.0 * (-0.2 + 0.2),
            30.0 * (0.0 - 0.3),
            40.0 * (0.0 + 0.4),
        ];
        for (a, b) in tau.iter().zip(expected) {
            assert!((a - b).abs() < 1e-12, "{tau:?} vs {expected:?}");
        }
    }
}
