//! One job process: started in a process group of its own that dies with the runner (parent-
//! death signal), holding the job's lock, with an optional address-space limit; its stdout read
//! line by line (metrics and progress arrive while it runs), its stderr kept as a bounded tail,
//! and its end described in words a user can act on (panic, signal, out of memory). Whatever
//! the job left behind in its group is killed before the job is reaped.

use crate::spec::{Metric, Progress};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::os::fd::RawFd;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{ChildStdin, Command, ExitStatus, Stdio};

/// Lines of a failed job's stderr kept for the store and the summary.
pub const STDERR_TAIL_LINES: usize = 20;

pub enum Line {
    Metric(Metric),
    Progress(Progress),
}

pub struct Ended {
    pub status: std::io::Result<ExitStatus>,
    pub metrics: Vec<Metric>,
    pub stderr_tail: String,
}

/// The thread pools' sizes a job inherits: the runner sets those the environment leaves unset.
const THREAD_VARS: [&str; 3] = ["OMP_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"];

/// The runner sizes its jobs' threads: the user set none of [`THREAD_VARS`] (a user or a test
/// that did keeps every job on that count, grants included).
pub fn runner_sizes_threads() -> bool {
    THREAD_VARS.iter().all(|v| std::env::var_os(v).is_none())
}

/// How a job process is started, besides its spec.
pub struct Limits {
    pub memory_limit_mb: Option<u64>,
    pub threads: usize,
    /// The runner will grant the job other thread counts as it runs, a line each on its stdin
    /// ([`dyad_stage::GRANTS_ON_STDIN`]); otherwise its stdin is empty.
    pub grants: bool,
    /// An open file the job inherits (its lock): held until the job and all it started are
    /// gone, whatever happens to the runner.
    pub inherit_fd: Option<RawFd>,
}

/// Starts `exe job SPEC` and returns its pid (= its process group, to stop it when the run is
/// cancelled), its stdin where [`Limits::grants`] asks for one, and a handle that blocks until
/// it ends; `on_line` sees each metric and progress line as it is printed. The job is killed
/// when the thread that called this dies, so call it from a thread that outlives the job (the
/// run loop's).
pub fn spawn(
    exe: &Path,
    spec: &Path,
    limits: &Limits,
    on_line: impl Fn(Line) + Send + 'static,
) -> std::io::Result<(u32, Option<ChildStdin>, impl FnOnce() -> Ended + Send)> {
    let threads = limits.threads;
    let mut cmd = Command::new(exe);
    // Jobs run side by side: each gets its share of the cores, or OpenMP/MKL pools of every
    // job spin on all of them (two LSTM folds ran 7x slower than one).
    for var in THREAD_VARS {
        if std::env::var_os(var).is_none() {
            cmd.env(var, threads.max(1).to_string());
        }
    }
    let stdin = if limits.grants {
        cmd.env(dyad_stage::GRANTS_ON_STDIN, "1");
        Stdio::piped()
    } else {
        Stdio::null()
    };
    cmd.arg("job")
        .arg(spec)
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        // Its own group: a cancel or a failure kills all it started, not only itself.
        .process_group(0);
    die_with_runner(&mut cmd, limits.inherit_fd);
    if let Some(mb) = limits.memory_limit_mb {
        limit_address_space(&mut cmd, mb * 1024 * 1024);
    }
    let mut child = cmd.spawn()?;
    let pid = child.id();
    let stdout = child.stdout.take().expect("stdout is piped");
    let stderr = child.stderr.take().expect("stderr is piped");
    let grants = child.stdin.take();
    let err_thread = std::thread::spawn(move || {
        let mut tail = VecDeque::with_capacity(STDERR_TAIL_LINES + 1);
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            tail.push_back(line);
            if tail.len() > STDERR_TAIL_LINES {
                tail.pop_front();
            }
        }
        Vec::from(tail).join("\n")
    });
    Ok((pid, grants, move || {
        let mut metrics = Vec::new();
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if let Some(m) = Metric::parse(&line) {
                on_line(Line::Metric(m.clone()));
                metrics.push(m);
            } else if let Some(p) = Progress::parse(&line) {
                on_line(Line::Progress(p));
            }
        }
        // The job closed its stdout: wait for it to exit without reaping it, so its pid (the
        // group's id) cannot be reused, then kill what it left in its group, then reap it.
        wait_unreaped(pid);
        kill(pid);
        let status = child.wait();
        let stderr_tail = err_thread.join().unwrap_or_default();
        Ended {
            status,
            metrics,
            stderr_tail,
        }
    }))
}

