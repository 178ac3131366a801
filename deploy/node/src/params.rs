//! The node's parameters: a TOML file (every key optional, defaults below), overridden by
//! command-line flags, validated against the bundle before anything starts. `future_distance`
//! can also be changed while running, as the ROS 2 parameter of the same name.

use crate::bundle::Layout;
use crate::error::NodeError;
use crate::guard::Limits;
use crate::torque::{SpringDamper, PAPER_MIRROR};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Duration;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub node_name: String,
    /// The node's ROS 2 namespace; relative topic names join it.
    pub namespace: String,
    pub input_topic: String,
    pub output_topic: String,
    pub status_topic: String,
    pub torque_topic: String,
    /// Also publish the predicted window as `trajectory_msgs/JointTrajectory` on
    /// `trajectory_topic` (a joint_trajectory_controller's `<controller>/joint_trajectory`).
    pub publish_trajectory: bool,
    pub trajectory_topic: String,
    /// `diagnostic_msgs/DiagnosticArray` for the aggregator and rqt, at `diagnostics_rate_hz`
    /// (1..=10) and at once when the mode changes.
    pub diagnostics_topic: String,
    pub diagnostics_rate_hz: f64,
    /// Run on the latest `/clock` (`rosgraph_msgs/Clock`) instead of the arrival times, as a
    /// ROS 2 node does under the parameter of this name: for replays, never on the robot.
    pub use_sim_time: bool,
    /// Samples ahead of the newest input the published prediction is for (0..=25, at most the
    /// bundle's horizon).
    pub future_distance: usize,
    pub stale_timeout_ms: f64,
    pub status_period_ms: f64,
    pub domain_id: u16,
    /// Local IP addresses DDS may announce and use; empty = all interfaces.
    pub interfaces: Vec<String>,
    /// Subscribe the input best-effort (matches any publisher) instead of reliable.
    pub best_effort_input: bool,
    pub torch_threads: usize,
    /// What runs the LSTMs: the native kernel or the TorchScript modules.
    pub kernel: Kernel,
    /// The patient walking with the node: its calibration in the bundle
    /// (`calibration/<patient>.json`) corrects every output; empty = none. An id the bundle
    /// does not hold is refused at start.
    pub patient: String,
    /// SCHED_FIFO priority (1..=99) for the input and engine threads; 0 = normal scheduling.
    pub realtime_priority: u8,
    /// mlockall at start, so no page fault lands in a sample period.
    pub lock_memory: bool,
    pub limits: LimitParams,
    pub interaction: InteractionParams,
}

/// Which code computes a prediction. Both give the bundle's numbers: the native kernel runs
/// only after it has reproduced the window module's golden outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// The native kernel when the bundle has its weights (or the model has the authors'
    /// layout), else TorchScript.
    #[default]
    Auto,
    /// The native kernel (`dyad-kernel`, ~5x faster per sample); refuse to start without it.
    Native,
    /// The TorchScript modules (the row module of the horizon when the bundle has one).
    Torchscript,
}

impl Kernel {
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Auto => "auto",
            Kernel::Native => "native",
            Kernel::Torchscript => "torchscript",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitParams {
    pub position_min_rad: [f64; 4],
    pub position_max_rad: [f64; 4],
    pub velocity_max_rad_s: [f64; 4],
    pub max_step_rad: f64,
    pub max_step_rad_s: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InteractionParams {
    pub publish_torque: bool,
    pub stiffness_nm_per_rad: Option<[f64; 4]>,
    pub damping_nm_s_per_rad: Option<[f64; 4]>,
    /// Therapist joint (1-based) coupled to each patient joint; the paper's mirrored legs.
    pub mirror: Option<[usize; 4]>,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            node_name: "synthetic_therapist".into(),
            namespace: "/".into(),
            input_topic: "/X2_SRA_A/joint_states".into(),
            output_topic: "/synthetic_therapist/joint_states".into(),
            status_topic: "/synthetic_therapist/status".into(),
            torque_topic: "/synthetic_therapist/interaction_torque".into(),
            publish_trajectory: true,
            trajectory_topic: "/synthetic_therapist_controller/joint_trajectory".into(),
            diagnostics_topic: "/diagnostics".into(),
            diagnostics_rate_hz: 2.0,
            use_sim_time: false,
            future_distance: 1,
            stale_timeout_ms: 20.0,
            status_period_ms: 100.0,
            domain_id: 0,
            interfaces: Vec::new(),
            best_effort_input: false,
            torch_threads: 1,
            kernel: Kernel::Auto,
            patient: String::new(),
            realtime_priority: 0,
            lock_memory: false,
            limits: LimitParams::default(),
            interaction: InteractionParams::default(),
        }
    }
}

