//! CORC controller CSV logs as written by the X2 exoskeletons (see
//! `shared/reference/CORC_CSV.md`): the file-name scheme and the columns that matter.

use std::fmt;

/// Which exoskeleton a log comes from. In the therapist–patient study exoskeleton A is worn by
/// the patient and B by the therapist.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    Patient,
    Therapist,
}

impl Role {
    pub const ALL: [Role; 2] = [Role::Patient, Role::Therapist];

    /// Exoskeleton letter in file names and ROS 2 namespaces (`X2_SRA_A`, `X2_SRA_B`).
    pub fn exo_letter(self) -> char {
        match self {
            Role::Patient => 'A',
            Role::Therapist => 'B',
        }
    }

    /// File-name prefix (`Patient`, `Therapist`).
    pub fn prefix(self) -> &'static str {
        match self {
            Role::Patient => "Patient",
            Role::Therapist => "Therapist",
        }
    }

    /// ROS 2 namespace of this exoskeleton, e.g. `/X2_SRA_A`.
    pub fn robot_namespace(self) -> String {
        format!("/X2_SRA_{}", self.exo_letter())
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Patient => "patient",
            Role::Therapist => "therapist",
        }
    }
}

/// `Patient{N}_X2_SRA_A_{DD-MM-YYYY}_{HH-MM-SS}.csv` and the therapist's `..._B_...` twin.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CorcFileName {
    pub role: Role,
    pub dyad: u32,
    /// (year, month 1..=12, day 1..=31)
    pub date: (u32, u32, u32),
    /// (hour, minute, second)
    pub time: (u32, u32, u32),
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FileNameError {
    #[error(
        "file name '{name}' does not follow the CORC scheme \
         'Patient{{N}}_X2_SRA_A_DD-MM-YYYY_HH-MM-SS.csv' or 'Therapist{{N}}_X2_SRA_B_...': {why}; \
         rename the file or move it out of the raw folder"
    )]
    Pattern { name: String, why: &'static str },
}

impl CorcFileName {
    /// The file name with the given extension (without dot), e.g. `csv`.
    pub fn file_name(&self, extension: &str) -> String {
        let (y, mo, d) = self.date;
        let (h, mi, s) = self.time;
        format!(
            "{}{}_X2_SRA_{}_{d:02}-{mo:02}-{y:04}_{h:02}-{mi:02}-{s:02}.{extension}",
            self.role.prefix(),
            self.dyad,
            self.role.exo_letter()
        )
    }

    /// Parses a file name (no directory). The extension is not checked here.
    pub fn parse(name: &str) -> Result<Self, FileNameError> {
        let bad = |why| FileNameError::Pattern {
            name: name.to_string(),
            why,
        };
        let stem = name.rsplit_once('.').map_or(name, |(stem, _)| stem);
        let (role, rest) = if let Some(rest) = stem.strip_prefix("Patient") {
            (Role::Patient, rest)
        } else if let Some(rest) = stem.strip_prefix("Therapist") {
            (Role::Therapist, rest)
        } else {
            return Err(bad("it starts with neither 'Patient' nor 'Therapist'"));
        };
        let digits = rest.chars().take_while(char::is_ascii_digit).count();
        if digits == 0 {
            return Err(bad("no dyad number after the role"));
        }
        let dyad: u32 = rest[..digits]
            .parse()
            .map_err(|_| bad("dyad number out of range"))?;
        let rest = &rest[digits..];
        let expected = format!("_X2_SRA_{}_", role.exo_letter());
        let rest = rest
            .strip_prefix(expected.as_str())
            .ok_or_else(|| bad("expected '_X2_SRA_A_' for a patient or '_X2_SRA_B_' for a therapist"))?;
        let (date, time) = rest
            .split_once('_')
            .ok_or_else(|| bad("missing '_' between date and time"))?;
        let triple = |text: &str, widths: [usize; 3]| -> Option<(u32, u32, u32)> {
            let parts: Vec<&str> = text.split('-').collect();
            if parts.len() != 3
                || parts
                    .iter()
                    .zip(widths)
                    .any(|(p, w)| p.len() != w || !p.bytes().all(|b| b.is_ascii_digit()))
            {
                return None;
            }
            Some((
                parts[0].parse().ok()?,
                parts[1].parse().ok()?,
                parts[2].parse().ok()?,
            ))
        };
        let (d, mo, y) = triple(date, [2, 2, 4]).ok_or_else(|| bad("date is not DD-MM-YYYY"))?;
        let (h, mi, s) = triple(time, [2, 2, 2]).ok_or_else(|| bad("time is not HH-MM-SS"))?;
        if !(1..=12).contains(&mo) || !(1..=31).contains(&d) || h > 23 || mi > 59 || s > 60 {
            return Err(bad("date or time out of range"));
        }
        Ok(CorcFileName {
            role,
            dyad,
            date: (y, mo, d),
            time: (h, mi, s),
        })
    }
}

impl CorcFileName {
    /// The start time in the name as seconds since 1970 (the name carries no time zone; all
    /// that matters is ordering and differences between logs).
    pub fn start_seconds(&self) -> i64 {
        let (y, mo, d) = self.date;
        let (h, mi, s) = self.time;
        days_from_civil(y as i64, mo as i64, d as i64) * 86_400 + (h * 3600 + mi * 60 + s) as i64
    }
}

/// Days since 1970-01-01 of a proleptic Gregorian date (Hinnant's algorithm).
pub fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// (year, month, day, hour, minute, second) of seconds since 1970 (UTC).
pub fn civil_from_seconds(s: i64) -> (u32, u32, u32, u32, u32, u32) {
    let days = s.div_euclid(86_400);
    let secs = s.rem_euclid(86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    (
        y as u32,
        m as u32,
        d as u32,
        (secs / 3600) as u32,
        (secs % 3600 / 60) as u32,
        (secs % 60) as u32,
    )
}

impl fmt::Display for CorcFileName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.file_name("csv"))
    }
}

