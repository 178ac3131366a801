//! `dyad`: the command-line entry point. It parses arguments, calls the library crates and
//! owns the terminal and the exit code; libraries never print.

mod deploy;
mod ingest;
mod job;
mod model;
mod progress;
mod queue;
mod replay;
mod run;
mod serve;
mod simulate;
mod status;
mod sweep;
mod sync;
mod table;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "dyad",
    version,
    about = "Therapist–patient exoskeleton pipeline: simulate, ingest, learn, deploy"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write a simulated therapist–patient dataset (CORC CSV and/or ROS 2 MCAP + truth.json).
    Simulate(simulate::Args),
    /// Convert raw CORC CSV / ROS 2 MCAP logs to typed Parquet streams + manifest.json.
    Ingest(ingest::Args),
    /// Put each session's patient and therapist on one 333 Hz grid, episodes only, mirrored joints paired.
    Sync(sync::Args),
    /// Run an experiment file's stages as jobs (cached by content hash).
    Run(run::Args),
    /// Add an experiment to the database's queue of runs.
    Queue(queue::QueueArgs),
    /// Take queued runs in order and run them (and runs whose runner died).
    Worker(queue::WorkerArgs),
    /// Serve the HTTP API (runs, metrics, tables, artifacts, model registry) with queue workers.
    Serve(serve::Args),
    /// Show runs, or the jobs of one run, from the database.
    Status(status::Args),
    /// Print the Synthetic Therapist's rMSE table (Table I shape) of a run.
    Table(table::Args),
    /// A sweep's combinations ranked, the best tested against each other.
    Sweep(sweep::Args),
    /// Run one job from a spec file (started by `dyad run`).
    #[command(hide = true)]
    Job { spec: std::path::PathBuf },
    /// TorchScript Synthetic Therapist models: check them against golden vectors.
    #[command(subcommand)]
    Model(model::Command),
    /// Stream a recorded session through the robot node's logic at real time (latency, rMSE, MCAP).
    Replay(Box<replay::Args>),
    /// Calibrate a bundle to a new patient from a recording with the therapist.
    Calibrate(Box<dyad_node::calibrate_cli::CalibrateArgs>),
    /// The robot side: build the package for the robot PC.
    #[command(subcommand)]
    Deploy(deploy::Command),
}

fn main() -> ExitCode {
    // `dyad status | head` ends quietly when the pipe closes, as command-line tools do.
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Model(command) => model::run(command),
        Command::Replay(args) => replay::run(*args),
        Command::Deploy(command) => deploy::run(command),
        Command::Calibrate(args) => dyad_node::calibrate_cli::calibrate(&args)
            .map(|report| print!("{report}"))
            .map_err(anyhow::Error::from),
        Command::Ingest(args) => ingest::run(args),
        Command::Sync(args) => sync::run(args),
        Command::Run(args) => run::run(args),
        Command::Status(args) => status::run(args),
        Command::Queue(args) => queue::queue(args),
        Command::Table(args) => table::run(args),
        Command::Sweep(args) => sweep::show(args),
        Command::Worker(args) => queue::worker(args),
        Command::Serve(args) => serve::run(args),
        Command::Job { spec } => job::run(&spec),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
