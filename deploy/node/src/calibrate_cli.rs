//! `dyad calibrate` (and `dyad-node calibrate` on the robot PC): a new patient's calibration
//! from a recording with the therapist, added to a bundle, checked as the node checks it, and
//! reported as text for the binary to print.

use crate::bundle::{Bundle, Source};
use crate::calibrate::fit_recording;
use crate::error::NodeError;
use crate::params::Params;
use dyad_bundle::{CalibrationMethod, PatientCalibration};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// A run's artifact record: a folder under an artifact store's `objects/` holding it is an
/// object, which never changes.
const ARTIFACT_RECORD: &str = "complete.json";

#[derive(Clone, Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The bundle folder (manifest.json, model.pt, golden.json).
    pub bundle: PathBuf,
    /// ROS 2 MCAP of a session with the therapist: the patient's and the therapist's joint
    /// states.
    #[arg(long)]
    pub session: PathBuf,
    /// Seconds from the recording's start to fit on (the windows wholly inside them).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// The patient's id, as the node's `patient` parameter will name it (e.g. PT9).
    #[arg(long)]
    pub patient: String,
    /// heads (each output's head refit on the model's hidden state, run by the native kernel;
    /// the best at paper scale), affine (offset and scale per output feature) or offset.
    #[arg(long, default_value = "heads", value_parser = method)]
    pub method: CalibrationMethod,
    /// Write a calibrated copy of the bundle here (a new folder) instead of adding to it; needed
    /// for a run's artifact, which never changes.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, default_value = "/X2_SRA_A/joint_states")]
    pub input_topic: String,
    #[arg(long, default_value = "/X2_SRA_B/joint_states")]
    pub truth_topic: String,
}

fn method(text: &str) -> Result<CalibrationMethod, String> {
    CalibrationMethod::from_name(text).ok_or_else(|| format!("{text:?}: use heads, affine or offset"))
}

