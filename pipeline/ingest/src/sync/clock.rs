//! The clock map between the two exoskeletons, `t_B = offset + rate·t_A`, first from the
//! partner time stamps (`TimeInteractionSubscription`) in both directions, NTP-like: the patient
//! log stamps the therapist's clock late by the network delay, the therapist log stamps the
//! patient's clock late by the same delay, so the mean of the two fits cancels it.

use super::stream::Stream;
use crate::error::IngestError;
use std::path::Path;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A least-squares line, refitted a few times without outliers: points further from the line
/// than `trim` or 4 robust standard deviations (whichever is larger) are left out. A partner
/// that stopped sending leaves a stale stamp whose error grows with time; network delay jitter
/// (~1 ms) stays well inside `trim`, so the fits on both sides keep the same delay distribution.
pub fn robust_line(x: &[f64], y: &[f64], trim: f64) -> Option<(f64, f64)> {
    let fit = |keep: &[bool]| -> Option<(f64, f64)> {
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for i in (0..x.len()).filter(|&i| keep[i]) {
            n += 1.0;
            sx += x[i];
            sy += y[i];
        }
        if n < 10.0 {
            return None;
        }
        let (mx, my) = (sx / n, sy / n);
        let (mut sxx, mut sxy) = (0.0, 0.0);
        for i in (0..x.len()).filter(|&i| keep[i]) {
            sxx += (x[i] - mx) * (x[i] - mx);
            sxy += (x[i] - mx) * (y[i] - my);
        }
        (sxx > 0.0).then(|| {
            let slope = sxy / sxx;
            (my - slope * mx, slope)
        })
    };
    let mut keep = vec![true; x.len()];
    let mut line = fit(&keep)?;
    for _ in 0..8 {
        let res: Vec<f64> = (0..x.len()).map(|i| y[i] - (line.0 + line.1 * x[i])).collect();
        let kept: Vec<f64> = (0..x.len()).filter(|&i| keep[i]).map(|i| res[i]).collect();
        let center = median(kept.clone());
        let mad = median(kept.iter().map(|r| (r - center).abs()).collect());
        let threshold = trim.max(4.0 * 1.4826 * mad);
        let next: Vec<bool> = res.iter().map(|r| (r - center).abs() < threshold).collect();
        if next == keep {
            break;
        }
        keep = next;
        line = fit(&keep)?;
    }
    Some(line)
}

#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct ClockMap {
    /// Therapist clock reading when the patient clock reads 0, s.
    pub offset_s: f64,
    /// d t_B / d t_A.
    pub rate: f64,
}

impl ClockMap {
    pub fn to_b(&self, t_a: f64) -> f64 {
        self.offset_s + self.rate * t_a
    }
    /// The inverse of [`ClockMap::to_b`]: a therapist time on the patient clock.
    pub fn to_a(&self, t_b: f64) -> f64 {
        (t_b - self.offset_s) / self.rate
    }
    pub fn drift_ppm(&self) -> f64 {
        (self.rate - 1.0) * 1e6
    }
}

/// How the time-stamp estimate was made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StampSource {
    BothDirections,
    PatientLogOnly,
    TherapistLogOnly,
    None,
}

