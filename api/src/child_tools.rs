//! The registry's bundle tools as the `dyad` binary's own subcommands in child processes
//! (`dyad model verify`, `dyad deploy package`): the server never loads libtorch, so a module
//! that crashes it cannot take the API down.

use crate::BundleTools;
use dyad_store::GoldenCheck;
use std::path::{Path, PathBuf};

/// The golden-vector check and the robot package, each run by `exe`.
pub struct DyadBinary {
    /// The `dyad` executable (the server's own, in `dyad serve`).
    pub exe: PathBuf,
}

impl BundleTools for DyadBinary {
    fn verify(&self, bundle: &Path) -> Result<GoldenCheck, String> {
        let out = std::process::Command::new(&self.exe)
            .arg("model")
            .arg("verify")
            .arg(bundle.join("model.pt"))
            .arg("--golden")
            .arg(bundle.join("golden.json"))
            .stdin(std::process::Stdio::null())
            .output()
            .map_err(|e| format!("starting {} model verify: {e}", self.exe.display()))?;
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        // "ok  model.pt  max |diff| 1.19e-7 (tolerance 1e-5), sha256 matches"
        let max_abs_diff = text
            .split("max |diff| ")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse::<f64>().ok());
        let message = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .collect::<Vec<_>>()
            .join("; ");
        Ok(GoldenCheck {
            passed: out.status.success(),
            max_abs_diff,
            message,
        })
    }

    /// `dyad deploy package` in a child process, with the `dyad-node` beside this binary.
    fn package(&self, bundle: &Path, out: &Path) -> Result<(), String> {
        let o = std::process::Command::new(&self.exe)
            .args(["deploy", "package"])
            .arg(bundle)
            .arg("--out")
            .arg(out)
            .stdin(std::process::Stdio::null())
            .output()
            .map_err(|e| format!("starting {} deploy package: {e}", self.exe.display()))?;
        if o.status.success() {
            Ok(())
        } else {
            Err(String::from_utf8_lossy(&o.stderr).trim().to_string())
        }
    }
}
