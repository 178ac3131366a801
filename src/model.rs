use anyhow::{bail, Context};
use dyad_torchscript::{GoldenFile, Model};
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Run TorchScript model(s) on a golden input and compare with the golden outputs.
    Verify(VerifyArgs),
}

#[derive(clap::Args)]
pub struct VerifyArgs {
    /// TorchScript files; each is matched to the golden entry with its file name.
    #[arg(required = true)]
    models: Vec<PathBuf>,
    /// Golden vectors (input window and expected outputs per model file name).
    #[arg(long)]
    golden: PathBuf,
    /// Largest allowed absolute difference per output value (default: the bound between two
    /// f32 implementations of the LSTMs, the one the package stage and the node check with).
    #[arg(long, default_value_t = dyad_tolerance::LSTM_OUTPUT)]
    tolerance: f32,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Verify(args) => verify(args),
    }
}

fn verify(args: VerifyArgs) -> anyhow::Result<()> {
    let golden = GoldenFile::read(&args.golden)?;
    let mut failed = Vec::new();
    for path in &args.models {
        let model = Model::load(path)?;
        let v = golden
            .verify(&model, args.tolerance)
            .with_context(|| format!("verifying {}", path.display()))?;
        let hash = match &v.expected_sha256 {
            Some(h) if *h == v.sha256 => "sha256 matches".to_string(),
            Some(h) => format!("sha256 {} differs from golden {h}", v.sha256),
            None => format!("sha256 {}", v.sha256),
        };
        let verdict = if v.passed() { "ok" } else { "FAILED" };
        println!(
            "{verdict:6} {}  max |diff| {:.2e} (tolerance {:.0e}), {hash}",
            path.display(),
            v.max_abs_diff,
            v.tolerance
        );
        if !v.passed() {
            failed.push(path.display().to_string());
        }
    }
    if !failed.is_empty() {
        bail!(
            "{} model(s) do not reproduce {}: {}",
            failed.len(),
            args.golden.display(),
            failed.join(", ")
        );
    }
    Ok(())
}
