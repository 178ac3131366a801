//! Command-line flags shared by `dyad-node` and `dyad replay`: where the model comes from,
//! and overrides of the parameter file.

use crate::bundle::Source;
use crate::error::NodeError;
use crate::params::Params;
use crate::ros_args::RosArgs;
use std::path::PathBuf;

#[derive(Clone, Debug, clap::Args)]
pub struct ModelArgs {
    /// Bundle folder written by `dyad` (manifest.json, model.pt, golden.json).
    #[arg(long, conflicts_with = "model", required_unless_present = "model")]
    pub bundle: Option<PathBuf>,
    /// A bare TorchScript file with the authors' layout instead of a bundle.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Golden vectors for --model (default: golden.json beside it).
    #[arg(long, conflicts_with = "bundle")]
    pub golden: Option<PathBuf>,
    /// For --model (required, the file does not say): time of the first output row relative to
    /// the newest input, in samples: -24 for stacked_future_model.pt, -48 for stacked_model.pt.
    #[arg(
        long,
        allow_negative_numbers = true,
        conflicts_with = "bundle",
        required_unless_present = "bundle"
    )]
    pub target_offset: Option<i64>,
}

impl ModelArgs {
    pub fn source(&self) -> Result<Source, NodeError> {
        match (&self.bundle, &self.model, self.target_offset) {
            (Some(dir), _, _) => Ok(Source::Bundle(dir.clone())),
            (None, Some(path), Some(target_offset)) => Ok(Source::Model {
                path: path.clone(),
                golden: self.golden.clone(),
                target_offset,
            }),
            _ => Err(NodeError::param(
                "--bundle / --model",
                "incomplete",
                "pass --bundle DIR, or --model FILE.pt with --target-offset (-24 or -48 for the authors' files)",
            )),
        }
    }
}

#[derive(Clone, Debug, Default, clap::Args)]
pub struct ParamArgs {
    /// TOML parameter file (every key optional; see the package's dyad-node.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    #[arg(long)]
    pub input_topic: Option<String>,
    #[arg(long)]
    pub output_topic: Option<String>,
    #[arg(long)]
    pub status_topic: Option<String>,
    #[arg(long)]
    pub torque_topic: Option<String>,
    /// Topic of the predicted window (`trajectory_msgs/JointTrajectory`), e.g.
    /// /therapist_controller/joint_trajectory.
    #[arg(long)]
    pub trajectory_topic: Option<String>,
    /// Do not publish the trajectory.
    #[arg(long)]
    pub no_trajectory: bool,
    /// Run on /clock (what `dyad-node play` publishes) instead of the arrival times.
    #[arg(long)]
    pub use_sim_time: bool,
    /// Horizon in samples after the newest input (0..=25).
    #[arg(long)]
    pub future_distance: Option<usize>,
    #[arg(long)]
    pub stale_timeout_ms: Option<f64>,
    /// Publish the spring–damper interaction torque (needs --stiffness and --damping).
    #[arg(long)]
    pub publish_torque: bool,
    /// K per patient joint, Nm/rad: four comma-separated values.
    #[arg(long, value_delimiter = ',')]
    pub stiffness: Option<Vec<f64>>,
    /// B per patient joint, Nm·s/rad: four comma-separated values.
    #[arg(long, value_delimiter = ',')]
    pub damping: Option<Vec<f64>>,
    /// Lower position limits per therapist joint, rad (four values).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub position_min: Option<Vec<f64>>,
    /// Upper position limits per therapist joint, rad (four values).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub position_max: Option<Vec<f64>>,
    #[arg(long)]
    pub max_step_rad: Option<f64>,
    #[arg(long)]
    pub max_step_rad_s: Option<f64>,
    /// The DDS domain (default: ROS_DOMAIN_ID, then the parameter file's `domain_id`).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// SCHED_FIFO priority 1..=99 for the input and engine threads (0 = off).
    #[arg(long)]
    pub realtime_priority: Option<u8>,
    /// Lock all memory at start (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// The patient walking with the node: its calibration in the bundle corrects every output.
    #[arg(long)]
    pub patient: Option<String>,
    /// What computes a prediction (overrides `kernel` in the parameter file).
    #[arg(long, value_enum)]
    pub kernel: Option<crate::params::Kernel>,
    /// Local IP address DDS may use (repeatable; default all). 127.0.0.1 = this computer only.
    #[arg(long = "interface")]
    pub interfaces: Vec<String>,
    /// ROS 2 arguments, last (up to `--`): -r from:=to, -r __ns:=/ns, -r __node:=name,
    /// -p name:=value, --params-file FILE.yaml (ROS 2's layout). They override the above.
    #[arg(long = "ros-args", num_args = 0.., allow_hyphen_values = true, value_terminator = "--")]
    pub ros_args: Option<Vec<String>>,
}

