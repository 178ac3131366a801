//! Talking to Slurm through its commands: `sbatch --array` to submit, `scontrol -o show job`
//! for the state and exit code of every array task (no slurmdbd or `sacct` needed), `scancel`.

use crate::executor::Resources;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    #[error(
        "cannot run `{command}`: {source} (is Slurm installed and on PATH? try scripts/slurm-cluster start)"
    )]
    Spawn {
        command: String,
        #[source]
        source: std::io::Error,
    },
    #[error("`{command}` failed: {stderr}")]
    Failed { command: String, stderr: String },
    #[error("`{command}` printed {output:?}, not a job id")]
    BadJobId { command: String, output: String },
}

/// Whether `sinfo` answers with at least one node that takes jobs (idle, mixed, allocated,
/// completing, planned — `%T` prints the long names); false without Slurm, or with every node
/// down, drained or not responding (`*`).
pub fn cluster_is_up() -> bool {
    Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).lines().any(node_takes_jobs))
}

fn node_takes_jobs(state: &str) -> bool {
    let state = state.trim();
    !state.ends_with('*')
        && ["idle", "mix", "alloc", "completing", "planned"]
            .iter()
            .any(|s| state.starts_with(s))
}

/// One task of a submitted array, as written in its staging folder (`ARRAYID_TASK`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct TaskRef {
    pub array: u64,
    pub task: u32,
}

impl std::fmt::Display for TaskRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}_{}", self.array, self.task)
    }
}

impl std::str::FromStr for TaskRef {
    type Err = ();
    fn from_str(s: &str) -> Result<TaskRef, ()> {
        let (a, t) = s.trim().split_once('_').ok_or(())?;
        Ok(TaskRef {
            array: a.parse().map_err(|_| ())?,
            task: t.parse().map_err(|_| ())?,
        })
    }
}

/// What Slurm says of one task.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TaskState {
    /// Pending, running, completing, requeued, suspended: not over yet.
    Live(String),
    /// Over: Slurm's final state (COMPLETED, FAILED, TIMEOUT, NODE_FAIL, CANCELLED, ...) and
    /// `ExitCode=code:signal`.
    Ended { state: String, code: i32, signal: i32 },
}

/// Everything Slurm remembers of one array, by task id; empty once it has forgotten the array
/// (older than `MinJobAge`) or never knew it.
pub fn array_states(array: u64) -> Result<BTreeMap<u32, TaskState>, SlurmError> {
    let mut cmd = Command::new("scontrol");
    cmd.args(["-o", "show", "job", &array.to_string()]);
    let command = format!("scontrol -o show job {array}");
    let out = cmd.output().map_err(|source| SlurmError::Spawn {
        command: command.clone(),
        source,
    })?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr).trim().to_string();
        if stderr.contains("Invalid job id") {
            return Ok(BTreeMap::new());
        }
        return Err(SlurmError::Failed { command, stderr });
    }
    Ok(parse_show_job(&String::from_utf8_lossy(&out.stdout)))
}

/// Parses `scontrol -o show job`: one line per task, or one line for a range of tasks that
/// have not started (`ArrayTaskId=2-8%2`).
pub fn parse_show_job(text: &str) -> BTreeMap<u32, TaskState> {
    let mut states = BTreeMap::new();
    for line in text.lines() {
        let fields: BTreeMap<&str, &str> = line
            .split_whitespace()
            .filter_map(|f| f.split_once('='))
            .collect();
        let (Some(tasks), Some(state)) = (fields.get("ArrayTaskId"), fields.get("JobState")) else {
            continue;
        };
        let (code, signal) = fields
            .get("ExitCode")
            .and_then(|e| e.split_once(':'))
            .map(|(c, s)| (c.parse().unwrap_or(0), s.parse().unwrap_or(0)))
            .unwrap_or((0, 0));
        let live = matches!(
            *state,
            "PENDING"
                | "RUNNING"
                | "CONFIGURING"
                | "COMPLETING"
                | "REQUEUED"
                | "REQUEUE_FED"
                | "REQUEUE_HOLD"
                | "RESIZING"
                | "SUSPENDED"
                | "STOPPED"
                | "SIGNALING"
                | "STAGE_OUT"
        );
        let s = if live {
            TaskState::Live(state.to_string())
        } else {
            TaskState::Ended {
                state: state.to_string(),
                code,
                signal,
            }
        };
        for t in task_ids(tasks) {
            states.insert(t, s.clone());
        }
    }
    states
}

