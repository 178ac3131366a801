//! The robot package: everything the robot PC needs next to the exoskeleton controller — the
//! bundle, the lean `dyad-node` binary, its parameter file, a launch script and a README.
//! The bundle must reproduce its golden vectors and the packaged binary must pass its own
//! `--check` before the package is complete; the folder is built under a temporary name and
//! renamed, so a failed packaging never leaves something that looks finished.

use crate::bundle::{Bundle, Source};
use crate::error::NodeError;
use crate::params::TEMPLATE;
use dyad_torchscript::sha256_file;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Clone, Debug)]
pub struct PackageReport {
    pub dir: PathBuf,
    /// (path inside the package, sha256), sorted.
    pub files: Vec<(String, String)>,
    pub model_sha256: String,
}

const LAUNCH: &str = r#"#!/bin/sh
# Starts the Synthetic Therapist node with this package's bundle and parameters.
# Extra arguments are passed on (e.g. --future-distance 5, --interface 192.168.1.10).
# libtorch 2.13.0 must be findable: set DYAD_LIBTORCH to a folder with lib/libtorch_cpu.so
# (e.g. the torch package of `pip install torch==2.13.0`) unless the binary's rpath finds it.
set -eu
here="$(cd "$(dirname "$0")" && pwd)"
if [ -n "${DYAD_LIBTORCH:-}" ]; then
  if [ ! -e "$DYAD_LIBTORCH/lib/libtorch_cpu.so" ]; then
    echo "run-dyad-node.sh: DYAD_LIBTORCH=$DYAD_LIBTORCH has no lib/libtorch_cpu.so; point it at the torch folder of pip install torch==2.13.0 (README.md, Install)" >&2
    exit 2
  fi
  LD_LIBRARY_PATH="$DYAD_LIBTORCH/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  export LD_LIBRARY_PATH
elif command -v ldd >/dev/null 2>&1 && ldd "$here/bin/dyad-node" 2>/dev/null | grep -q 'libtorch.*not found'; then
  echo "run-dyad-node.sh: libtorch 2.13.0 is not found on this PC; pip install torch==2.13.0 and set DYAD_LIBTORCH to its torch folder (README.md, Install)" >&2
  exit 2
fi
exec "$here/bin/dyad-node" --bundle "$here/bundle" --params "$here/dyad-node.toml" "$@"
"#;

