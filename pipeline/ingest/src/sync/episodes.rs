//! Episodes: runs of greenButton held for at least `min_episode_s`, numbered from 1 per session.

use super::grid::{Grid, Rows};
use super::EpisodeSpan;

/// Time spans where `on` holds for at least `min_s` (shorter presses are button bounce),
/// from the raw samples so that dropped rows do not split an episode.
pub fn spans(t: &[f64], on: &[f64], min_s: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start: Option<f64> = None;
    for (i, (&ti, &v)) in t.iter().zip(on).enumerate() {
        let held = v > 0.5;
        match (held, start) {
            (true, None) => start = Some(ti),
            (false, Some(s)) => {
                if ti - s >= min_s {
                    out.push((s, t[i - 1]));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        if t[t.len() - 1] - s >= min_s {
            out.push((s, t[t.len() - 1]));
        }
    }
    out
}

/// Each grid row's episode number, 0 outside every episode.
pub fn label(grid: &Grid, spans: &[(f64, f64)]) -> Vec<u32> {
    let mut episode_of = vec![0u32; grid.times.len()];
    for (k, &(a, b)) in spans.iter().enumerate() {
        episode_of[grid.within(a, b)]
            .iter_mut()
            .for_each(|e| *e = k as u32 + 1);
    }
    episode_of
}

/// The report's episode list: each span with the number of rows written for it, which is
/// fewer than its grid rows where a gap fell inside it.
pub fn report(spans: &[(f64, f64)], episode_of: &[u32], rows: &Rows) -> Vec<EpisodeSpan> {
    spans
        .iter()
        .enumerate()
        .map(|(k, &(a, b))| EpisodeSpan {
            episode: k as u32 + 1,
            start_s: a,
            end_s: b,
            rows: rows
                .keep
                .iter()
                .filter(|&&i| episode_of[i] == k as u32 + 1)
                .count() as u64,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_presses_are_not_episodes() {
        let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.01).collect();
        let mut on = vec![0.0; 1000];
        on[50..60].iter_mut().for_each(|v| *v = 1.0);
        on[100..700].iter_mut().for_each(|v| *v = 1.0);
        assert_eq!(spans(&t, &on, 2.0), vec![(1.0, 6.99)]);
    }

    #[test]
    fn an_episode_still_held_at_the_end_of_the_log_counts() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(spans(&t, &[0.0, 1.0, 1.0, 1.0, 1.0], 3.0), vec![(1.0, 4.0)]);
        assert!(spans(&t, &[0.0, 0.0, 1.0, 1.0, 1.0], 3.0).is_empty());
    }

    #[test]
    fn grid_rows_are_numbered_by_their_episode() {
        let grid = Grid {
            start: 0.0,
            dt: 1.0,
            times: (0..8).map(f64::from).collect(),
        };
        let spans = [(0.5, 2.0), (4.0, 5.5), (20.0, 30.0)];
        let episode_of = label(&grid, &spans);
        assert_eq!(episode_of, vec![0, 1, 1, 0, 2, 2, 0, 0]);

        let rows = Rows {
            keep: vec![1, 4, 5],
            outside_episodes: 4,
            in_gaps: 1,
        };
        let listed: Vec<(u32, u64)> = report(&spans, &episode_of, &rows)
            .iter()
            .map(|e| (e.episode, e.rows))
            .collect();
        assert_eq!(listed, vec![(1, 1), (2, 2), (3, 0)]);
    }
}
