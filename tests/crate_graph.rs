//! The crate ladder runs one way. What the training side and the robot side both need (the
//! LSTM weights layout, the ROS 2 messages and file formats, the tolerances, the parameters)
//! sits in top-level leaf crates; no crate under `pipeline/` depends on one under `deploy/`
//! and none under `deploy/` on one under `pipeline/`, dev-dependencies included. The robot's
//! `dyad-node` binary links no polars, sqlx or axum. Read from `cargo metadata` and `cargo tree`.

use std::path::Path;
use std::process::Command;

fn cargo() -> Command {
    let mut c = Command::new(env!("CARGO"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn metadata() -> serde_json::Value {
    let out = cargo()
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// (crate name, folder relative to the workspace root, workspace crates it depends on).
fn workspace() -> Vec<(String, String, Vec<String>)> {
    let meta = metadata();
    let root = Path::new(meta["workspace_root"].as_str().unwrap());
    let packages = meta["packages"].as_array().unwrap();
    let names: Vec<&str> = packages.iter().map(|p| p["name"].as_str().unwrap()).collect();
    packages
        .iter()
        .map(|p| {
            let manifest = Path::new(p["manifest_path"].as_str().unwrap());
            let folder = manifest.parent().unwrap().strip_prefix(root).unwrap();
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d["name"].as_str().unwrap())
                .filter(|d| names.contains(d))
                .map(String::from)
                .collect();
            (
                p["name"].as_str().unwrap().to_string(),
                folder.display().to_string(),
                deps,
            )
        })
        .collect()
}

#[test]
fn pipeline_and_deploy_crates_do_not_depend_on_each_other() {
    let crates = workspace();
    let folder_of = |name: &str| crates.iter().find(|c| c.0 == name).map(|c| c.1.clone()).unwrap();
    let mut wrong = Vec::new();
    for (name, folder, deps) in &crates {
        for d in deps {
            let theirs = folder_of(d);
            for (from, to) in [("pipeline/", "deploy/"), ("deploy/", "pipeline/")] {
                if folder.starts_with(from) && theirs.starts_with(to) {
                    wrong.push(format!("{name} ({folder}) -> {d} ({theirs})"));
                }
            }
        }
    }
    assert!(crates.len() >= 19, "{} workspace crates", crates.len());
    assert!(
        wrong.is_empty(),
        "move what both sides need into a top-level leaf crate:\n{}",
        wrong.join("\n")
    );
}

/// The fault campaigns' mutator is test code: no crate links it outside its tests.
#[test]
fn dyad_mutate_is_a_dev_dependency_only() {
    let meta = metadata();
    let mut users = Vec::new();
    for p in meta["packages"].as_array().unwrap() {
        for d in p["dependencies"].as_array().unwrap() {
            if d["name"] == "dyad-mutate" {
                users.push(format!("{} ({})", p["name"], d["kind"]));
                assert_eq!(
                    d["kind"], "dev",
                    "{} depends on dyad-mutate outside its tests",
                    p["name"]
                );
            }
        }
    }
    assert!(!users.is_empty(), "the campaigns use dyad-mutate");
}

#[test]
fn the_robot_node_binary_links_no_polars_sqlx_or_axum() {
    let out = cargo()
        .args([
            "tree",
            "-p",
            "dyad-node",
            "--features",
            "dds",
            "-e",
            "normal",
            "--prefix",
            "none",
            "--offline",
        ])
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(tree.lines().any(|l| l.starts_with("ros2-client ")), "{tree}");
    for heavy in ["polars ", "sqlx ", "axum "] {
        assert!(
            !tree.lines().any(|l| l.starts_with(heavy)),
            "dyad-node links {heavy}"
        );
    }
}
