//! The CSV and MCAP part of issue 19's fault campaign: seeded mutations (`dyad-mutate`) of one
//! valid CORC CSV pair and one valid session MCAP, each ingested by the real stage function
//! into a folder that already holds a good ingest. What must hold for every mutation: no
//! panic; success with a complete ingest (manifest and every stream it lists, nothing else),
//! or a refusal naming the mutated file and where in it; after a refusal the earlier ingest is
//! there byte for byte; no temporary left. `DYAD_MUTATIONS` sets the count per input kind,
//! `DYAD_MUTATION_SEED` the seed.

mod common;

use common::*;
use dyad_formats::Role;
use dyad_ingest::{ingest_stage, IngestOptions, MANIFEST};
use dyad_mutate::{mutate, LengthField, Rng};
use dyad_stage::{Collected, Folders};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Rows per log: enough for a few blocks of every kind, small enough for thousands of runs.
const ROWS_PER_LOG: usize = 50;

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[derive(Default)]
struct Tally {
    mutations: usize,
    accepted: usize,
    refused: usize,
    panics: usize,
    partial: usize,
    unnamed: usize,
    misses: Vec<String>,
}

impl Tally {
    fn row(&self, input: &str, seconds: f64) -> String {
        format!(
            "| {input} | {} | {} | {} | {} | {} | {} | {seconds:.1} |",
            self.mutations, self.accepted, self.refused, self.panics, self.partial, self.unnamed
        )
    }
}

/// Whether `message` (about `file`) says where in the file: `FILE:LINE: ...` (CSV rows and
/// header), `FILE: message N on TOPIC: ...` (an MCAP message), `... at byte N` (an MCAP
/// record), `... (after N messages)` (the MCAP reader's place in the stream), or one of the
/// whole-file refusals: nothing, nothing after the header, or no joint-state topic (listing the
/// file's channels, where a misnamed one shows).
fn names_where(message: &str, file: &Path) -> bool {
    let Some(rest) = message.strip_prefix(&format!("{}:", file.display())) else {
        return false;
    };
    let digits = rest.chars().take_while(char::is_ascii_digit).count();
    // `prefix`, a number, then `suffix`.
    let numbered = |prefix: &str, suffix: &str| {
        rest.split_once(prefix).is_some_and(|(_, tail)| {
            let n = tail.chars().take_while(char::is_ascii_digit).count();
            n > 0 && tail[n..].starts_with(suffix)
        })
    };
    (digits > 0 && rest[digits..].starts_with(": "))
        || (rest.starts_with(" message ") && numbered(" message ", " on /"))
        || numbered(" at byte ", "")
        || numbered(" (after ", " messages)")
        || rest.starts_with(" the file is empty (no header line)")
        || rest.starts_with(" no data rows after the header")
        || (rest.contains(" no sensor_msgs/msg/JointState on ")
            && (rest.contains("; the file's channels: /") || rest.ends_with("; the file has no channels")))
}

/// The names of temporaries (`dyad_files::is_temporary`) in `dirs`.
fn temporaries(dirs: &[&Path]) -> Vec<String> {
    dirs.iter()
        .filter(|d| d.is_dir())
        .flat_map(|d| names(d))
        .filter(|n| dyad_files::is_temporary(n))
        .collect()
}

/// A complete ingest in `out`: its manifest, every stream it lists, nothing else.
fn complete(out: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(out.join(MANIFEST)).map_err(|e| format!("no manifest: {e}"))?;
    let m: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("manifest: {e}"))?;
    let mut want: Vec<String> = m["streams"]
        .as_array()
        .ok_or("manifest has no streams")?
        .iter()
        .map(|s| s["output"].as_str().unwrap_or("?").to_string())
        .chain([MANIFEST.to_string()])
        .collect();
    want.sort();
    match names(out) {
        have if have == want && m["generator"] == "dyad-ingest" => Ok(()),
        have => Err(format!("holds {have:?}, the manifest lists {want:?}")),
    }
}

/// One input kind's campaign: `valid` are the raw folder's files (path, bytes); each mutation
/// changes one of them (`mutated` says which may be), runs the ingest stage into `out` (which
/// holds the last good ingest) and checks the rules.
fn campaign(
    tmp: &Path,
    raw: &Path,
    valid: &[(PathBuf, Vec<u8>)],
    lengths: &dyn Fn(&[u8]) -> Vec<LengthField>,
    count: usize,
    seed: u64,
) -> Tally {
    let out = tmp.join("data");
    let folders = Folders {
        job: "ingest".into(),
        inputs: [("raw".to_string(), raw.to_path_buf())].into(),
        output: out.clone(),
        scratch: None,
    };
    let opts = IngestOptions { keep_going: false };
    let run = || ingest_stage(&opts, &folders, &mut Collected::default());
    run().expect("the valid input ingests");
    let fields: Vec<Vec<LengthField>> = valid.iter().map(|(_, b)| lengths(b)).collect();
    let mut rng = Rng::new(seed);
    let mut t = Tally::default();
    for _ in 0..count {
        let which = rng.below(valid.len());
        let m = mutate(&mut rng, &valid[which].1, &fields[which]);
        for (i, (path, bytes)) in valid.iter().enumerate() {
            std::fs::write(path, if i == which { &m.bytes } else { bytes }).unwrap();
        }
        let file = &valid[which].0;
        let (before, around) = (snapshot(&out), outputs(tmp));
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(run));
        t.mutations += 1;
        let miss = |t: &mut Tally, what: String| {
            if t.misses.len() < 20 {
                t.misses.push(format!("{} of {}: {what}", m.kind, file.display()));
            }
        };
        let left = temporaries(&[tmp, &out]);
        if !left.is_empty() || outputs(tmp) != around {
            t.partial += 1;
            miss(
                &mut t,
                format!("left {left:?}, beside the output {:?}", outputs(tmp)),
            );
        }
        match result {
            Err(_) => {
                t.panics += 1;
                miss(&mut t, "panicked".into());
            }
            Ok(Ok(_)) => {
                t.accepted += 1;
                if let Err(e) = complete(&out) {
                    t.partial += 1;
                    miss(&mut t, format!("accepted, but the output {e}"));
                }
            }
            Ok(Err(e)) => {
                t.refused += 1;
                let message = e.to_string();
                if e.file() != file.as_path() || !names_where(&message, file) {
                    t.unnamed += 1;
                    miss(&mut t, format!("refused without saying where: {message}"));
                }
                if snapshot(&out) != before {
                    t.partial += 1;
                    miss(&mut t, format!("refused ({message}), but the output changed"));
                }
            }
        }
    }
    t
}

