//! The Synthetic Therapist's rMSE table, shaped like the paper's Table I, built from a run's
//! metric rows (`st_rmse` per fold, joint and quantity; the simulator's `noise_floor`): rows
//! all-dyads and PT1..PTn, position and velocity averages ± std over the four joints, the
//! per-joint values, the across-fold mean ± std of the leave-one-out folds, the ratio to the
//! noise floor when the data are simulated, and the rMSE by output row (`st_rmse_rows`).

use serde::Serialize;
use std::collections::BTreeMap;

mod closed_loop;
mod sweep;
mod sweep_rank;
mod wilcoxon;
pub use closed_loop::{closed_loop_table, ClosedLoopRow, ClosedLoopTable, CLOSED_LOOP_KEYS};
pub use sweep::{SweepHead, SweepMetric, SweepRow, SweepRunInput, SweepStage, SweepTable};
pub use sweep_rank::{holm, rank as rank_sweep, Candidate as SweepCandidate, Ranked as SweepRanked};
pub use wilcoxon::{signed_rank, Method as WilcoxonMethod, SignedRank};

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TableRow {
    pub fold: String,
    /// Degrees, joints 1..4 (therapist numbering).
    pub position_deg: Vec<f64>,
    /// Degrees per second.
    pub velocity_deg_s: Vec<f64>,
    pub position_mean: f64,
    pub position_std: f64,
    pub velocity_mean: f64,
    pub velocity_std: f64,
    /// Mean rMSE over the mean noise floor (simulated data only).
    pub position_floor_ratio: Option<f64>,
    pub velocity_floor_ratio: Option<f64>,
}

/// A baseline scored on the same test windows as the model (see `dyad_windows::baselines`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BaselineTable {
    /// `mirrored_copy` or `phase_mean`.
    pub baseline: String,
    pub rows: Vec<TableRow>,
    #[serde(serialize_with = "labelled")]
    pub loo_position: Option<(f64, f64)>,
    #[serde(serialize_with = "labelled")]
    pub loo_velocity: Option<(f64, f64)>,
}

/// One fold's rMSE over a band of output rows (joint averages; see `st_rmse_rows`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RowBand {
    pub fold: String,
    /// `0`, `1-9`, `10-49`, `24`: rows inclusive; row r has seen the first r + 1 inputs.
    pub rows: String,
    /// For a single row at or after the newest input: the node's horizon (future_distance).
    pub horizon: Option<i64>,
    pub position_deg: f64,
    pub velocity_deg_s: f64,
}

impl RowBand {
    /// (first, last) row of `rows` ("10-49", or "24" for one row); unparsable sorts last.
    fn span(&self) -> (u32, u32) {
        let mut ends = self.rows.split('-').map(|r| r.parse().unwrap_or(u32::MAX));
        let first = ends.next().unwrap_or(u32::MAX);
        (first, ends.next().unwrap_or(first))
    }
}

/// The held-out patients' rMSE after calibrating on their first `seconds` with `method`
/// (`none`: the fold's model as trained), on test windows after the longest span.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibratedTable {
    pub seconds: String,
    pub method: String,
    /// One per leave-one-out fold.
    pub rows: Vec<TableRow>,
    #[serde(serialize_with = "labelled")]
    pub loo_position: Option<(f64, f64)>,
    #[serde(serialize_with = "labelled")]
    pub loo_velocity: Option<(f64, f64)>,
}

/// The all-dyads model with one correction per known patient (`method`), or without (`none`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentityRow {
    pub method: String,
    pub row: TableRow,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StTable {
    pub rows: Vec<TableRow>,
    /// Mean ± std over the leave-one-out folds of their joint averages.
    #[serde(serialize_with = "labelled")]
    pub loo_position: Option<(f64, f64)>,
    #[serde(serialize_with = "labelled")]
    pub loo_velocity: Option<(f64, f64)>,
    pub noise_floor_position_deg: Option<f64>,
    pub noise_floor_velocity_deg_s: Option<f64>,
    pub baselines: Vec<BaselineTable>,
    /// In fold order, then by first and last row.
    pub row_bands: Vec<RowBand>,
    /// Per-patient calibration of the leave-one-out folds, by span then method (none first).
    pub calibrated: Vec<CalibratedTable>,
    /// The baselines on the calibration's test windows.
    pub calibrated_baselines: Vec<BaselineTable>,
    /// The all-dyads model without and with identity.
    pub identity: Vec<IdentityRow>,
}

/// A model's position and velocity mean ± std over the leave-one-out folds, when it has both.
type AcrossFolds = Option<((f64, f64), (f64, f64))>;

