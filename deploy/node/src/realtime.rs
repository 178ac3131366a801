//! Real-time scheduling for the threads on the sample path (input reader, engine): SCHED_FIFO
//! at a chosen priority, and the process's memory locked so that no page fault lands inside a
//! 3 ms period. Off by default; on the robot PC it needs root or the capabilities named in the
//! errors. Replays use the same settings, so a benchmark measures what the robot runs.

use crate::error::NodeError;

/// What the node applies at start-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Realtime {
    /// SCHED_FIFO priority 1..=99 for the sample-path threads; `None` leaves them as they are.
    pub priority: Option<u8>,
    pub lock_memory: bool,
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

    /// Puts the calling thread under SCHED_FIFO at `priority`.
    pub fn apply_thread(&self) -> Result<(), NodeError> {
        let Some(priority) = self.priority else {
            return Ok(());
        };
        let param = libc::sched_param {
            sched_priority: priority as i32,
        };
        // SAFETY: pthread_self is always valid for the calling thread; param outlives the call.
        let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc != 0 {
            let e = std::io::Error::from_raw_os_error(rc);
            return Err(NodeError::param(
                "realtime_priority",
                priority,
                format!(
                    "SCHED_FIFO refused ({e}); run as root, grant the binary CAP_SYS_NICE \
                     (setcap cap_sys_nice+ep bin/dyad-node) or an rtprio limit in limits.conf, or set realtime_priority = 0"
                ),
            ));
        }
        Ok(())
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
        (policy, param.sched_priority)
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
        assert!(Realtime::default().apply_thread().is_ok());
        assert!(Realtime::default().apply_process().is_ok());
    }
}
