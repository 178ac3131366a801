//! One attempt of a key at a time, across every runner on this machine: an attempt holds an
//! exclusive `flock` on `locks/<key>`, which its job process inherits. The lock outlives a
//! runner killed with -9 until the job is gone too, so a resumed runner waits for an earlier
//! attempt to die before it reuses that key's scratch folder (ARCHITECTURE 4.4).

use crate::exec::RunError;
use crate::plan::ContentHash;
use std::fs::File;
use std::os::fd::{AsRawFd, RawFd};
use std::path::Path;

/// A held lock; dropping it releases this process's hold (a job that inherited it keeps it).
#[derive(Debug)]
pub(crate) struct JobLock {
    file: File,
}

impl JobLock {
    /// The key's lock, or `None` while another attempt (of any runner) holds it. The lock files
    /// stay: removing one while another process waits on it would let two hold "the" lock.
    pub fn try_take(artifacts: &Path, key: &ContentHash) -> Result<Option<JobLock>, RunError> {
        let dir = artifacts.join("locks");
        std::fs::create_dir_all(&dir).map_err(RunError::store(&dir))?;
        let path = dir.join(&key.0);
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(RunError::store(&path))?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            return Ok(Some(JobLock { file }));
        }
        match std::io::Error::last_os_error() {
            e if e.raw_os_error() == Some(libc::EWOULDBLOCK) => Ok(None),
            e => Err(RunError::Store { path, source: e }),
        }
    }

    /// The descriptor a job process inherits.
    pub fn fd(&self) -> RawFd {
        self.file.as_raw_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_is_held_by_one_attempt_until_it_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (ContentHash::of(b"a"), ContentHash::of(b"b"));
        let held = JobLock::try_take(dir.path(), &a).unwrap().expect("free at first");
        assert!(
            JobLock::try_take(dir.path(), &a).unwrap().is_none(),
            "held, even within one process"
        );
        assert!(
            JobLock::try_take(dir.path(), &b).unwrap().is_some(),
            "other keys are free"
        );
        drop(held);
        assert!(JobLock::try_take(dir.path(), &a).unwrap().is_some());
    }
}