/// `stamps_in_a`: (t_A, partner stamp t_B) from the patient log; `stamps_in_b`: (t_B, partner
/// stamp t_A) from the therapist log. Zero stamps (nothing received yet) are ignored.
pub fn from_stamps(a: (&[f64], &[f64]), b: (&[f64], &[f64])) -> (Option<ClockMap>, StampSource) {
    let valid = |t: &[f64], s: &[f64]| -> (Vec<f64>, Vec<f64>) {
        t.iter()
            .zip(s)
            .filter(|(_, s)| s.is_finite() && **s > 0.0)
            .map(|(t, s)| (*t, *s))
            .unzip()
    };
    let (ta, sa) = valid(a.0, a.1);
    let (tb, sb) = valid(b.0, b.1);
    // Patient log: t_B(stamp) ≈ offset + rate·t_A − delay.
    let fa = robust_line(&ta, &sa, 0.02);
    // Therapist log: t_B ≈ offset + rate·t_A(stamp) + delay.
    let fb = robust_line(&sb, &tb, 0.02);
    match (fa, fb) {
        (Some((oa, ra)), Some((ob, rb))) => (
            Some(ClockMap {
                offset_s: 0.5 * (oa + ob),
                rate: 0.5 * (ra + rb),
            }),
            StampSource::BothDirections,
        ),
        (Some((o, r)), None) => (
            Some(ClockMap { offset_s: o, rate: r }),
            StampSource::PatientLogOnly,
        ),
        (None, Some((o, r))) => (
            Some(ClockMap { offset_s: o, rate: r }),
            StampSource::TherapistLogOnly,
        ),
        (None, None) => (None, StampSource::None),
    }
}

/// The clock-map step of a session: the map from the partner stamps of both logs. A session
/// without stamps on either side is refused rather than guessed: the cross-correlation only
/// searches a few ms around the stamp map, so it cannot find the offset on its own.
pub fn from_streams(p: &Stream, t: &Stream, patient: &Path) -> Result<(ClockMap, StampSource), IngestError> {
    let (map, stamps) = from_stamps(
        (p.time(), p.col("partner_time_s")),
        (t.time(), t.col("partner_time_s")),
    );
    let map = map.ok_or_else(|| IngestError::Input {
        path: patient.into(),
        message: "neither log has partner time stamps (TimeInteractionSubscription); cannot align the clocks"
            .into(),
    })?;
    Ok((map, stamps))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_without_stamps_are_refused_and_one_sided_stamps_used() {
        let time: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect();
        let bare = Stream::with(&time, &[]);
        let err = from_streams(&bare, &bare, Path::new("p.parquet")).unwrap_err();
        assert_eq!(err.file(), Path::new("p.parquet"));
        assert!(err.to_string().contains("partner time stamps"), "{err}");

        let stamped: Vec<f64> = time.iter().map(|t| 3.0 + t).collect();
        let p = Stream::with(&time, &[("partner_time_s", stamped)]);
        let (map, src) = from_streams(&p, &bare, Path::new("p.parquet")).unwrap();
        assert_eq!(src, StampSource::PatientLogOnly);
        assert!((map.offset_s - 3.0).abs() < 1e-9 && (map.rate - 1.0).abs() < 1e-9);
        assert!((map.to_a(map.to_b(1.25)) - 1.25).abs() < 1e-12);
    }

    #[test]
    fn symmetric_delay_cancels() {
        let (offset, rate, delay) = (-1.234, 1.0 + 80e-6, 0.0025);
        let ta: Vec<f64> = (0..20_000).map(|i| i as f64 * 0.003).collect();
        let sa: Vec<f64> = ta.iter().map(|t| offset + rate * t - delay).collect();
        let tb: Vec<f64> = (0..20_000).map(|i| 5.0 + i as f64 * 0.003).collect();
        let sb: Vec<f64> = tb.iter().map(|t| (t - delay - offset) / rate).collect();
        let (map, src) = from_stamps((&ta, &sa), (&tb, &sb));
        let map = map.unwrap();
        assert_eq!(src, StampSource::BothDirections);
        assert!((map.offset_s - offset).abs() < 1e-6 && (map.rate - rate).abs() < 1e-9);
    }

    #[test]
    fn stale_stamps_are_trimmed() {
        let x: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        let mut y: Vec<f64> = x.iter().map(|v| 2.0 + 0.5 * v).collect();
        for v in &mut y[900..] {
            *v = 450.0;
        }
        let (a, b) = robust_line(&x, &y, 0.02).unwrap();
        assert!((a - 2.0).abs() < 1e-9 && (b - 0.5).abs() < 1e-12);
    }
}