/// SIGKILL to a job's process group (the run was cancelled, or the job is over). Its staging
/// folder is removed as for any failed job, so nothing half-written remains.
pub fn kill(pid: u32) {
    // SAFETY: killpg(2) on the group of a child we spawned and have not reaped yet, so the
    // group id is still ours.
    unsafe {
        libc::killpg(pid as libc::pid_t, libc::SIGKILL);
    }
}

/// Blocks until the child `pid` has exited, leaving it a zombie for `Child::wait` to reap.
fn wait_unreaped(pid: u32) {
    loop {
        // SAFETY: waitid with WNOWAIT on our own child only reads its state.
        let r = unsafe {
            let mut info: libc::siginfo_t = std::mem::zeroed();
            libc::waitid(
                libc::P_PID,
                pid as libc::id_t,
                &mut info,
                libc::WEXITED | libc::WNOWAIT,
            )
        };
        if r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            return;
        }
    }
}

/// SIGKILL to the job when the runner's thread dies (even by `kill -9`), and `fd` kept open
/// across exec. A runner that died between fork and prctl sends no signal: the job sees its
/// new parent and exits at once.
fn die_with_runner(cmd: &mut Command, fd: Option<RawFd>) {
    // SAFETY: getpid before the fork; in the child only prctl, getppid and fcntl, which are
    // async-signal-safe and touch no memory of the parent.
    let runner = unsafe { libc::getpid() };
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != runner {
                return Err(std::io::Error::other("the runner died as the job started"));
            }
            if let Some(fd) = fd {
                let flags = libc::fcntl(fd, libc::F_GETFD);
                if flags < 0 || libc::fcntl(fd, libc::F_SETFD, flags & !libc::FD_CLOEXEC) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
}

/// RLIMIT_AS in the child only: an allocation beyond it fails inside the job (Rust aborts with
/// "memory allocation ... failed"), which the runner reports as out of memory.
fn limit_address_space(cmd: &mut Command, bytes: u64) {
    // SAFETY: setrlimit is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: bytes as libc::rlim_t,
                rlim_max: bytes as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// How a job ended, for the store and the summary.
pub fn describe_exit(status: &ExitStatus, stderr_tail: &str) -> String {
    use std::os::unix::process::ExitStatusExt;
    let oom = [
        "memory allocation of",
        "out of memory",
        "memory exhausted",
        "MemoryError",
        "bad_alloc",
    ]
    .iter()
    .any(|s| stderr_tail.contains(s));
    match (status.code(), status.signal()) {
        (_, _) if oom => match status.code() {
            Some(c) => format!("out of memory (exit code {c})"),
            None => format!("out of memory (signal {})", status.signal().unwrap_or(0)),
        },
        (Some(101), _) => "panicked (exit code 101)".into(),
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(9)) => "killed by SIGKILL (by a user, or by the kernel's OOM killer)".into(),
        (None, Some(s)) => format!("killed by signal {s} ({})", signal_name(s)),
        (None, None) => "ended without exit code or signal".into(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGABRT => "SIGABRT: aborted",
        libc::SIGSEGV => "SIGSEGV: invalid memory access",
        libc::SIGBUS => "SIGBUS",
        libc::SIGTERM => "SIGTERM: terminated",
        libc::SIGINT => "SIGINT: interrupted",
        libc::SIGFPE => "SIGFPE",
        libc::SIGILL => "SIGILL",
        _ => "see `kill -l`",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    #[test]
    fn exits_are_described_by_kind() {
        assert_eq!(
            describe_exit(&ExitStatus::from_raw(101 << 8), ""),
            "panicked (exit code 101)"
        );
        assert!(describe_exit(&ExitStatus::from_raw(9), "").contains("SIGKILL"));
        assert!(describe_exit(&ExitStatus::from_raw(6), "").contains("SIGABRT"));
        assert!(
            describe_exit(&ExitStatus::from_raw(6), "memory allocation of 8 bytes failed")
                .starts_with("out of memory")
        );
        assert_eq!(
            describe_exit(&ExitStatus::from_raw(2 << 8), "no such file"),
            "exit code 2"
        );
    }
}
