//! Which windows train, validate and test a model.

use crate::build::WindowSet;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Fold {
    /// Every dyad, split chronologically 70/20/10 within each.
    AllDyads,
    /// Train and validate on the other dyads, test on this one.
    LeaveOut(u32),
    /// The all-dyads split, for the model that also takes the patient's identity.
    Identity,
}

impl Fold {
    /// `all`, `identity`, or PTk for the k-th of `dyads` (the experiment's dyads in order).
    pub fn name(self, dyads: &[u32]) -> String {
        match self {
            Fold::AllDyads => "all".into(),
            Fold::Identity => "identity".into(),
            Fold::LeaveOut(d) => format!("PT{}", dyads.iter().position(|x| *x == d).map_or(0, |i| i + 1)),
        }
    }

    /// The inverse of [`Fold::name`]; `None` for a name that is neither.
    pub fn from_name(name: &str, dyads: &[u32]) -> Option<Fold> {
        match name.strip_prefix("PT").map(str::parse::<usize>) {
            None if name == "all" => Some(Fold::AllDyads),
            None if name == "identity" => Some(Fold::Identity),
            Some(Ok(k)) if (1..=dyads.len()).contains(&k) => Some(Fold::LeaveOut(dyads[k - 1])),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Validation,
    Test,
}

#[derive(Clone, Debug, Default)]
pub struct FoldSplit {
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
    pub test: Vec<usize>,
}

/// Chronological 70/20/10 position of each window within its dyad.
fn chronological(set: &WindowSet) -> Vec<Split> {
    let mut count: BTreeMap<u32, usize> = BTreeMap::new();
    for d in &set.window_dyad {
        *count.entry(*d).or_default() += 1;
    }
    let mut seen: BTreeMap<u32, usize> = BTreeMap::new();
    set.window_dyad
        .iter()
        .map(|d| {
            let rank = seen.entry(*d).or_default();
            let frac = *rank as f64 / count[d] as f64;
            *rank += 1;
            if frac < 0.7 {
                Split::Train
            } else if frac < 0.9 {
                Split::Validation
            } else {
                Split::Test
            }
        })
        .collect()
}

/// The windows of each split for `fold`. Windows of neighbouring splits within a dyad may
/// share samples at the boundary (by at most one window); the held-out dyad of a leave-one-out
/// fold shares none.
pub fn fold_split(set: &WindowSet, fold: Fold) -> FoldSplit {
    let chrono = chronological(set);
    let mut s = FoldSplit::default();
    for (i, (&d, &c)) in set.window_dyad.iter().zip(&chrono).enumerate() {
        match fold {
            Fold::AllDyads | Fold::Identity => match c {
                Split::Train => s.train.push(i),
                Split::Validation => s.validation.push(i),
                Split::Test => s.test.push(i),
            },
            Fold::LeaveOut(k) if d == k => s.test.push(i),
            Fold::LeaveOut(_) => match c {
                Split::Train => s.train.push(i),
                Split::Validation => s.validation.push(i),
                Split::Test => {}
            },
        }
    }
    s
}

/// A held-out patient's windows for per-patient calibration (issue 21): per calibration span
/// the windows lying wholly within the patient's first `seconds` of data, and the test windows,
/// which start after the longest span ends. The test windows are the same whatever the span,
/// so the rows of a table compare; every calibration window ends before every test window
/// starts, and none shares a sample with one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CalibrationSplit {
    /// (seconds, windows), in the order asked for.
    pub spans: Vec<(f64, Vec<usize>)>,
    pub test: Vec<usize>,
}

/// Where each of `dyad`'s rows lies in its data: samples recorded before it, across the
/// dyad's sessions and episodes in order (gaps between episodes do not count).
struct Elapsed {
    /// (first row, rows, samples before the segment) per segment of the dyad.
    segments: Vec<(usize, usize, usize)>,
}

impl Elapsed {
    fn of(set: &WindowSet, dyad: u32) -> Elapsed {
        let mut before = 0;
        let mut segments: Vec<(usize, usize, usize)> = Vec::new();
        for seg in set.segments.iter().filter(|s| s.dyad == dyad) {
            segments.push((seg.first_row, seg.rows, before));
            before += seg.rows;
        }
        segments.sort();
        Elapsed { segments }
    }

