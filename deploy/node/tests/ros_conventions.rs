//! ROS 2's conventions (issue 20.4), against the real `dyad-node` binary and an independent peer
//! (Eclipse Cyclone DDS from Python, which only watches DDS discovery): started with
//! ROS_DOMAIN_ID and no `--domain-id`, the node is heard on that domain and not on domain 0, and
//! `--domain-id` overrides the variable; `--ros-args` remaps a topic, renames and places the node
//! and sets parameters from `-p` and a ROS 2 parameter file, and the peer discovers the names.

mod common;
#[path = "common/dds.rs"]
mod dds;

use common::{authors, venv_python, CYCLONE_LOOPBACK};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};

/// Seconds the peer watches discovery on each domain.
const LISTEN_S: &str = "6";

/// Starts the node on the authors' model, loopback only, with `ROS_DOMAIN_ID=env_domain` and
/// `args`, and returns what the peer discovered on each of `domains`: writers' topics, and
/// `reader <topic>` for readers.
fn heard(env_domain: u16, args: &[&str], domains: &[u16]) -> BTreeMap<String, Vec<String>> {
    let model = authors().join("stacked_future_model.pt");
    let mut node = Command::new(env!("CARGO_BIN_EXE_dyad-node"))
        .args([
            "--model",
            model.to_str().unwrap(),
            "--target-offset",
            "-24",
            "--interface",
            "127.0.0.1",
        ])
        .args(args)
        .env("ROS_DOMAIN_ID", env_domain.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/domain_listener.py");
    let peer = Command::new(venv_python())
        .arg(&script)
        .arg(LISTEN_S)
        .args(domains.iter().map(u16::to_string))
        .env("CYCLONEDDS_URI", CYCLONE_LOOPBACK)
        .output()
        .unwrap();
    let still_running = node.try_wait().unwrap().is_none();
    let _ = node.kill();
    let out = node.wait_with_output().unwrap();
    assert!(
        still_running,
        "dyad-node exited early: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(peer.status.success(), "{}", String::from_utf8_lossy(&peer.stderr));
    serde_json::from_slice(&peer.stdout).unwrap()
}

#[test]
fn ros_domain_id_places_the_node_and_the_flag_overrides_it() {
    let domain = dds::domain(150);
    let topic = format!("/dyad_domain_test_{}/status", std::process::id());
    let dds_topic = format!("rt{topic}");
    let by_env = heard(domain, &["--status-topic", &topic], &[domain, 0]);
    assert!(
        by_env[&domain.to_string()].contains(&dds_topic),
        "a peer on ROS_DOMAIN_ID={domain} does not hear the node: {by_env:?}"
    );
    assert!(
        !by_env["0"].contains(&dds_topic),
        "a peer on domain 0 hears the node started with ROS_DOMAIN_ID={domain}: {by_env:?}"
    );
    let flagged = (domain + 1).to_string();
    let by_flag = heard(
        domain,
        &["--status-topic", &topic, "--domain-id", &flagged],
        &[domain + 1, domain],
    );
    assert!(
        by_flag[&flagged].contains(&dds_topic) && !by_flag[&domain.to_string()].contains(&dds_topic),
        "--domain-id {flagged} with ROS_DOMAIN_ID={domain}: {by_flag:?}"
    );
}

#[test]
fn ros_args_remap_rename_and_set_parameters_as_ros_2_does() {
    let domain = dds::domain(190);
    let ns = format!("/dyad_ros_args_{}", std::process::id());
    let tmp = tempfile::tempdir().unwrap();
    let params = tmp.path().join("params.yaml");
    // ROS 2's own layout; the node's entry names its new node name.
    std::fs::write(
        &params,
        "st:\n  ros__parameters:\n    status_topic: diagnostics_st\n",
    )
    .unwrap();
    let found = heard(
        domain,
        &[
            "--ros-args",
            "-r",
            &format!("__ns:={ns}"),
            "-r",
            "__node:=st",
            "-r",
            "/X2_SRA_A/joint_states:=exo_a/joint_states",
            "-p",
            "output_topic:=predicted",
            "--params-file",
            params.to_str().unwrap(),
            "--",
        ],
        &[domain],
    );
    let names = &found[&domain.to_string()];
    for want in [
        format!("reader rt{ns}/exo_a/joint_states"),
        format!("rt{ns}/predicted"),
        format!("rt{ns}/diagnostics_st"),
        format!("rr{ns}/st/get_parametersReply"),
    ] {
        assert!(names.contains(&want), "{want} not discovered: {names:?}");
    }
    assert!(
        !names.iter().any(|n| n.contains("X2_SRA_A")),
        "the remapped input is gone: {names:?}"
    );
}
