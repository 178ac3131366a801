//! Real-time scheduling for the threads on the sample path (input reader, engine): SCHED_FIFO
//! at a chosen priority, and the process's memory locked so that no page fault lands inside a
//! 3 ms period. Off by default; on the robot PC it needs root or the capabilities named in the
//! errors. Replays use the same settings, so a benchmark measures what the robot runs.
//!
//! The policy is given per thread, by each sample-path thread to itself, after the DDS
//! participant and the spinner have started their threads (a thread inherits its creator's
//! policy), and with SCHED_RESET_ON_FORK, so that no thread created later by a real-time
//! thread (libtorch's pools, anything spawned on the way) inherits it either. Every request
//! is recorded ([`thread_records`]) with the threads that existed at that moment.

use crate::error::NodeError;
use std::sync::Mutex;

/// What the node applies at start-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Realtime {
    /// SCHED_FIFO priority 1..=99 for the sample-path threads; `None` leaves them as they are.
    pub priority: Option<u8>,
    pub lock_memory: bool,
}

/// One thread's request for SCHED_FIFO.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ThreadRecord {
    /// "input", "engine", "replay", or "thread" for [`Realtime::apply_thread`].
    pub role: &'static str,
    /// Kernel thread id (as in /proc/self/task).
    pub tid: i32,
    /// The thread's name (`comm`).
    pub name: String,
    /// Requested policy (SCHED_FIFO) and priority.
    pub policy: i32,
    pub priority: u8,
    /// Granted, or the error from sched_setscheduler.
    pub granted: Result<(), String>,
    /// The process's threads (tid, name) when the request was made.
    pub threads_before: Vec<(i32, String)>,
}

static RECORDS: Mutex<Vec<ThreadRecord>> = Mutex::new(Vec::new());

/// Every SCHED_FIFO request of this process, oldest first.
pub fn thread_records() -> Vec<ThreadRecord> {
    RECORDS.lock().unwrap_or_else(|e| e.into_inner()).clone()
}

/// Forgets the records (a new node run in the same process).
pub fn clear_thread_records() {
    RECORDS.lock().unwrap_or_else(|e| e.into_inner()).clear();
}

/// The calling thread's kernel id.
pub fn gettid() -> i32 {
    // SAFETY: gettid takes no arguments and cannot fail.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

/// The process's threads: (tid, name).
pub fn threads() -> Vec<(i32, String)> {
    let mut out: Vec<(i32, String)> = std::fs::read_dir("/proc/self/task")
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .map(|tid: i32| (tid, thread_name(tid).unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// A thread's name from /proc/self/task/TID/comm.
pub fn thread_name(tid: i32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/self/task/{tid}/comm"))
        .ok()
        .map(|s| s.trim_end().to_string())
}

/// A thread's scheduling policy as the kernel reports it (SCHED_RESET_ON_FORK masked off), or
/// `None` when the thread is gone.
pub fn thread_policy(tid: i32) -> Option<i32> {
    // SAFETY: sched_getscheduler only reads the thread's policy.
    let p = unsafe { libc::sched_getscheduler(tid) };
    (p >= 0).then_some(p & !libc::SCHED_RESET_ON_FORK)
}

impl Realtime {
    /// Locks memory (once per process); call before the threads start.
    pub fn apply_process(&self) -> Result<(), NodeError> {
        if !self.lock_memory {
            return Ok(());
        }
        // SAFETY: mlockall takes flags only and touches no Rust-visible memory.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            let e = std::io::Error::last_os_error();
            return Err(NodeError::param(
                "lock_memory",
                true,
                format!(
                    "mlockall failed ({e}); run as root, grant the binary CAP_IPC_LOCK \
                     (setcap cap_ipc_lock+ep bin/dyad-node) or raise `ulimit -l`, or set lock_memory = false"
                ),
            ));
        }
        Ok(())
    }

    /// Puts the calling thread under SCHED_FIFO at `priority` (threads it creates later start
    /// under normal scheduling).
    pub fn apply_thread(&self) -> Result<(), NodeError> {
        self.apply_thread_as("thread")
    }

    /// [`Realtime::apply_thread`], recorded under `role`.
    pub fn apply_thread_as(&self, role: &'static str) -> Result<(), NodeError> {
        let Some(priority) = self.priority else {
            return Ok(());
        };
        let threads_before = threads();
        let param = libc::sched_param {
            sched_priority: priority as i32,
        };
        // SAFETY: pid 0 is the calling thread; param outlives the call.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param) };
        let granted = if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        };
        let tid = gettid();
        RECORDS
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(ThreadRecord {
                role,
                tid,
                name: thread_name(tid).unwrap_or_default(),
                policy: libc::SCHED_FIFO,
                priority,
                granted: granted.as_ref().map(|_| ()).map_err(|e| e.to_string()),
                threads_before,
            });
        granted.map_err(|e| {
            NodeError::param(
                "realtime_priority",
                priority,
                format!(
                    "SCHED_FIFO refused ({e}); run as root, grant the binary CAP_SYS_NICE \
                     (setcap cap_sys_nice+ep bin/dyad-node) or an rtprio limit in limits.conf, or set realtime_priority = 0"
                ),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calling thread's scheduling policy and priority.
    fn current_policy() -> (i32, i32) {
        let mut policy = 0;
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: both out-pointers are valid for the call.
        unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
        (policy & !libc::SCHED_RESET_ON_FORK, param.sched_priority)
    }

    #[test]
    fn fifo_applies_to_the_calling_thread_only_or_names_the_fix() {
        let rt = Realtime {
            priority: Some(5),
            lock_memory: false,
        };
        let got = std::thread::spawn(move || rt.apply_thread().map(|()| current_policy()))
            .join()
            .unwrap();
        match got {
            Ok(p) => assert_eq!(p, (libc::SCHED_FIFO, 5)),
            Err(e) => {
                let e = e.to_string();
                assert!(
                    e.contains("realtime_priority") && e.contains("CAP_SYS_NICE"),
                    "{e}"
                );
            }
        }
        // This thread was left alone.
        assert_eq!(current_policy().0, libc::SCHED_OTHER);
        let record = thread_records().into_iter().find(|r| r.priority == 5).unwrap();
        assert_eq!((record.role, record.policy), ("thread", libc::SCHED_FIFO));
        assert!(Realtime::default().apply_thread().is_ok());
        assert!(Realtime::default().apply_process().is_ok());
    }

    #[test]
    fn threads_started_by_a_realtime_thread_do_not_inherit_it() {
        let rt = Realtime {
            priority: Some(3),
            lock_memory: false,
        };
        let got = std::thread::spawn(move || {
            let me = rt.apply_thread_as("test");
            let child = std::thread::spawn(|| (gettid(), current_policy()))
                .join()
                .unwrap();
            (me.map(|()| current_policy()), child)
        })
        .join()
        .unwrap();
        match got {
            (Ok(me), (tid, child)) => {
                assert_eq!(me, (libc::SCHED_FIFO, 3));
                assert_eq!(child.0, libc::SCHED_OTHER, "SCHED_RESET_ON_FORK: thread {tid}");
            }
            (Err(e), _) => {
                // Not grantable here (no root, no CAP_SYS_NICE, no rtprio limit): the record
                // still names what was asked, of which thread.
                eprintln!("SCHED_FIFO not granted here ({e}); checked the request record only");
                let r = thread_records().into_iter().find(|r| r.role == "test").unwrap();
                assert!(r.granted.is_err() && r.priority == 3 && r.policy == libc::SCHED_FIFO);
            }
        }
    }
}
