//! `dyad-node`: the Synthetic Therapist on the robot. Checks the bundle's golden vectors,
//! then runs the ROS 2 node until SIGINT/SIGTERM.

use anyhow::Context;
use clap::Parser;
use dyad_node::cli::{ModelArgs, ParamArgs};
use dyad_node::Bundle;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser)]
#[command(
    name = "dyad-node",
    version,
    about = "Runs a Synthetic Therapist bundle as a ROS 2 node at the patient's sample rate",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Stream a recorded session through the node's logic at real time (latency on this
    /// computer, rMSE against the recorded therapist, an MCAP of everything published).
    Replay(Box<dyad_node::replay_cli::ReplayArgs>),
    /// Publish a recorded session over DDS with /clock, as `ros2 bag play --clock` does, for a
    /// node run with --use-sim-time (or `-p use_sim_time:=true`) at any --speed.
    Play(dyad_node::play::PlayArgs),
    /// Calibrate the bundle to a new patient from a recording with the therapist: a
    /// correction fitted on its first seconds, added as calibration/<patient>.json.
    Calibrate(Box<dyad_node::calibrate_cli::CalibrateArgs>),
}

#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    params: ParamArgs,
    /// Check the bundle and parameters, print what would run, and exit.
    #[arg(long)]
    check: bool,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

fn run(cli: RunArgs) -> anyhow::Result<()> {
    let source = cli.model.source()?;
    let mut bundle = Bundle::open(&source)?;
    let params = cli.params.params()?;
    let valid = params.validate(&bundle.layout)?;
    let calibrations = bundle.check_calibrations()?;
    if !calibrations.is_empty() {
        let ids: Vec<&str> = calibrations.iter().map(|p| p.id.as_str()).collect();
        eprintln!(
            "dyad-node: {} patient calibrations ({}) reproduce their golden vectors",
            ids.len(),
            ids.join(", ")
        );
    }
    bundle.select_patient(&valid.params.patient)?;
    if let Some(p) = &bundle.patient {
        eprintln!(
            "dyad-node: patient {}: {} ({}) {}; its golden vectors reproduce to {:.1e}",
            p.id,
            p.path.display(),
            p.correction.method.name(),
            if p.heads.is_some() {
                "refits the model's heads, which the native kernel runs"
            } else {
                "corrects every output"
            },
            p.max_abs_diff
        );
    }
    let l = &bundle.layout;
    eprintln!(
        "dyad-node: {} (sha256 {}) reproduces {} to {:.1e}; joints {:?}; horizon {} of 0..={} samples at {} Hz",
        bundle.model_path.display(),
        &bundle.sha256[..12],
        bundle.golden_path.display(),
        bundle.golden_max_abs_diff,
        l.joints,
        valid.params.future_distance,
        l.max_future_distance,
        l.rate_hz
    );
    if !bundle.rows.is_empty() {
        eprintln!(
            "dyad-node: {} row modules (output rows {}..={}) reproduce their rows; horizon {} runs row {}",
            bundle.rows.len(),
            bundle.rows.keys().next().unwrap_or(&0),
            bundle.rows.keys().last().unwrap_or(&0),
            valid.params.future_distance,
            l.row(valid.params.future_distance)
        );
    }
    match (&bundle.native, bundle.resolve_kernel(valid.params.kernel)?) {
        (Some(n), dyad_node::Kernel::Native) => eprintln!(
            "dyad-node: the native kernel ({}) on {} reproduces {} to {:.1e} and runs the predictions",
            n.kernel.isa().name(),
            n.source.display(),
            bundle.golden_path.display(),
            n.max_abs_diff
        ),
        _ => eprintln!(
            "dyad-node: TorchScript runs the predictions (kernel = {})",
            valid.params.kernel.name()
        ),
    }
    let p = &valid.params;
    eprintln!(
        "dyad-node: {} -> {}{} (status {}, {} at {} Hz{}), stale after {} ms{}, domain {}",
        p.input_topic,
        p.output_topic,
        if p.publish_trajectory {
            format!(" and {} (trajectory)", p.trajectory_topic)
        } else {
            String::new()
        },
        p.status_topic,
        p.diagnostics_topic,
        p.diagnostics_rate_hz,
        if valid.torque.is_some() {
            format!(", torque {}", p.torque_topic)
        } else {
            String::new()
        },
        p.stale_timeout_ms,
        if p.use_sim_time { " of /clock time" } else { "" },
        p.domain_id
    );
    let rt = valid.realtime;
    if rt.priority.is_some() || rt.lock_memory {
        eprintln!(
            "dyad-node: real time: {}{}",
            rt.priority.map_or("normal scheduling".to_string(), |p| format!(
                "SCHED_FIFO priority {p} for the input and engine threads"
            )),
            if rt.lock_memory { ", memory locked" } else { "" }
        );
    }
    if cli.check {
        println!("ok");
        return Ok(());
    }
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let report = dyad_node::node::run(bundle, &valid, &STOP).context("running the node")?;
    let c = report.counters;
    eprintln!(
        "dyad-node: stopped after {} samples: {} predictions, {} held, {} malformed, {} non-finite in / {} out, \
         {} model errors, {} bad stamps, {} refused for their rate, {} resampled, {} stale events, {} faults, \
         {} skipped and {} dropped behind newer samples, {} publish errors; latency p50 {:.0} us, p99 {:.0} us, \
         max {:.0} us, {} missed deadlines",
        c.samples,
        c.predictions,
        c.held,
        c.malformed,
        c.nonfinite_input,
        c.nonfinite_output,
        c.model_errors,
        c.stamp_errors,
        c.rate_refused,
        c.resampled,
        c.stale_events,
        c.fault_events,
        c.skipped,
        report.dropped,
        report.publish_errors,
        report.latency.p50_us,
        report.latency.p99_us,
        report.latency.max_us,
        report.missed_deadlines
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Replay(args)) => dyad_node::replay_cli::replay(&args, &|line| eprintln!("{line}"))
            .map(|report| print!("{report}"))
            .map_err(anyhow::Error::from),
        Some(Command::Play(args)) => dyad_node::play::play(&args, &|line| eprintln!("{line}"))
            .map(|r| {
                println!(
                    "published {} samples and /clock ticks ({:.1} s of recording) in {:.1} s",
                    r.samples, r.recording_s, r.wall_s
                )
            })
            .map_err(anyhow::Error::from),
        Some(Command::Calibrate(args)) => dyad_node::calibrate_cli::calibrate(&args)
            .map(|report| print!("{report}"))
            .map_err(anyhow::Error::from),
        None => run(cli.run),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dyad-node: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
