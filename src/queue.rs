//! `dyad queue` adds a run to the database's queue; `dyad worker` takes queued runs in order
//! (and runs whose runner died) and executes them like `dyad run`.

use crate::run::{execute, provenance, ExecArgs, StoreArgs};
use anyhow::Context;
use dyad_runner::{ContentHash, Experiment, Recorder};
use dyad_store::{QueuedRun, Store, StoreError};
use std::path::PathBuf;
use std::sync::{Condvar, Mutex};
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
    let store = Store::open_at(&args.store.db)?;
    let id = store.experiment(&experiment.name, &content, &ContentHash::of(content.as_bytes()).0)?;
    let run = store.queue_run(id, &provenance(&args.experiment, &experiment, &content))?;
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

/// How a claimed run ended.
enum End {
    Succeeded,
    Failed,
    Cancelled,
    /// Another runner took it over (this worker's lease on it expired): it is theirs now.
    TakenOver,
}

/// Whether `e` says this worker lost its lease on the run (the store refused a write).
fn lease_lost(e: &anyhow::Error) -> bool {
    e.chain()
        .any(|c| matches!(c.downcast_ref::<StoreError>(), Some(StoreError::LeaseLost { .. })))
}

fn work_on(store: &Store, q: &QueuedRun, resumed: bool, opts: &WorkerOptions) -> anyhow::Result<End> {
    let experiment = match experiment_of(q) {
        Ok(e) => e,
        Err(e) => {
            store.finish_run(q.id, "failed")?;
            eprintln!(
                "run {}: its experiment no longer validates, marked failed: {e:#}",
                q.id
            );
            return Ok(End::Failed);
        }
    };
    // Planning hashes the raw data, which can take longer than the lease: keep it meanwhile.
    let Some(planned) = dyad_runner::keep_lease_while(store, q.id, || -> anyhow::Result<_> {
        let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
        let recorder = Recorder::attach(store, q.id, resumed, &plan)?;
        Ok((plan, recorder))
    }) else {
        return Ok(End::TakenOver);
    };
    let (plan, recorder) = planned?;
    let summary = execute(store, &recorder, &experiment, &plan, &opts.exec, &opts.store)?;
    Ok(if summary.cancelled {
        End::Cancelled
    } else if summary.succeeded() {
        End::Succeeded
    } else {
        End::Failed
    })
}

/// What a worker loop needs; `dyad worker` runs one loop, `dyad serve` several threads of it.
#[derive(Clone)]
pub struct WorkerOptions {
    pub exec: ExecArgs,
    pub store: StoreArgs,
    /// Between looks at an empty queue (the doorbell cuts the wait short).
    pub poll: Duration,
    pub exit_when_empty: bool,
}

/// Rung when a run is queued in this process (by the HTTP API), so idle workers take it at
/// once instead of at their next poll. The generation count means a ring between a worker's
/// look at the queue and its wait is not lost.
#[derive(Default)]
pub struct Doorbell {
    generation: Mutex<u64>,
    rung: Condvar,
}

impl Doorbell {
    pub fn ring(&self) {
        *self.generation.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        self.rung.notify_all();
    }

    fn generation(&self) -> u64 {
        *self.generation.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wait(&self, since: u64, timeout: Duration) {
        let g = self.generation.lock().unwrap_or_else(|e| e.into_inner());
        let _ = self.rung.wait_timeout_while(g, timeout, |g| *g == since);
    }
}

#[derive(Default)]
pub struct Tally {
    pub succeeded: usize,
    pub failed: usize,
    pub cancelled: usize,
    /// Runs this worker lost to another runner (it was stopped or cut off past the lease).
    pub taken_over: usize,
}

/// Takes runs (orphaned ones first, then the queue in order) and runs them; returns when the
/// queue is empty if `exit_when_empty`, else never, unless the store fails. A run whose lease
/// this worker lost is left to the runner that took it over, and the worker goes on. A run
/// whose execution errors keeps its lease no longer: after [`dyad_store::LEASE_INTERVALS_TO_EXPIRY`]
/// intervals any worker (of this process too, as the one that restarts) takes it over.
pub fn work(store: &Store, opts: &WorkerOptions, bell: &Doorbell) -> anyhow::Result<Tally> {
    let mut tally = Tally::default();
    loop {
        let since = bell.generation();
        let next = match store.claim_orphaned_run()? {
            Some(q) => Some((q, true)),
            None => store.claim_queued_run()?.map(|q| (q, false)),
        };
        match next {
            Some((q, resumed)) => match work_on(store, &q, resumed, opts) {
                Ok(End::Succeeded) => tally.succeeded += 1,
                Ok(End::Failed) => tally.failed += 1,
                Ok(End::Cancelled) => tally.cancelled += 1,
                Ok(End::TakenOver) => {
                    eprintln!(
                        "run {}: another runner took it over while it was being planned",
                        q.id
                    );
                    tally.taken_over += 1
                }
                Err(e) if lease_lost(&e) => {
                    eprintln!("{e:#}");
                    tally.taken_over += 1
                }
                Err(e) => return Err(e),
            },
            None if opts.exit_when_empty => return Ok(tally),
            None => bell.wait(since, opts.poll),
        }
    }
}

pub fn poll_duration(poll_s: f64) -> anyhow::Result<Duration> {
    anyhow::ensure!(
        poll_s.is_finite() && poll_s > 0.0 && poll_s <= 3600.0,
        "--poll-s {poll_s} must be a number of seconds in (0, 3600]"
    );
    Ok(Duration::from_secs_f64(poll_s))
}

pub fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    let opts = WorkerOptions {
        poll: poll_duration(args.poll_s)?,
        exec: args.exec,
        store: args.store,
        exit_when_empty: args.exit_when_empty,
    };
    let store = Store::open_at(&opts.store.db)?;
    eprintln!("worker {} on {}", std::process::id(), opts.store.db.display());
    let t = work(&store, &opts, &Doorbell::default())?;
    let also = |n: usize, what: &str| {
        if n > 0 {
            format!(", {n} {what}")
        } else {
            String::new()
        }
    };
    println!(
        "queue empty: {} runs succeeded, {} failed{}{}",
        t.succeeded,
        t.failed,
        also(t.cancelled, "cancelled"),
        also(t.taken_over, "taken over by another runner")
    );
    anyhow::ensure!(
        t.failed == 0,
        "{} queued runs failed (dyad status shows their jobs)",
        t.failed
    );
    anyhow::ensure!(
        t.taken_over == 0,
        "{} runs were taken over by another runner: this worker was stopped or cut off from the \
         database for longer than {} lease intervals of {:?}, so it stopped them",
        t.taken_over,
        dyad_store::LEASE_INTERVALS_TO_EXPIRY,
        store.lease_interval()
    );
    Ok(())
}
