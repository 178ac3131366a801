//! `dyad queue` adds a run to the database's queue; `dyad worker` takes queued runs in order
//! (and runs whose runner died) and executes them like `dyad run`.

use crate::run::{execute, provenance, ExecArgs, StoreArgs};
use anyhow::Context;
use dyad_runner::{work_loop, Claim, ContentHash, Doorbell, Experiment, Polling, Recorder, RunEnd, Tally};
use dyad_store::{QueuedRun, Store, StoreError};
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct QueueArgs {
    /// Experiment file, validated before it is queued.
    experiment: PathBuf,
    #[command(flatten)]
    store: StoreArgs,
    /// Most runs the file's `[sweep]` may make; a larger sweep is refused with its count.
    #[arg(long, default_value_t = dyad_runner::SWEEP_MAX_RUNS)]
    max_sweep_runs: usize,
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
    if let Some((content, sweep)) = dyad_runner::sweep_in(&args.experiment, args.max_sweep_runs)? {
        let store = Store::open_at(&args.store.db)?;
        let (id, runs) = crate::sweep::queue(&store, &args.experiment, &content, &sweep)?;
        let db = args.store.db.display();
        println!("queued sweep {id} of {}: {runs}; `dyad worker --db {db}` runs them, `dyad sweep {id} --db {db}` ranks them", sweep.name);
        return Ok(());
    }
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

/// Whether `e` says this worker lost its lease on the run (the store refused a write).
fn lease_lost(e: &anyhow::Error) -> bool {
    e.chain()
        .any(|c| matches!(c.downcast_ref::<StoreError>(), Some(StoreError::LeaseLost { .. })))
}

fn work_on(store: &Store, q: &QueuedRun, resumed: bool, opts: &WorkerOptions) -> anyhow::Result<RunEnd> {
    let experiment = match dyad_runner::queued_experiment(q) {
        Ok(e) => e,
        Err(e) => {
            store.finish_run(q.id, "failed")?;
            eprintln!(
                "run {}: its experiment no longer validates, marked failed: {e:#}",
                q.id
            );
            return Ok(RunEnd::Failed);
        }
    };
    // Planning hashes the raw data, which can take longer than the lease: keep it meanwhile.
    let Some(planned) = dyad_runner::keep_lease_while(store, q.id, || -> anyhow::Result<_> {
        let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
        let recorder = Recorder::attach(store, q.id, resumed, &plan)?;
        Ok((plan, recorder))
    }) else {
        eprintln!(
            "run {}: another runner took it over while it was being planned",
            q.id
        );
        return Ok(RunEnd::TakenOver);
    };
    let (plan, recorder) = planned?;
    let summary = execute(store, &recorder, &experiment, &plan, &opts.exec, &opts.store)?;
    Ok(if summary.cancelled {
        RunEnd::Cancelled
    } else if summary.succeeded() {
        RunEnd::Succeeded
    } else {
        RunEnd::Failed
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

/// Takes runs (orphaned ones first, then the queue in order) and runs them; returns when the
/// queue is empty if `exit_when_empty`, else never, unless the store fails. A run whose lease
/// this worker lost is left to the runner that took it over, and the worker goes on. A run
/// whose execution errors keeps its lease no longer: after [`dyad_store::LEASE_INTERVALS_TO_EXPIRY`]
/// intervals any worker (of this process too, as the one that restarts) takes it over.
pub fn work(store: &Store, opts: &WorkerOptions, bell: &Doorbell) -> anyhow::Result<Tally> {
    work_from(store, opts, bell, &|| {
        Ok(match store.claim_orphaned_run()? {
            Some(q) => Some((q, true)),
            None => store.claim_queued_run()?.map(|q| (q, false)),
        })
    })
}

/// Runs the sweep's queued runs in order, as [`work`] runs the queue, until none is left.
pub fn work_sweep(store: &Store, sweep: i64, opts: &WorkerOptions) -> anyhow::Result<Tally> {
    let next = || Ok(store.claim_queued_run_of_sweep(sweep)?.map(|q| (q, false)));
    work_from(store, opts, &Doorbell::default(), &next)
}

fn work_from(store: &Store, opts: &WorkerOptions, bell: &Doorbell, claim: &Claim) -> anyhow::Result<Tally> {
    let polling = Polling {
        bell,
        poll: opts.poll,
        exit_when_empty: opts.exit_when_empty,
    };
    work_loop(
        &polling,
        claim,
        &mut |q, resumed| match work_on(store, q, resumed, opts) {
            Err(e) if lease_lost(&e) => {
                eprintln!("{e:#}");
                Ok(RunEnd::TakenOver)
            }
            end => end,
        },
    )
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
    println!("queue empty: {t}");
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