/// Fits, adds and checks the calibration; returns the report.
pub fn calibrate(args: &CalibrateArgs) -> Result<String, NodeError> {
    dyad_bundle::check_patient(&args.patient)
        .map_err(|e| NodeError::param("--patient", &args.patient, e.to_string()))?;
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(NodeError::param(
            "--seconds",
            args.seconds,
            "use a span above 0 s, e.g. 60",
        ));
    }
    // Fitted before anything is written, so a recording that cannot calibrate changes nothing.
    let mut bundle = Bundle::open(&Source::Bundle(args.bundle.clone()))?;
    if bundle.own_patient.is_some() {
        // A model that holds one patient's identity calibrates that patient only.
        bundle.select_patient(&args.patient)?;
    }
    let layout = bundle.layout.clone();
    let rec = crate::replay::read(
        &args.session,
        &args.input_topic,
        &args.truth_topic,
        &layout.joints,
    )?;
    let stale_timeout = Params::default().validate(&layout)?.stale_timeout;
    let fitted = fit_recording(&mut bundle, &rec, args.seconds, stale_timeout, args.method)?;
    let name = args
        .session
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let calibration = PatientCalibration::new(
        &args.patient,
        (fitted.correction.clone(), fitted.heads.clone()),
        format!(
            "the first {} s of {name} ({} windows)",
            args.seconds, fitted.windows
        ),
        Some(args.seconds),
        fitted.windows,
    );
    let dir = target(args)?;
    let added = add_and_check(&dir, &calibration, &bundle);
    if let (Err(_), Some(out)) = (&added, &args.out) {
        // Nothing half-made is left behind: the copy goes.
        let _ = std::fs::remove_dir_all(out);
    }
    let (entry, checked) = added?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "calibrated {} on the first {} s of {} ({} windows, {} rows): {}",
        args.patient,
        args.seconds,
        args.session.display(),
        fitted.windows,
        fitted.rows,
        args.method.name()
    );
    let deg = |v: f64| v.to_degrees();
    let c = &fitted.correction;
    if let Some(heads) = &fitted.heads {
        let ridge: Vec<String> = heads.ridge_per_row.iter().map(|r| format!("{r:.0e}")).collect();
        let _ = writeln!(
            s,
            "  each output's head refit on the model's hidden state (ridge per row, outputs 1-8: {}); the native kernel runs them",
            ridge.join(" ")
        );
    } else {
        let _ = writeln!(
            s,
            "  offsets (deg, joints 1-4): {}",
            (0..4)
                .map(|j| format!("{:+.2}", deg(c.offset[j])))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    if args.method == CalibrationMethod::Affine {
        let _ = writeln!(
            s,
            "  scales (joints 1-4): {}",
            (0..4)
                .map(|j| format!("{:.3}", c.scale[j]))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    match fitted.after {
        Some((windows, before, with)) => {
            let _ = writeln!(
                s,
                "  on the {windows} windows after them: position rMSE {:.2} deg as trained, {:.2} deg calibrated",
                deg(before),
                deg(with)
            );
        }
        None => {
            let _ = writeln!(s, "  the recording has no window after them to score it on");
        }
    }
    let _ = writeln!(
        s,
        "  {} in {} (sha256 {}); the bundle's {checked} calibrations reproduce their golden vectors",
        entry.file,
        dir.display(),
        &entry.sha256[..12],
    );
    let _ = writeln!(
        s,
        "  run the node with patient = \"{}\" (or --patient {})",
        args.patient, args.patient
    );
    Ok(s)
}

/// Adds the calibration to the bundle in `dir` (whose model is `bundle`'s), then checks it as
/// the package stage and the node do: the file, its hash and its golden vectors, and the
/// patient loads. A heads calibration's golden vectors are the native kernel's with its heads.
fn add_and_check(
    dir: &Path,
    calibration: &PatientCalibration,
    bundle: &Bundle,
) -> Result<(dyad_bundle::CalibrationRef, usize), NodeError> {
    let mut heads_output = |heads: &dyad_bundle::Heads, input: &dyad_bundle::Windows| {
        let native = bundle
            .native
            .as_ref()
            .ok_or("the bundle has no native kernel weights")?;
        let mut kernel = native.kernel_with(Some(heads)).map_err(|e| e.to_string())?;
        kernel.forward(input.values()).map_err(|e| e.to_string())
    };
    let entry = dyad_bundle::add_calibration(dir, calibration, Some(&mut heads_output))
        .map_err(NodeError::Manifest)?;
    let mut reopened = Bundle::open(&Source::Bundle(dir.into()))?;
    let checked = reopened.check_calibrations()?.len();
    reopened.select_patient(&calibration.patient)?;
    Ok((entry, checked))
}

/// The folder to add the calibration to: `--out` (a copy), or the bundle itself unless it is a
/// run's artifact.
fn target(args: &CalibrateArgs) -> Result<PathBuf, NodeError> {
    let Some(out) = &args.out else {
        let in_store = args
            .bundle
            .parent()
            .and_then(Path::file_name)
            .is_some_and(|n| n == "objects");
        if in_store && args.bundle.join(ARTIFACT_RECORD).exists() {
            return Err(NodeError::param(
                "BUNDLE",
                args.bundle.display(),
                "is a run's artifact, which never changes: pass --out DIR for a calibrated copy",
            ));
        }
        return Ok(args.bundle.clone());
    };
    if out.exists() {
        return Err(NodeError::param(
            "--out",
            out.display(),
            "already exists; choose a new folder",
        ));
    }
    copy_bundle(&args.bundle, out)?;
    Ok(out.clone())
}

/// The bundle's files into a new folder, built beside it and renamed into place whole.
fn copy_bundle(from: &Path, to: &Path) -> Result<(), NodeError> {
    let name = to
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let tmp = to.with_file_name(format!(".{name}.partial"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(NodeError::io(&tmp))?;
    }
    crate::package::copy_tree_except(from, &tmp, &[ARTIFACT_RECORD, "metrics.jsonl"])?;
    std::fs::rename(&tmp, to).map_err(NodeError::io(to))
}
