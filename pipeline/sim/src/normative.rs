//! Normative hip and knee angle curves over one stride (heel strike at phase 0), as Fourier
//! series. The coefficients were fitted by `scripts/fit_normative.py` to the mean of real
//! treadmill strides of `fukuchi_WBDS42walkT03` and `fukuchi_WBDS19walkT01` in
//! `shared/data/real-gait/` (Fukuchi et al. 2018, CC BY 4.0): hip from 73 strides of both legs,
//! knee from the 37 right-leg strides (the left knees carry marker artefacts); fit rMSE 0.07°
//! hip, 0.16° knee.
//! X2 convention: hip flexion positive, knee flexion negative, radians.

use crate::dual::Dual;
use std::f64::consts::TAU;

/// Harmonics kept (plus the mean).
pub const HARMONICS: usize = 6;

const HIP_COS: [f64; 7] = [
    0.209944,
    0.31225,
    -0.0102409,
    -0.0205885,
    -0.00185412,
    -0.00291591,
    -0.000294347,
];
const HIP_SIN: [f64; 7] = [
    0.0,
    -0.0189074,
    -0.0516912,
    0.010426,
    0.00154887,
    0.00236844,
    0.000223222,
];
const KNEE_COS: [f64; 7] = [
    -0.372259, -0.11337, 0.214944, 0.0625428, 0.00525249, 0.00556952, 0.00120423,
];
const KNEE_SIN: [f64; 7] = [
    0.0,
    0.285421,
    0.0396261,
    -0.0647186,
    -0.0287601,
    -0.0106445,
    -0.00536734,
];

/// `f(ψ) = a₀ + Σₖ aₖ cos(2πkψ) + bₖ sin(2πkψ)`, ψ in strides.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Curve {
    pub cos: [f64; HARMONICS + 1],
    pub sin: [f64; HARMONICS + 1],
}

impl Curve {
    pub const fn normative_hip() -> Curve {
        Curve {
            cos: HIP_COS,
            sin: HIP_SIN,
        }
    }

    pub const fn normative_knee() -> Curve {
        Curve {
            cos: KNEE_COS,
            sin: KNEE_SIN,
        }
    }

    pub fn mean(&self) -> f64 {
        self.cos[0]
    }

    /// Value and derivative with respect to ψ.
    pub fn eval(&self, psi: f64) -> (f64, f64) {
        let (s1, c1) = (TAU * psi).sin_cos();
        let (mut s, mut c) = (s1, c1);
        let mut value = self.cos[0];
        let mut slope = 0.0;
        for k in 1..=HARMONICS {
            value += self.cos[k] * c + self.sin[k] * s;
            slope += TAU * k as f64 * (self.sin[k] * c - self.cos[k] * s);
            let next_c = c * c1 - s * s1;
            s = s * c1 + c * s1;
            c = next_c;
        }
        (value, slope)
    }

    /// The curve as a function of a phase that itself depends on time.
    pub fn at(&self, psi: Dual) -> Dual {
        let (f, df) = self.eval(psi.v);
        psi.chain(f, df)
    }

    /// `center + gain·(self − center) + shift`, coefficient-wise (still a Fourier series).
    pub fn scaled_about(&self, center: f64, gain: f64, shift: f64) -> Curve {
        let mut out = *self;
        for k in 0..=HARMONICS {
            out.cos[k] *= gain;
            out.sin[k] *= gain;
        }
        out.cos[0] += center * (1.0 - gain) + shift;
        out
    }

    /// `self + w·(self − other)`: moves away from `other` by the fraction `w`.
    pub fn away_from(&self, other: &Curve, w: f64) -> Curve {
        let mut out = *self;
        for k in 0..=HARMONICS {
            out.cos[k] += w * (self.cos[k] - other.cos[k]);
            out.sin[k] += w * (self.sin[k] - other.sin[k]);
        }
        out
    }

    /// (min, max) over one stride, sampled at 1000 points.
    pub fn range(&self) -> (f64, f64) {
        (0..1000)
            .map(|i| self.eval(i as f64 / 1000.0).0)
            .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_gait_facts_shape() {
        // GAIT_FACTS.md: peak swing knee flexion 55–65° at 70–80 %, hip near its maximum at
        // heel strike, stance knee near extension.
        let knee = Curve::normative_knee();
        let (lo, hi) = knee.range();
        assert!((-1.15..-0.9).contains(&lo), "knee peak flexion {lo}");
        assert!(hi > -0.1, "knee extension {hi}");
        let peak_at = (0..100)
            .min_by(|&a, &b| {
                knee.eval(a as f64 / 100.0)
                    .0
                    .total_cmp(&knee.eval(b as f64 / 100.0).0)
            })
            .unwrap();
        assert!((68..=82).contains(&peak_at), "knee peak at {peak_at}%");
        let hip = Curve::normative_hip();
        assert!(hip.eval(0.0).0 > 0.4);
        assert!(hip.range().0 < 0.0);
    }

    #[test]
    fn slope_is_the_derivative() {
        let c = Curve::normative_knee();
        for i in 0..20 {
            let p = i as f64 / 20.0;
            let h = 1e-6;
            let numeric = (c.eval(p + h).0 - c.eval(p - h).0) / (2.0 * h);
            assert!((c.eval(p).1 - numeric).abs() < 1e-5);
        }
    }
}
