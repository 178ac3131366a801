//! ROS 2's ROS_DOMAIN_ID (issue 20.4), against the real `dyad-node` binary and an independent
//! peer (Eclipse Cyclone DDS from Python, which only watches DDS discovery): started with
//! ROS_DOMAIN_ID and no `--domain-id`, the node is heard on that domain and not on domain 0;
//! `--domain-id` overrides the variable.

mod common;
#[path = "common/dds.rs"]
mod dds;

use common::{authors, venv_python, CYCLONE_LOOPBACK};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};

/// Seconds the peer watches discovery on each domain.
const LISTEN_S: &str = "6";

/// Starts the node with `ROS_DOMAIN_ID=env_domain` (and `flag`, if any) and returns the topics of
/// the writers the peer discovered on each of `domains`.
fn heard(
    env_domain: u16,
    flag: Option<u16>,
    status_topic: &str,
    domains: &[u16],
) -> BTreeMap<String, Vec<String>> {
    let model = authors().join("stacked_future_model.pt");
    let mut args: Vec<String> = vec![
        "--model".into(),
        model.to_str().unwrap().into(),
        "--target-offset".into(),
        "-24".into(),
        "--interface".into(),
        "127.0.0.1".into(),
        "--status-topic".into(),
        status_topic.into(),
    ];
    if let Some(d) = flag {
        args.extend(["--domain-id".into(), d.to_string()]);
    }
    let mut node = Command::new(env!("CARGO_BIN_EXE_dyad-node"))
        .args(&args)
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
    let by_env = heard(domain, None, &topic, &[domain, 0]);
    assert!(
        by_env[&domain.to_string()].contains(&dds_topic),
        "a peer on ROS_DOMAIN_ID={domain} does not hear the node: {by_env:?}"
    );
    assert!(
        !by_env["0"].contains(&dds_topic),
        "a peer on domain 0 hears the node started with ROS_DOMAIN_ID={domain}: {by_env:?}"
    );
    let flagged = domain + 1;
    let by_flag = heard(domain, Some(flagged), &topic, &[flagged, domain]);
    assert!(
        by_flag[&flagged.to_string()].contains(&dds_topic)
            && !by_flag[&domain.to_string()].contains(&dds_topic),
        "--domain-id {flagged} with ROS_DOMAIN_ID={domain}: {by_flag:?}"
    );
}