/// One CSV column: its header name, physical unit, and the decimals the writer prints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    pub name: &'static str,
    pub unit: &'static str,
    pub decimals: usize,
}

const fn col(name: &'static str, unit: &'static str, decimals: usize) -> Column {
    Column { name, unit, decimals }
}

/// The columns the simulator writes, in file order. Joint index 1 left hip, 2 left knee,
/// 3 right hip, 4 right knee; interaction-force index 1 is the backpack, joint i is i + 1.
pub const COLUMNS: &[Column] = &[
    col("time", "s", 6),
    col("JointPositions_1", "rad", 6),
    col("JointPositions_2", "rad", 6),
    col("JointPositions_3", "rad", 6),
    col("JointPositions_4", "rad", 6),
    col("JointVelocities_1", "rad/s", 5),
    col("JointVelocities_2", "rad/s", 5),
    col("JointVelocities_3", "rad/s", 5),
    col("JointVelocities_4", "rad/s", 5),
    col("JointTorques_1", "Nm", 4),
    col("JointTorques_2", "Nm", 4),
    col("JointTorques_3", "Nm", 4),
    col("JointTorques_4", "Nm", 4),
    col("StanceInterpolationFactor", "1", 4),
    col("BackPackAngle", "rad", 6),
    col("BackPackAngularVelocity", "rad/s", 5),
    col("greenButton", "1", 0),
    col("TimeInteractionSubscription", "s", 6),
    col("DyadicJointStiffness_1", "Nm/rad", 2),
    col("DyadicJointStiffness_2", "Nm/rad", 2),
    col("DyadicJointStiffness_3", "Nm/rad", 2),
    col("DyadicJointStiffness_4", "Nm/rad", 2),
    col("DyadicJointDamping_1", "Nm*s/rad", 3),
    col("DyadicJointDamping_2", "Nm*s/rad", 3),
    col("DyadicJointDamping_3", "Nm*s/rad", 3),
    col("DyadicJointDamping_4", "Nm*s/rad", 3),
    col("InteractionForces_1", "Nm", 4),
    col("InteractionForces_2", "Nm", 4),
    col("InteractionForces_3", "Nm", 4),
    col("InteractionForces_4", "Nm", 4),
    col("InteractionForces_5", "Nm", 4),
    col("DesiredInteractionForces_1", "Nm", 4),
    col("DesiredInteractionForces_2", "Nm", 4),
    col("DesiredInteractionForces_3", "Nm", 4),
    col("DesiredInteractionForces_4", "Nm", 4),
    col("DesiredInteractionForces_5", "Nm", 4),
    col("AnklePositionActual_1", "1", 0),
    col("AnklePositionActual_2", "1", 0),
];

/// Index of a column in [`COLUMNS`] by name (used by writers to stay in sync with the list).
pub fn column_index(name: &str) -> Option<usize> {
    COLUMNS.iter().position(|c| c.name == name)
}

/// The header line as CORC writes it: `time` first, every other name preceded by a space.
pub fn header_line() -> String {
    let mut line = String::new();
    for (i, c) in COLUMNS.iter().enumerate() {
        if i > 0 {
            line.push_str(", ");
        }
        line.push_str(c.name);
    }
    line.push('\n');
    line
}

/// Foot-plate state coded in `AnklePositionActual_1` (left) and `_2` (right).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum FootState {
    /// No contact (swing).
    Swing = 0,
    /// Heel sensor only: initial contact / loading response.
    Heel = 1,
    /// Heel and toe: foot flat.
    Flat = 2,
    /// Toe sensor only: push-off.
    Toe = 3,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_name_round_trips() {
        let name = CorcFileName {
            role: Role::Therapist,
            dyad: 12,
            date: (2024, 3, 7),
            time: (9, 5, 59),
        };
        let text = name.file_name("csv");
        assert_eq!(text, "Therapist12_X2_SRA_B_07-03-2024_09-05-59.csv");
        assert_eq!(CorcFileName::parse(&text).unwrap(), name);
    }

    #[test]
    fn file_name_errors_say_why() {
        for bad in [
            "Patient_X2_SRA_A_07-03-2024_09-05-59.csv",
            "Patient3_X2_SRA_B_07-03-2024_09-05-59.csv",
            "Patient3_X2_SRA_A_2024-03-07_09-05-59.csv",
            "Patient3_X2_SRA_A_07-13-2024_09-05-59.csv",
            "notes.csv",
        ] {
            let err = CorcFileName::parse(bad).unwrap_err().to_string();
            assert!(err.contains(bad) && err.contains("rename"), "{err}");
        }
    }

    #[test]
    fn civil_dates_round_trip() {
        assert_eq!(days_from_civil(1970, 1, 1), 0);
        let s = days_from_civil(2024, 2, 29) * 86_400 + 3661;
        assert_eq!(civil_from_seconds(s), (2024, 2, 29, 1, 1, 1));
        let n = CorcFileName {
            role: Role::Patient,
            dyad: 1,
            date: (2024, 2, 29),
            time: (1, 1, 1),
        };
        assert_eq!(n.start_seconds(), s);
    }

    #[test]
    fn header_has_space_before_every_name_but_time() {
        let header = header_line();
        assert!(header.starts_with("time, JointPositions_1, "));
        assert_eq!(header.matches(", ").count(), COLUMNS.len() - 1);
        assert_eq!(column_index("greenButton"), Some(16));
    }
}
