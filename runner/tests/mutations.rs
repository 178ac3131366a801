//! The experiment-file part of issue 19's fault campaign: seeded mutations (`dyad-mutate`) of a
//! valid experiment with every table (`experiments/quick.toml` and an `[executor]` with Slurm
//! settings and a per-stage override), each read by `Experiment::load` (what `dyad run` and
//! `dyad queue` call). What must hold: no panic, and every refusal names the file and either
//! the line and column or the key (`lstm.epochs`) of a table the format has. `DYAD_MUTATIONS`
//! sets the count, `DYAD_MUTATION_SEED` the seed.

use dyad_mutate::{mutate, Rng};
use dyad_runner::{Experiment, ExperimentError};
use std::path::Path;
use std::time::Instant;

/// The shipped quick experiment (every stage's table) and an executor table with every key.
fn valid() -> String {
    format!(
        "{}\n[executor]\nkind = \"local\"\n\n[executor.slurm]\npartition = \"gpu\"\ntime_limit_min = 120\n\
         cpus = 4\nmemory_mb = 8000\ngpus = 0\nretries = 1\narray_throttle = 8\npoll_ms = 2000\n\n\
         [executor.slurm.stage.lstm]\ncpus = 8\ngpus = 1\nmemory_mb = 16000\n",
        include_str!("../../experiments/quick.toml")
    )
}

/// The top-level keys and tables of an experiment file.
const TOP_LEVEL: [&str; 15] = [
    "name",
    "dataset",
    "ingest",
    "sync",
    "segment",
    "outliers",
    "vae",
    "gmm",
    "forcefield",
    "windows",
    "lstm",
    "calibrate",
    "package",
    "closedloop",
    "executor",
];

/// `line N, column M` somewhere in `message`.
fn has_line_and_column(message: &str) -> bool {
    message.match_indices("line ").any(|(i, _)| {
        let tail = &message[i + 5..];
        let n = tail.chars().take_while(char::is_ascii_digit).count();
        n > 0
            && tail[n..]
                .strip_prefix(", column ")
                .is_some_and(|c| c.starts_with(|d: char| d.is_ascii_digit()))
    })
}

/// Whether a refusal says where: the file, and the line and column (syntax, unknown key, wrong
/// type), or a key under one of the format's tables, shown in backticks (a value out of range).
fn names_where(e: &ExperimentError, file: &Path) -> bool {
    let message = e.to_string();
    let keyed = match e {
        ExperimentError::Invalid { key, .. } => {
            TOP_LEVEL.contains(&key.split('.').next().unwrap_or_default())
                && message.contains(&format!("`{key}`"))
        }
        _ => false,
    };
    message.contains(&file.display().to_string()) && (keyed || has_line_and_column(&message))
}

#[test]
fn mutated_experiment_files_never_panic_and_refusals_say_where() {
    let env = |name: &str, default: u64| {
        std::env::var(name)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (count, seed) = (env("DYAD_MUTATIONS", 10_000), env("DYAD_MUTATION_SEED", 19));
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("experiment.toml");
    let valid = valid();
    std::fs::write(&file, &valid).unwrap();
    Experiment::load(&file).expect("the valid experiment loads");
    let mut rng = Rng::new(seed);
    let (mut accepted, mut refused, mut panics, mut unnamed) = (0, 0, 0, 0);
    let mut misses = Vec::new();
    let started = Instant::now();
    for _ in 0..count {
        let m = mutate(&mut rng, valid.as_bytes(), &[]);
        std::fs::write(&file, &m.bytes).unwrap();
        match std::panic::catch_unwind(|| Experiment::load(&file)) {
            Err(_) => {
                panics += 1;
                misses.push(format!("{}: panicked", m.kind));
            }
            Ok(Ok(_)) => accepted += 1,
            Ok(Err(e)) => {
                refused += 1;
                if !names_where(&e, &file) {
                    unnamed += 1;
                    misses.push(format!("{}: refused without saying where: {e}", m.kind));
                }
            }
        }
    }
    eprintln!("| input | mutations | accepted | refused | panics | partial outputs | refusals not naming where | s |");
    eprintln!("|---|---|---|---|---|---|---|---|");
    eprintln!(
        "| experiment TOML | {count} | {accepted} | {refused} | {panics} | – | {unnamed} | {:.1} |",
        started.elapsed().as_secs_f64()
    );
    eprintln!("(seed {seed})");
    assert!(
        misses.is_empty(),
        "{} misses in {count} mutated experiment files; the first ones:\n{}",
        misses.len(),
        misses.iter().take(15).cloned().collect::<Vec<_>>().join("\n")
    );
}