impl Default for LimitParams {
    /// The X2's sagittal ranges (hips about -0.5..1.5 rad, knees -2.0..0) with a margin; the
    /// robot's own limits belong in the parameter file.
    fn default() -> Self {
        LimitParams {
            position_min_rad: [-0.6, -2.1, -0.6, -2.1],
            position_max_rad: [1.6, 0.05, 1.6, 0.05],
            velocity_max_rad_s: [5.0, 8.0, 5.0, 8.0],
            // The knees' 8 rad/s at 333 Hz; the hips' 5 rad/s cap theirs at 0.015.
            max_step_rad: 0.024,
            max_step_rad_s: 2.0,
        }
    }
}

/// The parameter file the robot package ships: every key with its default and why.
pub const TEMPLATE: &str = r#"# dyad-node parameters. Every key is optional; command-line flags override this file.
node_name = "synthetic_therapist"
# The node's ROS 2 namespace (--ros-args -r __ns:=/name); a relative topic name below joins it.
namespace = "/"
# Patient exoskeleton (exo A) joint states in, predicted therapist joint states out.
input_topic = "/X2_SRA_A/joint_states"
output_topic = "/synthetic_therapist/joint_states"
status_topic = "/synthetic_therapist/status"
torque_topic = "/synthetic_therapist/interaction_torque"
# The predicted window (horizon future_distance to the bundle's last row) as a
# trajectory_msgs/JointTrajectory, stamped with the newest input's time, for a ros2_control
# joint_trajectory_controller: name its topic <controller_name>/joint_trajectory.
publish_trajectory = true
trajectory_topic = "/synthetic_therapist_controller/joint_trajectory"
# diagnostic_msgs/DiagnosticArray for the diagnostic aggregator and rqt_robot_monitor, at this
# rate (1..=10 Hz) and at once whenever the mode changes.
diagnostics_topic = "/diagnostics"
diagnostics_rate_hz = 2.0
# Simulated time: the stale timeout, holds and /diagnostics stamps follow the latest /clock
# (what `dyad-node replay --publish` sends) instead of the arrival times. For replays at any
# speed; never on the robot, where a silent /clock would stop the stale watchdog.
use_sim_time = false
# Samples after the newest input the prediction is for (3 ms each at 333 Hz), 0..=25 and at most
# what the bundle offers. Changeable at run time: ros2 param set /synthetic_therapist future_distance 5
future_distance = 1
# No usable input for this long -> status inactive (the controller drops the coupling).
stale_timeout_ms = 20.0
status_period_ms = 100.0
# The DDS domain when ROS_DOMAIN_ID is unset and --domain-id not given (either overrides this).
domain_id = 0
# Local IP addresses DDS may use; [] = all. ["127.0.0.1"] keeps traffic on this computer.
interfaces = []
# true: subscribe best-effort (matches every publisher); false: reliable.
best_effort_input = false
torch_threads = 1
# What computes a prediction: "native" (dyad's own LSTM kernel, checked against the bundle's
# golden outputs at start), "torchscript" (the bundle's TorchScript modules), or "auto" (native
# when the bundle carries its weights, else TorchScript).
kernel = "auto"
# The patient walking with the node: its calibration in the bundle (calibration/<patient>.json,
# e.g. "PT3") corrects every output for that patient; "" = none. An id the bundle does not hold
# is refused at start; add one with `dyad calibrate BUNDLE --session FILE --patient ID`.
patient = ""
# Real-time scheduling of the input and engine threads: SCHED_FIFO priority 1..=99 (0 = off),
# and all memory locked at start. Both need root or capabilities (CAP_SYS_NICE, CAP_IPC_LOCK);
# on a dedicated core they keep the rest of the PC from delaying a sample.
realtime_priority = 0
lock_memory = false

