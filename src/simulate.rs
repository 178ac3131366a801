use anyhow::Context;
use dyad_sim::{OutputFormat, SimParams};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Folder to write into (must be new or empty, see --overwrite).
    #[arg(long)]
    out: PathBuf,
    /// Number of therapist–patient dyads.
    #[arg(long, default_value_t = 8, allow_negative_numbers = true)]
    dyads: i64,
    /// Sessions per dyad.
    #[arg(long, default_value_t = 3, allow_negative_numbers = true)]
    sessions: i64,
    /// Minutes of log per session.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    minutes: f64,
    /// Seed of every random draw; the same arguments give byte-identical files.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// csv (one CORC CSV per exoskeleton per session), mcap (one ROS 2 MCAP per session) or both.
    #[arg(long, default_value = "csv")]
    format: OutputFormat,
    /// shared (one therapist for every dyad, as in the paper: the same reaction delays, motor
    /// noise and joint impedance) or per-dyad (each dyad its own therapist).
    #[arg(long, default_value = "shared")]
    therapist: dyad_sim::TherapistMode,
    /// Replace the files of an earlier `dyad simulate` in --out (anything else there is refused).
    #[arg(long)]
    overwrite: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let params = SimParams {
        dyads: args.dyads,
        sessions: args.sessions,
        minutes: args.minutes,
        seed: args.seed,
        format: args.format,
        therapist: args.therapist,
    }
    .validate()?;
    let started = Instant::now();
    let quiet = args.quiet;
    let progress = move |p: dyad_sim::Progress| {
        if !quiet {
            eprint!(
                "\rsimulate: {}/{} sessions (last: dyad {} session {})   ",
                p.done, p.total, p.dyad, p.session
            );
            let _ = std::io::stderr().flush();
        }
    };
    let summary = dyad_sim::simulate(&params, &args.out, args.overwrite, &progress)
        .with_context(|| format!("simulating into {}", args.out.display()))?;
    if quiet {
        return Ok(());
    }
    eprintln!();
    let secs = started.elapsed().as_secs_f64();
    let f = &summary.noise_floor;
    let deg = |r: f64| r.to_degrees();
    println!(
        "simulated {} dyads x {} sessions x {} min (seed {}) in {:.1} s",
        params.dyads, params.sessions, params.minutes, params.seed, secs
    );
    println!("  output      {}", summary.out_dir.display());
    println!(
        "  files       {} ({:.1} MB)",
        summary.files.len(),
        summary.bytes as f64 / 1e6
    );
    println!(
        "  rows        patient {}  therapist {}",
        summary.patient_rows, summary.therapist_rows
    );
    println!(
        "  heel strikes (patient) {}  abnormal strides {}",
        summary.heel_strikes, summary.abnormal_strides
    );
    println!(
        "  noise floor therapist position J1..J4 {:.2} {:.2} {:.2} {:.2} deg, velocity {:.1} {:.1} {:.1} {:.1} deg/s",
        deg(f.position_rad[0]),
        deg(f.position_rad[1]),
        deg(f.position_rad[2]),
        deg(f.position_rad[3]),
        deg(f.velocity_rad_s[0]),
        deg(f.velocity_rad_s[1]),
        deg(f.velocity_rad_s[2]),
        deg(f.velocity_rad_s[3])
    );
    println!(
        "  ground truth {}",
        summary.out_dir.join(dyad_sim::TRUTH_FILE).display()
    );
    Ok(())
}
