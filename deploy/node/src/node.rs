//! The ROS 2 side: one DDS participant, the patient's joint states in, the prediction,
//! optional torque and status out. Data-driven: a reader thread takes each sample off DDS the
//! moment it arrives and stamps it; the engine thread sleeps until a sample (or the stale
//! watchdog, or the status period) is due and answers the newest window state at once
//! ([`Driver`]). Between the two, a bounded queue where the latest wins ([`Mailbox`]): a
//! backlog is entered into the window, answered once, and what overflowed is counted.
//!
//! Threads: the DDS participant's and the spinner's are started first, under normal
//! scheduling; then the input thread and the engine thread (the caller) each put themselves
//! under SCHED_FIFO when `realtime_priority` is set ([`Realtime::apply_thread_as`]).

use crate::bundle::Bundle;
use crate::clock::SimClock;

use crate::driver::{Arrival, Driver};
use crate::error::NodeError;
use crate::guard::Counters;
use crate::latency::Summary;
use crate::mailbox::{Mailbox, QUEUE_CAPACITY};
use crate::msg::{self, Clock, DiagnosticArray, DiagnosticStatus, JointState, JointTrajectory, Shared, Time};
use crate::params::{split_topic, Valid};
use crate::realtime::Realtime;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{History, QosProfile, Reliability, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue, Publisher, Subscription,
};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Totals when the node stops.
#[derive(Clone, Debug)]
pub struct Report {
    pub counters: Counters,
    pub latency: Summary,
    pub missed_deadlines: u64,
    pub publish_errors: u64,
    /// Samples the input queue dropped (the engine was behind; the newest won).
    pub dropped: u64,
}

pub(crate) fn dds<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> NodeError + '_ {
    move |e| NodeError::Dds(format!("{what}: {e:?}"))
}

/// A resolved (absolute) topic as ros2-client names it.
pub fn topic_name(topic: &str) -> Result<Name, NodeError> {
    let (ns, base) = split_topic(topic).ok_or_else(|| NodeError::Dds(format!("bad topic name {topic}")))?;
    Name::new(&ns, &base).map_err(dds("topic name"))
}

/// The DDS participant, restricted to `interfaces` when given (e.g. loopback only).
pub fn context(domain_id: u16, interfaces: &[String]) -> Result<Context, NodeError> {
    let mut builder = DomainParticipantBuilder::new(domain_id);
    if !interfaces.is_empty() {
        let ips = interfaces
            .iter()
            .map(|s| s.parse::<std::net::IpAddr>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(dds("interfaces"))?;
        builder = builder.with_only_networks(ips);
    }
    let participant = builder.build().map_err(dds("creating the DDS participant"))?;
    Context::from_domain_participant(participant).map_err(dds("creating the ROS 2 context"))
}

/// Reliable, keep-last 10, volatile: what `ros2 topic pub` and rclcpp's defaults offer. A
/// full send window drops the sample rather than stalling the control loop.
pub fn reliable_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Fail,
        })
        .history(History::KeepLast { depth: 10 })
}

struct Wiring {
    node: Node,
    input: Subscription<JointState>,
    output: Publisher<Shared<JointState>>,
    torque: Option<Publisher<Shared<JointState>>>,
    trajectory: Option<Publisher<Shared<JointTrajectory>>>,
    status: Publisher<Shared<DiagnosticStatus>>,
    diagnostics: Publisher<Shared<DiagnosticArray>>,
    /// `/clock`, under `use_sim_time`.
    clock: Option<Subscription<Clock>>,
}

