//! A test-side DDS peer in Rust and the stream of patient samples the DDS tests send.
#![allow(dead_code)]

use dyad_node::msg::{DiagnosticStatus, Header, JointState, Time};
use dyad_node::node::{context, reliable_qos};
use ros2_client::{MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, Subscription};
use std::time::{Duration, Instant};

pub const JOINTS: [&str; 4] = ["left_hip", "left_knee", "right_hip", "right_knee"];

/// A domain of its own per test process, so parallel test runs never hear each other.
pub fn domain(base: u16) -> u16 {
    base + (std::process::id() % 40) as u16
}

/// Gait-like patient sample `i` at 333 Hz: positions (rad) then velocities (rad/s).
pub fn gait(i: usize) -> [f64; 8] {
    let t = i as f64 / 333.0;
    let w = 2.0 * std::f64::consts::PI / 1.2;
    let amp = [0.4, 0.5, 0.4, 0.5];
    let mid = [0.3, -0.6, 0.3, -0.6];
    let phase = [0.0, 1.0, std::f64::consts::PI, std::f64::consts::PI + 1.0];
    let mut s = [0.0; 8];
    for j in 0..4 {
        s[j] = mid[j] + amp[j] * (w * t + phase[j]).sin();
        s[4 + j] = amp[j] * w * (w * t + phase[j]).cos();
    }
    s
}

pub fn stamp(i: usize) -> Time {
    Time::from_nanos(100_000_000_000 + i as i64 * 3_003_003)
}

pub fn joint_state(i: usize, s: &[f64; 8]) -> JointState {
    JointState {
        header: Header {
            stamp: stamp(i),
            frame_id: String::new(),
        },
        name: JOINTS.iter().map(|s| s.to_string()).collect(),
        position: s[..4].to_vec(),
        velocity: s[4..].to_vec(),
        effort: vec![0.0; 4],
    }
}

pub struct Peer {
    pub node: Node,
    pub input: Publisher<JointState>,
    pub output: Subscription<JointState>,
    pub status: Subscription<DiagnosticStatus>,
}

impl Peer {
    pub fn new(domain: u16) -> Peer {
        let ctx = context(domain, &["127.0.0.1".to_string()]).unwrap();
        let mut node = ctx
            .new_node(
                NodeName::new("/", "test_peer").unwrap(),
                NodeOptions::new()
                    .enable_rosout(false)
                    .start_parameter_services(false),
            )
            .unwrap();
        let spinner = node.spinner().unwrap();
        std::thread::spawn(move || futures::executor::block_on(spinner.spin()));
        let js = || MessageTypeName::new("sensor_msgs", "JointState");
        let qos = reliable_qos();
        let t = node
            .create_topic(&Name::new("/X2_SRA_A", "joint_states").unwrap(), js(), &qos)
            .unwrap();
        let input = node.create_publisher(&t, None).unwrap();
        let t = node
            .create_topic(
                &Name::new("/synthetic_therapist", "joint_states").unwrap(),
                js(),
                &qos,
            )
            .unwrap();
        let output = node.create_subscription(&t, None).unwrap();
        let t = node
            .create_topic(
                &Name::new("/synthetic_therapist", "status").unwrap(),
                MessageTypeName::new("diagnostic_msgs", "DiagnosticStatus"),
                &qos,
            )
            .unwrap();
        let status = node.create_subscription(&t, None).unwrap();
        Peer {
            node,
            input,
            output,
            status,
        }
    }

    /// Waits until the node's subscription and publishers are matched.
    pub fn wait_matched(&self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while self.input.get_subscription_count(&self.node) == 0
            || self.output.get_publisher_count(&self.node) == 0
            || self.status.get_publisher_count(&self.node) == 0
        {
            assert!(
                Instant::now() < deadline,
                "the node was not discovered on loopback within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        // Matching is reported before the reliable handshake settles; give it a beat.
        std::thread::sleep(Duration::from_millis(300));
    }
}
