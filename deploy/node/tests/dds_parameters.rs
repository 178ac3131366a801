//! `future_distance` is a ROS 2 parameter: set through the standard `set_parameters` service
//! while the node runs, it changes which output row is published; an out-of-range value is
//! refused and the horizon stays.

mod common;
#[path = "common/dds.rs"]
mod dds;

use common::{authors, spawn_authors_node};
use dds::{gait, joint_state, Peer};
use dyad_node::msg::{DiagnosticStatus, JointState};
use dyad_node::Params;
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::{Model, Window};
use ros2_client::rcl_interfaces::{SetParametersRequest, SetParametersResponse};
use ros2_client::{Name, Parameter, ParameterValue, ServiceMapping, ServiceTypeName};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Calls `/synthetic_therapist/set_parameters` with future_distance = `k`; returns success.
fn set_future_distance(peer: &mut Peer, k: i64) -> bool {
    let qos = ros2_client::QosProfile::publisher_default()
        .history(ros2_client::qos::History::KeepLast { depth: 1 });
    let client = peer
        .node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/synthetic_therapist", "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            qos.clone(),
            qos,
        )
        .unwrap();
    let request = SetParametersRequest {
        parameter: vec![Parameter {
            name: "future_distance".into(),
            value: ParameterValue::Integer(k),
        }
        .into()],
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let node = &peer.node;
    std::thread::scope(|s| {
        s.spawn(|| {
            let call = async {
                client.wait_for_service(node).await;
                // Matching is reported before the reliable handshake settles.
                std::thread::sleep(Duration::from_millis(300));
                client.async_call_service(request).await
            };
            let _ = tx.send(futures::executor::block_on(call));
        });
        let response = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("no set_parameters response within 30 s")
            .expect("service call");
        response.results[0].successful
    })
}

#[test]
fn future_distance_changes_at_run_time_through_ros2_parameters() {
    let domain = dds::domain(110);
    let mut params = Params {
        future_distance: 1,
        domain_id: domain,
        interfaces: vec!["127.0.0.1".into()],
        status_period_ms: 20.0,
        stale_timeout_ms: common::TEST_STALE_TIMEOUT_MS,
        ..Params::default()
    };
    params.limits.position_min_rad = [-10.0; 4];
    params.limits.position_max_rad = [10.0; 4];
    params.limits.velocity_max_rad_s = [100.0; 4];
    // A step per sample may not exceed the velocity clamp: 100 rad/s at 333 Hz.
    params.limits.max_step_rad = 0.3;
    params.limits.max_step_rad_s = 1000.0;
    let stop = Arc::new(AtomicBool::new(false));
    let node = spawn_authors_node(params, stop.clone());
    let mut peer = Peer::new(domain);
    peer.wait_matched(Duration::from_secs(30));
    assert!(set_future_distance(&mut peer, 7), "7 is within 0..=25");
    assert!(
        !set_future_distance(&mut peer, 30),
        "30 is beyond the bundle's horizon"
    );

    for i in 0..50 {
        peer.input.publish(joint_state(i, &gait(i))).unwrap();
        std::thread::sleep(Duration::from_millis(3));
    }
    let mut outputs: Vec<JointState> = Vec::new();
    let mut statuses: Vec<DiagnosticStatus> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while outputs.is_empty() && Instant::now() < deadline {
        while let Ok(Some((m, _))) = peer.output.take() {
            outputs.push(m);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let out = outputs.first().expect("a prediction for sample 49");
    let window: Vec<f32> = (0..50).flat_map(|i| gait(i).map(|v| v as f32)).collect();
    let y = Model::load(&authors().join("stacked_future_model.pt"))
        .unwrap()
        .forward(&Window::new(window).unwrap())
        .unwrap();
    let row = 24 + 7;
    for f in 0..4 {
        assert!(
            (out.position[f] - y.values[row * 8 + f] as f64).abs() < f64::from(LSTM_OUTPUT),
            "row {row}, joint {f}"
        );
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while !statuses.iter().any(|s| s.get("future_distance") == Some("7")) {
        assert!(
            Instant::now() < deadline,
            "status never reported future_distance 7"
        );
        while let Ok(Some((m, _))) = peer.status.take() {
            statuses.push(m);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    stop.store(true, Ordering::Relaxed);
    assert_eq!(node.join().unwrap().counters.predictions, 1);
}
