use crate::data::check_rows;
use crate::{fit, GmmError, Mixture, ValidGmmParams};

/// Fits one mixture per candidate number of components on `train` and keeps the one with the
/// highest mean log-likelihood on `valid` (the first of equals). Returns it with every
/// (components, validation mean log-likelihood) pair, in the order of `candidates`.
pub fn select_components(
    train: &[Vec<f64>],
    valid: &[Vec<f64>],
    candidates: &[usize],
    params: &ValidGmmParams,
) -> Result<(Mixture, Vec<(usize, f64)>), GmmError> {
    if candidates.is_empty() {
        return Err(GmmError::InvalidParameter {
            name: "candidates",
            value: "[]".into(),
            fix: "list at least one number of components, e.g. [2, 4, 6, 8, 10]".into(),
        });
    }
    // Checked before any fit, so that a bad validation set does not cost the whole search.
    let (train_dims, valid_dims) = (check_rows(train, "train")?, check_rows(valid, "valid")?);
    if train_dims != valid_dims {
        return Err(GmmError::Shape {
            what: "valid",
            problem: format!("rows have {valid_dims} columns but train rows have {train_dims}"),
        });
    }
    let mut scores = Vec::with_capacity(candidates.len());
    let mut best: Option<(f64, Mixture)> = None;
    for &k in candidates {
        let mixture = fit(train, &params.with_components(k)?)?;
        let ll = mixture.mean_log_likelihood(valid);
        scores.push((k, ll));
        if best.as_ref().is_none_or(|(best_ll, _)| ll > *best_ll) {
            best = Some((ll, mixture));
        }
    }
    Ok((best.expect("candidates is not empty").1, scores))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{synthetic, GmmParams};

    #[test]
    fn picks_the_candidate_with_the_best_validation_likelihood() {
        let t = synthetic::truth();
        let (train, valid) = (t.sample(2000, 2), t.sample(1000, 3));
        let params = GmmParams::default().validate().unwrap();
        let (best, scores) = select_components(&train, &valid, &[1, 4], &params).unwrap();
        assert_eq!(scores.iter().map(|s| s.0).collect::<Vec<_>>(), vec![1, 4]);
        // One Gaussian cannot fit four separated clusters.
        assert!(scores[1].1 > scores[0].1 + 0.1, "{scores:?}");
        assert_eq!(best.components(), 4);
        assert_eq!(best.mean_log_likelihood(&valid), scores[1].1);
    }

    #[test]
    fn rejects_empty_candidates_and_mismatched_validation_rows() {
        let t = synthetic::truth();
        let train = t.sample(100, 2);
        let params = GmmParams::default().validate().unwrap();
        let err = select_components(&train, &train, &[], &params).unwrap_err();
        assert!(err.to_string().starts_with("`candidates` = []"), "{err}");
        let narrow: Vec<Vec<f64>> = train.iter().map(|r| r[..3].to_vec()).collect();
        let err = select_components(&train, &narrow, &[2], &params).unwrap_err();
        assert!(err.to_string().contains("valid: rows have 3 columns"), "{err}");
        let err = select_components(&train, &train, &[2, 0], &params).unwrap_err();
        assert!(err.to_string().starts_with("`components` = 0"), "{err}");
    }
}
