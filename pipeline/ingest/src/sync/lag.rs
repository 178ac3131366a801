//! The residual-lag step: the lag left after the stamp alignment, by cross-correlation of the
//! mirrored-joint springs ([`xcorr`]), and whether it may override the stamps.

use super::clock::{ClockMap, StampSource};
use super::grid::Grid;
use super::resample::{brackets, linear};
use super::stream::Stream;
use super::xcorr::{self, LagEstimate};
use super::{SyncOptions, JOINTS, MIRROR};

/// A sixth of a 333 Hz sample; the parabola through the peak refines it further.
const SEARCH_STEP_S: f64 = 0.0005;

/// The spring of one joint as its exoskeleton computed it, D/K, times `sign`: the therapist's
/// is negated because it sees the same mirrored-joint difference from the other end. NaN where
/// K is zero: no spring, nothing to compare.
fn spring(st: &Stream, joint: &str, sign: f64) -> Vec<f64> {
    let k = st.col(&format!("stiffness_{joint}_nm_per_rad"));
    let d = st.col(&format!("desired_interaction_{joint}_nm"));
    k.iter()
        .zip(d)
        .map(|(&k, &d)| if k.abs() > 1e-9 { sign * d / k } else { f64::NAN })
        .collect()
}

/// The lag to add to `stamp_map`'s therapist times that best lines the springs up, or None
/// where the patient log has no spring to correlate.
pub fn residual(
    p: &Stream,
    t: &Stream,
    grid: &Grid,
    episode_of: &[u32],
    stamp_map: &ClockMap,
    opts: &SyncOptions,
) -> Option<LagEstimate> {
    // Episode rows only, as those are the rows written. Every other one halves the cost: the
    // resolution comes from interpolating the therapist at each trial lag, not from the rows.
    let sub_t: Vec<f64> = (0..grid.times.len())
        .step_by(2)
        .filter(|&i| episode_of[i] > 0)
        .map(|i| grid.times[i])
        .collect();
    let sub_pb = brackets(p.time(), sub_t.iter().copied(), opts.max_gap_s);
    let p_sig: Vec<Vec<f64>> = JOINTS
        .iter()
        .map(|j| linear(&spring(p, j, 1.0), &sub_pb))
        .collect();
    if p_sig.iter().all(|v| v.iter().all(|x| x.is_nan())) {
        return None;
    }
    let t_springs: Vec<Vec<f64>> = MIRROR.iter().map(|&m| spring(t, JOINTS[m], -1.0)).collect();
    let t_at = |lag: f64| -> Vec<Vec<f64>> {
        let b = brackets(
            t.time(),
            sub_t.iter().map(|&x| stamp_map.to_b(x) + lag),
            opts.max_gap_s,
        );
        t_springs.iter().map(|sig| linear(sig, &b)).collect()
    };
    xcorr::best_lag(&p_sig, &t_at, opts.max_refine_lag_s, SEARCH_STEP_S)
}

/// The lag to apply, if any. The springs carry each side's network delay (up to ~2 ms of bias)
/// that two-way stamps cancel, so the lag overrides the stamps only where they cannot be
/// trusted: one direction only, or off by more than one sample. A weak peak, or one at the
/// limit of the search, says the springs never lined up.
pub fn trusted(
    lag: Option<LagEstimate>,
    stamps: StampSource,
    one_sample_s: f64,
    max_lag_s: f64,
) -> Option<LagEstimate> {
    lag.filter(|l| {
        l.peak_correlation > 0.5
            && l.lag_s.abs() < max_lag_s
            && (stamps != StampSource::BothDirections || l.lag_s.abs() > one_sample_s)
    })
}

