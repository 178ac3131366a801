//! The answer of a sweep (issue 25): its combinations ranked by a metric's mean over the
//! leave-one-out folds (lower is better), the best marked, and the best tested against each
//! other combination — the paired Wilcoxon signed-rank test over the folds both have (the one
//! `GET /api/v1/compare` runs) with Holm's step-down correction over those comparisons, so that
//! "better" keeps its meaning when a sweep makes many of them.

use crate::wilcoxon::{signed_rank, SignedRank};

/// One combination's metric per leave-one-out fold (`PT1` → rMSE).
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub folds: Vec<(String, f64)>,
}

impl Candidate {
    /// The mean over the folds; `None` without any.
    pub fn mean(&self) -> Option<f64> {
        (!self.folds.is_empty())
            .then(|| self.folds.iter().map(|(_, v)| v).sum::<f64>() / self.folds.len() as f64)
    }
}

/// A combination's place in the answer.
#[derive(Clone, Debug, PartialEq)]
pub struct Ranked {
    /// Its index in the candidates given.
    pub index: usize,
    pub mean: Option<f64>,
    pub best: bool,
    /// The best against it (this one − the best, fold by fold); `None` for the best, and for a
    /// combination with no fold in common with it or no difference from it.
    pub test: Option<SignedRank>,
    /// The test's p-value after Holm's correction over every comparison that has a test.
    pub p_holm: Option<f64>,
}

/// Holm's step-down adjustment of the p-values `p` (each in 0..=1), in their order: the i-th
/// smallest times (m − i), kept from falling below the one before it, at most 1.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut out = vec![0.0; m];
    let mut floor = 0.0_f64;
    for (rank, &i) in order.iter().enumerate() {
        floor = floor.max(((m - rank) as f64 * p[i]).min(1.0));
        out[i] = floor;
    }
    out
}

/// The candidates by their mean (lowest first; one without folds last), the first best, each
/// other tested against it.
pub fn rank(candidates: &[Candidate]) -> Vec<Ranked> {
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|&a, &b| {
        let key = |i: usize| candidates[i].mean().unwrap_or(f64::INFINITY);
        key(a).total_cmp(&key(b)).then(a.cmp(&b))
    });
    let Some(&best) = order.first().filter(|&&b| candidates[b].mean().is_some()) else {
        return order
            .into_iter()
            .map(|index| Ranked {
                index,
                mean: None,
                best: false,
                test: None,
                p_holm: None,
            })
            .collect();
    };
    let tests: Vec<Option<SignedRank>> = order
        .iter()
        .map(|&i| {
            (i != best)
                .then(|| signed_rank(&differences(&candidates[best], &candidates[i])))
                .flatten()
        })
        .collect();
    let raw: Vec<f64> = tests.iter().flatten().map(|t| t.p_value).collect();
    let mut adjusted = holm(&raw).into_iter();
    order
        .iter()
        .zip(tests)
        .map(|(&index, test)| Ranked {
            index,
            mean: candidates[index].mean(),
            best: index == best,
            p_holm: test.as_ref().and_then(|_| adjusted.next()),
            test,
        })
        .collect()
}

/// `other − best` on each fold both have, in `best`'s fold order.
fn differences(best: &Candidate, other: &Candidate) -> Vec<f64> {
    best.folds
        .iter()
        .filter_map(|(fold, b)| other.folds.iter().find(|(f, _)| f == fold).map(|(_, o)| o - b))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(values: [f64; 8]) -> Candidate {
        Candidate {
            folds: values
                .iter()
                .enumerate()
                .map(|(k, v)| (format!("PT{}", k + 1), *v))
                .collect(),
        }
    }

    #[test]
    fn holm_is_the_step_down_correction() {
        let adjusted = holm(&[0.01, 0.04, 0.03, 0.005]);
        let want = [0.03, 0.06, 0.06, 0.02];
        for (a, w) in adjusted.iter().zip(want) {
            assert!((a - w).abs() < 1e-15, "{adjusted:?}");
        }
        assert_eq!(holm(&[0.5, 0.9]), [1.0, 1.0]);
        assert!(holm(&[]).is_empty());
    }

    /// Expected values from scipy 1.17.1 (`scipy.stats.wilcoxon(other - best)`, its defaults)
    /// and Holm's correction computed in Python on the same folds.
    #[test]
    fn the_best_is_tested_against_each_other_with_holm_as_python_computes_it() {
        let c = [
            candidate([3.1, 3.4, 2.9, 3.8, 3.3, 3.0, 3.6, 3.2]),
            candidate([3.3, 3.9, 3.1, 4.2, 3.2, 3.5, 3.9, 3.6]),
            candidate([3.0, 3.5, 3.0, 3.7, 3.4, 3.1, 3.5, 3.3]),
            candidate([4.1, 4.0, 3.9, 4.6, 4.4, 4.2, 4.5, 4.0]),
        ];
        let r = rank(&c);
        let order: Vec<usize> = r.iter().map(|x| x.index).collect();
        assert_eq!(order, [0, 2, 1, 3], "by mean: 3.2875, 3.3125, 3.5875, 4.2125");
        assert!(r[0].best && r[0].test.is_none() && r[0].p_holm.is_none());
        let scipy = [(12.5, 0.5703125), (1.0, 0.015625), (0.0, 0.0078125)];
        let python_holm = [0.5703125, 0.03125, 0.0234375];
        for ((x, (statistic, p)), h) in r[1..].iter().zip(scipy).zip(python_holm) {
            let t = x.test.as_ref().unwrap();
            assert_eq!(t.statistic, statistic, "{x:?}");
            assert!((t.p_value - p).abs() < 1e-12, "{x:?}");
            assert!((x.p_holm.unwrap() - h).abs() < 1e-12, "{x:?}");
        }
    }

    #[test]
    fn a_combination_without_folds_ranks_last_untested() {
        let none = Candidate { folds: vec![] };
        let r = rank(&[none.clone(), candidate([1.0; 8])]);
        assert_eq!((r[0].index, r[0].best), (1, true));
        assert_eq!((r[1].index, r[1].best, r[1].test.is_none()), (0, false, true));
        let r = rank(&[none]);
        assert!(!r[0].best);
    }
}
