//! The outliers stage: removes the pairs "outside the 90th percentile", as in the paper.
//!
//! The statistic, per dyad and patient leg: for the patient stride and the therapist stride of
//! a pair, the RMS distance (hip and knee together) to the median stride of its dyad, leg and
//! owner, divided by the median of those distances; and the stride duration's distance to the
//! median duration in robust standard deviations (1.4826·MAD). The pair's score is the
//! Euclidean norm of the three; pairs above the group's `percentile` of scores are removed
//! together. Medians rather than means, so the abnormal strides themselves do not move the
//! reference they are measured against.

use crate::error::StridesError;
use crate::segment::patient_leg;
use crate::table::{read_strides, write_strides, Leg, Owner, Stride};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

pub const KEPT_FILE: &str = "strides.parquet";
pub const OUTLIER_REPORT_FILE: &str = "outlier_report.json";

pub use dyad_params::outliers::OutlierParams;

/// Outlier parameters that passed [`OutlierParams::validate`].
pub type ValidOutlierParams = dyad_params::Valid<OutlierParams>;

#[derive(Clone, Debug, Serialize)]
pub struct GroupReport {
    pub dyad: u32,
    /// The patient leg of the pairs.
    pub leg: Leg,
    pub kept: usize,
    pub removed: usize,
    pub score_threshold: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RemovedPair {
    pub pair: u64,
    pub dyad: u32,
    pub session: u32,
    pub leg: Leg,
    pub start_s: f64,
    pub duration_s: f64,
    pub score: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct OutlierReport {
    pub params: OutlierParams,
    pub statistic: &'static str,
    pub groups: Vec<GroupReport>,
    pub kept_pairs: usize,
    pub removed_pairs: usize,
    pub removed: Vec<RemovedPair>,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `p`-th percentile (0..100), linear between order statistics.
fn percentile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let x = (v.len() - 1) as f64 * p / 100.0;
    let (i, w) = (x.floor() as usize, x - x.floor());
    if i + 1 < v.len() {
        v[i] * (1.0 - w) + v[i + 1] * w
    } else {
        v[i]
    }
}

fn samples(s: &Stride) -> impl Iterator<Item = f64> + '_ {
    s.hip_rad.iter().chain(&s.knee_rad).copied()
}

/// Scores of the pairs of one group (all strides of one dyad and patient leg).
fn scores(pairs: &[(&Stride, &Stride)]) -> Vec<f64> {
    let mut distance_terms: Vec<Vec<f64>> = Vec::new();
    for pick in [0usize, 1] {
        let strides: Vec<&Stride> = pairs.iter().map(|p| if pick == 0 { p.0 } else { p.1 }).collect();
        let rows: Vec<Vec<f64>> = strides.iter().map(|s| samples(s).collect()).collect();
        let n = rows[0].len();
        let reference: Vec<f64> = (0..n)
            .map(|k| median(rows.iter().map(|r| r[k]).collect()))
            .collect();
        let d: Vec<f64> = rows
            .iter()
            .map(|r| {
                (r.iter()
                    .zip(&reference)
                    .map(|(x, m)| (x - m).powi(2))
                    .sum::<f64>()
                    / n as f64)
                    .sqrt()
            })
            .collect();
        let scale = median(d.clone()).max(1e-12);
        distance_terms.push(d.iter().map(|x| x / scale).collect());
    }
    let durations: Vec<f64> = pairs.iter().map(|p| p.0.duration_s).collect();
    let med = median(durations.clone());
    let mad = 1.4826 * median(durations.iter().map(|d| (d - med).abs()).collect());
    let mad = mad.max(1e-3);
    (0..pairs.len())
        .map(|i| {
            let dur = (durations[i] - med) / mad;
            (distance_terms[0][i].powi(2) + distance_terms[1][i].powi(2) + dur * dur).sqrt()
        })
        .collect()
}

/// Reads `input/strides.parquet`, writes the kept pairs to `out/strides.parquet` and the
/// report to `out/outlier_report.json`.
pub fn remove_outliers(
    input: &Path,
    out: &Path,
    params: &ValidOutlierParams,
) -> Result<OutlierReport, StridesError> {
    let strides = read_strides(&input.join(crate::segment::STRIDES_FILE))?;
    let p = params.get();
    let mut by_pair: BTreeMap<u64, [Option<&Stride>; 2]> = BTreeMap::new();
    for s in &strides {
        by_pair.entry(s.pair).or_default()[(s.owner == Owner::Therapist) as usize] = Some(s);
    }
    let mut groups: BTreeMap<(u32, Leg), Vec<(&Stride, &Stride)>> = BTreeMap::new();
    for (_, [pt, th]) in by_pair {
        if let (Some(pt), Some(th)) = (pt, th) {
            groups
                .entry((pt.dyad, patient_leg(pt)))
                .or_default()
                .push((pt, th));
        }
    }
    let mut keep: std::collections::BTreeSet<u64> = Default::default();
    let mut report = OutlierReport {
        params: p.clone(),
        statistic: "per dyad and patient leg: norm of (patient RMS distance to the median stride / its median, \
                    therapist RMS distance to the median stride / its median, duration distance to the median in robust SDs); \
                    pairs above the percentile are removed together",
        groups: vec![],
        kept_pairs: 0,
        removed_pairs: 0,
        removed: vec![],
    };
    for ((dyad, leg), pairs) in &groups {
        let sc = scores(pairs);
        let threshold = percentile(sc.clone(), p.percentile);
        let mut g = GroupReport {
            dyad: *dyad,
            leg: *leg,
            kept: 0,
            removed: 0,
            score_threshold: threshold,
        };
        for ((pt, _), &score) in pairs.iter().zip(&sc) {
            if score <= threshold {
                keep.insert(pt.pair);
                g.kept += 1;
            } else {
                g.removed += 1;
                report.removed.push(RemovedPair {
                    pair: pt.pair,
                    dyad: pt.dyad,
                    session: pt.session,
                    leg: pt.leg,
                    start_s: pt.start_s,
                    duration_s: pt.duration_s,
                    score,
                });
            }
        }
        report.kept_pairs += g.kept;
        report.removed_pairs += g.removed;
        report.groups.push(g);
    }
    let kept: Vec<Stride> = strides
        .iter()
        .filter(|s| keep.contains(&s.pair))
        .cloned()
        .collect();
    std::fs::create_dir_all(out).map_err(|e| StridesError::Write {
        path: out.into(),
        message: e.to_string(),
    })?;
    write_strides(&out.join(KEPT_FILE), &kept)?;
    crate::report::write_report(&out.join(OUTLIER_REPORT_FILE), &report)?;
    Ok(report)
}

/// A stride known to be abnormal (the simulator's truth), patient clock.
#[derive(Clone, Debug)]
pub struct KnownAbnormal {
    pub dyad: u32,
    pub session: u32,
    pub leg: Leg,
    pub start_s: f64,
}

/// Of the known abnormal strides that segmentation found (a patient stride of the same dyad,
/// session and leg starting within `tolerance_s`), how many the stage removed: (found, removed).
pub fn abnormal_recall(
    segmented: &[Stride],
    report: &OutlierReport,
    known: &[KnownAbnormal],
    tolerance_s: f64,
) -> (usize, usize) {
    let removed: std::collections::BTreeSet<u64> = report.removed.iter().map(|r| r.pair).collect();
    let mut found = 0;
    let mut hit = 0;
    for k in known {
        let m = segmented.iter().find(|s| {
            s.owner == Owner::Patient
                && s.dyad == k.dyad
                && s.session == k.session
                && s.leg == k.leg
                && (s.start_s - k.start_s).abs() <= tolerance_s
        });
        if let Some(s) = m {
            found += 1;
            hit += removed.contains(&s.pair) as usize;
        }
    }
    (found, hit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_and_median() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(percentile((0..=10).map(f64::from).collect(), 90.0), 9.0);
        assert_eq!(percentile(vec![1.0, 2.0], 50.0), 1.5);
    }
}
