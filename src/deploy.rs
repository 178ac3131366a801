//! `dyad deploy package`: the self-contained folder for the robot PC (bundle, dyad-node,
//! parameter file, launch script, README).

use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Build the robot package for a bundle folder.
    Package(PackageArgs),
}

#[derive(clap::Args)]
pub struct PackageArgs {
    /// Bundle folder written by the pipeline's package stage (manifest.json, model.pt, golden.json).
    bundle: PathBuf,
    /// New folder for the package.
    #[arg(long)]
    out: PathBuf,
    /// The dyad-node binary to ship (default: dyad-node beside this dyad binary).
    #[arg(long)]
    node_binary: Option<PathBuf>,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Package(args) => package(args),
    }
}

fn package(args: PackageArgs) -> anyhow::Result<()> {
    let node_binary = match args.node_binary {
        Some(p) => p,
        None => std::env::current_exe()
            .context("locating the dyad binary")?
            .with_file_name("dyad-node"),
    };
    let report = dyad_node::package(&args.bundle, &node_binary, &args.out)
        .with_context(|| format!("packaging {}", args.bundle.display()))?;
    println!(
        "robot package {} (model sha256 {}):",
        report.dir.display(),
        report.model_sha256
    );
    for (file, sha) in &report.files {
        println!("  {file:<28} {}", &sha[..16]);
    }
    Ok(())
}
