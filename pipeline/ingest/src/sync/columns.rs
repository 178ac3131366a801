//! The synced table: the patient's and the mirrored therapist's signals side by side on the kept
//! grid rows, and the unit of every column.

use super::clock::ClockMap;
use super::grid::Grid;
use super::resample::{hold, linear, Bracket};
use super::stream::Stream;
use super::{JOINTS, MIRROR};
use polars::prelude::*;
use std::collections::BTreeMap;

/// One exoskeleton's stream and where each grid row falls among its samples.
#[derive(Clone, Copy)]
pub struct Side<'a> {
    pub stream: &'a Stream,
    pub at: &'a [Bracket],
}

pub struct Table {
    pub columns: Vec<Column>,
    pub units: BTreeMap<String, &'static str>,
}

type Resample = fn(&[f64], &[Bracket]) -> Vec<f64>;

/// Per joint, in column order: the stream column, the table column after `patient_` or
/// `therapist_` (`{j}` is the joint), the unit, and the resampling. Stiffness is held, not
/// interpolated: it is set in blocks, and a value between two blocks was never applied.
const PER_JOINT: [(&str, &str, &str, Resample); 3] = [
    ("position_{j}_rad", "{j}_rad", "rad", linear),
    ("velocity_{j}_rad_s", "{j}_rad_s", "rad/s", linear),
    (
        "stiffness_{j}_nm_per_rad",
        "stiffness_{j}_nm_per_rad",
        "Nm/rad",
        hold,
    ),
];

/// Per side, after the foot states: the stream column (also the table column after the side's
/// name) and its unit.
const PER_SIDE: [(&str, &str); 2] = [
    ("stance_interpolation_factor", "1"),
    ("backpack_angle_rad", "rad"),
];

const FOOT_STATE_UNIT: &str = "0 swing, 1 heel, 2 flat, 3 toe";

/// Collects the columns on the kept rows, each with its unit.
struct Builder<'a> {
    keep: &'a [usize],
    table: Table,
}

impl Builder<'_> {
    fn signal(&mut self, name: String, unit: &'static str, v: &[f64]) {
        let kept: Vec<f64> = self.keep.iter().map(|&i| v[i]).collect();
        self.table.columns.push(Column::new(name.as_str().into(), kept));
        self.table.units.insert(name, unit);
    }

    /// Codes are stored as UInt8 like in the ingested streams; a row in no code (NaN) reads 0.
    fn code(&mut self, name: String, unit: &'static str, v: &[f64]) {
        let kept: Vec<u8> = self.keep.iter().map(|&i| v[i] as u8).collect();
        self.table.columns.push(Column::new(name.as_str().into(), kept));
        self.table.units.insert(name, unit);
    }
}