fn four(flag: &str, v: &[f64]) -> Result<[f64; 4], NodeError> {
    v.try_into().map_err(|_| {
        NodeError::param(
            flag,
            format!("{v:?}"),
            "give 4 comma-separated values, one per joint (e.g. 10,7,10,7)",
        )
    })
}

/// The environment variable ROS 2 reads its DDS domain from.
pub const ROS_DOMAIN_ID_VAR: &str = "ROS_DOMAIN_ID";

/// ROS 2's domain ids: 0..=232 (what its DDS port arithmetic allows).
const MAX_DOMAIN_ID: u16 = 232;

/// The domain of a ROS_DOMAIN_ID value; an empty one counts as unset, as in ROS 2.
fn domain_from_env(value: &str) -> Result<Option<u16>, NodeError> {
    let value = value.trim();
    if value.is_empty() {
        return Ok(None);
    }
    match value.parse::<u16>() {
        Ok(d) if d <= MAX_DOMAIN_ID => Ok(Some(d)),
        _ => Err(NodeError::param(
            ROS_DOMAIN_ID_VAR,
            format!("{value:?}"),
            format!("set it to a domain id 0..={MAX_DOMAIN_ID}, as for the rest of the robot's ROS 2 stack, or pass --domain-id"),
        )),
    }
}

/// The domain this process's ROS_DOMAIN_ID names (`None` when unset or empty).
pub fn domain_from_env_var() -> Result<Option<u16>, NodeError> {
    match std::env::var(ROS_DOMAIN_ID_VAR) {
        Ok(v) => domain_from_env(&v),
        Err(_) => Ok(None),
    }
}

impl ParamArgs {
    /// The parameter file (or defaults) with ROS_DOMAIN_ID and the flags applied.
    pub fn params(&self) -> Result<Params, NodeError> {
        self.params_with(std::env::var(ROS_DOMAIN_ID_VAR).ok().as_deref())
    }

