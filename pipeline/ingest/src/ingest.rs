//! `ingest`: every raw log in a folder to one typed Parquet file per stream
//! (`dyad{N}_session{S}_{patient|therapist}.parquet`) plus `manifest.json`. Which file feeds
//! which stream is settled from the names (and a session MCAP's summary) before anything is
//! converted; the output is built beside the folder it replaces ([`OutDir`]).

use crate::atomic;
use crate::csv_in::read_csv;
use crate::error::IngestError;
use crate::mcap_in::{present_fields, read_mcap, robots_in, write_robot};
use crate::out_dir::{OutDir, Owner};
use crate::rows::RowStats;
use crate::schema::FIELDS;
use crate::sink::ParquetSink;
use dyad_formats::{CorcFileName, Role};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

pub const MANIFEST: &str = "manifest.json";
pub const GENERATOR: &str = "dyad-ingest";
/// Patient and therapist logs whose names start within this many seconds are one session.
pub const SESSION_GAP_S: i64 = 300;

const OWNER: Owner = Owner {
    report: MANIFEST,
    generator: GENERATOR,
    stage: "ingest",
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceFormat {
    Csv,
    Mcap,
}

/// A raw file and where its streams go.
#[derive(Clone, Debug)]
struct Source {
    path: PathBuf,
    format: SourceFormat,
    dyad: u32,
    /// Session number, assigned after all names are known.
    session: u32,
    /// The single role of a CSV or a CORC-named MCAP; None for a session MCAP (both robots).
    role: Option<Role>,
    /// The streams to convert from it: its role, or the robots a session MCAP holds, less
    /// those another file already provides.
    streams: Vec<Role>,
    /// Seconds since 1970 from the file name, for session grouping.
    start_s: Option<i64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct StreamEntry {
    pub source: PathBuf,
    pub format: SourceFormat,
    pub sha256: String,
    pub dyad: u32,
    pub session: u32,
    pub role: &'static str,
    pub output: String,
    #[serde(flatten)]
    pub stats: RowStats,
    pub estimated_rate_hz: Option<f64>,
    pub missing_columns: Vec<&'static str>,
    pub ignored_columns: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct Failure {
    pub source: PathBuf,
    pub error: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Manifest {
    pub generator: &'static str,
    pub raw_dir: PathBuf,
    pub streams: Vec<StreamEntry>,
    pub failures: Vec<Failure>,
    /// Parquet column name -> unit.
    pub units: BTreeMap<&'static str, &'static str>,
}

/// The `[ingest]` table; the job's parameters.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IngestOptions {
    pub keep_going: bool,
}

#[derive(Clone, Debug)]
pub struct IngestProgress {
    pub done: usize,
    pub total: usize,
    pub file: PathBuf,
}

/// `Dyad{N}_Session{S}_...mcap` -> (N, S).
fn session_mcap_name(name: &str) -> Option<(u32, u32)> {
    let rest = name.strip_prefix("Dyad")?;
    let (dyad, rest) = rest.split_once("_Session")?;
    let session: String = rest.chars().take_while(char::is_ascii_digit).collect();
    Some((dyad.parse().ok()?, session.parse().ok()?))
}

fn classify(path: &Path) -> Result<Option<Source>, IngestError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let format = match path.extension().and_then(|e| e.to_str()) {
        Some("csv") => SourceFormat::Csv,
        Some("mcap") => SourceFormat::Mcap,
        _ => return Ok(None),
    };
    if format == SourceFormat::Mcap {
        if let Some((dyad, session)) = session_mcap_name(&name) {
            return Ok(Some(Source {
                path: path.into(),
                format,
                dyad,
                session,
                role: None,
                streams: Vec::new(),
                start_s: None,
            }));
        }
    }
    match CorcFileName::parse(&name) {
        Ok(n) => Ok(Some(Source {
            path: path.into(),
            format,
            dyad: n.dyad,
            session: 0,
            role: Some(n.role),
            streams: Vec::new(),
            start_s: Some(n.start_seconds()),
        })),
        Err(e) => Err(IngestError::FileName {
            file: path.into(),
            message: if format == SourceFormat::Mcap {
                format!("{e}; an MCAP of a whole session may also be named Dyad{{N}}_Session{{S}}_....mcap")
            } else {
                e.to_string()
            },
        }),
    }
}

/// Numbers each dyad's sessions by start time: logs starting within SESSION_GAP_S belong
/// together; explicitly numbered session MCAPs keep their number.
fn assign_sessions(sources: &mut [Source]) {
    let mut by_dyad: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, s) in sources.iter().enumerate() {
        if s.start_s.is_some() {
            by_dyad.entry(s.dyad).or_default().push(i);
        }
    }
    for idx in by_dyad.values_mut() {
        idx.sort_by_key(|&i| (sources[i].start_s, sources[i].path.clone()));
        let mut session = 0;
        let mut anchor: Option<i64> = None;
        for &i in idx.iter() {
            let t = sources[i].start_s.expect("filtered above");
            if anchor.is_none_or(|a| t - a > SESSION_GAP_S) {
                session += 1;
                anchor = Some(t);
            }
            sources[i].session = session;
        }
    }
}

pub fn stream_file_name(dyad: u32, session: u32, role: Role) -> String {
    format!("dyad{dyad}_session{session}_{}.parquet", role.as_str())
}

fn metadata(source: &Source, role: Role) -> Vec<(String, String)> {
    let units: BTreeMap<&str, &str> = FIELDS.iter().map(|f| (f.name, f.unit)).collect();
    vec![
        ("dyad".into(), source.dyad.to_string()),
        ("session".into(), source.session.to_string()),
        ("role".into(), role.as_str().into()),
        ("source".into(), source.path.display().to_string()),
        (
            "units".into(),
            serde_json::to_string(&units).expect("units serialise"),
        ),
        ("generator".into(), GENERATOR.into()),
    ]
}

fn convert(source: &Source, out: &Path) -> Result<Vec<StreamEntry>, IngestError> {
    match source.format {
        SourceFormat::Csv => {
            let role = source.role.expect("CSV sources have a role");
            let output = stream_file_name(source.dyad, source.session, role);
            let meta = metadata(source, role);
            let path = out.join(&output);
            let res = atomic::write_with(&path, |tmp| {
                let (res, sink) = read_csv(&source.path, |present| {
                    ParquetSink::new(tmp, &path, present, meta)
                })?;
                sink.finish()?;
                Ok(res)
            })?;
            let rate = res.stats.rate_hz();
            Ok(vec![StreamEntry {
                source: source.path.clone(),
                format: source.format,
                sha256: res.sha256,
                dyad: source.dyad,
                session: source.session,
                role: role.as_str(),
                output,
                stats: res.stats,
                estimated_rate_hz: rate,
                missing_columns: res.missing,
                ignored_columns: res.extra_columns,
            }])
        }
        SourceFormat::Mcap => {
            let contents = read_mcap(&source.path)?;
            let mut entries: Vec<StreamEntry> = Vec::new();
            for (&role, messages) in &contents.robots {
                if !source.streams.contains(&role) {
                    continue;
                }
                let output = stream_file_name(source.dyad, source.session, role);
                let present = present_fields(messages);
                let missing = FIELDS
                    .iter()
                    .zip(&present)
                    .filter(|(_, p)| !**p)
                    .map(|(f, _)| f.corc)
                    .collect();
                let path = out.join(&output);
                let written = atomic::write_with(&path, |tmp| {
                    let mut sink = ParquetSink::new(tmp, &path, present, metadata(source, role));
                    let stats = write_robot(&source.path, role, messages, &mut sink)?;
                    sink.finish()?;
                    Ok(stats)
                });
                let stats = match written {
                    Ok(stats) => stats,
                    Err(e) => {
                        // All robots of the file or none: a kept-going ingest lists the file
                        // as failed, so none of its streams may stay.
                        for done in &entries {
                            let _ = std::fs::remove_file(out.join(&done.output));
                        }
                        return Err(e);
                    }
                };
                entries.push(StreamEntry {
                    source: source.path.clone(),
                    format: source.format,
                    sha256: contents.sha256.clone(),
                    dyad: source.dyad,
                    session: source.session,
                    role: role.as_str(),
                    output,
                    estimated_rate_hz: stats.rate_hz(),
                    stats,
                    missing_columns: missing,
                    ignored_columns: contents.ignored_topics.len(),
                });
            }
            Ok(entries)
        }
    }
}

/// The streams each source holds: a CSV's or CORC-named MCAP's from its name, a session
/// MCAP's from its summary (channels, not data).
fn find_streams(source: &Source) -> Result<Vec<Role>, IngestError> {
    match source.role {
        Some(role) => Ok(vec![role]),
        None => Ok(robots_in(&source.path)?.into_iter().collect()),
    }
}

/// Two sources of one stream (a CSV and a session MCAP of the same session, say). The first by
/// path keeps the stream. With `keep_going` the others lose it and are listed as failures;
/// without, every duplicate is reported at once, naming both files.
fn settle_duplicates(
    raw: &Path,
    sources: &mut [Source],
    keep_going: bool,
    failures: &mut Vec<Failure>,
) -> Result<(), IngestError> {
    let mut claims: Vec<(u32, u32, Role, PathBuf, usize)> = sources
        .iter()
        .enumerate()
        .flat_map(|(i, s)| {
            s.streams
                .iter()
                .map(move |&r| (s.dyad, s.session, r, s.path.clone(), i))
        })
        .collect();
    claims.sort();
    let mut duplicates = Vec::new();
    let mut first: Option<&(u32, u32, Role, PathBuf, usize)> = None;
    for c in &claims {
        match first {
            Some(f) if (f.0, f.1, f.2) == (c.0, c.1, c.2) => duplicates.push((
                c.4,
                c.2,
                IngestError::DuplicateStream {
                    file: c.3.clone(),
                    other: f.3.clone(),
                    dyad: c.0,
                    session: c.1,
                    role: c.2.as_str(),
                },
            )),
            _ => first = Some(c),
        }
    }
    if duplicates.is_empty() {
        return Ok(());
    }
    if !keep_going {
        if duplicates.len() == 1 {
            return Err(duplicates.remove(0).2);
        }
        return Err(IngestError::DuplicateStreams {
            raw: raw.into(),
            each: duplicates.iter().map(|(_, _, e)| e.to_string()).collect(),
        });
    }
    for (i, role, e) in duplicates {
        sources[i].streams.retain(|&r| r != role);
        failures.push(Failure {
            source: sources[i].path.clone(),
            error: e.to_string(),
        });
    }
    Ok(())
}

/// Ingests every `.csv` and `.mcap` directly in `raw`. Without `keep_going` the first bad
/// file stops the ingest and `out` stays as it was (an earlier ingest there is kept whole);
/// with it, good files are ingested and the failures listed in the manifest. The new output
/// replaces `out` only once complete.
pub fn ingest(
    raw: &Path,
    out: &Path,
    opts: &IngestOptions,
    progress: &(dyn Fn(IngestProgress) + Sync),
) -> Result<Manifest, IngestError> {
    let entries = std::fs::read_dir(raw).map_err(|source| IngestError::Read {
        path: raw.into(),
        source,
    })?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    let mut failures = Vec::new();
    let mut sources = Vec::new();
    for p in &paths {
        match classify(p) {
            Ok(Some(s)) => sources.push(s),
            Ok(None) => {}
            Err(e) if opts.keep_going => failures.push(Failure {
                source: p.clone(),
                error: e.to_string(),
            }),
            Err(e) => return Err(e),
        }
    }
    if sources.is_empty() && failures.is_empty() {
        return Err(IngestError::Input {
            path: raw.into(),
            message: "no .csv or .mcap logs here; point to the folder that holds the raw logs".into(),
        });
    }
    assign_sessions(&mut sources);
    let mut named = Vec::with_capacity(sources.len());
    for mut s in sources {
        match find_streams(&s) {
            Ok(streams) => {
                s.streams = streams;
                named.push(s);
            }
            Err(e) if opts.keep_going => failures.push(Failure {
                source: s.path.clone(),
                error: e.to_string(),
            }),
            Err(e) => return Err(e),
        }
    }
    let mut sources = named;
    settle_duplicates(raw, &mut sources, opts.keep_going, &mut failures)?;
    sources.retain(|s| !s.streams.is_empty());
    let dir = OutDir::begin(out, &OWNER)?;
    let building = dir.path();

    let done = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    // Files run on a pool of their own: polars' writer runs parallel work on rayon's global
    // pool, and a file-level task stolen there would open more files than there are cores.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(std::thread::available_parallelism().map_or(1, |n| n.get()))
        .build()
        .map_err(|e| IngestError::Input {
            path: raw.into(),
            message: format!("cannot start worker threads: {e}"),
        })?;
    let results: Vec<Option<Result<Vec<StreamEntry>, IngestError>>> = pool.install(|| {
        sources
            .par_iter()
            .map(|source| {
                if stop.load(Ordering::SeqCst) {
                    return None;
                }
                let r = convert(source, building);
                if r.is_err() && !opts.keep_going {
                    stop.store(true, Ordering::SeqCst);
                }
                let n = done.fetch_add(1, Ordering::SeqCst) + 1;
                progress(IngestProgress {
                    done: n,
                    total: sources.len(),
                    file: source.path.clone(),
                });
                Some(r)
            })
            .collect()
    });
    let mut streams: Vec<StreamEntry> = Vec::new();
    let mut first_error = None;
    for (r, s) in results.into_iter().zip(&sources) {
        match r {
            Some(Ok(entries)) => streams.extend(entries),
            Some(Err(e)) => {
                failures.push(Failure {
                    source: s.path.clone(),
                    error: e.to_string(),
                });
                first_error.get_or_insert(e);
            }
            None => {}
        }
    }
    if let (Some(e), false) = (first_error, opts.keep_going) {
        // All or nothing: the new folder goes when `dir` drops.
        return Err(e);
    }
    streams.sort_by(|a, b| (a.dyad, a.session, a.role).cmp(&(b.dyad, b.session, b.role)));
    failures.sort_by(|a, b| a.source.cmp(&b.source));
    let manifest = Manifest {
        generator: GENERATOR,
        raw_dir: raw.into(),
        streams,
        failures,
        units: FIELDS.iter().map(|f| (f.name, f.unit)).collect(),
    };
    let text = serde_json::to_vec_pretty(&manifest).expect("manifest serialises");
    atomic::write(&building.join(MANIFEST), &text)?;
    dir.commit()?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sessions_group_patient_and_therapist_by_start_time() {
        let names = [
            "Patient3_X2_SRA_A_04-03-2024_09-05-19.csv",
            "Therapist3_X2_SRA_B_04-03-2024_09-05-17.csv",
            "Patient3_X2_SRA_A_06-03-2024_09-30-00.csv",
            "Therapist3_X2_SRA_B_06-03-2024_09-30-02.csv",
            "Patient1_X2_SRA_A_06-03-2024_09-30-02.csv",
        ];
        let mut sources: Vec<Source> = names
            .iter()
            .map(|n| classify(Path::new(n)).unwrap().unwrap())
            .collect();
        assign_sessions(&mut sources);
        let sessions: Vec<(u32, u32)> = sources.iter().map(|s| (s.dyad, s.session)).collect();
        assert_eq!(sessions, vec![(3, 1), (3, 1), (3, 2), (3, 2), (1, 1)]);
    }

    #[test]
    fn names_are_classified_or_rejected_with_the_fix() {
        assert!(classify(Path::new("notes.txt")).unwrap().is_none());
        let s = classify(Path::new("Dyad12_Session3_04-03-2024_09-05-19.mcap"))
            .unwrap()
            .unwrap();
        assert_eq!((s.dyad, s.session, s.role), (12, 3, None));
        let err = classify(Path::new("patient3.csv")).unwrap_err().to_string();
        assert!(err.contains("patient3.csv") && err.contains("rename"), "{err}");
    }
}
