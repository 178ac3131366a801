//! glibc's allocator as libtorch needs it. libtorch allocates and frees megabyte tensors at
//! every training step; by default glibc maps each one afresh (over its mmap threshold) and
//! hands freed memory straight back to the kernel (over its trim threshold), so every step pays
//! page faults: on the CPUs measured (BENCHMARKS.md, "Session 22"), a libtorch training loop ran
//! at about half its speed. Keeping freed memory in the process is what `dyad job` does for
//! every stage, and what the benchmarks do for every side that uses libtorch or PyTorch.

/// The mmap and trim thresholds set by [`keep_freed_memory`], in bytes: 1 GiB, far above any
/// tensor of the pipeline's, so none is mapped on its own and nothing is trimmed.
pub const THRESHOLD_BYTES: i32 = 1 << 30;

/// Sets glibc's mmap and trim thresholds to [`THRESHOLD_BYTES`] for this process; the same as
/// starting it with `MALLOC_MMAP_THRESHOLD_` and `MALLOC_TRIM_THRESHOLD_` set to that value.
/// Call it first thing in `main`, before any other thread exists. Returns whether glibc took
/// both settings (it refuses a threshold it cannot honour; other C libraries are untouched).
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only tunes the allocator's parameters.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, THRESHOLD_BYTES) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, THRESHOLD_BYTES) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    false
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_both_thresholds() {
        assert!(super::keep_freed_memory());
    }
}
