//! The binary owns the terminal, the arguments and the exit code; every stage lives in its
//! crate (ARCHITECTURE.md §3). So `src/` neither names libtorch, polars or plotters nor
//! depends on them directly, and stays small enough to read in one sitting.

use std::path::{Path, PathBuf};

/// Every `.rs` file under `src/`, sorted.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(sources(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    out.sort();
    out
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The identifiers a use of the heavy crates starts with, in code rather than a comment.
const HEAVY: [&str; 3] = ["tch::", "polars::", "plotters::"];

#[test]
fn src_uses_no_libtorch_polars_or_plotters() {
    let mut found = Vec::new();
    for path in sources(&src()) {
        let text = std::fs::read_to_string(&path).unwrap();
        for (i, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or_default();
            if HEAVY.iter().any(|h| code.contains(h)) {
                found.push(format!("{}:{}: {}", path.display(), i + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "stage logic belongs in its pipeline crate:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_binary_has_no_direct_dependency_on_them() {
    let manifest = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).unwrap();
    let package = manifest.split("[package]").nth(1).unwrap();
    let deps = package
        .split("[dependencies]")
        .nth(1)
        .unwrap()
        .split("\n[")
        .next()
        .unwrap();
    for heavy in ["tch", "polars", "plotters"] {
        let direct = deps
            .lines()
            .any(|l| l.split(['.', ' ', '=']).next() == Some(heavy));
        assert!(!direct, "the binary depends on {heavy} directly:\n{deps}");
    }
}

#[test]
fn src_is_under_1500_lines() {
    let lines: usize = sources(&src())
        .iter()
        .map(|p| std::fs::read_to_string(p).unwrap().lines().count())
        .sum();
    assert!(
        lines < 1500,
        "src/ has {lines} lines: move logic that is not arguments, printing or exit codes into a crate"
    );
}

#[test]
fn the_line_scan_sees_a_planted_use() {
    let code = "let t = tch::Tensor::zeros(&[1], tch::kind::FLOAT_CPU); // tch:: in a comment is fine";
    let stripped = code.split("//").next().unwrap();
    assert!(HEAVY.iter().any(|h| stripped.contains(h)));
    assert!(!HEAVY.iter().any(|h| "// tch:: only in a comment"
        .split("//")
        .next()
        .unwrap()
        .contains(h)));
}