/// The session's final clock map: the stamp map moved by the applied lag.
pub fn corrected(stamp_map: ClockMap, applied: Option<LagEstimate>) -> ClockMap {
    match applied {
        Some(l) => ClockMap {
            offset_s: stamp_map.offset_s + l.lag_s,
            ..stamp_map
        },
        None => stamp_map,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn springs(time: &[f64], k: f64, signal: impl Fn(usize, f64) -> f64) -> Vec<(String, Vec<f64>)> {
        let mut cols = Vec::new();
        for (j, name) in JOINTS.iter().enumerate() {
            cols.push((format!("stiffness_{name}_nm_per_rad"), vec![k; time.len()]));
            let d = time.iter().map(|&x| k * signal(j, x)).collect();
            cols.push((format!("desired_interaction_{name}_nm"), d));
        }
        cols
    }

    fn stream(time: &[f64], cols: &[(String, Vec<f64>)]) -> Stream {
        let named: Vec<(&str, Vec<f64>)> = cols.iter().map(|(n, v)| (n.as_str(), v.clone())).collect();
        Stream::with(time, &named)
    }

    /// A different wave per joint, so that pairing the wrong joints would not correlate.
    fn wave(j: usize, x: f64) -> f64 {
        let f = 0.6 + 0.35 * j as f64;
        (std::f64::consts::TAU * f * x).sin() + 0.4 * (std::f64::consts::TAU * 2.3 * f * x + j as f64).sin()
    }

    #[test]
    fn spring_is_d_over_k_signed_and_nan_without_stiffness() {
        let s = Stream::with(
            &[0.0, 1.0, 2.0],
            &[
                ("stiffness_left_knee_nm_per_rad", vec![100.0, 0.0, 50.0]),
                ("desired_interaction_left_knee_nm", vec![10.0, 5.0, -5.0]),
            ],
        );
        let v = spring(&s, "left_knee", -1.0);
        assert_eq!((v[0], v[2]), (-0.1, 0.1));
        assert!(v[1].is_nan());
    }

    #[test]
    fn finds_a_known_lag_between_mirrored_springs() {
        // Therapist clock 5 s ahead per the stamps, and its springs 4 ms later still.
        let (offset, true_lag) = (5.0, 0.004);
        let tp: Vec<f64> = (0..6000).map(|i| i as f64 * 0.003).collect();
        let tt: Vec<f64> = (0..6000).map(|i| offset + 0.001 + i as f64 * 0.003).collect();
        let p = stream(&tp, &springs(&tp, 100.0, wave));
        // Patient joint j pairs with the therapist's MIRROR[j], which sees it negated.
        let t = stream(
            &tt,
            &springs(&tt, 80.0, |j, x| {
                let pj = MIRROR.iter().position(|&m| m == j).unwrap();
                -wave(pj, x - offset - true_lag)
            }),
        );
        let map = ClockMap {
            offset_s: offset,
            rate: 1.0,
        };
        let opts = SyncOptions::default();
        let grid = Grid::overlap(p.time(), t.time(), &map, opts.rate_hz);
        let episode_of = vec![1; grid.times.len()];
        let lag = residual(&p, &t, &grid, &episode_of, &map, &opts).unwrap();
        assert!((lag.lag_s - true_lag).abs() < 2e-4, "{lag:?}");
        assert!(lag.peak_correlation > 0.99, "{lag:?}");

        // Without springs on the patient side there is nothing to correlate.
        let bare = Stream::with(&tp, &[]);
        assert!(residual(&bare, &t, &grid, &episode_of, &map, &opts).is_none());
    }

    #[test]
    fn lag_overrides_only_stamps_that_cannot_cancel_the_delay() {
        let lag = |lag_s, peak_correlation| {
            Some(LagEstimate {
                lag_s,
                peak_correlation,
            })
        };
        let (sample, max) = (0.003, 0.015);
        let both = StampSource::BothDirections;
        let one = StampSource::PatientLogOnly;
        assert!(trusted(lag(0.002, 0.9), both, sample, max).is_none());
        assert!(trusted(lag(-0.004, 0.9), both, sample, max).is_some());
        assert!(trusted(lag(0.002, 0.9), one, sample, max).is_some());
        assert!(trusted(lag(0.002, 0.4), one, sample, max).is_none());
        assert!(trusted(lag(0.015, 0.9), one, sample, max).is_none());
        assert!(trusted(None, one, sample, max).is_none());

        let map = ClockMap {
            offset_s: 1.0,
            rate: 1.5,
        };
        let moved = corrected(map, lag(0.25, 0.9));
        assert_eq!((moved.offset_s, moved.rate), (1.25, 1.5));
        assert_eq!(corrected(map, None).offset_s, 1.0);
    }
}