fn readme(model_sha256: &str) -> String {
    format!(
        r#"# Synthetic Therapist — robot package

Runs the therapist model as a ROS 2 node beside the exoskeleton-interaction controller.

## Contents
- `bin/dyad-node`: the node (tch + ros2-client; no ROS installation needed, it speaks DDS itself).
- `bundle/`: the TorchScript model (`model.pt`, sha256 `{model_sha256}`), one row module per
  horizon (`rows/`), the same weights for the node's native kernel (`lstm.safetensors`),
  `manifest.json` (feature order and units, rate, horizon rule, joints, mirroring) and
  `golden.json`. The node refuses to start if the model, a row module or the native kernel
  does not reproduce the golden vectors. It runs the native kernel (about 0.1 ms per sample
  with AVX2) unless `kernel = "torchscript"` is set; the status topic's `kernel` key says which.
- `dyad-node.toml`: parameters with their defaults — set the joint limits of your robot here.
- `run-dyad-node.sh`: starts the node with the two above.

## Install
1. Copy this folder to the robot PC (Linux x86_64).
2. Make libtorch 2.13.0 available: `python3 -m pip install torch==2.13.0`, then
   `export DYAD_LIBTORCH=$(python3 -c 'import os, torch; print(os.path.dirname(torch.__file__))')`.
3. Check: `./run-dyad-node.sh --check` prints `ok` after verifying the bundle and parameters.
4. Run: `./run-dyad-node.sh` on the controller's DDS domain: the node reads `ROS_DOMAIN_ID` as
   every ROS 2 node does (`--domain-id N` overrides it; without either, `domain_id` of the
   parameter file). A launch file may pass ROS 2 arguments last: `--ros-args -r __ns:=/lab
   -r /X2_SRA_A/joint_states:=/exo_a/joint_states -p future_distance:=5 --params-file p.yaml`.
5. Optional, for the fewest late outputs: `realtime_priority = 10` and `lock_memory = true` in
   `dyad-node.toml` (SCHED_FIFO for the node's input and engine threads, memory locked); they
   need root or `setcap cap_sys_nice,cap_ipc_lock+ep bin/dyad-node`, and the node refuses to
   start, saying so, when it lacks them.

## Topics
- in: `/X2_SRA_A/joint_states` (`sensor_msgs/msg/JointState`, joints by name: left_hip,
  left_knee, right_hip, right_knee; positions rad, velocities rad/s).
- out: `/synthetic_therapist/joint_states` — the predicted therapist state (exoskeleton B's own
  joint numbering, positions and velocities, stamped with the input sample's stamp), one per
  input sample once 50 samples (150 ms) are in; a held output has `frame_id` "held". Remap it
  onto what the controller reads in place of exoskeleton B.
- out: `/synthetic_therapist/status` (`diagnostic_msgs/msg/DiagnosticStatus`): key `active` is
  `true` only while predictions are fresh; drop the coupling otherwise. `fault` says why not,
  `output` what the last output was (fresh, ramping, clamped, held), `input_rate` whether the
  input is used as it comes, resampled or refused. Also counters and latency.
- out: `/synthetic_therapist_controller/joint_trajectory` (`trajectory_msgs/msg/JointTrajectory`,
  `trajectory_topic`; off with `publish_trajectory = false`) — the predicted window: header
  stamp = the newest input sample's stamp, one point per predicted sample from the horizon
  (`future_distance`) to the last the bundle predicts (25 samples ahead), positions and
  velocities, `time_from_start` = horizon × 3.003 ms. Points obey the same joint and velocity
  limits as the JointState output; while the guard holds or ramps, the trajectory is that one
  guarded point, so a controller following it is never ahead of the guard.
- out: `/diagnostics` (`diagnostic_msgs/msg/DiagnosticArray`, `diagnostics_topic`) at
  `diagnostics_rate_hz` (default 2, 1..=10) and at once when the mode changes: one status named
  `synthetic_therapist: synthetic_therapist` (node name, then task, as diagnostic_updater
  names them) with the status topic's keys plus `model_sha256`.
- out (optional): `/synthetic_therapist/interaction_torque` — spring–damper torque per patient
  joint in `effort` (Nm), when `interaction.publish_torque` and the gains are set.

The input subscription is reliable (what rclcpp's default publishers offer); if the controller
publishes best-effort ("sensor data" QoS), set `best_effort_input = true`.

## Latency on this PC
`bin/dyad-node replay SESSION.mcap --bundle bundle --params dyad-node.toml --speed 1` streams a
recorded session (ROS 2 MCAP) through the node's logic in real time and prints the latency
histogram, missed 3 ms deadlines and the rMSE against the recorded therapist. To tell the
node's misses from the PC's, measure the PC alone first, at the priority the node will get:
`cyclictest -m -t1 -p 80 -i 3003 -D 10m -h 20000 -q` (Debian/Ubuntu package `rt-tests`)
reports how late a thread with no work wakes up. Every wake-up over 3000 us is a deadline
that no node can meet on that PC. On the development VM there were 11 in 10 minutes, with a
maximum of 31 ms.

## Wiring to ros2_control
The trajectory is what a `joint_trajectory_controller` takes. For a controller named
`therapist_controller` driving exoskeleton B's four joints, start the node with
`-p trajectory_topic:=/therapist_controller/joint_trajectory` (after `--ros-args`) or set
`trajectory_topic` in `dyad-node.toml`, and give the controller the node's joint names:

```yaml
therapist_controller:
  ros__parameters:
    joints: [left_hip, left_knee, right_hip, right_knee]
    command_interfaces: [position]
    state_interfaces: [position, velocity]
    # Each window ends moving: the next one (3 ms later) replaces it from its stamp on.
    allow_nonzero_velocity_at_trajectory_end: true
```

Each message starts at the newest input's time, so the controller samples it `now - stamp`
into the window: the 75 ms horizon the model predicts ahead covers the transport and the
controller's own delay. Keep the JointState output for a controller that renders the spring
anchor itself (it is the trajectory's first point). When `/diagnostics` (or the status topic's
`active`) leaves OK, the controller must drop the coupling; the node stops sending fresh
windows then, and a held trajectory is a single point.

## Reading /diagnostics
`ros2 topic echo /diagnostics`, `rqt_robot_monitor`, or the diagnostic aggregator read the
array. Levels: OK (active, fresh predictions), WARN (filling the first 150 ms, or holding after
a bad sample), ERROR (fault: `fault` says which), STALE (no input for the stale timeout). The
keys include `latency_p50_us`, `latency_p99_us`, `latency_max_us`, `missed_deadlines`,
`dropped`, `clamped_limit`, `clamped_step`, `held`, `stale_events` and `model_sha256` (the
bundle's model, to tell which version runs).

## Rolling back
The lab's server keeps every promotion: `curl -H "Authorization: Bearer $TOKEN"
$SERVER/api/v1/models/st/deployments` lists who moved the `robot` alias, when and from which
version. Move it back (`PUT /api/v1/models/st/aliases/robot {{"version": N}}`), download the
package again (`GET /api/v1/models/st/aliases/robot/bundle`), unpack it beside this one, run its
`--check`, stop this node and start the other. The `model_sha256` on `/diagnostics` says which
model is live.

## Patients
The bundle may carry per-patient calibrations (`bundle/calibration/<patient>.json`, listed in
its manifest): the model's output heads refit for that patient (method `heads`, run by the
native kernel, so keep `kernel` at `auto` or `native`), or a correction of every output
(`affine`, `offset`). `./run-dyad-node.sh --patient PT3` (or `patient = "PT3"` in
`dyad-node.toml`, or `-p patient:=PT3`) applies PT3's; `--check` verifies every calibration's
golden vectors and says which patients the bundle holds, and an id it does not hold is refused.
A new patient: record a session with the therapist, then `bin/dyad-node calibrate bundle
--session SESSION.mcap --seconds 60 --patient PT9` adds PT9's calibration (fitted on the first
60 s, scored on the rest) and checks it.

## Replaying a session to the node (simulated time)
`bin/dyad-node play SESSION.mcap --speed 0.25` publishes a recorded session's joint states with
`/clock` (like `ros2 bag play --clock`); a node started with `-p use_sim_time:=true` (after
`--ros-args`) or `--use-sim-time` then runs its stale timeout and holds on the recording's time
and stamps `/diagnostics` with it, at any speed. Never set `use_sim_time` on the robot: a
silent `/clock` would stop the stale watchdog.

## Run-time horizon
`ros2 param set /synthetic_therapist future_distance 5` (samples ahead, 3 ms each).

## Safety
Outputs are clamped to the joint limits and to a maximum change per sample (which must not
exceed the velocity limits), also after an outage: the output ramps from the last published
value, it never jumps. NaN/inf input or output, a stamp that does not move forward, or an input
slower than the model's 333 Hz holds the last output for at most the stale timeout (20 ms),
marked held, then the node goes inactive (`fault`) until a whole fresh window (50 clean samples)
is in; a faster input (500 Hz, 1 kHz) is resampled onto 333 Hz by its stamps. No input for the
stale timeout publishes an inactive status (`stale`); malformed messages are counted and
skipped. If the node falls behind, it answers only the newest sample (`skipped`, `dropped`).
"#
    )
}

/// The parameters file: the defaults, with the bundle's own patient for a bundle of fold
/// identity (which runs for no other).
fn params_for(own_patient: Option<&str>) -> String {
    match own_patient {
        Some(own) => TEMPLATE.replace(
            "\npatient = \"\"\n",
            &format!("\n# This bundle's model holds {own}'s identity (fold identity): it runs for {own} only.\npatient = \"{own}\"\n"),
        ),
        None => TEMPLATE.to_string(),
    }
}

fn pkg_err(path: &Path, message: impl Into<String>) -> NodeError {
    NodeError::Package {
        path: path.into(),
        message: message.into(),
    }
}

fn copy(from: &Path, to: &Path) -> Result<(), NodeError> {
    std::fs::copy(from, to).map_err(NodeError::io(from))?;
    Ok(())
}

/// Builds the package for `bundle_dir` with the `dyad-node` binary at `node_binary` in `out`
/// (which must not exist yet).
pub fn package(bundle_dir: &Path, node_binary: &Path, out: &Path) -> Result<PackageReport, NodeError> {
    if out.exists() {
        return Err(pkg_err(out, "already exists; choose a new folder or remove it"));
    }
    if !node_binary.is_file() {
        return Err(pkg_err(
            node_binary,
            "no dyad-node binary here; build it with `cargo build --release -p dyad-node` or pass --node-binary",
        ));
    }
    let mut bundle = Bundle::open(&Source::Bundle(bundle_dir.into()))?;
    bundle.check_calibrations()?;
    let model_sha256 = bundle.sha256.clone();
    let params = params_for(bundle.own_patient.as_deref());
    drop(bundle);
    let name = out
        .file_name()
        .ok_or_else(|| pkg_err(out, "needs a folder name"))?
        .to_string_lossy();
    let tmp = out.with_file_name(format!(".{name}.partial"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(NodeError::io(&tmp))?;
    }
    for sub in ["bin", "bundle"] {
        std::fs::create_dir_all(tmp.join(sub)).map_err(NodeError::io(tmp.join(sub)))?;
    }
    copy_tree(bundle_dir, &tmp.join("bundle"))?;
    let bin = tmp.join("bin/dyad-node");
    copy(node_binary, &bin)?;
    std::fs::write(tmp.join("dyad-node.toml"), params).map_err(NodeError::io(tmp.join("dyad-node.toml")))?;
    let launch = tmp.join("run-dyad-node.sh");
    std::fs::write(&launch, LAUNCH).map_err(NodeError::io(&launch))?;
    std::fs::write(tmp.join("README.md"), readme(&model_sha256))
        .map_err(NodeError::io(tmp.join("README.md")))?;
    {
        use std::os::unix::fs::PermissionsExt;
        for exe in [&bin, &launch] {
            std::fs::set_permissions(exe, std::fs::Permissions::from_mode(0o755))
                .map_err(NodeError::io(exe))?;
        }
    }
    // The packaged binary checks the packaged bundle and parameters, as it will on the robot.
    let check = Command::new(&launch)
        .arg("--check")
        .output()
        .map_err(NodeError::io(&launch))?;
    if !check.status.success() || String::from_utf8_lossy(&check.stdout).trim() != "ok" {
        return Err(pkg_err(
            &launch,
            format!(
                "the packaged node failed its --check: {}",
                String::from_utf8_lossy(&check.stderr).trim()
            ),
        ));
    }
    let mut files = Vec::new();
    collect(&tmp, &tmp, &mut files)?;
    files.sort();
    std::fs::rename(&tmp, out).map_err(NodeError::io(out))?;
    Ok(PackageReport {
        dir: out.into(),
        files,
        model_sha256,
    })
}

/// The bundle's files and folders (`rows/` holds the per-horizon row modules); symlinks and
/// other special files are left out.
fn copy_tree(from: &Path, to: &Path) -> Result<(), NodeError> {
    copy_tree_except(from, to, &[])
}

/// [`copy_tree`] without the top-level files named in `skip`.
pub(crate) fn copy_tree_except(from: &Path, to: &Path, skip: &[&str]) -> Result<(), NodeError> {
    std::fs::create_dir_all(to).map_err(NodeError::io(to))?;
    for entry in std::fs::read_dir(from).map_err(NodeError::io(from))? {
        let entry = entry.map_err(NodeError::io(from))?;
        let kind = entry.file_type().map_err(NodeError::io(entry.path()))?;
        if kind.is_file() && !skip.iter().any(|s| entry.file_name() == *s) {
            copy(&entry.path(), &to.join(entry.file_name()))?;
        } else if kind.is_dir() {
            copy_tree(&entry.path(), &to.join(entry.file_name()))?;
        }
    }
    Ok(())
}

fn collect(root: &Path, dir: &Path, out: &mut Vec<(String, String)>) -> Result<(), NodeError> {
    for entry in std::fs::read_dir(dir).map_err(NodeError::io(dir))? {
        let path = entry.map_err(NodeError::io(dir))?.path();
        if path.is_dir() {
            collect(root, &path, out)?;
        } else {
            let rel = path.strip_prefix(root).unwrap_or(&path).display().to_string();
            out.push((rel, sha256_file(&path)?));
        }
    }
    Ok(())
}
