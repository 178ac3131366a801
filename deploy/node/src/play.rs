//! `dyad-node play`: a recorded session published over DDS as the exoskeleton would send it,
//! with `/clock` (`rosgraph_msgs/Clock`) carrying each sample's recorded stamp just before the
//! sample, like `ros2 bag play --clock`. A node under `use_sim_time` then runs on the
//! recording's time at any `--speed`: slower than real time (to watch it) or faster.

use crate::error::NodeError;
use crate::msg::{self, Clock, JointState};
use crate::node::{context, dds, reliable_qos};
use crate::params::split_topic;
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Debug, clap::Args)]
pub struct PlayArgs {
    /// ROS 2 MCAP of a session or a CORC CSV of the patient's exoskeleton.
    pub input: PathBuf,
    /// 1.0 = the recording's pace; 0.25 = four times slower.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Only the first this many seconds of the recording.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Topic the samples go out on (and are read from in an MCAP).
    #[arg(long, default_value = "/X2_SRA_A/joint_states")]
    pub input_topic: String,
    /// The DDS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Local IP address DDS may use (repeatable; default all).
    #[arg(long = "interface")]
    pub interfaces: Vec<String>,
    /// Seconds to wait for a subscriber of the samples before publishing (0 = do not wait).
    #[arg(long, default_value_t = 30.0)]
    pub wait_s: f64,
}

/// What was published.
#[derive(Clone, Debug, PartialEq)]
pub struct PlayReport {
    pub samples: usize,
    pub recording_s: f64,
    pub wall_s: f64,
    /// Subscribers of the samples when publishing started.
    pub subscribers: usize,
}

fn topic(name: &str, key: &str) -> Result<Name, NodeError> {
    let (ns, base) = split_topic(name).ok_or_else(|| {
        NodeError::param(
            key,
            name,
            "use an absolute ROS 2 name such as /X2_SRA_A/joint_states",
        )
    })?;
    Name::new(&ns, &base).map_err(dds("topic name"))
}

/// Publishes the session; `progress` receives a line when publishing starts.
pub fn play(args: &PlayArgs, progress: &dyn Fn(&str)) -> Result<PlayReport, NodeError> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        return Err(NodeError::param("--speed", args.speed, "use > 0 (1 = real time)"));
    }
    if let Some(s) = args.seconds.filter(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(NodeError::param(
            "--seconds",
            s,
            "use a positive number of seconds",
        ));
    }
    let joints = dyad_formats::ros2::JOINT_NAMES.map(String::from);
    let rec = crate::recording::read(&args.input, &args.input_topic, "/X2_SRA_B/joint_states", &joints)?;
    let t0 = rec.input[0].0;
    let end = args.seconds.map_or(f64::INFINITY, |s| t0 + s);
    let samples: Vec<&(f64, JointState)> = rec.input.iter().take_while(|(t, _)| *t <= end).collect();
    let domain = match args.domain_id {
        Some(d) => d,
        None => crate::cli::domain_from_env_var()?.unwrap_or(0),
    };
    let ctx = context(domain, &args.interfaces)?;
    let mut node = ctx
        .new_node(
            NodeName::new("/", "dyad_play").map_err(dds("node name"))?,
            NodeOptions::new().enable_rosout(false),
        )
        .map_err(dds("creating the node"))?;
    let qos = reliable_qos();
    let t = node
        .create_topic(
            &topic(&args.input_topic, "--input-topic")?,
            MessageTypeName::new(msg::JOINT_STATE_TYPE.0, msg::JOINT_STATE_TYPE.1),
            &qos,
        )
        .map_err(dds("input topic"))?;
    let samples_pub = node
        .create_publisher::<JointState>(&t, None)
        .map_err(dds("sample publisher"))?;
    let t = node
        .create_topic(
            &topic("/clock", "/clock")?,
            MessageTypeName::new(msg::CLOCK_TYPE.0, msg::CLOCK_TYPE.1),
            &qos,
        )
        .map_err(dds("/clock topic"))?;
    let clock_pub = node
        .create_publisher::<Clock>(&t, None)
        .map_err(dds("/clock publisher"))?;
    let spinner = node.spinner().map_err(dds("starting the spinner"))?;
    let spin = std::thread::spawn(move || futures::executor::block_on(spinner.spin()));
    let deadline = Instant::now() + Duration::from_secs_f64(args.wait_s.max(0.0));
    while samples_pub.get_subscription_count(&node) == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    // Discovery of the subscriber's endpoints settles a moment after it is counted.
    let subscribers = samples_pub.get_subscription_count(&node);
    if subscribers > 0 {
        std::thread::sleep(Duration::from_millis(300));
    }
    progress(&format!(
        "play: {} samples ({:.1} s) from {} at speed {} on domain {domain}, {subscribers} subscriber(s)",
        samples.len(),
        samples.last().map_or(0.0, |l| l.0) - t0,
        args.input.display(),
        args.speed
    ));
    let wall = Instant::now();
    for (t, m) in &samples {
        let due = wall + Duration::from_secs_f64((t - t0) / args.speed);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let _ = clock_pub.publish(Clock {
            clock: m.header.stamp,
        });
        let _ = samples_pub.publish(m.clone());
    }
    let wall_s = wall.elapsed().as_secs_f64();
    // Let the last samples leave before the participant goes.
    std::thread::sleep(Duration::from_millis(200));
    node.stop_spinner();
    let _ = spin.join();
    Ok(PlayReport {
        samples: samples.len(),
        recording_s: samples.last().map_or(0.0, |l| l.0) - t0,
        wall_s,
        subscribers,
    })
}