/// Offsets of every record's length in an MCAP file, of the records inside an uncompressed
/// chunk, of a chunk's sizes and compression name, and of each message's first CDR string
/// length (the header's frame id).
fn mcap_lengths(bytes: &[u8]) -> Vec<LengthField> {
    fn u64_at(b: &[u8], at: usize) -> Option<u64> {
        Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
    }
    fn records(b: &[u8], mut at: usize, end: usize, out: &mut Vec<LengthField>) {
        let field = |offset, width| LengthField { offset, width };
        while let Some(len) = u64_at(b, at + 1).filter(|_| at + 9 <= end) {
            let (op, body) = (b[at], at + 9);
            let Some(body_end) = body.checked_add(len as usize).filter(|&e| e <= end) else {
                return;
            };
            out.push(field(at + 1, 8));
            match op {
                // Chunk: start, end, uncompressed size, crc, compression (string), records.
                0x06 => {
                    let name_len = u32::from_le_bytes(b[body + 28..body + 32].try_into().unwrap()) as usize;
                    out.extend([
                        field(body + 16, 8),
                        field(body + 28, 4),
                        field(body + 32 + name_len, 8),
                    ]);
                    if name_len == 0 {
                        records(b, body + 40, body_end, out);
                    }
                }
                // Message: channel, sequence, log and publish time, then the CDR payload:
                // encapsulation (4), stamp (8), frame id length.
                0x05 => out.push(field(body + 22 + 12, 4)),
                _ => {}
            }
            at = body_end;
        }
    }
    let mut out = Vec::new();
    records(bytes, 8, bytes.len(), &mut out);
    out
}

fn report(input: &str, t: &Tally, seconds: f64, seed: u64) {
    eprintln!(
        "| input | mutations | accepted | refused | panics | partial outputs | refusals not naming where | s |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|");
    eprintln!("{}", t.row(input, seconds));
    eprintln!("(seed {seed})");
    let misses = t.panics + t.partial + t.unnamed;
    assert!(
        misses == 0,
        "{misses} misses in {} mutations of {input}; the first ones:\n{}",
        t.mutations,
        t.misses.join("\n")
    );
}

/// Mutations per input kind by default: each test stays under ~45 s on 2 cores. A CSV pair
/// costs 4-6 ms a mutation (the partner file is converted and flushed too), an MCAP 1-2 ms.
const CSV_MUTATIONS: u64 = 5_000;
const MCAP_MUTATIONS: u64 = 10_000;

#[test]
fn mutated_csv_logs_are_ingested_whole_or_refused_naming_where() {
    let count = env_or("DYAD_MUTATIONS", CSV_MUTATIONS) as usize;
    let seed = env_or("DYAD_MUTATION_SEED", 19);
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let valid: Vec<(PathBuf, Vec<u8>)> = [Role::Patient, Role::Therapist]
        .into_iter()
        .map(|role| {
            let p = csv_of(&raw, 1, role, ROWS_PER_LOG);
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect();
    let started = Instant::now();
    let t = campaign(tmp.path(), &raw, &valid, &|_| Vec::new(), count, seed);
    report("CORC CSV pair", &t, started.elapsed().as_secs_f64(), seed);
}

#[test]
fn mutated_session_mcaps_are_ingested_whole_or_refused_naming_where() {
    let count = env_or("DYAD_MUTATIONS", MCAP_MUTATIONS) as usize;
    let seed = env_or("DYAD_MUTATION_SEED", 19);
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let p = session_mcap_of(&raw, 1, &Role::ALL, &[], true, ROWS_PER_LOG);
    let bytes = std::fs::read(&p).unwrap();
    assert!(
        mcap_lengths(&bytes).len() > 2 * ROWS_PER_LOG,
        "the walk finds the messages"
    );
    let started = Instant::now();
    let t = campaign(tmp.path(), &raw, &[(p, bytes)], &mcap_lengths, count, seed);
    report("session MCAP", &t, started.elapsed().as_secs_f64(), seed);
}