fn wire(
    context: &Context,
    valid: &Valid,
    future_distance: Arc<AtomicUsize>,
    max: usize,
) -> Result<Wiring, NodeError> {
    let p = &valid.params;
    let initial = p.future_distance as i64;
    let options = NodeOptions::new()
        .enable_rosout(false)
        .declare_parameter("future_distance", ParameterValue::Integer(initial))
        .parameter_validator(Box::new(move |name, value| match (name, value) {
            ("future_distance", ParameterValue::Integer(k)) if (0..=max as i64).contains(k) => Ok(()),
            ("future_distance", _) => Err(format!("future_distance must be an integer 0..={max}")),
            _ => Ok(()),
        }))
        .parameter_set_action(Box::new(move |name, value| {
            if let ("future_distance", ParameterValue::Integer(k)) = (name, value) {
                future_distance.store(*k as usize, Ordering::Relaxed);
            }
            Ok(())
        }));
    let mut node = context
        .new_node(
            NodeName::new(&p.namespace, &p.node_name).map_err(dds("node_name"))?,
            options,
        )
        .map_err(dds("creating the node"))?;
    let joint_state = || MessageTypeName::new(msg::JOINT_STATE_TYPE.0, msg::JOINT_STATE_TYPE.1);
    let qos = reliable_qos();
    let input_qos = if p.best_effort_input {
        qos.clone().reliability(Reliability::BestEffort)
    } else {
        qos.clone()
    };
    let t = node
        .create_topic(&topic_name(&p.input_topic)?, joint_state(), &input_qos)
        .map_err(dds("input topic"))?;
    let input = node
        .create_subscription(&t, None)
        .map_err(dds("subscribing the input"))?;
    let t = node
        .create_topic(&topic_name(&p.output_topic)?, joint_state(), &qos)
        .map_err(dds("output topic"))?;
    let output = node.create_publisher(&t, None).map_err(dds("output publisher"))?;
    let torque = match &valid.torque {
        Some(_) => {
            let t = node
                .create_topic(&topic_name(&p.torque_topic)?, joint_state(), &qos)
                .map_err(dds("torque topic"))?;
            Some(node.create_publisher(&t, None).map_err(dds("torque publisher"))?)
        }
        None => None,
    };
    let t = node
        .create_topic(
            &topic_name(&p.status_topic)?,
            MessageTypeName::new(msg::DIAGNOSTIC_STATUS_TYPE.0, msg::DIAGNOSTIC_STATUS_TYPE.1),
            &qos,
        )
        .map_err(dds("status topic"))?;
    let status = node.create_publisher(&t, None).map_err(dds("status publisher"))?;
    let trajectory = if p.publish_trajectory {
        let t = node
            .create_topic(
                &topic_name(&p.trajectory_topic)?,
                MessageTypeName::new(msg::JOINT_TRAJECTORY_TYPE.0, msg::JOINT_TRAJECTORY_TYPE.1),
                &qos,
            )
            .map_err(dds("trajectory topic"))?;
        Some(
            node.create_publisher(&t, None)
                .map_err(dds("trajectory publisher"))?,
        )
    } else {
        None
    };
    let t = node
        .create_topic(
            &topic_name(&p.diagnostics_topic)?,
            MessageTypeName::new(msg::DIAGNOSTIC_ARRAY_TYPE.0, msg::DIAGNOSTIC_ARRAY_TYPE.1),
            &qos,
        )
        .map_err(dds("diagnostics topic"))?;
    let diagnostics = node
        .create_publisher(&t, None)
        .map_err(dds("diagnostics publisher"))?;
    let clock = if p.use_sim_time {
        // Best effort matches every /clock publisher; only the latest value matters.
        let clock_qos = qos
            .clone()
            .reliability(Reliability::BestEffort)
            .history(History::KeepLast { depth: 1 });
        let t = node
            .create_topic(
                &topic_name("/clock")?,
                MessageTypeName::new(msg::CLOCK_TYPE.0, msg::CLOCK_TYPE.1),
                &clock_qos,
            )
            .map_err(dds("/clock topic"))?;
        Some(
            node.create_subscription(&t, None)
                .map_err(dds("subscribing /clock"))?,
        )
    } else {
        None
    };
    Ok(Wiring {
        node,
        input,
        output,
        torque,
        trajectory,
        status,
        diagnostics,
        clock,
    })
}

/// ROS time without `use_sim_time`: the system clock, as rclcpp's default clock (no
/// allocation).
fn system_now() -> Time {
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Time::from_nanos(since.as_nanos() as i64)
}

