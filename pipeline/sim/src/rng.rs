//! Seeded random streams. Every random quantity comes from a stream derived from the user's
//! seed and a label path (dyad, session, purpose), so adding a new random draw in one place
//! never shifts the draws elsewhere, and sessions can be simulated in parallel.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

pub struct Rng {
    inner: ChaCha8Rng,
    spare_normal: Option<f64>,
}

/// FNV-1a over the labels, mixed with the seed by splitmix64.
fn derive(seed: u64, labels: &[u64]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed;
    for &l in labels {
        for b in l.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    let mut z = h.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Labels of the independent streams.
pub mod stream {
    pub const DYAD: u64 = 1;
    pub const SESSION_PLAN: u64 = 2;
    pub const PHYSICS: u64 = 3;
    pub const SAMPLING_A: u64 = 4;
    pub const SAMPLING_B: u64 = 5;
    pub const FOOT: u64 = 6;
    pub const THERAPIST: u64 = 7;
    pub const CLOSED_LOOP: u64 = 8;
}

impl Rng {
    pub fn new(seed: u64, labels: &[u64]) -> Self {
        Rng {
            inner: ChaCha8Rng::seed_from_u64(derive(seed, labels)),
            spare_normal: None,
        }
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.inner.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Uniform integer in `lo..=hi`.
    pub fn int(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.inner.next_u64() % (hi - lo + 1)
    }

    /// Standard normal (Box–Muller, both values used).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        let u1 = 1.0 - self.unit();
        let u2 = self.unit();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare_normal = Some(r * s);
        r * c
    }

    pub fn gauss(&mut self, mean: f64, sd: f64) -> f64 {
        mean + sd * self.normal()
    }

    /// Exponential with the given mean.
    pub fn exponential(&mut self, mean: f64) -> f64 {
        -mean * (1.0 - self.unit()).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = (0..5)
            .map({
                let mut r = Rng::new(7, &[1, 2]);
                move |_| r.unit()
            })
            .collect();
        let mut r = Rng::new(7, &[1, 2]);
        let b: Vec<f64> = (0..5).map(|_| r.unit()).collect();
        let mut r = Rng::new(7, &[1, 3]);
        let c: Vec<f64> = (0..5).map(|_| r.unit()).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn normal_has_unit_variance() {
        let mut r = Rng::new(1, &[]);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "mean {mean} var {var}"
        );
    }
}