/// The table on the rows `keep`. Each patient joint sits next to the therapist's mirrored one
/// (patient left hip with therapist right hip), the pairing the model learns.
pub fn table(
    patient: Side,
    therapist: Side,
    grid: &Grid,
    map: &ClockMap,
    episode_of: &[u32],
    keep: &[usize],
) -> Table {
    let mut b = Builder {
        keep,
        table: Table {
            columns: Vec::new(),
            units: BTreeMap::new(),
        },
    };
    b.signal("time_s".into(), "s (patient clock)", &grid.times);
    let therapist_time: Vec<f64> = grid.times.iter().map(|&x| map.to_b(x)).collect();
    b.signal("therapist_time_s".into(), "s (therapist clock)", &therapist_time);
    b.table.columns.push(Column::new(
        "episode".into(),
        keep.iter().map(|&i| episode_of[i]).collect::<Vec<u32>>(),
    ));
    b.table
        .units
        .insert("episode".into(), "greenButton episode, from 1");
    for (source, column, unit, resample) in PER_JOINT {
        for j in 0..4 {
            for (who, side, joint) in [
                ("patient", patient, JOINTS[j]),
                ("therapist", therapist, JOINTS[MIRROR[j]]),
            ] {
                let v = resample(side.stream.col(&source.replace("{j}", joint)), side.at);
                b.signal(format!("{who}_{}", column.replace("{j}", joint)), unit, &v);
            }
        }
    }
    for (who, side) in [("patient", patient), ("therapist", therapist)] {
        for foot in ["left", "right"] {
            let v = hold(side.stream.col(&format!("foot_state_{foot}")), side.at);
            b.code(format!("{who}_foot_state_{foot}"), FOOT_STATE_UNIT, &v);
        }
        for (source, unit) in PER_SIDE {
            b.signal(
                format!("{who}_{source}"),
                unit,
                &linear(side.stream.col(source), side.at),
            );
        }
    }
    b.table
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(t: &Table, name: &str) -> Vec<f64> {
        let c = t.columns.iter().find(|c| c.name().as_str() == name).expect(name);
        c.cast(&DataType::Float64)
            .unwrap()
            .f64()
            .unwrap()
            .into_no_null_iter()
            .collect()
    }

    #[test]
    fn mirrored_joints_side_by_side_on_the_kept_rows() {
        let p = Stream::with(
            &[0.0, 1.0, 2.0],
            &[
                ("position_left_hip_rad", vec![0.0, 1.0, 2.0]),
                ("stiffness_left_hip_nm_per_rad", vec![5.0, 6.0, 7.0]),
                ("foot_state_left", vec![0.0, 1.0, 2.0]),
            ],
        );
        let t = Stream::with(
            &[10.0, 11.0, 12.0],
            &[
                ("position_right_hip_rad", vec![10.0, 11.0, 12.0]),
                ("foot_state_right", vec![3.0, 3.0, 3.0]),
            ],
        );
        let map = ClockMap {
            offset_s: 10.0,
            rate: 1.0,
        };
        let grid = Grid {
            start: 0.0,
            dt: 0.5,
            times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
        };
        let pb = grid.brackets(p.time(), |x| x, 1.0);
        let tb = grid.brackets(t.time(), |x| map.to_b(x), 1.0);
        let table = table(
            Side { stream: &p, at: &pb },
            Side { stream: &t, at: &tb },
            &grid,
            &map,
            &[0, 1, 1, 2, 0],
            &[1, 3],
        );

        let names: Vec<&str> = table.columns.iter().map(|c| c.name().as_str()).collect();
        assert_eq!(
            &names[..6],
            &[
                "time_s",
                "therapist_time_s",
                "episode",
                "patient_left_hip_rad",
                "therapist_right_hip_rad",
                "patient_left_knee_rad"
            ]
        );
        assert_eq!(names.len(), 3 + 3 * 4 * 2 + 2 * 4);
        assert_eq!(table.units.len(), names.len());
        assert_eq!(values(&table, "time_s"), vec![0.5, 1.5]);
        assert_eq!(values(&table, "therapist_time_s"), vec![10.5, 11.5]);
        assert_eq!(values(&table, "episode"), vec![1.0, 2.0]);
        assert_eq!(values(&table, "patient_left_hip_rad"), vec![0.5, 1.5]);
        assert_eq!(values(&table, "therapist_right_hip_rad"), vec![10.5, 11.5]);
        assert_eq!(
            values(&table, "patient_stiffness_left_hip_nm_per_rad"),
            vec![5.0, 6.0]
        );
        assert_eq!(values(&table, "patient_foot_state_left"), vec![0.0, 1.0]);
        assert_eq!(values(&table, "therapist_foot_state_right"), vec![3.0, 3.0]);
        // A code the log lacks reads 0, a signal it lacks NaN.
        assert_eq!(values(&table, "therapist_foot_state_left"), vec![0.0, 0.0]);
        assert!(values(&table, "patient_backpack_angle_rad")
            .iter()
            .all(|v| v.is_nan()));
        assert_eq!(table.units["patient_left_hip_rad_s"], "rad/s");
        assert_eq!(table.units["therapist_foot_state_left"], FOOT_STATE_UNIT);
        assert_eq!(table.units["time_s"], "s (patient clock)");
    }
}
