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

/// The most seconds the peer waits for the names it wants: the node loads and checks its model
/// first, which takes seconds on a busy CI machine (CI missed it once with a fixed 6 s window).
const DEADLINE_S: &str = "60";
/// Seconds the peer keeps watching every domain once it heard what it wanted, so a domain that
/// must stay silent is watched past the moment discovery succeeded on the one that hears.
const GRACE_S: &str = "3";

/// Starts the node on the authors' model, loopback only, with `ROS_DOMAIN_ID=env_domain` and
/// `args`, and returns what the peer discovered on each of `domains` (writers' topics, and
/// `reader <topic>` for readers) once it heard every name `wanted` lists for a domain.
fn heard(
    env_domain: u16,
    args: &[&str],
    domains: &[u16],
    wanted: &[(u16, &str)],
) -> BTreeMap<String, Vec<String>> {
    let mut want = BTreeMap::<String, Vec<&str>>::new();
    for (domain, name) in wanted {
        want.entry(domain.to_string()).or_default().push(name);
    }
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
        .args([DEADLINE_S, GRACE_S, &serde_json::to_string(&want).unwrap()])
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
    let by_env = heard(
        domain,
        &["--status-topic", &topic],
        &[domain, 0],
        &[(domain, &dds_topic)],
    );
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
        &[(domain + 1, &dds_topic)],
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
    let wanted = [
        format!("reader rt{ns}/exo_a/joint_states"),
        format!("rt{ns}/predicted"),
        format!("rt{ns}/diagnostics_st"),
        format!("rr{ns}/st/get_parametersReply"),
    ];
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
        &wanted.iter().map(|w| (domain, w.as_str())).collect::<Vec<_>>(),
    );
    let names = &found[&domain.to_string()];
    for want in &wanted {
        assert!(names.contains(want), "{want} not discovered: {names:?}");
    }
    assert!(
        !names.iter().any(|n| n.contains("X2_SRA_A")),
        "the remapped input is gone: {names:?}"
    );
}
