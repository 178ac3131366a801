//! The closed-loop table (issue 22): per patient and controller, what the trial did to the
//! patient's gait against the human therapist's trial of the same session, the interaction
//! torque, stability and the node's guard events; then per controller the mean over patients.
//! Built from the closedloop stage's metric rows (`closedloop_*`, labelled `patient`,
//! `controller`, and `joint`, `leg` or `event`).

use serde::Serialize;
use std::collections::BTreeMap;

/// The metric keys the table reads.
pub const CLOSED_LOOP_KEYS: [&str; 10] = [
    "closedloop_gait_rmse_deg",
    "closedloop_torque_rms_nm",
    "closedloop_torque_peak_nm",
    "closedloop_peak_knee_flexion_deg",
    "closedloop_hip_rom_deg",
    "closedloop_step_symmetry",
    "closedloop_bounded",
    "closedloop_settling_s",
    "closedloop_events",
    "closedloop_noise_floor_deg",
];

/// Controllers in the order the table lists them.
const ORDER: [&str; 5] = ["human", "oracle", "st_known", "st_novel", "transparent"];

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClosedLoopRow {
    pub patient: String,
    pub controller: String,
    /// Against the human trial, deg: hip (mean of both), knee (mean of both), all four.
    pub gait_hip_deg: f64,
    pub gait_knee_deg: f64,
    pub gait_deg: f64,
    /// Left, right.
    pub peak_knee_flexion_deg: [f64; 2],
    pub hip_rom_deg: [f64; 2],
    pub step_symmetry: f64,
    /// Mean over joints of the RMS, and the largest peak, N·m.
    pub torque_rms_nm: f64,
    pub torque_peak_nm: f64,
    pub bounded: bool,
    pub settling_s: f64,
    pub events: BTreeMap<String, f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClosedLoopTable {
    pub noise_floor_deg: Option<f64>,
    /// Per patient then controller.
    pub rows: Vec<ClosedLoopRow>,
    /// Per controller, the mean over patients (`patient` = "mean"; bounded: every trial).
    pub summary: Vec<ClosedLoopRow>,
}

type PatientKey = (u64, String);
/// A row being read, with its per-joint gait and torque.
type Partial = (ClosedLoopRow, [f64; 4], [f64; 4]);
type ControllerKey = (usize, String);

fn order(controller: &str) -> ControllerKey {
    (
        ORDER.iter().position(|c| *c == controller).unwrap_or(ORDER.len()),
        controller.into(),
    )
}

fn patient_order(p: &str) -> PatientKey {
    (
        p.strip_prefix("PT")
            .and_then(|n| n.parse().ok())
            .unwrap_or(u64::MAX),
        p.into(),
    )
}

/// The table from `(key, value, labels JSON)` rows; `None` without closed-loop metrics.
pub fn closed_loop_table<'a>(
    metrics: impl IntoIterator<Item = (&'a str, f64, &'a str)>,
) -> Option<ClosedLoopTable> {
    let mut floor = None;
    // (patient, controller) in table order → the row, and its per-joint gait and torque.
    let mut by: BTreeMap<(PatientKey, ControllerKey), Partial> = BTreeMap::new();
    for (key, value, labels) in metrics {
        if !CLOSED_LOOP_KEYS.contains(&key) {
            continue;
        }
        let l: BTreeMap<String, String> = serde_json::from_str(labels).unwrap_or_default();
        let label = |k: &str| l.get(k).cloned().unwrap_or_default();
        if key == "closedloop_noise_floor_deg" {
            floor = Some(value);
            continue;
        }
        let (patient, controller) = (label("patient"), label("controller"));
        let (row, gait, torque) = &mut by
            .entry((patient_order(&patient), order(&controller)))
            .or_insert_with(|| {
                let row = ClosedLoopRow {
                    patient: patient.clone(),
                    controller: controller.clone(),
                    bounded: true,
                    ..Default::default()
                };
                (row, [f64::NAN; 4], [f64::NAN; 4])
            });
        let joint = l
            .get("joint")
            .and_then(|j| j.parse::<usize>().ok())
            .filter(|j| (1..=4).contains(j));
        let leg = (label("leg") == "right") as usize;
        match (key, joint) {
            ("closedloop_gait_rmse_deg", Some(j)) => gait[j - 1] = value,
            ("closedloop_torque_rms_nm", Some(j)) => torque[j - 1] = value,
            ("closedloop_torque_peak_nm", Some(_)) => row.torque_peak_nm = row.torque_peak_nm.max(value),
            ("closedloop_peak_knee_flexion_deg", None) => row.peak_knee_flexion_deg[leg] = value,
            ("closedloop_hip_rom_deg", None) => row.hip_rom_deg[leg] = value,
            ("closedloop_step_symmetry", None) => row.step_symmetry = value,
            ("closedloop_bounded", None) => row.bounded = value > 0.5,
            ("closedloop_settling_s", None) => row.settling_s = value,
            ("closedloop_events", None) => {
                row.events.insert(label("event"), value);
            }
            _ => {}
        }
    }
    if by.is_empty() {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let rows: Vec<ClosedLoopRow> = by
        .into_values()
        .map(|(mut row, gait, torque)| {
            // CORC order: left hip, left knee, right hip, right knee.
            row.gait_hip_deg = mean(&[gait[0], gait[2]]);
            row.gait_knee_deg = mean(&[gait[1], gait[3]]);
            row.gait_deg = mean(&gait);
            row.torque_rms_nm = mean(&torque);
            row
        })
        .collect();
    let mut per: BTreeMap<(usize, String), Vec<&ClosedLoopRow>> = BTreeMap::new();
    for r in &rows {
        per.entry(order(&r.controller)).or_default().push(r);
    }
    let summary = per
        .into_values()
        .map(|rs| {
            let m = |f: &dyn Fn(&ClosedLoopRow) -> f64| mean(&rs.iter().map(|r| f(r)).collect::<Vec<_>>());
            let mut events: BTreeMap<String, f64> = BTreeMap::new();
            for r in &rs {
                for (k, v) in &r.events {
                    *events.entry(k.clone()).or_default() += v;
                }
            }
            ClosedLoopRow {
                patient: "mean".into(),
                controller: rs[0].controller.clone(),
                gait_hip_deg: m(&|r| r.gait_hip_deg),
                gait_knee_deg: m(&|r| r.gait_knee_deg),
                gait_deg: m(&|r| r.gait_deg),
                peak_knee_flexion_deg: [
                    m(&|r| r.peak_knee_flexion_deg[0]),
                    m(&|r| r.peak_knee_flexion_deg[1]),
                ],
                hip_rom_deg: [m(&|r| r.hip_rom_deg[0]), m(&|r| r.hip_rom_deg[1])],
                step_symmetry: m(&|r| r.step_symmetry),
                torque_rms_nm: m(&|r| r.torque_rms_nm),
                torque_peak_nm: rs.iter().map(|r| r.torque_peak_nm).fold(0.0, f64::max),
                bounded: rs.iter().all(|r| r.bounded),
                settling_s: m(&|r| r.settling_s),
                events,
            }
        })
        .collect();
    Some(ClosedLoopTable {
        noise_floor_deg: floor,
        rows,
        summary,
    })
}

/// Guard events worth a column: what moved or replaced the model's output.
const EVENTS: [&str; 5] = [
    "held",
    "clamped_limit",
    "clamped_step",
    "stale_events",
    "fault_events",
];

impl ClosedLoopTable {
    fn line(&self, r: &ClosedLoopRow) -> String {
        let ratio = self
            .noise_floor_deg
            .filter(|f| *f > 0.0)
            .map_or(String::new(), |f| format!("{:.2}×", r.gait_deg / f));
        let events = if r.events.is_empty() {
            "–".to_string()
        } else {
            EVENTS
                .iter()
                .map(|e| format!("{:.0}", r.events.get(*e).copied().unwrap_or(0.0)))
                .collect::<Vec<_>>()
                .join(" / ")
        };
        format!(
            "| {} | {} | {:.2} | {} | {:.2} | {:.2} | {:.1} / {:.1} | {:.1} / {:.1} | {:.3} | {:.2} | {:.1} | {} | {:.1} | {} |\n",
            r.patient,
            r.controller,
            r.gait_deg,
            ratio,
            r.gait_hip_deg,
            r.gait_knee_deg,
            r.peak_knee_flexion_deg[0],
            r.peak_knee_flexion_deg[1],
            r.hip_rom_deg[0],
            r.hip_rom_deg[1],
            r.step_symmetry,
            r.torque_rms_nm,
            r.torque_peak_nm,
            if r.bounded { "yes" } else { "**no**" },
            r.settling_s,
            events
        )
    }

    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "Closed-loop trials (each patient's new session; gait against the human therapist's trial of it):\n\n\
             | patient | controller | gait rMSE (deg) | × floor | hip | knee | peak knee flexion L / R (deg) | hip ROM L / R (deg) | step symmetry | torque RMS (N·m) | torque peak (N·m) | bounded | settling (s) | held / clamped limit / clamped step / stale / faults |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in self.summary.iter().chain(&self.rows) {
            s += &self.line(r);
        }
        if let Some(f) = self.noise_floor_deg {
            s += &format!("\nnoise floor of the simulated therapist: {f:.2} deg (its motor noise, mean of the joints)\n");
        }
        s
    }

    pub fn csv(&self) -> String {
        let mut s = String::from(
            "patient,controller,gait_rmse_deg,gait_hip_deg,gait_knee_deg,peak_knee_flexion_left_deg,peak_knee_flexion_right_deg,hip_rom_left_deg,hip_rom_right_deg,step_symmetry,torque_rms_nm,torque_peak_nm,bounded,settling_s\n",
        );
        for r in self.summary.iter().chain(&self.rows) {
            s += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.patient,
                r.controller,
                r.gait_deg,
                r.gait_hip_deg,
                r.gait_knee_deg,
                r.peak_knee_flexion_deg[0],
                r.peak_knee_flexion_deg[1],
                r.hip_rom_deg[0],
                r.hip_rom_deg[1],
                r.step_symmetry,
                r.torque_rms_nm,
                r.torque_peak_nm,
                r.bounded,
                r.settling_s
            );
        }
        s
    }

    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).expect("the table serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_per_patient_and_controller_and_a_mean_per_controller() {
        let mut m: Vec<(&str, f64, String)> = vec![("closedloop_noise_floor_deg", 1.2, "{}".into())];
        for (p, c, g) in [
            ("PT2", "transparent", 3.0),
            ("PT1", "oracle", 0.01),
            ("PT1", "transparent", 1.0),
            ("PT2", "oracle", 0.03),
        ] {
            for j in 1..=4 {
                m.push((
                    "closedloop_gait_rmse_deg",
                    g,
                    format!(r#"{{"patient":"{p}","controller":"{c}","joint":"{j}"}}"#),
                ));
                m.push((
                    "closedloop_torque_rms_nm",
                    2.0,
                    format!(r#"{{"patient":"{p}","controller":"{c}","joint":"{j}"}}"#),
                ));
            }
            m.push((
                "closedloop_bounded",
                1.0,
                format!(r#"{{"patient":"{p}","controller":"{c}"}}"#),
            ));
        }
        m.push((
            "closedloop_bounded",
            0.0,
            r#"{"patient":"PT2","controller":"transparent"}"#.into(),
        ));
        let t = closed_loop_table(m.iter().map(|(k, v, l)| (*k, *v, l.as_str()))).unwrap();
        let order: Vec<(&str, &str)> = t
            .rows
            .iter()
            .map(|r| (r.patient.as_str(), r.controller.as_str()))
            .collect();
        assert_eq!(
            order,
            [
                ("PT1", "oracle"),
                ("PT1", "transparent"),
                ("PT2", "oracle"),
                ("PT2", "transparent")
            ]
        );
        assert_eq!(t.summary.len(), 2);
        assert!((t.summary[1].gait_deg - 2.0).abs() < 1e-12 && !t.summary[1].bounded);
        let md = t.markdown();
        assert!(
            md.contains("| mean | transparent | 2.00 | 1.67× |") && md.contains("**no**"),
            "{md}"
        );
        assert_eq!(t.csv().lines().count(), 1 + 2 + 4);
        assert!(closed_loop_table([("st_rmse", 1.0, "{}")]).is_none());
    }
}
