//! Every comparison between two independent float implementations takes its bound from
//! `dyad-tolerance`, the one module that says where each bound comes from. This test reads the
//! workspace's Rust and Python sources: in any file that runs a second implementation (the
//! native kernel, a TorchScript model or golden vectors, PyTorch, scikit-learn, gmr), an upper
//! bound written as a literal in scientific notation (`< 1e-6`, `<= 2e-6`) fails it, naming the
//! file and line and the constant to use instead, unless that line or the one above says it
//! compares "not two implementations" and why (a fake's own arithmetic, a hand-computed value).

use std::path::{Path, PathBuf};

/// A file that mentions one of these compares against another implementation.
const PEERS: [&str; 10] = [
    "NativeLstm",
    "dyad_torchscript",
    "GoldenFile",
    "golden.json",
    "torch.jit",
    "sklearn",
    "from gmr",
    "gmr_predict",
    "authors_weights",
    "verify_native",
];

/// What a line (or the line above it) says when its literal bound is not between two
/// implementations.
const EXEMPT: &str = "not two implementations";

/// Folders that hold no sources of ours.
const SKIP: [&str; 6] = ["target", ".venv", ".git", ".dyad", "node_modules", "tolerance"];

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p.is_dir() {
            if !SKIP.contains(&name.as_str()) && !name.starts_with('.') {
                sources(&p, out);
            }
        } else if name.ends_with(".rs") || name.ends_with(".py") {
            out.push(p);
        }
    }
}

/// The literal after `<` or `<=` at `at`, if it is a number in scientific notation.
fn bound_literal(line: &str, at: usize) -> Option<&str> {
    let rest = line[at + 1..]
        .strip_prefix('=')
        .unwrap_or(&line[at + 1..])
        .trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || "._eE-+".contains(c)))
        .unwrap_or(rest.len());
    let lit = &rest[..end];
    let starts_with_digit = lit.chars().next().is_some_and(|c| c.is_ascii_digit());
    (starts_with_digit && lit.contains(['e', 'E'])).then_some(lit)
}

/// A line split into its code and its comment (`//` in Rust, `#` in Python).
fn split_comment<'a>(line: &'a str, marker: &str) -> (&'a str, &'a str) {
    match line.find(marker) {
        Some(at) => (&line[..at], &line[at..]),
        None => (line, ""),
    }
}

/// Whether the statement that line `n` belongs to says [`EXEMPT`]: in a comment on the line
/// itself, or on the lines above it up to the end of the previous statement (a line whose code
/// ends in `;`, `{` or `}`).
fn exempt(lines: &[&str], n: usize, marker: &str) -> bool {
    let says = |comment: &str| comment.to_lowercase().contains(EXEMPT);
    if says(split_comment(lines[n], marker).1) {
        return true;
    }
    for line in lines[..n].iter().rev() {
        let (code, comment) = split_comment(line, marker);
        if code.trim_end().ends_with([';', '{', '}']) {
            return false;
        }
        if says(comment) {
            return true;
        }
    }
    false
}

/// `(line number, literal)` of every literal upper bound in `text` (Rust, or Python when
/// `marker` is `#`): comments skipped, statements [`exempt`]ed skipped.
fn literal_bounds(text: &str, marker: &str) -> Vec<(usize, String)> {
    let mut found = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    for (n, line) in lines.iter().enumerate() {
        let code = split_comment(line, marker).0;
        if code.trim().is_empty() || exempt(&lines, n, marker) {
            continue;
        }
        for (at, _) in code.match_indices('<') {
            if let Some(lit) = bound_literal(code, at) {
                found.push((n + 1, lit.to_string()));
            }
        }
    }
    found
}

#[test]
fn the_scanner_finds_literal_bounds_and_nothing_else() {
    let text = [
        "assert!(d < 1e-6);",
        "// d < 1e-6 in a comment",
        "assert diff <= 2.5e-5",
        "let v: Vec<f32> = x;",
        "if a < b {}",
        "assert!(d < 10.0);",
        "// Not two implementations: the fake's own arithmetic.",
        "assert!(d < 1e-9);",
        "assert!(d < 1e-9); // not two implementations: by hand",
        "assert!(d <= 3E-7 && e < 1e-4);",
        "// Not two implementations: a statement over lines.",
        "assert!(",
        "    d < 1e-9,",
        ");",
    ]
    .join("\n");
    assert_eq!(
        literal_bounds(&text, "//"),
        [
            (1, "1e-6".to_string()),
            (3, "2.5e-5".to_string()),
            (10, "3E-7".to_string()),
            (10, "1e-4".to_string())
        ]
    );
    assert!(literal_bounds("assert d <= 1e-5  # not two implementations: by hand", "#").is_empty());
    assert_eq!(
        literal_bounds("assert d <= 1e-5  # torch", "#"),
        [(1, "1e-5".to_string())]
    );
}

#[test]
fn cross_implementation_bounds_come_from_dyad_tolerance() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    sources(root, &mut files);
    let mut offences = Vec::new();
    let mut peers = 0;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        if f.ends_with("tests/tolerances.rs") || !PEERS.iter().any(|p| text.contains(p)) {
            continue;
        }
        peers += 1;
        let marker = if f.extension().is_some_and(|e| e == "py") {
            "#"
        } else {
            "//"
        };
        for (line, lit) in literal_bounds(&text, marker) {
            offences.push(format!(
                "{}:{line}: bound {lit} written as a literal",
                f.strip_prefix(root).unwrap().display()
            ));
        }
    }
    // The scan must have seen the comparisons it guards (kernel, node, lstm, gmm, Python peers).
    assert!(
        peers >= 10,
        "only {peers} files compare implementations: is the scan reading the tree?"
    );
    assert!(
        offences.is_empty(),
        "use the constant for the pair from dyad_tolerance (LSTM_OUTPUT, KERNEL_ISAS, GMM_SCORE, \
         GMR_PREDICT, GMM_FIT_RELATIVE; Python peers take it as an argument), or add one there \
         with where its size comes from:\n{}",
        offences.join("\n")
    );
}