/// Number of forwards before going live (the first few are slow, see [`Bundle::warm_up`]).
const WARM_UP_RUNS: usize = 20;

/// Takes samples off the DDS reader as soon as they arrive, so arrival times (which the stale
/// rule and the latency figures use) do not depend on how long the model takes.
fn read_input(
    mut input: Subscription<JointState>,
    mut clock: Option<(Subscription<Clock>, Arc<SimClock>)>,
    mailbox: &Mailbox<Arrival>,
    stop: &AtomicBool,
) -> Result<(), NodeError> {
    let mut poll = Poll::new().map_err(NodeError::io("mio poll"))?;
    poll.registry()
        .register(&mut input, Token(0), Interest::READABLE)
        .map_err(NodeError::io("registering the input subscription"))?;
    if let Some((sub, _)) = &mut clock {
        poll.registry()
            .register(sub, Token(1), Interest::READABLE)
            .map_err(NodeError::io("registering the /clock subscription"))?;
    }
    let mut events = Events::with_capacity(16);
    while !stop.load(Ordering::Relaxed) {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(5))) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(NodeError::Dds(format!("poll: {e}")));
            }
        }
        // The clock first: a sample arrives at the simulated time of its own /clock.
        if let Some((sub, sim)) = &clock {
            while let Ok(Some((m, _))) = sub.take() {
                sim.set(m.clock);
            }
        }
        // Errors advance the reader past the bad sample; the cap only guards against an error
        // that repeats without consuming anything.
        let mut errors = 0;
        while errors < 64 {
            match input.take() {
                Ok(Some((msg, _info))) => {
                    mailbox.push(Arrival {
                        at: Instant::now(),
                        msg,
                    });
                }
                Ok(None) => break,
                Err(_) => {
                    errors += 1;
                    mailbox.note_undecodable();
                }
            }
        }
    }
    Ok(())
}

/// Closes the mailbox when the input thread ends, however it ends.
struct CloseOnDrop<'a>(&'a Mailbox<Arrival>);