/// A mean ± std written in JSON with its labels (`{"mean": …, "std": …}`), `null` when absent.
fn labelled<S: serde::Serializer>(v: &Option<(f64, f64)>, s: S) -> Result<S::Ok, S::Error> {
    #[derive(Serialize)]
    struct MeanAndStd {
        mean: f64,
        std: f64,
    }
    v.map(|(mean, std)| MeanAndStd { mean, std }).serialize(s)
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt())
}

/// The tables' order of folds: all, identity, PT1, PT2, ... (PT10 after PT9).
pub fn fold_order(f: &str) -> (u8, u32) {
    match f.strip_prefix("PT").and_then(|n| n.parse().ok()) {
        Some(n) => (1, n),
        None => (0, (f == "identity") as u32),
    }
}

type PerFold = BTreeMap<String, [[f64; 4]; 2]>;

/// Rows in fold order (all, PT1, PT2, ...) with joint averages and noise-floor ratios.
fn fold_rows(rmse: PerFold, fp: Option<f64>, fv: Option<f64>) -> Vec<TableRow> {
    let mut folds: Vec<(String, [[f64; 4]; 2])> = rmse.into_iter().collect();
    folds.sort_by_key(|(f, _)| fold_order(f));
    folds
        .into_iter()
        .map(|(fold, v)| {
            let (pm, ps) = mean_std(&v[0]);
            let (vm, vs) = mean_std(&v[1]);
            TableRow {
                fold,
                position_deg: v[0].to_vec(),
                velocity_deg_s: v[1].to_vec(),
                position_mean: pm,
                position_std: ps,
                velocity_mean: vm,
                velocity_std: vs,
                position_floor_ratio: fp.map(|f| pm / f),
                velocity_floor_ratio: fv.map(|f| vm / f),
            }
        })
        .collect()
}

/// Mean ± std over the leave-one-out rows of their position and velocity averages.
/// Mean ± std, when there is anything to average.
type MeanStd = Option<(f64, f64)>;

fn across_folds(rows: &[TableRow]) -> (MeanStd, MeanStd) {
    let loo: Vec<&TableRow> = rows.iter().filter(|r| r.fold.starts_with("PT")).collect();
    let across = |f: fn(&TableRow) -> f64| {
        (!loo.is_empty()).then(|| mean_std(&loo.iter().map(|r| f(r)).collect::<Vec<_>>()))
    };
    (across(|r| r.position_mean), across(|r| r.velocity_mean))
}

/// The metric keys the table reads; other rows are skipped, so a reader may fetch only these
/// (the HTTP API does, for speed) and still get the same table.
pub const TABLE_KEYS: [&str; 7] = [
    "st_rmse",
    "st_baseline_rmse",
    "noise_floor",
    "st_rmse_rows",
    "st_calibrated_rmse",
    "st_calibrated_baseline_rmse",
    "st_identity_rmse",
];

/// How calibration rows sort: spans by their seconds, then `none` before the methods.
fn calibration_order(seconds: &str, method: &str) -> (u64, bool, String) {
    let s = seconds.parse::<f64>().map_or(u64::MAX, |s| (s * 1000.0) as u64);
    (s, method != "none", method.to_string())
}

