use polars::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const SERIES_FILE: &str = "series.f32";
pub const WINDOWS_FILE: &str = "windows.json";

/// Model inputs: patient positions 1..4 then velocities 1..4 (joint 1 left hip, 2 left knee,
/// 3 right hip, 4 right knee), as the authors' models take them.
pub const INPUTS: [&str; 8] = [
    "patient_left_hip_rad",
    "patient_left_knee_rad",
    "patient_right_hip_rad",
    "patient_right_knee_rad",
    "patient_left_hip_rad_s",
    "patient_left_knee_rad_s",
    "patient_right_hip_rad_s",
    "patient_right_knee_rad_s",
];

/// Targets: therapist positions 1..4 then velocities 1..4 in the therapist's own numbering.
pub const TARGETS: [&str; 8] = [
    "therapist_left_hip_rad",
    "therapist_left_knee_rad",
    "therapist_right_hip_rad",
    "therapist_right_knee_rad",
    "therapist_left_hip_rad_s",
    "therapist_left_knee_rad_s",
    "therapist_right_hip_rad_s",
    "therapist_right_knee_rad_s",
];

#[derive(Debug, thiserror::Error)]
pub enum WindowError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error(transparent)]
    Param(#[from] dyad_params::ParamError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
    #[error("no window fits in any episode: episodes are shorter than {samples} samples; record longer episodes or shorten `windows.window`")]
    Empty { samples: i64 },
}

pub use dyad_params::windows::WindowParams;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub dyad: u32,
    pub session: u32,
    pub episode: u32,
    /// First row in `series.f32`.
    pub first_row: usize,
    pub rows: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct WindowSet {
    pub params: WindowParams,
    pub rate_hz: f64,
    pub inputs: Vec<String>,
    pub targets: Vec<String>,
    pub segments: Vec<Segment>,
    /// Per window: its dyad and the row of its newest input sample t, in chronological order
    /// within each dyad.
    pub window_dyad: Vec<u32>,
    pub window_end_row: Vec<usize>,
    /// sha256 of `series.f32`.
    pub series_sha256: String,
    #[serde(skip)]
    pub series: Vec<f32>,
}

pub const COLUMNS: usize = 16;

impl WindowSet {
    /// An in-memory set of one gap-free segment (dyad 1, session 1, episode 1) of `series`
    /// (16 f32 per row: the 8 inputs then the 8 targets), windowed as [`build_windows`] would.
    pub fn single_segment(params: WindowParams, rate_hz: f64, series: Vec<f32>) -> WindowSet {
        WindowSet::of_dyads(params, rate_hz, vec![(1, series)])
    }

    /// An in-memory set of one gap-free segment per dyad (session 1, episode 1), in the order
    /// given, each of its series (16 f32 per row) windowed as [`build_windows`] would.
    pub fn of_dyads(params: WindowParams, rate_hz: f64, dyads: Vec<(u32, Vec<f32>)>) -> WindowSet {
        let (before, after) = (params.window as i64 - 1, params.lookahead().max(0));
        let (mut series, mut segments) = (Vec::new(), Vec::new());
        let (mut window_dyad, mut window_end_row) = (Vec::new(), Vec::new());
        for (dyad, rows_of) in dyads {
            let (first_row, rows) = (series.len() / COLUMNS, rows_of.len() / COLUMNS);
            for t in (before..rows as i64 - after).step_by(params.shift) {
                window_dyad.push(dyad);
                window_end_row.push(first_row + t as usize);
            }
            segments.push(Segment {
                dyad,
                session: 1,
                episode: 1,
                first_row,
                rows,
            });
            series.extend(rows_of);
        }
        let bytes: Vec<u8> = series.iter().flat_map(|v| v.to_le_bytes()).collect();
        WindowSet {
            params,
            rate_hz,
            inputs: INPUTS.iter().map(|s| s.to_string()).collect(),
            targets: TARGETS.iter().map(|s| s.to_string()).collect(),
            segments,
            window_dyad,
            window_end_row,
            series_sha256: dyad_files::sha256_hex(&bytes),
            series,
        }
    }

    /// Input window (window × 8) of window `i`, row-major.
    pub fn input(&self, i: usize) -> &[f32] {
        let w = self.params.window;
        let start = self.window_end_row[i] + 1 - w;
        &self.series[start * COLUMNS..(start + w) * COLUMNS]
    }

    /// Value of column `c` at row `r`.
    pub fn at(&self, r: usize, c: usize) -> f32 {
        self.series[r * COLUMNS + c]
    }

    /// First target row of window `i`.
    pub fn target_start(&self, i: usize) -> usize {
        (self.window_end_row[i] as i64 + self.params.target_offset) as usize
    }

    pub fn len(&self) -> usize {
        self.window_end_row.len()
    }

    pub fn is_empty(&self) -> bool {
        self.window_end_row.is_empty()
    }
}

fn synced_tables(dir: &Path) -> Result<Vec<(u32, u32, PathBuf)>, WindowError> {
    let mut out = Vec::new();
    let entries = std::fs::read_dir(dir).map_err(|e| WindowError::Input {
        path: dir.into(),
        message: e.to_string(),
    })?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some((d, s)) = name
            .strip_prefix("dyad")
            .and_then(|r| r.strip_suffix(".parquet"))
            .and_then(|r| r.split_once("_session"))
        {
            if let (Ok(d), Ok(s)) = (d.parse(), s.parse()) {
                out.push((d, s, e.path()));
            }
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(WindowError::Input {
            path: dir.into(),
            message: "no synced table (dyad{N}_session{S}.parquet): run the sync stage first".into(),
        });
    }
    Ok(out)
}