    /// Samples of the dyad recorded before `row` (a row of one of its segments).
    fn at(&self, row: usize) -> usize {
        let i = self.segments.partition_point(|(first, _, _)| *first <= row);
        let (first, _, before) = self.segments[i.saturating_sub(1)];
        before + row.saturating_sub(first)
    }
}

/// The first and last row window `i` reads, inputs and targets together.
fn window_rows(set: &WindowSet, i: usize) -> (usize, usize) {
    let w = set.params.window;
    let (end, target) = (set.window_end_row[i], set.target_start(i));
    ((end + 1 - w).min(target), end.max(target + w - 1))
}

/// The calibration and test windows of `dyad` for calibration spans of `seconds` each (see
/// [`CalibrationSplit`]); spans are counted in samples at the set's rate, from the dyad's
/// first sample.
pub fn calibration_split(set: &WindowSet, dyad: u32, seconds: &[f64]) -> CalibrationSplit {
    let samples = |s: f64| (s.max(0.0) * set.rate_hz).round() as usize;
    let longest = seconds.iter().copied().map(samples).max().unwrap_or(0);
    let elapsed = Elapsed::of(set, dyad);
    let mine: Vec<(usize, usize, usize)> = (0..set.len())
        .filter(|&i| set.window_dyad[i] == dyad)
        .map(|i| {
            let (first, last) = window_rows(set, i);
            (i, elapsed.at(first), elapsed.at(last))
        })
        .collect();
    CalibrationSplit {
        spans: seconds
            .iter()
            .map(|&s| {
                let span = samples(s);
                let windows = mine.iter().filter(|w| w.2 < span).map(|w| w.0).collect();
                (s, windows)
            })
            .collect(),
        test: mine.iter().filter(|w| w.1 >= longest).map(|w| w.0).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fold_names_round_trip_and_unknown_names_are_none() {
        let dyads = [3, 9, 11];
        for fold in [Fold::AllDyads, Fold::LeaveOut(3), Fold::LeaveOut(11)] {
            assert_eq!(Fold::from_name(&fold.name(&dyads), &dyads), Some(fold));
        }
        assert_eq!(Fold::LeaveOut(9).name(&dyads), "PT2");
        for bad in ["PT0", "PT4", "PTx", "All", ""] {
            assert_eq!(Fold::from_name(bad, &dyads), None, "{bad}");
        }
    }

    fn set(rows: usize, rate_hz: f64) -> WindowSet {
        let params = crate::WindowParams {
            window: 50,
            shift: 3,
            target_offset: -24,
        };
        WindowSet::single_segment(params, rate_hz, vec![0.0; rows * crate::build::COLUMNS])
    }

    #[test]
    fn a_set_of_dyads_windows_each_dyad_as_its_own_segment() {
        let params = crate::WindowParams::default();
        let rows = |n: usize, v: f32| vec![v; n * crate::build::COLUMNS];
        let one = WindowSet::single_segment(params.clone(), 333.0, rows(400, 0.0));
        let two = WindowSet::of_dyads(params, 333.0, vec![(4, rows(400, 0.0)), (9, rows(300, 1.0))]);
        let count = |d: u32| two.window_dyad.iter().filter(|x| **x == d).count();
        assert_eq!(count(4), one.len());
        assert_eq!(two.segments[1].first_row, 400);
        for (i, d) in two.window_dyad.iter().enumerate() {
            let seg = two.segments.iter().find(|s| s.dyad == *d).unwrap();
            let (end, target) = (two.window_end_row[i], two.target_start(i));
            assert!(
                end + 1 >= seg.first_row + 50 && target + 50 <= seg.first_row + seg.rows,
                "window {i}"
            );
            assert_eq!(two.at(end, 0), if *d == 9 { 1.0 } else { 0.0 });
        }
        // Every split of the all-dyads fold takes windows of both.
        let split = fold_split(&two, Fold::AllDyads);
        assert!([4, 9]
            .iter()
            .all(|d| split.test.iter().any(|&i| two.window_dyad[i] == *d)));
    }

    #[test]
    fn calibration_windows_come_before_the_test_windows_and_share_no_sample() {
        let mut s = set(3000, 100.0);
        // Three episodes of the held-out dyad (rows 0..1000 are one, 1000..3000 two more, split
        // where no window crosses) and none of another dyad.
        s.segments = vec![
            crate::Segment {
                dyad: 1,
                session: 1,
                episode: 1,
                first_row: 0,
                rows: 1000,
            },
            crate::Segment {
                dyad: 1,
                session: 1,
                episode: 2,
                first_row: 1000,
                rows: 1000,
            },
            crate::Segment {
                dyad: 1,
                session: 2,
                episode: 1,
                first_row: 2000,
                rows: 1000,
            },
        ];
        let keep: Vec<usize> = (0..s.len())
            .filter(|&i| {
                let (a, b) = window_rows(&s, i);
                a / 1000 == b / 1000
            })
            .collect();
        s.window_end_row = keep.iter().map(|&i| s.window_end_row[i]).collect();
        s.window_dyad = vec![1; keep.len()];
        let seconds = [0.0, 3.0, 12.0, 5.0];
        let split = calibration_split(&s, 1, &seconds);
        assert_eq!(split.spans.iter().map(|x| x.0).collect::<Vec<_>>(), seconds);
        assert!(split.spans[0].1.is_empty(), "0 s calibrates on nothing");
        let test_first = split.test.iter().map(|&i| window_rows(&s, i).0).min().unwrap();
        // 12 s = 1,200 samples: the test windows start in the second episode, 200 rows in.
        assert_eq!(test_first, 1200);
        for (sec, windows) in &split.spans {
            let last = windows.iter().map(|&i| window_rows(&s, i).1).max();
            if let Some(last) = last {
                assert!(
                    last < test_first,
                    "{sec} s: row {last} is not before {test_first}"
                );
                assert!(last < (sec * 100.0) as usize, "{sec} s: row {last}");
            }
            assert!(windows.iter().all(|i| !split.test.contains(i)), "{sec} s");
            assert!(windows.windows(2).all(|w| w[0] < w[1]), "in time order");
        }
        // Longer spans hold more windows, and each holds the shorter ones'.
        let n = |k: usize| split.spans[k].1.len();
        assert!(n(1) < n(3) && n(3) < n(2), "{} {} {}", n(1), n(3), n(2));
        assert!(split.spans[1].1.iter().all(|i| split.spans[2].1.contains(i)));
        // The last 3 s window ends at row 299 at the latest.
        assert!(split.spans[1].1.iter().all(|&i| window_rows(&s, i).1 < 300));
        // The same test windows whatever spans are asked for, as long as the longest is the same.
        assert_eq!(calibration_split(&s, 1, &[12.0]).test, split.test);
        assert!(
            calibration_split(&s, 2, &seconds).test.is_empty(),
            "another dyad has none here"
        );
    }
}
