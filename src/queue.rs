//! `dyad queue` adds a run to the database's queue; `dyad worker` takes queued runs in order
//! (and runs whose runner died) and executes them like `dyad run`.

use crate::run::{execute, provenance, ExecArgs, StoreArgs};
use anyhow::Context;
use dyad_runner::{ContentHash, Experiment, Recorder};
use dyad_store::{QueuedRun, Store};
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct QueueArgs {
    /// Experiment file, validated before it is queued.
    experiment: PathBuf,
    #[command(flatten)]
    store: StoreArgs,
}

#[derive(clap::Args)]
pub struct WorkerArgs {
    #[command(flatten)]
    exec: ExecArgs,
    #[command(flatten)]
    store: StoreArgs,
    /// Seconds between looks at an empty queue.
    #[arg(long, default_value_t = 2.0)]
    poll_s: f64,
    /// Exit once the queue is empty instead of waiting for more runs.
    #[arg(long)]
    exit_when_empty: bool,
}

pub fn queue(args: QueueArgs) -> anyhow::Result<()> {
    let experiment = Experiment::load(&args.experiment)?;
    let content = std::fs::read_to_string(&args.experiment)
        .with_context(|| format!("reading {}", args.experiment.display()))?;
    let store = Store::open(&args.store.db)?;
    let id = store.experiment(&experiment.name, &content, &ContentHash::of(content.as_bytes()).0)?;
    let run = store.queue_run(id, &provenance(&args.experiment, &experiment))?;
    println!(
        "queued run {run} of {} in {}; `dyad worker --db {}` runs it",
        experiment.name,
        args.store.db.display(),
        args.store.db.display()
    );
    Ok(())
}

/// The experiment of a claimed run, parsed again from its stored content (relative raw paths
/// resolve against the file it was queued from).
fn experiment_of(q: &QueuedRun) -> anyhow::Result<Experiment> {
    let p: serde_json::Value = serde_json::from_str(&q.provenance).context("run provenance is not JSON")?;
    let file = PathBuf::from(p["experiment_file"].as_str().unwrap_or("queued.toml"));
    Ok(Experiment::parse(&file, &q.content)?)
}

fn work_on(store: &Store, q: &QueuedRun, resumed: bool, args: &WorkerArgs) -> anyhow::Result<bool> {
    let experiment = match experiment_of(q) {
        Ok(e) => e,
        Err(e) => {
            store.finish_run(q.id, "failed")?;
            eprintln!(
                "run {}: its experiment no longer validates, marked failed: {e:#}",
                q.id
            );
            return Ok(false);
        }
    };
    let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
    let recorder = Recorder::attach(store, q.id, resumed, &plan)?;
    let summary = execute(store, &recorder, &experiment.name, &plan, &args.exec, &args.store)?;
    Ok(summary.succeeded())
}

pub fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.poll_s.is_finite() && args.poll_s > 0.0,
        "--poll-s {} must be a positive number of seconds",
        args.poll_s
    );
    let store = Store::open(&args.store.db)?;
    let (mut done, mut failed) = (0usize, 0usize);
    eprintln!("worker {} on {}", std::process::id(), args.store.db.display());
    loop {
        let next = match store.claim_orphaned_run()? {
            Some(q) => Some((q, true)),
            None => store.claim_queued_run()?.map(|q| (q, false)),
        };
        match next {
            Some((q, resumed)) => {
                if work_on(&store, &q, resumed, &args)? {
                    done += 1;
                } else {
                    failed += 1;
                }
            }
            None if args.exit_when_empty => break,
            None => std::thread::sleep(Duration::from_secs_f64(args.poll_s)),
        }
    }
    println!("queue empty: {done} runs succeeded, {failed} failed");
    anyhow::ensure!(
        failed == 0,
        "{failed} queued runs failed (dyad status shows their jobs)"
    );
    Ok(())
}
