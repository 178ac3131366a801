//! The robot package and the lean-binary rule: dyad-node links tch, ros2-client and mcap,
//! never polars, sqlx or axum.

mod common;

use common::{bundle_from_authors, manifest};
use std::path::{Path, PathBuf};
use std::process::Command;

const FORBIDDEN: [&str; 3] = ["polars", "sqlx", "axum"];

fn node_binary() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_dyad-node"))
}

#[test]
fn cargo_tree_of_dyad_node_has_no_polars_sqlx_or_axum() {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(&workspace)
        .args([
            "tree",
            "--offline",
            "-p",
            "dyad-node",
            "--edges",
            "normal",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ])
        .output()
        .unwrap();
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let crates: Vec<&str> = tree.lines().filter_map(|l| l.split_whitespace().next()).collect();
    for needed in ["tch", "ros2-client", "mcap", "dyad-torchscript"] {
        assert!(
            crates.contains(&needed),
            "{needed} missing from the tree:\n{tree}"
        );
    }
    for bad in FORBIDDEN {
        let hits: Vec<&&str> = crates.iter().filter(|c| c.starts_with(bad)).collect();
        assert!(hits.is_empty(), "dyad-node depends on {hits:?}");
    }
}

#[test]
fn the_binary_carries_no_trace_of_them_and_resolves_its_libraries() {
    let bytes = std::fs::read(node_binary()).unwrap();
    let contains = |needle: &str| bytes.windows(needle.len()).any(|w| w == needle.as_bytes());
    // Crate names survive in symbols and panic locations: the scan sees what is linked.
    assert!(
        contains("rustdds") && contains("dyad_torchscript"),
        "the scan must see linked crates"
    );
    for bad in FORBIDDEN {
        assert!(!contains(bad), "`{bad}` appears in {}", node_binary().display());
    }
    let ldd = Command::new("ldd").arg(node_binary()).output().unwrap();
    let libs = String::from_utf8_lossy(&ldd.stdout);
    assert!(libs.contains("libtorch_cpu.so"), "{libs}");
    assert!(!libs.contains("not found"), "unresolved libraries:\n{libs}");
}

#[test]
fn the_package_holds_everything_and_its_node_checks_out() {
    let tmp = tempfile::tempdir().unwrap();
    let bundle = bundle_from_authors(&tmp.path().join("bundle"), &manifest());
    let out = tmp.path().join("robot");
    let report = dyad_node::package(&bundle, &node_binary(), &out).unwrap();
    let files: Vec<&str> = report.files.iter().map(|(f, _)| f.as_str()).collect();
    assert_eq!(
        files,
        [
            "README.md",
            "bin/dyad-node",
            "bundle/golden.json",
            "bundle/manifest.json",
            "bundle/model.pt",
            "dyad-node.toml",
            "run-dyad-node.sh"
        ]
    );
    let check = Command::new(out.join("run-dyad-node.sh"))
        .arg("--check")
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&check.stdout).trim(), "ok");
    let params: dyad_node::Params =
        toml::from_str(&std::fs::read_to_string(out.join("dyad-node.toml")).unwrap()).unwrap();
    assert_eq!(params, dyad_node::Params::default());
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(readme.contains(&report.model_sha256));
    for section in [
        "## Install",
        "cyclictest",
        "## Wiring to ros2_control",
        "## Reading /diagnostics",
        "## Rolling back",
        "## Patients",
        "dyad-node calibrate",
    ] {
        assert!(
            readme.contains(section),
            "the robot PC's README lacks {section:?}"
        );
    }

    // A PC where the binary cannot find libtorch (as ldd reports it) and DYAD_LIBTORCH is unset:
    // the start script says what to install and where to point, instead of a loader error.
    let fake = tmp.path().join("fake-ldd");
    std::fs::create_dir_all(&fake).unwrap();
    let ldd = fake.join("ldd");
    std::fs::write(&ldd, "#!/bin/sh\necho '\tlibtorch_cpu.so => not found'\n").unwrap();
    std::fs::set_permissions(&ldd, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let missing = Command::new(out.join("run-dyad-node.sh"))
        .arg("--check")
        .env_remove("DYAD_LIBTORCH")
        .env(
            "PATH",
            format!("{}:{}", fake.display(), std::env::var("PATH").unwrap()),
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(missing.status.code(), Some(2), "{err}");
    assert!(
        err.contains("libtorch 2.13.0 is not found") && err.contains("DYAD_LIBTORCH"),
        "{err}"
    );

    let again = dyad_node::package(&bundle, &node_binary(), &out)
        .unwrap_err()
        .to_string();
    assert!(again.contains("already exists"), "{again}");
}

#[test]
fn the_package_of_a_bundle_that_holds_one_patient_s_identity_runs_for_that_patient() {
    let tmp = tempfile::tempdir().unwrap();
    let mut m = manifest();
    m.fold = "identity".into();
    m.patient = Some("PT3".into());
    let bundle = bundle_from_authors(&tmp.path().join("bundle"), &m);
    let out = tmp.path().join("robot");
    dyad_node::package(&bundle, &node_binary(), &out).unwrap();
    let params: dyad_node::Params =
        toml::from_str(&std::fs::read_to_string(out.join("dyad-node.toml")).unwrap()).unwrap();
    assert_eq!(params.patient, "PT3");
    let other = Command::new(out.join("run-dyad-node.sh"))
        .args(["--check", "--patient", "PT2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(!other.status.success(), "{err}");
    assert!(err.contains("holds PT3's identity"), "{err}");
}

#[test]
fn a_bundle_that_fails_its_golden_vectors_is_not_packaged() {
    let tmp = tempfile::tempdir().unwrap();
    let bundle = bundle_from_authors(&tmp.path().join("bundle"), &manifest());
    std::fs::copy(
        common::authors().join("stacked_model.pt"),
        bundle.join("model.pt"),
    )
    .unwrap();
    let out = tmp.path().join("robot");
    let err = dyad_node::package(&bundle, &node_binary(), &out)
        .unwrap_err()
        .to_string();
    assert!(err.contains("does not reproduce"), "{err}");
    assert!(!out.exists());
    let err = dyad_node::package(&bundle, &tmp.path().join("no-such-binary"), &out)
        .unwrap_err()
        .to_string();
    assert!(err.contains("cargo build --release -p dyad-node"), "{err}");
}
