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
}

impl Fold {
    /// `all`, or PTk for the k-th of `dyads` (the experiment's dyads in order).
    pub fn name(self, dyads: &[u32]) -> String {
        match self {
            Fold::AllDyads => "all".into(),
            Fold::LeaveOut(d) => format!("PT{}", dyads.iter().position(|x| *x == d).map_or(0, |i| i + 1)),
        }
    }

    /// The inverse of [`Fold::name`]; `None` for a name that is neither.
    pub fn from_name(name: &str, dyads: &[u32]) -> Option<Fold> {
        match name.strip_prefix("PT").map(str::parse::<usize>) {
            None if name == "all" => Some(Fold::AllDyads),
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
            Fold::AllDyads => match c {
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
}