/// `3`, `2-8%2`, `0,4,6-7`.
fn task_ids(spec: &str) -> Vec<u32> {
    let spec = spec.split('%').next().unwrap_or("");
    let mut ids = Vec::new();
    for part in spec.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<u32>(), b.parse::<u32>()) {
                    ids.extend(a..=b);
                }
            }
            None => ids.extend(part.parse::<u32>().ok()),
        }
    }
    ids
}

/// One array submission.
pub struct Submission<'a> {
    pub name: String,
    /// The batch script; it gets `tasks_file` as its argument.
    pub script: &'a Path,
    /// One line per task: its staging folder.
    pub tasks_file: &'a Path,
    pub tasks: usize,
    pub throttle: Option<u32>,
    pub resources: &'a Resources,
    /// Where Slurm writes each task's own log (`%A_%a`); the job's stdout/stderr go to its
    /// staging folder.
    pub log_dir: &'a Path,
    pub workdir: &'a Path,
    pub env: Vec<(String, String)>,
}

/// `sbatch --parsable --array=...`: the array job id.
pub fn submit(s: &Submission) -> Result<u64, SlurmError> {
    let mut args: Vec<String> = vec![
        "--parsable".into(),
        format!("--job-name={}", s.name),
        format!(
            "--array=0-{}{}",
            s.tasks.saturating_sub(1),
            s.throttle.map(|t| format!("%{t}")).unwrap_or_default()
        ),
        format!("--output={}", s.log_dir.join("slurm-%A_%a.log").display()),
        format!("--chdir={}", s.workdir.display()),
        format!("--cpus-per-task={}", s.resources.cpus),
        // Slurm exports the submitter's environment by default; ALL keeps that explicit when a
        // site changes the default, plus what the job script needs.
        std::iter::once("--export=ALL".to_string())
            .chain(s.env.iter().map(|(k, v)| format!("{k}={v}")))
            .collect::<Vec<_>>()
            .join(","),
    ];
    if let Some(p) = &s.resources.partition {
        args.push(format!("--partition={p}"));
    }
    if let Some(t) = s.resources.time_limit_min {
        args.push(format!("--time={t}"));
    }
    if let Some(m) = s.resources.memory_mb {
        args.push(format!("--mem={m}M"));
    }
    if s.resources.gpus > 0 {
        args.push(format!("--gres=gpu:{}", s.resources.gpus));
    }
    args.push(s.script.display().to_string());
    args.push(s.tasks_file.display().to_string());
    let (command, text) = run("sbatch", &args)?;
    // `--parsable` prints `id` or `id;cluster`.
    text.split(';')
        .next()
        .and_then(|id| id.parse().ok())
        .ok_or(SlurmError::BadJobId {
            command,
            output: text,
        })
}

/// `scancel` of whole arrays; tasks that already ended are not touched.
pub fn cancel(arrays: &[u64]) -> Result<(), SlurmError> {
    if arrays.is_empty() {
        return Ok(());
    }
    let ids: Vec<String> = arrays.iter().map(|a| a.to_string()).collect();
    run("scancel", &ids).map(|_| ())
}