impl Drop for CloseOnDrop<'_> {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Runs the node until `stop` is set. Errors only at start-up; at run time every problem is
/// counted and reported on the status topic.
pub fn run(mut bundle: Bundle, valid: &Valid, stop: &AtomicBool) -> Result<Report, NodeError> {
    tch::set_num_threads(valid.params.torch_threads as i32);
    valid.realtime.apply_process()?;
    bundle.warm_up(valid.params.kernel, WARM_UP_RUNS)?;
    let layout = bundle.layout.clone();
    let identity = crate::status::Identity::of(&valid.params.node_name, &bundle);
    let future_distance = Arc::new(AtomicUsize::new(valid.params.future_distance));
    // The DDS participant's threads and the spinner start under normal scheduling: a thread
    // inherits its creator's policy, so the real-time policy is given only after them.
    let context = context(valid.params.domain_id, &valid.params.interfaces)?;
    let w = wire(
        &context,
        valid,
        future_distance.clone(),
        layout.max_future_distance,
    )?;
    let Wiring {
        mut node,
        input,
        output,
        torque,
        trajectory,
        status: status_pub,
        diagnostics,
        clock,
    } = w;
    let spinner = node.spinner().map_err(dds("starting the spinner"))?;
    let spin = std::thread::Builder::new()
        .name("ros2-spinner".into())
        .spawn(move || futures::executor::block_on(spinner.spin()))
        .map_err(NodeError::io("spinner thread"))?;
    let engine = bundle.into_engine(valid)?;
    // The node's clock starts before the first sample can arrive.
    let start = Instant::now();
    let mut driver = Driver::new(engine, start, identity);
    let sim = clock.map(|sub| (sub, Arc::new(SimClock::default())));
    if let Some((_, c)) = &sim {
        driver.use_sim_clock(c.clone());
    }
    let sim_now = sim.as_ref().map(|(_, c)| c.clone());
    let ros_now = move || sim_now.as_ref().map_or_else(system_now, |c| c.now());
    let mailbox = Arc::new(Mailbox::<Arrival>::new(QUEUE_CAPACITY));
    let reader_stop = Arc::new(AtomicBool::new(false));
    let (rt_tx, rt_rx) = std::sync::mpsc::sync_channel(1);
    let reader = {
        let (reader_stop, mailbox) = (reader_stop.clone(), mailbox.clone());
        let realtime: Realtime = valid.realtime;
        std::thread::Builder::new()
            .name("dyad-node-input".into())
            .spawn(move || {
                let _close = CloseOnDrop(&mailbox);
                let granted = realtime.apply_thread_as("input");
                let ok = granted.is_ok();
                let _ = rt_tx.send(granted);
                if !ok {
                    return Ok(());
                }
                read_input(input, sim, &mailbox, &reader_stop)
            })
            .map_err(NodeError::io("input thread"))?
    };
    let engine_rt = valid.realtime.apply_thread_as("engine");
    let input_rt = rt_rx
        .recv()
        .unwrap_or_else(|_| Err(NodeError::Dds("the input thread stopped".into())));
    let stop_threads = |node: &mut Node| {
        reader_stop.store(true, Ordering::Relaxed);
        node.stop_spinner();
    };
    if let Err(e) = engine_rt.and(input_rt) {
        stop_threads(&mut node);
        let _ = spin.join();
        let _ = reader.join();
        return Err(e);
    }

    // The watchdog must notice silence well within the stale timeout.
    let wake = (valid.stale_timeout / 4).max(Duration::from_millis(1));
    let mut next_status = start;
    let mut next_diagnostics = start;
    let mut reader_failed = false;
    let mut batch = mailbox.buffer();
    while !stop.load(Ordering::Relaxed) {
        let until_status = next_status
            .min(next_diagnostics)
            .saturating_duration_since(Instant::now());
        let taken = mailbox.wait_take(&mut batch, wake.min(until_status));
        if taken.closed && batch.is_empty() {
            reader_failed = true;
            break;
        }
        // Everything that has arrived is entered, the newest answered, before the watchdog
        // looks at the clock.
        let answer = driver.handle(&mut batch, taken, future_distance.load(Ordering::Relaxed));
        let mut changed = answer.changed;
        let mut errors = 0;
        if let Some(m) = answer.prediction {
            errors += output.publish(m).is_err() as u64;
        }
        if let (Some(p), Some(m)) = (&torque, answer.torque) {
            errors += p.publish(m).is_err() as u64;
        }
        if let Some(arrived) = answer.arrived {
            driver.record_latency(arrived.elapsed());
        }
        if let (Some(p), Some(m)) = (&trajectory, driver.trajectory()) {
            errors += p.publish(m).is_err() as u64;
        }
        driver.note_publish_errors(errors);
        changed |= driver.tick(Instant::now());
        let now = Instant::now();
        let (status_due, diagnostics_due) =
            (changed || now >= next_status, changed || now >= next_diagnostics);
        if status_due || diagnostics_due {
            // Brought up to date for either; published on its own topic when due.
            let status = driver.status();
            if status_due {
                let failed = status_pub.publish(status).is_err() as u64;
                driver.note_publish_errors(failed);
                next_status = now + valid.status_period;
            }
        }
        if diagnostics_due {
            let failed = diagnostics.publish(driver.diagnostics(ros_now())).is_err() as u64;
            driver.note_publish_errors(failed);
            next_diagnostics = now + valid.diagnostics_period;
        }
    }
    stop_threads(&mut node);
    let _ = spin.join();
    let read = reader.join();
    if reader_failed {
        return Err(match read {
            Ok(Err(e)) => e,
            _ => NodeError::Dds("the input thread stopped".into()),
        });
    }
    let latencies = driver.latencies();
    Ok(Report {
        counters: *driver.engine().counters(),
        latency: latencies.recent(),
        missed_deadlines: latencies.missed_deadlines,
        publish_errors: driver.publish_errors(),
        dropped: driver.dropped(),
    })
}
