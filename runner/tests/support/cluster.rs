//! The gate of the tests that need a Slurm cluster, shared by `runner/tests/slurm.rs` and the
//! workspace's `tests/slurm.rs` (included by path: test crates cannot depend on each other).

/// A cluster answers `sinfo` with a node that takes jobs; without one the test is skipped,
/// unless CI asked for it (`DYAD_REQUIRE_SLURM=1`).
pub fn cluster_is_up() -> bool {
    let up = dyad_runner::slurm_cluster_is_up();
    if !up {
        assert!(
            std::env::var("DYAD_REQUIRE_SLURM").as_deref() != Ok("1"),
            "DYAD_REQUIRE_SLURM=1 but no Slurm node is up: run scripts/slurm-cluster start"
        );
        eprintln!("skipped: no Slurm cluster (scripts/slurm-cluster start gives a local one)");
    }
    up
}
