//! The PCA-2 baseline the VAE must beat: the top principal directions of the training strides
//! (per-sample mean removed), reconstruction = mean + projection.

use tch::{Kind, Tensor};

pub struct Pca {
    mean: Tensor,
    /// (100, k) principal directions.
    components: Tensor,
}

fn matrix(rows: &[Vec<f64>]) -> Tensor {
    let n = rows.first().map_or(0, |r| r.len()) as i64;
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Tensor::from_slice(&flat).view([rows.len() as i64, n])
}

fn rows_of(t: &Tensor) -> Vec<Vec<f64>> {
    let (n, m) = (t.size()[0], t.size()[1]);
    let flat: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).flatten(0, -1)).expect("f64 tensor");
    (0..n as usize)
        .map(|i| flat[i * m as usize..(i + 1) * m as usize].to_vec())
        .collect()
}

impl Pca {
    /// Fits `k` components on `train` (rows of equal length).
    pub fn fit(train: &[Vec<f64>], k: usize) -> Pca {
        let x = matrix(train);
        let mean = x.mean_dim(0, true, Kind::Double);
        let c = &x - &mean;
        let cov = c.tr().matmul(&c) / (train.len().max(2) - 1) as f64;
        // Eigenvalues come in ascending order: the last k columns are the top directions.
        let (_, vectors) = cov.linalg_eigh("L");
        let m = vectors.size()[1];
        let components = vectors.narrow(1, m - k as i64, k as i64);
        Pca { mean, components }
    }

    pub fn reconstruct(&self, x: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let c = matrix(x) - &self.mean;
        rows_of(&(c.matmul(&self.components).matmul(&self.components.tr()) + &self.mean))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn data_on_a_plane_is_rebuilt_exactly_by_two_components() {
        let rows: Vec<Vec<f64>> = (0..50)
            .map(|i| {
                let (a, b) = ((i as f64 * 0.37).sin(), (i as f64 * 0.11).cos());
                (0..10)
                    .map(|t| 1.0 + a * t as f64 + b * (t * t) as f64 * 0.1)
                    .collect()
            })
            .collect();
        let pca = Pca::fit(&rows, 2);
        let rec = pca.reconstruct(&rows);
        let err: f64 = rows
            .iter()
            .flatten()
            .zip(rec.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "{err}");
        let one = Pca::fit(&rows, 1).reconstruct(&rows);
        let err1: f64 = rows
            .iter()
            .flatten()
            .zip(one.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err1 > 1e-3, "one component cannot rebuild a plane: {err1}");
    }
}
