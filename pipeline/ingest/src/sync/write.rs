//! Writing one synced session's Parquet file, with what a reader needs to interpret it (units,
//! the clock map, the mirroring) in its key-value metadata.

use super::clock::ClockMap;
use crate::atomic;
use crate::error::IngestError;
use polars::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

pub fn file_name(dyad: u32, session: u32) -> String {
    format!("dyad{dyad}_session{session}.parquet")
}

pub fn metadata(
    dyad: u32,
    session: u32,
    units: &BTreeMap<String, &str>,
    map: &ClockMap,
) -> Vec<(String, String)> {
    vec![
        ("dyad".to_string(), dyad.to_string()),
        ("session".to_string(), session.to_string()),
        (
            "units".to_string(),
            serde_json::to_string(units).expect("units serialise"),
        ),
        ("offset_s".to_string(), format!("{:.9}", map.offset_s)),
        ("drift_ppm".to_string(), format!("{:.3}", map.drift_ppm())),
        (
            "mirroring".to_string(),
            "patient left hip with therapist right hip, etc. (therapist left leg <-> patient right leg)"
                .to_string(),
        ),
    ]
}

/// Writes `out/name` crash-safely ([`crate::atomic`]), so that a failed or interrupted write
/// never leaves a file that looks finished to the next stage.
pub fn parquet(
    out: &Path,
    name: &str,
    columns: Vec<Column>,
    meta: Vec<(String, String)>,
) -> Result<(), IngestError> {
    let path = out.join(name);
    let werr = |e: &dyn std::fmt::Display| IngestError::Write {
        path: path.clone(),
        message: e.to_string(),
    };
    let mut df = DataFrame::new_infer_height(columns).map_err(|e| werr(&e))?;
    atomic::write_with(&path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| werr(&e))?;
        ParquetWriter::new(file)
            .with_compression(ParquetCompression::Zstd(None))
            .with_key_value_metadata(Some(KeyValueMetadata::from_static(meta)))
            .finish(&mut df)
            .map_err(|e| werr(&e))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_names_the_session_units_and_clock_map() {
        let units = BTreeMap::from([("time_s".to_string(), "s (patient clock)")]);
        let map = ClockMap {
            offset_s: -1.5,
            rate: 1.0 + 25e-6,
        };
        let meta: BTreeMap<String, String> = metadata(3, 2, &units, &map).into_iter().collect();
        assert_eq!(meta["dyad"], "3");
        assert_eq!(meta["session"], "2");
        assert_eq!(meta["units"], r#"{"time_s":"s (patient clock)"}"#);
        assert_eq!(meta["offset_s"], "-1.500000000");
        assert_eq!(meta["drift_ppm"], "25.000");
        assert!(meta["mirroring"].starts_with("patient left hip with therapist right hip"));
        assert_eq!(file_name(3, 2), "dyad3_session2.parquet");
    }

    #[test]
    fn written_file_reads_back_and_no_partial_file_is_left() {
        let dir = std::env::temp_dir().join(format!("dyad-sync-write-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let columns = vec![Column::new("time_s".into(), vec![0.0, 0.5])];
        let meta = vec![("dyad".to_string(), "7".to_string())];
        parquet(&dir, "s.parquet", columns, meta).unwrap();

        let mut reader = ParquetReader::new(std::fs::File::open(dir.join("s.parquet")).unwrap());
        let kv = reader.get_metadata().unwrap().key_value_metadata.clone().unwrap();
        assert!(kv
            .iter()
            .any(|e| e.key == "dyad" && e.value.as_deref() == Some("7")));
        let df = reader.finish().unwrap();
        let t: Vec<f64> = df
            .column("time_s")
            .unwrap()
            .f64()
            .unwrap()
            .into_no_null_iter()
            .collect();
        assert_eq!(t, vec![0.0, 0.5]);
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["s.parquet"]);
        std::fs::remove_dir_all(&dir).unwrap();

        // Into a folder that does not exist: an error naming the final file, not the temporary.
        let err = parquet(
            &dir,
            "s.parquet",
            vec![Column::new("a".into(), vec![1.0])],
            vec![],
        )
        .unwrap_err();
        assert_eq!(err.file(), dir.join("s.parquet"));
    }
}
