//! The uniform grid on the patient clock that both streams are resampled onto, and which of
//! its rows the synced table keeps.

use super::clock::ClockMap;
use super::resample::{brackets, Bracket};
use std::ops::Range;

pub struct Grid {
    /// Patient clock, s.
    pub start: f64,
    pub dt: f64,
    pub times: Vec<f64>,
}

impl Grid {
    /// Only the overlap of both logs: outside it one side has no sample to pair with.
    pub fn overlap(patient: &[f64], therapist: &[f64], map: &ClockMap, rate_hz: f64) -> Grid {
        let dt = 1.0 / rate_hz;
        let start = patient[0].max(map.to_a(therapist[0]));
        let end = patient[patient.len() - 1].min(map.to_a(therapist[therapist.len() - 1]));
        let n = (((end - start) / dt).floor() as i64 + 1).max(0) as usize;
        Grid {
            start,
            dt,
            times: (0..n).map(|i| start + i as f64 * dt).collect(),
        }
    }

    /// The grid indices with times in `[a, b]`, clipped to the grid, computed from the step
    /// rather than searched so that spans far outside the grid cost nothing.
    pub fn within(&self, a: f64, b: f64) -> Range<usize> {
        let n = self.times.len();
        let first = ((a - self.start) / self.dt).ceil().max(0.0) as usize;
        let last = (((b - self.start) / self.dt).floor() as i64 + 1).clamp(0, n as i64) as usize;
        first.min(n)..last
    }

    /// Where each grid time falls among one stream's samples; `to_stream` reads a patient time
    /// on that stream's clock.
    pub fn brackets(&self, t: &[f64], to_stream: impl Fn(f64) -> f64, max_gap_s: f64) -> Vec<Bracket> {
        brackets(t, self.times.iter().map(|&x| to_stream(x)), max_gap_s)
    }
}

/// The grid rows that are written, and the counts of the others for the report.
pub struct Rows {
    pub keep: Vec<usize>,
    pub outside_episodes: u64,
    pub in_gaps: u64,
}

impl Rows {
    /// A row is written only inside an episode and where both streams have samples close
    /// enough to interpolate: a row with one side invented would teach the model a pairing
    /// that never happened.
    pub fn select(episode_of: &[u32], patient: &[Bracket], therapist: &[Bracket]) -> Rows {
        let n = episode_of.len();
        let in_gap: Vec<bool> = patient
            .iter()
            .zip(therapist)
            .map(|(a, b)| a.is_none() || b.is_none())
            .collect();
        Rows {
            keep: (0..n).filter(|&i| episode_of[i] > 0 && !in_gap[i]).collect(),
            outside_episodes: (0..n).filter(|&i| episode_of[i] == 0).count() as u64,
            in_gaps: (0..n).filter(|&i| episode_of[i] > 0 && in_gap[i]).count() as u64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_covers_the_overlap_on_the_patient_clock() {
        // Therapist clock 10 s ahead: its samples 10.5..12 are 0.5..2 on the patient clock.
        let map = ClockMap {
            offset_s: 10.0,
            rate: 1.0,
        };
        let grid = Grid::overlap(&[0.0, 1.0, 1.6], &[10.5, 12.0], &map, 4.0);
        assert_eq!(grid.times, vec![0.5, 0.75, 1.0, 1.25, 1.5]);
        assert_eq!(grid.dt, 0.25);
        // No overlap at all: an empty grid, not a panic.
        assert!(Grid::overlap(&[0.0, 1.0], &[20.0, 21.0], &map, 4.0)
            .times
            .is_empty());
    }

    #[test]
    fn within_clips_spans_to_the_grid() {
        let grid = Grid {
            start: 1.0,
            dt: 0.5,
            times: vec![1.0, 1.5, 2.0, 2.5, 3.0],
        };
        assert_eq!(grid.within(1.2, 2.5), 1..4);
        assert_eq!(grid.within(1.5, 1.5), 1..2);
        assert_eq!(grid.within(0.0, 9.0), 0..5);
        assert_eq!(grid.within(-5.0, -4.0), 0..0);
        assert_eq!(grid.within(7.0, 9.0), 5..5);
    }

    #[test]
    fn rows_outside_episodes_or_in_either_gap_are_dropped_and_counted() {
        let (ok, gap) = (Some((0, 0.5)), None);
        let episode_of = [0, 1, 1, 1, 2, 0];
        let patient = [ok, ok, gap, ok, ok, gap];
        let therapist = [ok, ok, ok, gap, ok, ok];
        let rows = Rows::select(&episode_of, &patient, &therapist);
        assert_eq!(rows.keep, vec![1, 4]);
        assert_eq!((rows.outside_episodes, rows.in_gaps), (2, 2));
    }
}