/// The table from `(key, value, labels JSON)` metric rows (`st_rmse`, `st_baseline_rmse`,
/// `noise_floor`, `st_rmse_rows`); `None` when the run has no `st_rmse` metrics.
pub fn st_table<'a>(metrics: impl IntoIterator<Item = (&'a str, f64, &'a str)>) -> Option<StTable> {
    let mut rmse: PerFold = BTreeMap::new();
    let mut baselines: BTreeMap<String, PerFold> = BTreeMap::new();
    let mut floor = [[f64::NAN; 4]; 2];
    // (fold, rows) → (horizon, [position, velocity]).
    let mut bands: BTreeMap<(String, String), (Option<i64>, [f64; 2])> = BTreeMap::new();
    // (seconds, method) → per fold; baseline → per fold; method → the all-dyads row.
    let mut calibrated: BTreeMap<(String, String), PerFold> = BTreeMap::new();
    let mut calibrated_baselines: BTreeMap<String, PerFold> = BTreeMap::new();
    let mut identity: BTreeMap<String, PerFold> = BTreeMap::new();
    for (key, value, labels) in metrics {
        if !TABLE_KEYS.contains(&key) {
            continue;
        }
        let l: BTreeMap<String, String> = serde_json::from_str(labels).unwrap_or_default();
        let joint = l
            .get("joint")
            .and_then(|j| j.parse::<usize>().ok())
            .filter(|j| (1..=4).contains(j));
        let q = (l.get("quantity").map(String::as_str) == Some("velocity")) as usize;
        let fold = || l.get("fold").cloned().unwrap_or_default();
        let label = |k: &str| l.get(k).cloned().unwrap_or_default();
        // One joint's value of one fold, in a table of folds.
        let put = |per_fold: &mut PerFold, j: usize| {
            per_fold.entry(fold()).or_insert([[f64::NAN; 4]; 2])[q][j - 1] = value
        };
        match (key, joint) {
            ("st_rmse", Some(j)) => put(&mut rmse, j),
            ("st_baseline_rmse", Some(j)) => put(baselines.entry(label("baseline")).or_default(), j),
            ("st_rmse_rows", None) => {
                let rows = l.get("rows").cloned().unwrap_or_default();
                let band = bands.entry((fold(), rows)).or_insert((None, [f64::NAN; 2]));
                band.0 = l.get("horizon").and_then(|h| h.parse().ok());
                band.1[q] = value;
            }
            ("st_calibrated_rmse", Some(j)) => put(
                calibrated.entry((label("seconds"), label("method"))).or_default(),
                j,
            ),
            ("st_calibrated_baseline_rmse", Some(j)) => {
                put(calibrated_baselines.entry(label("baseline")).or_default(), j)
            }
            ("st_identity_rmse", Some(j)) => put(identity.entry(label("method")).or_default(), j),
            ("noise_floor", Some(j)) => {
                let q = (l.get("unit").map(String::as_str) == Some("rad/s")) as usize;
                floor[q][j - 1] = value.to_degrees();
            }
            _ => {}
        }
    }
    if rmse.is_empty() {
        return None;
    }
    let floor_mean = |q: usize| {
        let f = floor[q];
        f.iter()
            .all(|v| v.is_finite())
            .then(|| f.iter().sum::<f64>() / 4.0)
    };
    let (fp, fv) = (floor_mean(0), floor_mean(1));
    let rows = fold_rows(rmse, fp, fv);
    let (loo_position, loo_velocity) = across_folds(&rows);
    let baseline_tables = |b: BTreeMap<String, PerFold>| -> Vec<BaselineTable> {
        b.into_iter()
            .map(|(baseline, per_fold)| {
                let rows = fold_rows(per_fold, fp, fv);
                let (loo_position, loo_velocity) = across_folds(&rows);
                BaselineTable {
                    baseline,
                    rows,
                    loo_position,
                    loo_velocity,
                }
            })
            .collect()
    };
    let baselines = baseline_tables(baselines);
    let calibrated_baselines = baseline_tables(calibrated_baselines);
    let mut calibrated: Vec<CalibratedTable> = calibrated
        .into_iter()
        .map(|((seconds, method), per_fold)| {
            let rows = fold_rows(per_fold, fp, fv);
            let (loo_position, loo_velocity) = across_folds(&rows);
            CalibratedTable {
                seconds,
                method,
                rows,
                loo_position,
                loo_velocity,
            }
        })
        .collect();
    calibrated.sort_by_key(|c| calibration_order(&c.seconds, &c.method));
    let mut identity: Vec<IdentityRow> = identity
        .into_iter()
        .flat_map(|(method, per_fold)| {
            fold_rows(per_fold, fp, fv)
                .into_iter()
                .map(move |row| IdentityRow {
                    method: method.clone(),
                    row,
                })
        })
        .collect();
    identity.sort_by_key(|r| (fold_order(&r.row.fold), calibration_order("0", &r.method)));
    let mut row_bands: Vec<RowBand> = bands
        .into_iter()
        .map(|((fold, rows), (horizon, [p, v]))| RowBand {
            fold,
            rows,
            horizon,
            position_deg: p,
            velocity_deg_s: v,
        })
        .collect();
    row_bands.sort_by_key(|b| (fold_order(&b.fold), b.span()));
    Some(StTable {
        rows,
        loo_position,
        loo_velocity,
        noise_floor_position_deg: fp,
        noise_floor_velocity_deg_s: fv,
        baselines,
        row_bands,
        calibrated,
        calibrated_baselines,
        identity,
    })
}

/// A baseline's name as the tables write it.
pub fn baseline_label(b: &str) -> &str {
    match b {
        "mirrored_copy" => "mirrored patient copy",
        "phase_mean" => "per-phase mean",
        other => other,
    }
}