/// Runs a Slurm command; its command line (for messages) and trimmed stdout, or why it failed.
fn run(program: &str, args: &[String]) -> Result<(String, String), SlurmError> {
    let command = format!("{program} {}", args.join(" "));
    let out = Command::new(program)
        .args(args)
        .output()
        .map_err(|source| SlurmError::Spawn {
            command: command.clone(),
            source,
        })?;
    if !out.status.success() {
        return Err(SlurmError::Failed {
            command,
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    Ok((command, String::from_utf8_lossy(&out.stdout).trim().to_string()))
}

/// The batch script every task runs: its line of the tasks file names its staging folder; the
/// job's streams go there, and its exit code last (written by rename, so a present file is a
/// whole one), which tells a runner that was restarted how the job ended even after Slurm has
/// forgotten it.
pub const TASK_SCRIPT: &str = r#"#!/usr/bin/env bash
# Written by the dyad runner: one task of a job array runs `dyad job SPEC`.
set -u
dir="$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" "$1")"
[[ -n "$dir" ]] || { echo "dyad: no task $SLURM_ARRAY_TASK_ID in $1" >&2; exit 2; }
threads="${SLURM_CPUS_PER_TASK:-1}"
export OMP_NUM_THREADS="$threads" MKL_NUM_THREADS="$threads" RAYON_NUM_THREADS="$threads"
"$DYAD_EXE" job "$dir/job.json" >"$dir/stdout" 2>"$dir/stderr"
code=$?
echo "$code" >"$dir/exit_code.tmp" && mv "$dir/exit_code.tmp" "$dir/exit_code"
exit "$code"
"#;

/// Where the runner keeps its submissions: the batch script, task lists and Slurm's logs.
pub fn submissions_dir(artifacts: &Path) -> PathBuf {
    artifacts.join("slurm")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn show_job_lines_give_every_task_its_state() {
        // As printed by Slurm 22.05 for `--array=0-3%2` with task 1 exiting 3.
        let text = "JobId=1 ArrayJobId=1 ArrayTaskId=3 JobName=t.sh JobState=RUNNING Reason=None ExitCode=0:0\n\
                    JobId=4 ArrayJobId=1 ArrayTaskId=2 JobName=t.sh JobState=TIMEOUT Reason=TimeLimit ExitCode=0:15\n\
                    JobId=3 ArrayJobId=1 ArrayTaskId=1 JobName=t.sh JobState=FAILED Reason=NonZeroExitCode ExitCode=3:0\n\
                    JobId=2 ArrayJobId=1 ArrayTaskId=0 JobName=t.sh JobState=COMPLETED Reason=None ExitCode=0:0\n";
        let s = parse_show_job(text);
        assert_eq!(s[&3], TaskState::Live("RUNNING".into()));
        assert_eq!(
            s[&1],
            TaskState::Ended {
                state: "FAILED".into(),
                code: 3,
                signal: 0
            }
        );
        assert!(matches!(&s[&2], TaskState::Ended { state, signal: 15, .. } if state == "TIMEOUT"));
        assert!(matches!(&s[&0], TaskState::Ended { state, code: 0, .. } if state == "COMPLETED"));
        let pending =
            parse_show_job("JobId=9 ArrayJobId=9 ArrayTaskId=2-4,7%2 JobState=PENDING ExitCode=0:0");
        assert_eq!(pending.keys().copied().collect::<Vec<_>>(), vec![2, 3, 4, 7]);
        assert!(parse_show_job("slurm_load_jobs error: Invalid job id specified").is_empty());
    }

    #[test]
    fn busy_nodes_take_jobs_and_down_ones_do_not() {
        for up in ["idle", "mixed", "allocated", "alloc", "completing", "idle~"] {
            assert!(node_takes_jobs(up), "{up}");
        }
        for down in ["down", "drained", "draining", "idle*", "allocated*", "fail", ""] {
            assert!(!node_takes_jobs(down), "{down}");
        }
    }

    #[test]
    fn task_refs_round_trip() {
        let t = TaskRef { array: 42, task: 7 };
        assert_eq!(t.to_string().parse::<TaskRef>(), Ok(t));
        assert!("42".parse::<TaskRef>().is_err() && "a_1".parse::<TaskRef>().is_err());
    }
}
