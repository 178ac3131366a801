//! `dyad`: the command-line entry point. It parses arguments, calls the library crates and
//! owns the terminal and the exit code; libraries never print.

mod ingest;
mod model;
mod simulate;
mod sync;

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
    /// TorchScript Synthetic Therapist models: check them against golden vectors.
    #[command(subcommand)]
    Model(model::Command),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Model(command) => model::run(command),
        Command::Ingest(args) => ingest::run(args),
        Command::Sync(args) => sync::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
