//! `dyad replay`: a recorded session through the robot node's logic at real time, with a
//! latency histogram and the live predictions' rMSE against the recorded therapist (the same
//! command as `dyad-node replay` on the robot PC).

pub use dyad_node::replay_cli::ReplayArgs as Args;

pub fn run(args: Args) -> anyhow::Result<()> {
    let report = dyad_node::replay_cli::replay(&args, &|line| eprintln!("{line}"))?;
    print!("{report}");
    Ok(())
}
