//! The simulator's DDS side: one participant that publishes the patient's joint states on the
//! node's input topic and reads the node's predictions and status, with the node's own QoS.

use crate::SilError;
use dyad_node::msg::{self, DiagnosticStatus, JointState};
use dyad_node::node::{context, reliable_qos, topic_name};
use dyad_node::Valid;
use ros2_client::{MessageTypeName, Node, NodeName, NodeOptions, Publisher, Subscription};
use std::time::{Duration, Instant};

pub struct Link {
    pub(crate) node: Node,
    pub(crate) input: Publisher<JointState>,
    pub(crate) output: Subscription<JointState>,
    pub(crate) status: Subscription<DiagnosticStatus>,
    pub domain: u16,
    pub input_topic: String,
    pub output_topic: String,
    spin: Option<std::thread::JoinHandle<()>>,
}

fn dds<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> SilError {
    move |e| SilError::Dds(format!("{what}: {e:?}"))
}

impl Link {
    /// On the node's domain and interfaces, with the node's topics (as `valid` resolved them).
    pub fn open(valid: &Valid) -> Result<Link, SilError> {
        let p = &valid.params;
        let ctx = context(p.domain_id, &p.interfaces)?;
        let mut node = ctx
            .new_node(
                NodeName::new("/", "dyad_sil").map_err(dds("node name"))?,
                NodeOptions::new().enable_rosout(false),
            )
            .map_err(dds("creating the node"))?;
        let qos = reliable_qos();
        let joint_state = || MessageTypeName::new(msg::JOINT_STATE_TYPE.0, msg::JOINT_STATE_TYPE.1);
        let t = node
            .create_topic(&topic_name(&p.input_topic)?, joint_state(), &qos)
            .map_err(dds("input topic"))?;
        let input = node.create_publisher(&t, None).map_err(dds("input publisher"))?;
        let t = node
            .create_topic(&topic_name(&p.output_topic)?, joint_state(), &qos)
            .map_err(dds("output topic"))?;
        let output = node
            .create_subscription(&t, None)
            .map_err(dds("output subscription"))?;
        let t = node
            .create_topic(
                &topic_name(&p.status_topic)?,
                MessageTypeName::new(msg::DIAGNOSTIC_STATUS_TYPE.0, msg::DIAGNOSTIC_STATUS_TYPE.1),
                &qos,
            )
            .map_err(dds("status topic"))?;
        let status = node
            .create_subscription(&t, None)
            .map_err(dds("status subscription"))?;
        let spinner = node.spinner().map_err(dds("starting the spinner"))?;
        let spin = std::thread::spawn(move || {
            let _ = futures::executor::block_on(spinner.spin());
        });
        Ok(Link {
            node,
            input,
            output,
            status,
            domain: p.domain_id,
            input_topic: p.input_topic.clone(),
            output_topic: p.output_topic.clone(),
            spin: Some(spin),
        })
    }

    /// Waits until a node reads the input topic and writes the output topic; `alive` is asked
    /// in between (a node that exited will never answer).
    pub fn wait_for_node(
        &self,
        timeout: Duration,
        alive: &mut dyn FnMut() -> Result<(), SilError>,
    ) -> Result<(), SilError> {
        let deadline = Instant::now() + timeout;
        loop {
            let readers = self.input.get_subscription_count(&self.node);
            let writers = self.output.get_publisher_count(&self.node);
            if readers > 0 && writers > 0 {
                break;
            }
            alive()?;
            if Instant::now() >= deadline {
                return Err(SilError::NoNode {
                    domain: self.domain,
                    waited_s: timeout.as_secs_f64(),
                    what: format!(
                        "{readers} reader(s) of {}, {writers} writer(s) of {}; start dyad-node with the same \
                         --domain-id and --interface, or wait longer (--wait-s)",
                        self.input_topic, self.output_topic
                    ),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Discovery of the endpoints settles a moment after they are counted (as `dyad-node play`).
        std::thread::sleep(Duration::from_millis(300));
        Ok(())
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.node.stop_spinner();
        if let Some(s) = self.spin.take() {
            let _ = s.join();
        }
    }
}