    /// [`ParamArgs::params`] with `ros_domain_id` as ROS_DOMAIN_ID's value: the domain is the
    /// flag's, else the variable's, else the parameter file's.
    pub fn params_with(&self, ros_domain_id: Option<&str>) -> Result<Params, NodeError> {
        let mut p = match &self.params {
            Some(path) => Params::read(path)?,
            None => Params::default(),
        };
        let set = |field: &mut String, v: &Option<String>| {
            if let Some(v) = v {
                *field = v.clone();
            }
        };
        set(&mut p.input_topic, &self.input_topic);
        set(&mut p.output_topic, &self.output_topic);
        set(&mut p.status_topic, &self.status_topic);
        set(&mut p.torque_topic, &self.torque_topic);
        set(&mut p.trajectory_topic, &self.trajectory_topic);
        if self.no_trajectory {
            p.publish_trajectory = false;
        }
        if self.use_sim_time {
            p.use_sim_time = true;
        }
        if let Some(k) = self.kernel {
            p.kernel = k;
        }
        set(&mut p.patient, &self.patient);
        if let Some(r) = self.realtime_priority {
            p.realtime_priority = r;
        }
        if self.lock_memory {
            p.lock_memory = true;
        }
        if let Some(k) = self.future_distance {
            p.future_distance = k;
        }
        if let Some(ms) = self.stale_timeout_ms {
            p.stale_timeout_ms = ms;
        }
        p.interaction.publish_torque |= self.publish_torque;
        if let Some(k) = &self.stiffness {
            p.interaction.stiffness_nm_per_rad = Some(four("--stiffness", k)?);
        }
        if let Some(b) = &self.damping {
            p.interaction.damping_nm_s_per_rad = Some(four("--damping", b)?);
        }
        if let Some(v) = &self.position_min {
            p.limits.position_min_rad = four("--position-min", v)?;
        }
        if let Some(v) = &self.position_max {
            p.limits.position_max_rad = four("--position-max", v)?;
        }
        if let Some(v) = self.max_step_rad {
            p.limits.max_step_rad = v;
        }
        if let Some(v) = self.max_step_rad_s {
            p.limits.max_step_rad_s = v;
        }
        if let Some(d) = ros_domain_id.map(domain_from_env).transpose()?.flatten() {
            p.domain_id = d;
        }
        if let Some(d) = self.domain_id {
            if d > MAX_DOMAIN_ID {
                return Err(NodeError::param(
                    "--domain-id",
                    d,
                    format!("use 0..={MAX_DOMAIN_ID}"),
                ));
            }
            p.domain_id = d;
        }
        if !self.interfaces.is_empty() {
            p.interfaces = self.interfaces.clone();
        }
        // Without --ros-args too: relative topic names resolve against the namespace.
        let ros = RosArgs::parse(self.ros_args.as_deref().unwrap_or_default())?;
        ros.apply(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        params: ParamArgs,
    }

    fn parse(args: &[&str]) -> Params {
        Cli::parse_from([&["dyad-node"], args].concat())
            .params
            .params()
            .unwrap()
    }

    #[test]
    fn flags_override_the_parameter_file() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.toml");
        std::fs::write(
            &file,
            "future_distance = 4\nstale_timeout_ms = 30.0\n[limits]\nmax_step_rad = 0.2\n",
        )
        .unwrap();
        let f = file.to_str().unwrap();
        let p = parse(&["--params", f]);
        assert_eq!(
            (p.future_distance, p.stale_timeout_ms, p.limits.max_step_rad),
            (4, 30.0, 0.2)
        );
        let p = parse(&[
            "--params",
            f,
            "--future-distance",
            "9",
            "--stiffness",
            "10,7,10,7",
            "--damping",
            "0.5,0.5,0.5,0.5",
            "--publish-torque",
            "--position-min",
            "-1,-2,-1,-2",
            "--interface",
            "127.0.0.1",
            "--input-topic",
            "/X2_SRA_A/joint_states_filtered",
        ]);
        assert_eq!(p.future_distance, 9);
        assert_eq!(p.stale_timeout_ms, 30.0, "not overridden, from the file");
        assert_eq!(p.interaction.stiffness_nm_per_rad, Some([10.0, 7.0, 10.0, 7.0]));
        assert!(p.interaction.publish_torque);
        assert_eq!(p.limits.position_min_rad, [-1.0, -2.0, -1.0, -2.0]);
        assert_eq!(p.interfaces, ["127.0.0.1"]);
        assert_eq!(p.input_topic, "/X2_SRA_A/joint_states_filtered");
        let err = Cli::parse_from(["dyad-node", "--params", "/nonexistent.toml"])
            .params
            .params()
            .unwrap_err();
        assert!(err.to_string().contains("/nonexistent.toml"), "{err}");
    }

    fn domain(args: &[&str], env: Option<&str>) -> Result<u16, NodeError> {
        let cli = Cli::parse_from([&["dyad-node"], args].concat());
        cli.params.params_with(env).map(|p| p.domain_id)
    }

    #[test]
    fn the_domain_is_the_flags_then_ros_domain_id_then_the_files() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.toml");
        std::fs::write(&file, "domain_id = 3\n").unwrap();
        let f = file.to_str().unwrap();
        assert_eq!(domain(&[], None).unwrap(), 0);
        assert_eq!(domain(&["--params", f], None).unwrap(), 3);
        assert_eq!(domain(&["--params", f], Some("7")).unwrap(), 7);
        assert_eq!(
            domain(&["--params", f], Some("")).unwrap(),
            3,
            "empty is unset, as in ROS 2"
        );
        assert_eq!(
            domain(&["--params", f, "--domain-id", "9"], Some("7")).unwrap(),
            9
        );
        for bad in ["seven", "-1", "233", "70000"] {
            let err = domain(&[], Some(bad)).unwrap_err().to_string();
            assert!(
                err.contains("ROS_DOMAIN_ID") && err.contains("0..=232"),
                "{bad}: {err}"
            );
        }
        let err = domain(&["--domain-id", "300"], None).unwrap_err().to_string();
        assert!(err.contains("--domain-id"), "{err}");
    }
}
