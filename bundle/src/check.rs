use crate::{BundleError, Manifest, FEATURES, JOINTS};

impl Manifest {
    /// The format's own consistency, independent of any reader: what every bundle of this
    /// format version must satisfy. A reader adds its own needs (the node's window of 50).
    /// The first problem found is returned, naming the field (dotted), the value and the fix.
    pub fn check(&self) -> Result<(), BundleError> {
        if !self.format.is_readable() {
            return Err(BundleError::invalid(
                "format",
                format!("{:?}", self.format.to_string()),
                self.format.refusal(),
            ));
        }
        let count = |field: &str, got: usize, want: usize, what: &str| {
            if got == want {
                Ok(())
            } else {
                Err(BundleError::invalid(
                    field,
                    format!("{got} long"),
                    format!("list {want} {what}"),
                ))
            }
        };
        let features = "features: the four joints' positions, then their velocities";
        count("inputs", self.inputs.len(), FEATURES, features)?;
        count("outputs", self.outputs.len(), FEATURES, features)?;
        count(
            "units.inputs",
            self.units.inputs.len(),
            FEATURES,
            "units, one per input feature",
        )?;
        count(
            "units.outputs",
            self.units.outputs.len(),
            FEATURES,
            "units, one per output feature",
        )?;
        count(
            "joints",
            self.joints.len(),
            JOINTS,
            "joint names in feature order",
        )?;
        match (self.fold.as_str(), &self.patient) {
            ("identity", None) => {
                return Err(BundleError::invalid(
                    "patient",
                    "missing",
                    "fold identity holds one known patient's identity: package it with package.patient",
                ))
            }
            (fold, Some(p)) if fold != "identity" => {
                return Err(BundleError::invalid(
                    "patient",
                    format!("{p:?}"),
                    format!("fold {fold} holds no patient's identity: remove `patient`"),
                ))
            }
            _ => {}
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(BundleError::invalid(
                "rate_hz",
                self.rate_hz,
                "the sample rate must be a positive number of Hz (333 for the X2 exoskeletons)",
            ));
        }
        if self.window == 0 {
            return Err(BundleError::invalid(
                "window",
                0,
                "a window holds at least one sample",
            ));
        }
        self.check_rows()
    }

    /// Output rows: where the target window sits, and which rows the horizons read.
    fn check_rows(&self) -> Result<(), BundleError> {
        let window = self.window as i64;
        let [first, last] = self.target_offsets;
        if last - first != window - 1 {
            return Err(BundleError::invalid(
                "target_offsets",
                format!("[{first}, {last}]"),
                format!(
                    "the output has one row per sample of the {window}-sample window: [first, first + {}]",
                    window - 1
                ),
            ));
        }
        let newest = self.horizon.output_index_of_newest_input;
        if !(0..window).contains(&newest) {
            return Err(BundleError::invalid(
                "horizon.output_index_of_newest_input",
                newest,
                format!(
                    "the newest input's time must be an output row 0..{window}: the target window must start at or before it (windows.target_offset <= 0)"
                ),
            ));
        }
        if newest != -first {
            return Err(BundleError::invalid(
                "horizon.output_index_of_newest_input",
                newest,
                format!(
                    "target_offsets starts at {first}, so the newest input's row is {}",
                    -first
                ),
            ));
        }
        let choices = &self.horizon.choices_samples;
        if choices.is_empty() {
            return Err(BundleError::invalid(
                "horizon.choices_samples",
                "[]",
                "list at least one horizon (0 predicts the newest input's time)",
            ));
        }
        if let Some(bad) = choices.iter().find(|&&k| k < 0 || newest + k >= window) {
            return Err(BundleError::invalid(
                "horizon.choices_samples",
                format!("{choices:?}"),
                format!(
                    "{bad} is not a horizon the output covers: list horizons k >= 0 with {newest} + k < {window}"
                ),
            ));
        }
        if let Some(rows) = &self.row_modules {
            if let Some(row) = rows.files.keys().find(|&&r| r >= self.window) {
                return Err(BundleError::invalid(
                    "row_modules.files",
                    format!("keyed by row {row}"),
                    format!("keys are output rows 0..{window}"),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::manifest;
    use crate::{FormatVersion, Manifest, RowModules};

    /// A change to a manifest that a test expects refused.
    type Edit = fn(&mut Manifest);

    /// The field the check names for `edit`, and its message.
    fn refused(edit: impl FnOnce(&mut Manifest)) -> (String, String) {
        let mut m = manifest();
        edit(&mut m);
        let e = m.check().expect_err("must be refused");
        (e.field().unwrap_or_default().to_string(), e.to_string())
    }

    #[test]
    fn the_example_manifest_is_consistent() {
        manifest().check().unwrap();
    }

    #[test]
    fn each_inconsistency_names_its_field() {
        let cases: Vec<(&str, Edit)> = vec![
            ("format", (|m| m.format = FormatVersion { major: 2, minor: 0 })),
            (
                "inputs",
                (|m| {
                    m.inputs.pop();
                }),
            ),
            ("outputs", (|m| m.outputs.push("x".into()))),
            ("units.inputs", (|m| m.units.inputs.clear())),
            (
                "units.outputs",
                (|m| {
                    m.units.outputs.pop();
                }),
            ),
            (
                "joints",
                (|m| {
                    m.joints.pop();
                }),
            ),
            ("rate_hz", (|m| m.rate_hz = 0.0)),
            ("rate_hz", (|m| m.rate_hz = f64::NAN)),
            ("window", (|m| m.window = 0)),
            ("target_offsets", (|m| m.target_offsets = [-24, 26])),
            (
                "horizon.output_index_of_newest_input",
                (|m| {
                    m.target_offsets = [2, 51];
                    m.horizon.output_index_of_newest_input = -2;
                }),
            ),
            (
                "horizon.output_index_of_newest_input",
                (|m| m.horizon.output_index_of_newest_input = 23),
            ),
            (
                "horizon.choices_samples",
                (|m| m.horizon.choices_samples = vec![0, 26]),
            ),
            (
                "horizon.choices_samples",
                (|m| m.horizon.choices_samples = vec![-1, 3]),
            ),
            ("horizon.choices_samples", (|m| m.horizon.choices_samples.clear())),
            (
                "row_modules.files",
                (|m| {
                    m.row_modules = Some(RowModules {
                        files: [(24, "rows/row_24.pt".into()), (50, "rows/row_50.pt".into())].into(),
                        signature: String::new(),
                        r#use: String::new(),
                    })
                }),
            ),
        ];
        for (want, edit) in cases {
            let (field, message) = refused(edit);
            assert_eq!(field, want, "{message}");
            assert!(message.starts_with(&format!("field `{want}` is ")), "{message}");
        }
    }

    #[test]
    fn a_message_says_the_value_and_the_fix() {
        let (_, m) = refused(|m| m.horizon.choices_samples = vec![0, 26]);
        assert!(
            m.contains("[0, 26]") && m.contains("26 is not a horizon") && m.contains("24 + k < 50"),
            "{m}"
        );
        let (_, m) = refused(|m| m.format = FormatVersion { major: 2, minor: 1 });
        assert!(
            m.contains("bundle 2.1") && m.contains("reads major version 1"),
            "{m}"
        );
    }
}