/// Reads every synced table of `synced`, cuts it into gap-free episode segments and lists the
/// windows; writes `series.f32` and `windows.json` into `out`.
pub fn build_windows(synced: &Path, out: &Path, params: &WindowParams) -> Result<WindowSet, WindowError> {
    params.check()?;
    let mut series: Vec<f32> = Vec::new();
    let mut segments = Vec::new();
    let mut window_dyad = Vec::new();
    let mut window_end_row = Vec::new();
    let mut rate_hz = 0.0;
    let before = params.window as i64 - 1;
    let after = params.lookahead().max(0);
    for (dyad, session, path) in synced_tables(synced)? {
        let bad = |m: String| WindowError::Input {
            path: path.clone(),
            message: m,
        };
        let file = std::fs::File::open(&path).map_err(|e| bad(e.to_string()))?;
        let df = ParquetReader::new(file)
            .finish()
            .map_err(|e| bad(format!("not a readable synced table: {e}")))?;
        let f64s = |n: &str| -> Result<Vec<f64>, WindowError> {
            Ok(df
                .column(n)
                .map_err(|_| bad(format!("column `{n}` is missing; re-run the sync stage")))?
                .f64()
                .map_err(|e| bad(format!("{n}: {e}")))?
                .iter()
                .map(|v| v.unwrap_or(f64::NAN))
                .collect())
        };
        let time = f64s("time_s")?;
        let episode: Vec<u32> = df
            .column("episode")
            .map_err(|_| bad("column `episode` is missing; re-run the sync stage".into()))?
            .u32()
            .map_err(|e| bad(format!("episode: {e}")))?
            .iter()
            .map(|v| v.unwrap_or(0))
            .collect();
        let cols: Vec<Vec<f64>> = INPUTS
            .iter()
            .chain(&TARGETS)
            .map(|n| f64s(n))
            .collect::<Result<_, _>>()?;
        let mut dts: Vec<f64> = time
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d > 0.0)
            .collect();
        if dts.is_empty() {
            continue;
        }
        dts.sort_by(f64::total_cmp);
        let dt = dts[dts.len() / 2];
        rate_hz = 1.0 / dt;
        // Segments: same episode, no gap of the grid, every value finite.
        let mut start = 0;
        for i in 1..=time.len() {
            let cut = i == time.len()
                || episode[i] != episode[i - 1]
                || time[i] - time[i - 1] > 1.5 * dt
                || cols.iter().any(|c| !c[i].is_finite());
            if !cut {
                continue;
            }
            let rows = i - start;
            if rows as i64 > before + after {
                let first_row = series.len() / COLUMNS;
                for r in start..i {
                    series.extend(cols.iter().map(|c| c[r] as f32));
                }
                segments.push(Segment {
                    dyad,
                    session,
                    episode: episode[start],
                    first_row,
                    rows,
                });
                let mut t = before;
                while t + after < rows as i64 {
                    window_dyad.push(dyad);
                    window_end_row.push(first_row + t as usize);
                    t += params.shift as i64;
                }
            }
            // A row with a non-finite value starts no segment.
            start = if i < time.len() && cols.iter().any(|c| !c[i].is_finite()) {
                i + 1
            } else {
                i
            };
        }
    }
    std::fs::create_dir_all(out).map_err(|e| WindowError::Write {
        path: out.into(),
        message: e.to_string(),
    })?;
    let bytes: Vec<u8> = series.iter().flat_map(|v| v.to_le_bytes()).collect();
    let set = WindowSet {
        params: params.clone(),
        rate_hz,
        inputs: INPUTS.iter().map(|s| s.to_string()).collect(),
        targets: TARGETS.iter().map(|s| s.to_string()).collect(),
        segments,
        window_dyad,
        window_end_row,
        series_sha256: dyad_files::sha256_hex(&bytes),
        series,
    };
    let write = |name: &str, data: &[u8]| {
        let path = out.join(name);
        dyad_files::write(&path, data).map_err(|e| WindowError::Write {
            path,
            message: e.to_string(),
        })
    };
    write(SERIES_FILE, &bytes)?;
    write(
        WINDOWS_FILE,
        &serde_json::to_vec(&set).expect("window set serialises"),
    )?;
    Ok(set)
}

/// Reads a window set written by [`build_windows`].
pub fn read_windows(dir: &Path) -> Result<WindowSet, WindowError> {
    let bad = |path: &Path, m: String| WindowError::Input {
        path: path.into(),
        message: m,
    };
    let meta = dir.join(WINDOWS_FILE);
    let mut set: WindowSet =
        serde_json::from_slice(&std::fs::read(&meta).map_err(|e| bad(&meta, e.to_string()))?)
            .map_err(|e| bad(&meta, format!("not a window set: {e}; re-run the windows stage")))?;
    let path = dir.join(SERIES_FILE);
    let bytes = std::fs::read(&path).map_err(|e| bad(&path, e.to_string()))?;
    if bytes.len() % (4 * COLUMNS) != 0 {
        return Err(bad(
            &path,
            format!(
                "{} bytes is not a whole number of {COLUMNS}-column f32 rows",
                bytes.len()
            ),
        ));
    }
    set.series = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(set)
}
