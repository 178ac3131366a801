//! For other crates' tests (feature `testing`): a manifest that passes [`Manifest::check`],
//! as the package stage writes it for the default windows (rows t-24..t+25 at 333 Hz), without
//! row modules or native weights (a test adds the files it has).

use crate::{feature_names, text, FormatVersion, Horizon, Manifest, Metrics, Training, Units};
use serde_json::json;

pub const JOINT_NAMES: [&str; crate::JOINTS] = ["left_hip", "left_knee", "right_hip", "right_knee"];

pub fn manifest() -> Manifest {
    let units = || text::UNITS.map(String::from).to_vec();
    Manifest {
        format: FormatVersion::CURRENT,
        module: "model.pt".into(),
        module_sha256: "0".repeat(64),
        signature: text::MODULE_SIGNATURE.into(),
        inputs: feature_names("patient", &JOINT_NAMES),
        outputs: feature_names("therapist", &JOINT_NAMES),
        units: Units {
            inputs: units(),
            outputs: units(),
        },
        normalisation: text::NORMALISATION.into(),
        rate_hz: 333.0,
        window: crate::WINDOW,
        target_offsets: [-24, 25],
        horizon: Horizon {
            output_index_of_newest_input: 24,
            choices_samples: (0..=25).collect(),
            rule: text::HORIZON_RULE.into(),
        },
        mirroring: text::MIRRORING.into(),
        joints: JOINT_NAMES.map(String::from).to_vec(),
        libtorch: "2.13.0".into(),
        fold: "all".into(),
        patient: None,
        training: Training {
            params: json!({"epochs": 2, "learning_rate": 0.003}),
            epochs_run: 2,
            best_epoch: 2,
            windows_series_sha256: "f".repeat(64),
            train_windows: 100,
        },
        metrics: Metrics {
            test: json!({"rmse_deg": 4.0}),
            table: serde_json::Value::Null,
        },
        golden: "golden.json".into(),
        row_modules: None,
        native: None,
        calibrations: Default::default(),
    }
}