[limits]
# Therapist joints in their own numbering: left hip, left knee, right hip, right knee.
position_min_rad = [-0.6, -2.1, -0.6, -2.1]
position_max_rad = [1.6, 0.05, 1.6, 0.05]
velocity_max_rad_s = [5.0, 8.0, 5.0, 8.0]
# Largest change between two consecutive outputs, also after a stale period or a fault (the
# output ramps from the last published value). A position step is a velocity: each joint's is
# also capped at its velocity_max_rad_s per sample (5 rad/s at 333 Hz: 0.015 rad for the
# hips), and a max_step_rad above every joint's clamp is refused. 0.024 rad = 8 rad/s.
max_step_rad = 0.024
max_step_rad_s = 2.0

[interaction]
# Also publish the spring-damper torque on the patient's joints (effort, Nm):
# tau[j] = K[j] (q_t[mirror[j]] - q_p[j]) + B[j] (qdot_t[mirror[j]] - qdot_p[j]).
publish_torque = false
# stiffness_nm_per_rad = [10.0, 7.0, 10.0, 7.0]
# damping_nm_s_per_rad = [0.5, 0.5, 0.5, 0.5]
# Therapist joint (1-based) coupled to each patient joint; default = the paper's mirrored legs.
# mirror = [3, 4, 1, 2]
"#;