/// A fold's name as the tables write it (`all` is "all dyads").
pub fn fold_label(f: &str) -> String {
    match f {
        "all" => "all dyads".into(),
        "identity" => "all dyads, with identity".into(),
        other => other.to_string(),
    }
}

impl StTable {
    pub fn markdown(&self) -> String {
        let ratio = |r: Option<f64>| r.map_or("–".to_string(), |r| format!("{r:.2}×"));
        let joints = |v: &[f64]| {
            v.iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join(" | ")
        };
        let row = |label: String, r: &TableRow| {
            format!(
                "| {label} | {:.2} ± {:.2} | {:.2} ± {:.2} | {} | {} | {} | {} |\n",
                r.position_mean,
                r.position_std,
                r.velocity_mean,
                r.velocity_std,
                joints(&r.position_deg),
                joints(&r.velocity_deg_s),
                ratio(r.position_floor_ratio),
                ratio(r.velocity_floor_ratio),
            )
        };
        let across = |label: &str, p: (f64, f64), v: (f64, f64)| {
            format!(
                "| {label} | {:.2} ± {:.2} | {:.2} ± {:.2} | | | | | | | | | {} | {} |\n",
                p.0,
                p.1,
                v.0,
                v.1,
                ratio(self.noise_floor_position_deg.map(|f| p.0 / f)),
                ratio(self.noise_floor_velocity_deg_s.map(|f| v.0 / f)),
            )
        };
        let mut s = String::from(
            "| model | position (deg) | velocity (deg/s) | pos J1 | pos J2 | pos J3 | pos J4 | vel J1 | vel J2 | vel J3 | vel J4 | pos / floor | vel / floor |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in &self.rows {
            s += &row(fold_label(&r.fold), r);
        }
        if let (Some(p), Some(v)) = (self.loo_position, self.loo_velocity) {
            s += &across("across leave-one-out folds", p, v);
        }
        // Baselines on the same test windows: the all-dyads row and the leave-one-out mean.
        for b in &self.baselines {
            let name = baseline_label(&b.baseline);
            if let Some(r) = b.rows.iter().find(|r| r.fold == "all") {
                s += &row(format!("baseline: {name}, all dyads"), r);
            }
            if let (Some(p), Some(v)) = (b.loo_position, b.loo_velocity) {
                s += &across(&format!("baseline: {name}, across leave-one-out folds"), p, v);
            }
        }
        if let (Some(p), Some(v)) = (self.noise_floor_position_deg, self.noise_floor_velocity_deg_s) {
            s += &format!("\nnoise floor of the simulated therapist: {p:.2} deg, {v:.2} deg/s (mean of the four joints)\n");
        }
        s += &self.row_bands_markdown("all");
        s += &self.calibration_markdown();
        s
    }

    /// The per-patient rows: novel patients per span and method, then known patients.
    fn calibration_markdown(&self) -> String {
        let mut s = String::new();
        let ratio = |v: f64, f: Option<f64>| f.map_or("–".to_string(), |f| format!("{:.2}×", v / f));
        let pm = |m: Option<(f64, f64)>| m.map_or("–".to_string(), |(m, s)| format!("{m:.2} ± {s:.2}"));
        if let Some(first) = self.calibrated.first() {
            let folds: Vec<&str> = first.rows.iter().map(|r| r.fold.as_str()).collect();
            let longest = self
                .calibrated
                .iter()
                .map(|c| c.seconds.as_str())
                .max_by(|a, b| calibration_order(a, "").cmp(&calibration_order(b, "")))
                .unwrap_or("0");
            s += &format!(
                "\nCalibrated to the held-out patient on its first seconds with the therapist (test windows: those after its first {longest} s, the same for every span; 0 s is the fold's model as trained), position per fold:\n\n\
                 | span | method | position (deg) | velocity (deg/s) | pos / floor | vel / floor | {} |\n|---|---|---|---|---|---|{}\n",
                folds.join(" | "),
                "---|".repeat(folds.len())
            );
            let line =
                |span: &str, label: &str, p: Option<(f64, f64)>, v: Option<(f64, f64)>, rows: &[TableRow]| {
                    let per_fold: Vec<String> = folds
                        .iter()
                        .map(|f| {
                            rows.iter()
                                .find(|r| r.fold == *f)
                                .map_or("–".to_string(), |r| format!("{:.2}", r.position_mean))
                        })
                        .collect();
                    format!(
                        "| {span} | {label} | {} | {} | {} | {} | {} |\n",
                        pm(p),
                        pm(v),
                        p.map_or("–".into(), |p| ratio(p.0, self.noise_floor_position_deg)),
                        v.map_or("–".into(), |v| ratio(v.0, self.noise_floor_velocity_deg_s)),
                        per_fold.join(" | ")
                    )
                };
            for c in &self.calibrated {
                s += &line(
                    &format!("{} s", c.seconds),
                    &c.method,
                    c.loo_position,
                    c.loo_velocity,
                    &c.rows,
                );
            }
            for b in &self.calibrated_baselines {
                let label = format!("baseline: {}", baseline_label(&b.baseline));
                s += &line("–", &label, b.loo_position, b.loo_velocity, &b.rows);
            }
        }
        if !self.identity.is_empty() {
            s += "\nKnown patients: the all-dyads model (with identity, when trained) and a calibration per patient (output corrections, or its heads refit), fitted on that patient's training windows (`none`: without):\n\n\
                  | model | calibration | position (deg) | velocity (deg/s) | pos / floor | vel / floor |\n|---|---|---|---|---|---|\n";
            for r in &self.identity {
                s += &format!(
                    "| {} | {} | {:.2} ± {:.2} | {:.2} ± {:.2} | {} | {} |\n",
                    fold_label(&r.row.fold),
                    r.method,
                    r.row.position_mean,
                    r.row.position_std,
                    r.row.velocity_mean,
                    r.row.velocity_std,
                    ratio(r.row.position_mean, self.noise_floor_position_deg),
                    ratio(r.row.velocity_mean, self.noise_floor_velocity_deg_s),
                );
            }
        }
        s
    }

