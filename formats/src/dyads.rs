//! How dyads are numbered: the eight the paper used (as in the authors' file names), then 14,
//! 15, ... for larger simulated cohorts; and the dyads a raw folder holds.

use std::path::Path;

pub const PAPER_DYAD_IDS: [u32; 8] = [1, 2, 3, 6, 9, 11, 12, 13];

/// The ids of the first `n` dyads.
pub fn dyad_ids(n: usize) -> Vec<u32> {
    (0..n)
        .map(|i| {
            PAPER_DYAD_IDS
                .get(i)
                .copied()
                .unwrap_or_else(|| 14 + (i - PAPER_DYAD_IDS.len()) as u32)
        })
        .collect()
}

/// Dyads named by the files of a raw folder (CORC CSVs and `Dyad{N}_...mcap`), sorted.
pub fn dyads_in_folder(dir: &Path) -> std::io::Result<Vec<u32>> {
    let mut ids = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir)?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Ok(f) = crate::CorcFileName::parse(&name) {
            ids.insert(f.dyad);
        } else if let Some(n) = name
            .strip_prefix("Dyad")
            .and_then(|r| r.split('_').next())
            .and_then(|n| n.parse().ok())
        {
            ids.insert(n);
        }
    }
    Ok(ids.into_iter().collect())
}

#[cfg(test)]
mod tests {
    #[test]
    fn ids_follow_the_paper_then_count_on() {
        assert_eq!(super::dyad_ids(10), vec![1, 2, 3, 6, 9, 11, 12, 13, 14, 15]);
    }
}