impl Params {
    /// Every topic parameter, by name: the one list validation and name resolution use.
    pub fn topics(&self) -> [(&'static str, &String); 6] {
        [
            ("input_topic", &self.input_topic),
            ("output_topic", &self.output_topic),
            ("status_topic", &self.status_topic),
            ("torque_topic", &self.torque_topic),
            ("trajectory_topic", &self.trajectory_topic),
            ("diagnostics_topic", &self.diagnostics_topic),
        ]
    }

    /// [`Params::topics`], to rewrite them.
    pub fn topics_mut(&mut self) -> [&mut String; 6] {
        [
            &mut self.input_topic,
            &mut self.output_topic,
            &mut self.status_topic,
            &mut self.torque_topic,
            &mut self.trajectory_topic,
            &mut self.diagnostics_topic,
        ]
    }

    pub fn read(path: &Path) -> Result<Params, NodeError> {
        let text = std::fs::read_to_string(path).map_err(NodeError::io(path))?;
        toml::from_str(&text).map_err(|e| NodeError::ParamFile {
            path: path.into(),
            message: e.to_string(),
        })
    }

    /// Checks every value against the bundle; returns what the node runs with.
    pub fn validate(&self, layout: &Layout) -> Result<Valid, NodeError> {
        if !self.patient.is_empty() {
            dyad_bundle::check_patient(&self.patient)
                .map_err(|_| NodeError::param("patient", &self.patient, "use the id of a calibration in the bundle (letters, digits, '_' or '-', e.g. PT3), or \"\" for none"))?;
        }
        for (key, topic) in self.topics() {
            split_topic(topic).ok_or_else(|| {
                NodeError::param(
                    key,
                    topic,
                    "use an absolute ROS 2 name such as /X2_SRA_A/joint_states",
                )
            })?;
        }
        if self.future_distance > layout.max_future_distance {
            return Err(NodeError::param(
                "future_distance",
                self.future_distance,
                format!(
                    "this bundle predicts 0..={} samples ahead",
                    layout.max_future_distance
                ),
            ));
        }
        let stale = duration("stale_timeout_ms", self.stale_timeout_ms, 1.0..=1000.0)?;
        let status_period = duration("status_period_ms", self.status_period_ms, 1.0..=10_000.0)?;
        let rate = self.diagnostics_rate_hz;
        if !(rate.is_finite() && (1.0..=10.0).contains(&rate)) {
            return Err(NodeError::param(
                "diagnostics_rate_hz",
                rate,
                "use 1..=10 Hz (diagnostic_updater publishes at 1 Hz)",
            ));
        }
        let diagnostics_period = Duration::from_secs_f64(1.0 / rate);
        if !(1..=64).contains(&self.torch_threads) {
            return Err(NodeError::param(
                "torch_threads",
                self.torch_threads,
                "use 1..=64 (1 is fastest for one window)",
            ));
        }
        if self.realtime_priority > 99 {
            return Err(NodeError::param(
                "realtime_priority",
                self.realtime_priority,
                "use 1..=99 for SCHED_FIFO, or 0 for normal scheduling",
            ));
        }
        for ip in &self.interfaces {
            ip.parse::<std::net::IpAddr>()
                .map_err(|_| NodeError::param("interfaces", ip, "list IP addresses such as \"127.0.0.1\""))?;
        }
        let l = &self.limits;
        for j in 0..4 {
            let (lo, hi) = (l.position_min_rad[j], l.position_max_rad[j]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(NodeError::param(
                    "limits.position_min_rad/position_max_rad",
                    format!("[{lo}, {hi}] for joint {}", j + 1),
                    "each minimum must be finite and below its maximum",
                ));
            }
            let v = l.velocity_max_rad_s[j];
            if !(v.is_finite() && v > 0.0) {
                return Err(NodeError::param(
                    "limits.velocity_max_rad_s",
                    v,
                    "use positive rad/s values",
                ));
            }
        }
        for (key, v) in [
            ("limits.max_step_rad", l.max_step_rad),
            ("limits.max_step_rad_s", l.max_step_rad_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(NodeError::param(key, v, "use a positive change per sample"));
            }
        }
        // A position step per sample is a velocity: it must not exceed the velocity clamp, or
        // the published positions could move faster than the published velocities allow.
        // Each joint's step is capped at its own clamp; a step above every clamp is refused.
        let fastest = l.velocity_max_rad_s.iter().copied().fold(0.0, f64::max);
        let per_second = l.max_step_rad * layout.rate_hz;
        if per_second > fastest * (1.0 + 1e-9) {
            return Err(NodeError::param(
                "limits.max_step_rad",
                l.max_step_rad,
                format!(
                    "{} rad per sample at {} Hz is {per_second:.1} rad/s, above every joint's \
                     limits.velocity_max_rad_s (at most {fastest} rad/s); use at most {:.4} rad, or raise the \
                     velocity limits",
                    l.max_step_rad,
                    layout.rate_hz,
                    fastest / layout.rate_hz
                ),
            ));
        }
        let max_step_rad: [f64; 4] =
            std::array::from_fn(|j| l.max_step_rad.min(l.velocity_max_rad_s[j] / layout.rate_hz));
        let i = &self.interaction;
        let mirror = match i.mirror {
            None => PAPER_MIRROR,
            Some(m) => {
                let mut sorted = m;
                sorted.sort_unstable();
                if sorted != [1, 2, 3, 4] {
                    return Err(NodeError::param(
                        "interaction.mirror",
                        format!("{m:?}"),
                        "list each therapist joint 1..4 once, e.g. [3, 4, 1, 2]",
                    ));
                }
                m.map(|t| t - 1)
            }
        };
        let torque = if i.publish_torque {
            let gains = |key: &str, v: Option<[f64; 4]>| match v {
                Some(g) if g.iter().all(|x| x.is_finite() && *x >= 0.0) => Ok(g),
                Some(g) => Err(NodeError::param(
                    key,
                    format!("{g:?}"),
                    "use 4 finite values >= 0",
                )),
                None => Err(NodeError::param(
                    key,
                    "missing",
                    "interaction.publish_torque needs both gains (per patient joint)",
                )),
            };
            Some(SpringDamper {
                stiffness_nm_per_rad: gains("interaction.stiffness_nm_per_rad", i.stiffness_nm_per_rad)?,
                damping_nm_s_per_rad: gains("interaction.damping_nm_s_per_rad", i.damping_nm_s_per_rad)?,
                mirror,
            })
        } else {
            None
        };
        Ok(Valid {
            params: self.clone(),
            limits: Limits {
                position_min_rad: l.position_min_rad,
                position_max_rad: l.position_max_rad,
                velocity_max_rad_s: l.velocity_max_rad_s,
                max_step_rad,
                max_step_rad_s: l.max_step_rad_s,
            },
            stale_timeout: stale,
            status_period,
            diagnostics_period,
            realtime: crate::realtime::Realtime {
                priority: (self.realtime_priority > 0).then_some(self.realtime_priority),
                lock_memory: self.lock_memory,
            },
            torque,
        })
    }
}

/// Parameters that passed [`Params::validate`].
#[derive(Clone, Debug)]
pub struct Valid {
    pub params: Params,
    pub limits: Limits,
    pub stale_timeout: Duration,
    pub status_period: Duration,
    pub diagnostics_period: Duration,
    pub torque: Option<SpringDamper>,
    pub realtime: crate::realtime::Realtime,
}

fn duration(key: &str, ms: f64, range: std::ops::RangeInclusive<f64>) -> Result<Duration, NodeError> {
    if !(ms.is_finite() && range.contains(&ms)) {
        return Err(NodeError::param(
            key,
            ms,
            format!("use {}..={} ms", range.start(), range.end()),
        ));
    }
    Ok(Duration::from_secs_f64(ms / 1000.0))
}

/// `/a/b/c` → (`/a/b`, `c`); `None` unless absolute with a non-empty last part.
pub fn split_topic(topic: &str) -> Option<(String, String)> {
    let parts: Vec<&str> = topic.strip_prefix('/')?.split('/').collect();
    let ok = |s: &&str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !parts.iter().all(ok) {
        return None;
    }
    let (base, ns) = parts.split_last()?;
    Some((format!("/{}", ns.join("/")), base.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout::authors(-24).unwrap()
    }

    #[test]
    fn the_shipped_template_is_the_defaults() {
        let parsed: Params = toml::from_str(TEMPLATE).unwrap();
        assert_eq!(parsed, Params::default());
        parsed.validate(&layout()).unwrap();
    }

    #[test]
    fn a_partial_file_keeps_other_defaults_and_unknown_keys_fail() {
        let p: Params = toml::from_str("future_distance = 5\n[limits]\nmax_step_rad = 0.1\n").unwrap();
        assert_eq!((p.future_distance, p.limits.max_step_rad), (5, 0.1));
        assert_eq!(p.limits.max_step_rad_s, LimitParams::default().max_step_rad_s);
        let err = toml::from_str::<Params>("future_distanse = 5\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("future_distanse"), "{err}");
    }

    #[test]
    fn values_are_checked_against_the_bundle() {
        let check = |p: Params| p.validate(&layout()).err().map(|e| e.to_string());
        let mut p = Params {
            future_distance: 26,
            ..Params::default()
        };
        assert!(check(p.clone()).unwrap().contains("0..=25"));
        p.future_distance = 2;
        let one_step = Layout::authors(-48).unwrap();
        assert!(p.validate(&one_step).unwrap_err().to_string().contains("0..=1"));
        p.future_distance = 25;
        assert!(check(p.clone()).is_none());
        p.stale_timeout_ms = 0.0;
        assert!(check(p.clone()).unwrap().contains("stale_timeout_ms"));
        p.stale_timeout_ms = 20.0;
        p.diagnostics_rate_hz = 20.0;
        assert!(check(p.clone()).unwrap().contains("diagnostics_rate_hz"));
        p.diagnostics_rate_hz = 1.0;
        p.trajectory_topic = "/a b".into();
        assert!(check(p.clone()).unwrap().contains("trajectory_topic"));
        p.trajectory_topic = "/c/joint_trajectory".into();
        p.limits.position_min_rad[1] = 1.0;
        assert!(check(p.clone()).unwrap().contains("joint 2"));
        p.limits = LimitParams::default();
        // The position step limit must not exceed the velocity clamp: 0.05 rad/sample at
        // 333 Hz is 16.7 rad/s, over every joint's (5 and 8 rad/s) ...
        p.limits.max_step_rad = 0.05;
        let err = check(p.clone()).unwrap();
        assert!(
            err.contains("limits.max_step_rad") && err.contains("16.7 rad/s"),
            "{err}"
        );
        p.limits.max_step_rad = 8.0 / 333.0;
        assert!(check(p.clone()).is_none(), "exactly the fastest clamp is allowed");
        // ... and each joint's step is capped at its own clamp.
        p.limits = LimitParams::default();
        let steps = p.validate(&layout()).unwrap().limits.max_step_rad;
        assert_eq!(steps, [5.0 / 333.0, 0.024, 5.0 / 333.0, 0.024]);
        for (step, v) in steps.iter().zip(p.limits.velocity_max_rad_s) {
            assert!(step * 333.0 <= v + 1e-9);
        }
        p.input_topic = "X2_SRA_A/joint_states".into();
        assert!(check(p.clone()).unwrap().contains("input_topic"));
        p.input_topic = "/X2_SRA_A/joint_states".into();
        p.interaction.publish_torque = true;
        assert!(check(p.clone()).unwrap().contains("stiffness_nm_per_rad"));
        p.interaction.stiffness_nm_per_rad = Some([10.0, 7.0, 10.0, 7.0]);
        p.interaction.damping_nm_s_per_rad = Some([0.5; 4]);
        p.interaction.mirror = Some([3, 3, 1, 2]);
        assert!(check(p.clone()).unwrap().contains("mirror"));
        p.interaction.mirror = Some([3, 4, 1, 2]);
        p.realtime_priority = 100;
        assert!(check(p.clone()).unwrap().contains("realtime_priority"));
        p.realtime_priority = 0;
        assert_eq!(p.validate(&layout()).unwrap().realtime.priority, None);
        (p.realtime_priority, p.lock_memory) = (20, true);
        let rt = p.validate(&layout()).unwrap().realtime;
        assert_eq!((rt.priority, rt.lock_memory), (Some(20), true));
        (p.realtime_priority, p.lock_memory) = (0, false);
        let v = p.validate(&layout()).unwrap();
        assert_eq!(v.torque.unwrap().mirror, PAPER_MIRROR);
        assert_eq!(v.stale_timeout, Duration::from_millis(20));
    }

    #[test]
    fn topics_split_into_namespace_and_name() {
        assert_eq!(
            split_topic("/X2_SRA_A/joint_states"),
            Some(("/X2_SRA_A".into(), "joint_states".into()))
        );
        assert_eq!(split_topic("/status"), Some(("/".into(), "status".into())));
        assert_eq!(split_topic("/a/b/c"), Some(("/a/b".into(), "c".into())));
        for bad in ["", "/", "a/b", "/a//b", "/a/", "/a b"] {
            assert_eq!(split_topic(bad), None, "{bad:?}");
        }
    }
}