    /// The bands of one fold: what the first rows' short history costs, and the horizons.
    fn row_bands_markdown(&self, fold: &str) -> String {
        let bands: Vec<&RowBand> = self.row_bands.iter().filter(|b| b.fold == fold).collect();
        if bands.is_empty() {
            return String::new();
        }
        let ratio = |v: f64, f: Option<f64>| f.map_or("–".to_string(), |f| format!("{:.2}×", v / f));
        let mut s = format!(
            "\n{} by output row (row r has seen the first r + 1 input samples):\n\n\
             | rows | position (deg) | velocity (deg/s) | pos / floor | vel / floor |\n|---|---|---|---|---|\n",
            fold_label(fold)
        );
        for b in bands {
            let rows = match b.horizon {
                Some(h) => format!("{} (horizon {h})", b.rows),
                None => b.rows.clone(),
            };
            s += &format!(
                "| {rows} | {:.2} | {:.2} | {} | {} |\n",
                b.position_deg,
                b.velocity_deg_s,
                ratio(b.position_deg, self.noise_floor_position_deg),
                ratio(b.velocity_deg_s, self.noise_floor_velocity_deg_s)
            );
        }
        s
    }

    /// One line per model and fold, as the Markdown: `model` is `lstm`, the baseline's name,
    /// `calibrated_<span>s_<method>` (the held-out patients after calibration),
    /// `calibrated_test_<baseline>` (a baseline on the calibration's test windows) or
    /// `identity_<method>` (the all-dyads model per known patient); fold `across_folds` is a
    /// model's mean ± std over the leave-one-out folds (no per-joint values). Then model
    /// `lstm_rows`: each fold's rMSE over a band of output rows (`rows`, with the `horizon` of a
    /// single row at or after the newest input; joint averages, no std).
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "model,fold,position_mean_deg,position_std_deg,velocity_mean_deg_s,velocity_std_deg_s,\
             position_j1_deg,position_j2_deg,position_j3_deg,position_j4_deg,\
             velocity_j1_deg_s,velocity_j2_deg_s,velocity_j3_deg_s,velocity_j4_deg_s,\
             position_floor_ratio,velocity_floor_ratio,rows,horizon\n",
        );
        let num = |v: f64| format!("{v:.6}");
        let opt = |v: Option<f64>| v.map_or(String::new(), num);
        let across = |p: Option<(f64, f64)>, v: Option<(f64, f64)>| p.zip(v);
        let calibrated = self
            .calibrated
            .iter()
            .map(|c| {
                let model = format!("calibrated_{}s_{}", c.seconds, c.method);
                (model, &c.rows, across(c.loo_position, c.loo_velocity))
            })
            .chain(self.calibrated_baselines.iter().map(|b| {
                let model = format!("calibrated_test_{}", b.baseline);
                (model, &b.rows, across(b.loo_position, b.loo_velocity))
            }));
        let identity: Vec<(String, Vec<TableRow>)> = self
            .identity
            .iter()
            .map(|r| (format!("identity_{}", r.method), vec![r.row.clone()]))
            .collect();
        let models: Vec<(String, &Vec<TableRow>, AcrossFolds)> = std::iter::once((
            "lstm".to_string(),
            &self.rows,
            across(self.loo_position, self.loo_velocity),
        ))
        .chain(self.baselines.iter().map(|b| {
            (
                b.baseline.clone(),
                &b.rows,
                across(b.loo_position, b.loo_velocity),
            )
        }))
        .chain(calibrated)
        .chain(identity.iter().map(|(m, rows)| (m.clone(), rows, None)))
        .collect();
        for (model, rows, loo) in models {
            for r in rows {
                let vals: Vec<String> = [r.position_mean, r.position_std, r.velocity_mean, r.velocity_std]
                    .iter()
                    .chain(&r.position_deg)
                    .chain(&r.velocity_deg_s)
                    .map(|v| num(*v))
                    .collect();
                s += &format!(
                    "{model},{},{},{},{},,\n",
                    r.fold,
                    vals.join(","),
                    opt(r.position_floor_ratio),
                    opt(r.velocity_floor_ratio)
                );
            }
            if let Some(((pm, ps), (vm, vs))) = loo {
                s += &format!(
                    "{model},across_folds,{},{},{},{},,,,,,,,,{},{},,\n",
                    num(pm),
                    num(ps),
                    num(vm),
                    num(vs),
                    opt(self.noise_floor_position_deg.map(|f| pm / f)),
                    opt(self.noise_floor_velocity_deg_s.map(|f| vm / f)),
                );
            }
        }
        for b in &self.row_bands {
            s += &format!(
                "lstm_rows,{},{},,{},,,,,,,,,,{},{},{},{}\n",
                b.fold,
                num(b.position_deg),
                num(b.velocity_deg_s),
                opt(self.noise_floor_position_deg.map(|f| b.position_deg / f)),
                opt(self.noise_floor_velocity_deg_s.map(|f| b.velocity_deg_s / f)),
                b.rows,
                b.horizon.map_or(String::new(), |h| h.to_string()),
            );
        }
        s
    }

    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).expect("table serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_orders_folds_and_averages_joints() {
        let mut rows = Vec::new();
        for (fold, base) in [
            ("PT2", 6.0),
            ("identity", 3.0),
            ("all", 4.0),
            ("PT1", 5.0),
            ("PT10", 7.0),
        ] {
            for j in 1..=4 {
                rows.push((
                    "st_rmse".to_string(),
                    base + j as f64 * 0.1,
                    format!(r#"{{"fold":"{fold}","joint":"{j}","quantity":"position","unit":"deg"}}"#),
                ));
                rows.push((
                    "st_rmse".to_string(),
                    10.0 * base,
                    format!(r#"{{"fold":"{fold}","joint":"{j}","quantity":"velocity","unit":"deg/s"}}"#),
                ));
            }
        }
        for j in 1..=4 {
            rows.push((
                "noise_floor".into(),
                2f64.to_radians(),
                format!(r#"{{"joint":"{j}","unit":"rad"}}"#),
            ));
            rows.push((
                "noise_floor".into(),
                5f64.to_radians(),
                format!(r#"{{"joint":"{j}","unit":"rad/s"}}"#),
            ));
        }
        let t = st_table(rows.iter().map(|(k, v, l)| (k.as_str(), *v, l.as_str()))).unwrap();
        let folds: Vec<&str> = t.rows.iter().map(|r| r.fold.as_str()).collect();
        assert_eq!(folds, ["all", "identity", "PT1", "PT2", "PT10"]);
        assert!((t.rows[0].position_mean - 4.25).abs() < 1e-12);
        assert!((t.rows[0].position_floor_ratio.unwrap() - 4.25 / 2.0).abs() < 1e-9);
        let (m, s) = t.loo_position.unwrap();
        assert!((m - 6.25).abs() < 1e-12 && (s - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(t
            .markdown()
            .contains("| all dyads | 4.25 ± 0.11 | 40.00 ± 0.00 |"));
        assert!(t
            .markdown()
            .contains("| all dyads, with identity | 3.25 ± 0.11 | 30.00 ± 0.00 |"));
        // Five folds and the across-folds row of PT1, PT2, PT10.
        assert_eq!(t.csv().lines().count(), 7);
        assert!(t
            .csv()
            .lines()
            .any(|l| l.starts_with("lstm,across_folds,6.250000,0.816497,")));
        assert!(t.csv().lines().nth(1).unwrap().starts_with("lstm,all,4.25"));
        assert!(t.baselines.is_empty());
        assert!(t.row_bands.is_empty() && !t.markdown().contains("by output row"));
        assert!(st_table(std::iter::empty()).is_none());
    }

    #[test]
    fn row_bands_sort_by_fold_and_row_and_show_the_all_dyads_model() {
        let mut rows = vec![(
            "st_rmse".to_string(),
            3.0,
            r#"{"fold":"all","joint":"1","quantity":"position"}"#.to_string(),
        )];
        for (fold, band, horizon, p) in [
            ("PT1", "0", None, 9.0),
            ("all", "24", Some(0), 3.5),
            ("all", "10-49", None, 3.0),
            ("all", "1-9", None, 6.0),
            ("all", "0", None, 10.0),
        ] {
            for (q, v) in [("position", p), ("velocity", 10.0 * p)] {
                let h = horizon.map_or(String::new(), |h: i64| format!(r#","horizon":"{h}""#));
                rows.push((
                    "st_rmse_rows".to_string(),
                    v,
                    format!(r#"{{"fold":"{fold}","rows":"{band}","quantity":"{q}"{h}}}"#),
                ));
            }
        }
        let t = st_table(rows.iter().map(|(k, v, l)| (k.as_str(), *v, l.as_str()))).unwrap();
        let order: Vec<(&str, &str)> = t
            .row_bands
            .iter()
            .map(|b| (b.fold.as_str(), b.rows.as_str()))
            .collect();
        assert_eq!(
            order,
            [
                ("all", "0"),
                ("all", "1-9"),
                ("all", "10-49"),
                ("all", "24"),
                ("PT1", "0")
            ]
        );
        assert_eq!(t.row_bands[3].horizon, Some(0));
        assert_eq!(t.row_bands[3].velocity_deg_s, 35.0);
        let md = t.markdown();
        assert!(md.contains("all dyads by output row"), "{md}");
        assert!(md.contains("| 24 (horizon 0) | 3.50 | 35.00 | – | – |"), "{md}");
        assert!(
            !md.contains("| 0 | 9.00"),
            "only the all-dyads model's bands: {md}"
        );
        assert!(t.json().contains("\"row_bands\""));
        // The CSV has every fold's bands, each with its rows and horizon.
        let csv = t.csv();
        assert!(
            csv.lines()
                .any(|l| l == "lstm_rows,all,3.500000,,35.000000,,,,,,,,,,,,24,0"),
            "{csv}"
        );
        assert_eq!(
            csv.lines().filter(|l| l.starts_with("lstm_rows,")).count(),
            t.row_bands.len()
        );
    }

    #[test]
    fn baselines_get_their_own_rows_on_the_same_folds() {
        let mut rows = Vec::new();
        for (key, baseline, base) in [
            ("st_rmse", "", 2.0),
            ("st_baseline_rmse", "phase_mean", 8.0),
            ("st_baseline_rmse", "mirrored_copy", 20.0),
        ] {
            for (fold, extra) in [("all", 0.0), ("PT1", 1.0), ("PT2", 3.0)] {
                for j in 1..=4 {
                    for q in ["position", "velocity"] {
                        rows.push((
                            key.to_string(),
                            base + extra,
                            format!(r#"{{"fold":"{fold}","joint":"{j}","quantity":"{q}","baseline":"{baseline}"}}"#),
                        ));
                    }
                }
            }
        }
        let t = st_table(rows.iter().map(|(k, v, l)| (k.as_str(), *v, l.as_str()))).unwrap();
        let names: Vec<&str> = t.baselines.iter().map(|b| b.baseline.as_str()).collect();
        assert_eq!(names, ["mirrored_copy", "phase_mean"]);
        assert_eq!(t.rows.len(), 3);
        let phase = &t.baselines[1];
        assert_eq!(phase.rows[0].fold, "all");
        assert!((phase.rows[0].position_mean - 8.0).abs() < 1e-12);
        assert_eq!(phase.loo_position, Some((10.0, 1.0)));
        let md = t.markdown();
        assert!(
            md.contains("| baseline: per-phase mean, all dyads | 8.00 ± 0.00 |"),
            "{md}"
        );
        assert!(
            md.contains("| baseline: mirrored patient copy, across leave-one-out folds | 22.00 ± 1.00 |"),
            "{md}"
        );
        let csv = t.csv();
        // Three models of three folds, each with its across-folds row.
        assert_eq!(csv.lines().count(), 1 + 3 * (3 + 1), "{csv}");
        assert!(
            csv.lines().any(|l| l.starts_with("phase_mean,PT2,11.000000")),
            "{csv}"
        );
        assert!(
            csv.lines()
                .any(|l| l.starts_with("mirrored_copy,across_folds,22.000000,1.000000,")),
            "{csv}"
        );
    }

    #[test]
    fn calibration_rows_sort_by_span_and_method_and_average_over_the_folds() {
        let mut rows = vec![(
            "st_rmse".to_string(),
            3.0,
            r#"{"fold":"all","joint":"1","quantity":"position"}"#.to_string(),
        )];
        let mut add = |key: &str, extra: &str, fold: &str, v: f64| {
            for j in 1..=4 {
                for (q, scale) in [("position", 1.0), ("velocity", 10.0)] {
                    rows.push((
                        key.to_string(),
                        v * scale,
                        format!(r#"{{"fold":"{fold}","joint":"{j}","quantity":"{q}"{extra}}}"#),
                    ));
                }
            }
        };
        for (seconds, method, base) in [
            ("60", "offset", 3.0),
            ("0", "none", 5.0),
            ("60", "affine", 3.5),
            ("7.5", "offset", 4.0),
        ] {
            let extra = format!(r#","seconds":"{seconds}","method":"{method}""#);
            add("st_calibrated_rmse", &extra, "PT1", base);
            add("st_calibrated_rmse", &extra, "PT2", base + 2.0);
        }
        add(
            "st_calibrated_baseline_rmse",
            r#","baseline":"phase_mean""#,
            "PT1",
            9.0,
        );
        add(
            "st_calibrated_baseline_rmse",
            r#","baseline":"phase_mean""#,
            "PT2",
            11.0,
        );
        add("st_identity_rmse", r#","method":"offset""#, "all", 2.0);
        add("st_identity_rmse", r#","method":"none""#, "all", 3.0);
        add("st_identity_rmse", r#","method":"none""#, "identity", 1.5);
        for j in 1..=4 {
            for (unit, v) in [("rad", 1.0f64), ("rad/s", 10.0)] {
                rows.push((
                    "noise_floor".into(),
                    v.to_radians(),
                    format!(r#"{{"joint":"{j}","unit":"{unit}"}}"#),
                ));
            }
        }
        let t = st_table(rows.iter().map(|(k, v, l)| (k.as_str(), *v, l.as_str()))).unwrap();
        let order: Vec<(&str, &str)> = t
            .calibrated
            .iter()
            .map(|c| (c.seconds.as_str(), c.method.as_str()))
            .collect();
        assert_eq!(
            order,
            [
                ("0", "none"),
                ("7.5", "offset"),
                ("60", "affine"),
                ("60", "offset")
            ]
        );
        assert_eq!(t.calibrated[3].loo_position, Some((4.0, 1.0)));
        assert_eq!(t.calibrated[3].rows.len(), 2);
        assert_eq!(t.calibrated_baselines[0].loo_position, Some((10.0, 1.0)));
        let methods: Vec<(&str, &str)> = t
            .identity
            .iter()
            .map(|r| (r.row.fold.as_str(), r.method.as_str()))
            .collect();
        assert_eq!(
            methods,
            [("all", "none"), ("all", "offset"), ("identity", "none")]
        );
        let md = t.markdown();
        assert!(md.contains("those after its first 60 s"), "{md}");
        assert!(
            md.contains("| 60 s | offset | 4.00 ± 1.00 | 40.00 ± 10.00 | 4.00× | 4.00× | 3.00 | 5.00 |"),
            "{md}"
        );
        assert!(
            md.contains("| – | baseline: per-phase mean | 10.00 ± 1.00 |"),
            "{md}"
        );
        assert!(
            md.contains("| all dyads | offset | 2.00 ± 0.00 | 20.00 ± 0.00 | 2.00× | 2.00× |"),
            "{md}"
        );
        assert!(
            md.contains("| all dyads, with identity | none | 1.50 ± 0.00 | 15.00 ± 0.00 | 1.50× | 1.50× |"),
            "{md}"
        );
        let csv = t.csv();
        assert!(
            csv.lines()
                .any(|l| l.starts_with("calibrated_60s_offset,PT2,5.000000")),
            "{csv}"
        );
        assert!(
            csv.lines().any(|l| l.starts_with("identity_offset,all,2.000000")),
            "{csv}"
        );
        assert!(
            csv.lines()
                .any(|l| l.starts_with("calibrated_test_phase_mean,PT1,9.000000")),
            "{csv}"
        );
    }
}
