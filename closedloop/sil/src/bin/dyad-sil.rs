//! `dyad-sil`: a simulated patient walks with the real `dyad-node` over DDS, in real time.
//! Starts the node with the flags after `--` (or uses one already running, `--external`),
//! walks the patient's new session, records what went out and came back to MCAP, then runs
//! the same trial in process and prints how the two agree.

use anyhow::Context;
use clap::Parser;
use dyad_sil::{compare, node_engine, walk, Link, NodeArgs, SilReport, SilTrial};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "dyad-sil",
    version,
    about = "Software in the loop: a simulated patient walks with the real dyad-node over DDS in real time",
    after_help = "Example:\n  dyad-sil --experiment experiments/quick.toml --patient PT2 --seconds 60 --out sil/ -- \\\n      --bundle .dyad/robot/bundle --interface 127.0.0.1 --domain-id 42"
)]
struct Cli {
    /// Experiment file whose `[dataset.simulate]` the patient comes from.
    #[arg(long)]
    experiment: PathBuf,
    /// The simulated patient: PTk, the k-th dyad of the experiment. It walks session
    /// `sessions + 1`, which no model trained on.
    #[arg(long)]
    patient: String,
    /// Seconds of that session to walk, in real time.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Folder for sil.json, sil.mcap and node.log (created; those files replaced).
    #[arg(long)]
    out: PathBuf,
    /// The node binary to start (default: dyad-node beside this one).
    #[arg(long, conflicts_with = "external")]
    node: Option<PathBuf>,
    /// Start no node: one is already running with the flags after `--`.
    #[arg(long)]
    external: bool,
    /// Seconds to wait for the node to come up (it checks its bundle first).
    #[arg(long, default_value_t = 60.0)]
    wait_s: f64,
    /// The compute latency of the in-process trial beside it, ms.
    #[arg(long, default_value_t = dyad_params::closedloop::ClosedLoopParams::default().compute_latency_ms)]
    compute_latency_ms: f64,
    /// The exoskeleton actuators' torque-control bandwidth, Hz (0 = ideal).
    #[arg(long, default_value_t = dyad_params::closedloop::ClosedLoopParams::default().actuator_bandwidth_hz)]
    actuator_bandwidth_hz: f64,
    /// The node's flags: `--bundle DIR` (or `--model FILE --target-offset N`) and any of its
    /// parameters; the in-process engine is built from the same.
    #[arg(last = true, required = true)]
    node_args: Vec<String>,
}

/// The node's process: interrupted (as Ctrl-C would) and waited for when dropped.
struct NodeProcess(Child);

impl NodeProcess {
    fn stop(&mut self) -> Option<std::process::ExitStatus> {
        unsafe {
            libc::kill(self.0.id() as libc::pid_t, libc::SIGINT);
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.0.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        self.0.wait().ok()
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            self.stop();
        }
    }
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(15)..].join("\n")
}

fn start_node(cli: &Cli, log: &Path) -> anyhow::Result<NodeProcess> {
    let bin = match &cli.node {
        Some(b) => b.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("this binary's folder")?
            .join("dyad-node"),
    };
    anyhow::ensure!(
        bin.exists(),
        "{}: no node binary there; build it (cargo build --release -p dyad-node) or pass --node PATH",
        bin.display()
    );
    let file = File::create(log).with_context(|| log.display().to_string())?;
    let child = Command::new(&bin)
        .args(&cli.node_args)
        .stdout(Stdio::null())
        .stderr(file)
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))?;
    Ok(NodeProcess(child))
}

fn run(cli: Cli) -> anyhow::Result<SilReport> {
    // The bounds the closedloop stage checks its table against.
    dyad_params::closedloop::ClosedLoopParams {
        actuator_bandwidth_hz: cli.actuator_bandwidth_hz,
        compute_latency_ms: cli.compute_latency_ms,
        ..Default::default()
    }
    .check()
    .context("--actuator-bandwidth-hz / --compute-latency-ms")?;
    let mut trial = SilTrial::from_experiment(&cli.experiment, &cli.patient, cli.seconds)?;
    trial.actuator_bandwidth_hz = cli.actuator_bandwidth_hz;
    let node = NodeArgs::parse_args(&cli.node_args)?;
    // The engine is built once here so a bad bundle or flag fails before anything starts.
    let (_, valid) = node_engine(&node)?;
    std::fs::create_dir_all(&cli.out).with_context(|| cli.out.display().to_string())?;
    let log = cli.out.join("node.log");
    let mut process = if cli.external {
        None
    } else {
        Some(start_node(&cli, &log)?)
    };
    let link = Link::open(&valid)?;
    let mut alive = || match process.as_mut().map(|p| p.0.try_wait()) {
        Some(Ok(Some(status))) => Err(dyad_sil::SilError::NoNode {
            domain: valid.params.domain_id,
            waited_s: 0.0,
            what: format!("dyad-node exited ({status}):\n{}", tail(&log)),
        }),
        _ => Ok(()),
    };
    link.wait_for_node(Duration::from_secs_f64(cli.wait_s), &mut alive)?;
    eprintln!(
        "dyad-sil: {} walks {:.0} s of session {} with the node on domain {} ({} → {}), in real time",
        trial.patient, trial.seconds, trial.session, link.domain, link.input_topic, link.output_topic
    );
    let mcap = cli.out.join("sil.mcap");
    let mut recorder = dyad_node::Recorder::create(&mcap)?;
    let progress = |t: f64| eprintln!("dyad-sil: {t:.0} s");
    let (grid, timing, record_error) = walk(&trial, &link, Some(&mut recorder), &progress);
    drop(link);
    if let Some(mut p) = process.take() {
        let status = p.stop();
        eprintln!(
            "dyad-sil: node stopped ({})",
            status.map_or("killed".into(), |s| s.to_string())
        );
    }
    recorder.finish()?;
    eprintln!("dyad-sil: replaying the trial in process");
    let mut report = compare(
        &trial,
        (&node, &cli.node_args),
        (&grid, &timing),
        cli.compute_latency_ms,
    )?;
    report.record_error = record_error;
    let json = cli.out.join("sil.json");
    dyad_files::write(&json, &serde_json::to_vec_pretty(&report)?)
        .with_context(|| json.display().to_string())?;
    eprintln!("dyad-sil: wrote {} and {}", json.display(), mcap.display());
    Ok(report)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn print(r: &SilReport) {
    println!(
        "{} session {}, {:.0} s: {} samples sent, {} answered ({} later ones without an answer of their own: superseded by a newer one, or refilling the window after a gap)",
        r.patient, r.session, r.seconds, r.samples_sent, r.samples_answered, r.unanswered
    );
    println!(
        "latency: sample → answer at the spring {:.2} ms median, {:.2} p95, {:.2} max; over DDS and the node {:.2} ms median, {:.2} p95; the in-process model {:.2} ms median (sample taken → engine)",
        r.loop_latency.median_ms,
        r.loop_latency.p95_ms,
        r.loop_latency.max_ms,
        r.transport.median_ms,
        r.transport.p95_ms,
        r.modelled_latency.median_ms
    );
    println!(
        "{:<22} {:>10} {:>10} {:>10} {:>9} {:>9} {:>8}",
        "trial", "gait deg", "torque Nm", "peak Nm", "knee deg", "hip deg", "symmetry"
    );
    for (name, m) in [
        ("over DDS (dyad-node)", &r.sil),
        ("replay in process", &r.replay),
        ("at median latency", &r.at_median_latency),
        ("in process (model)", &r.in_process),
    ] {
        println!(
            "{:<22} {:>10.3} {:>10.3} {:>10.2} {:>9.2} {:>9.2} {:>8.3}",
            name,
            mean(&m.gait_rmse_deg),
            mean(&m.torque_rms_nm),
            m.torque_peak_nm.iter().fold(0.0f64, |a, b| a.max(*b)),
            mean(&m.peak_knee_flexion_deg),
            mean(&m.hip_rom_deg),
            m.step_symmetry
        );
    }
    println!(
        "patient trajectory against the DDS trial, RMS: replay {:.4} deg (the same anchors until {:.3} s), at median latency {:.4} deg, in-process model {:.4} deg; {} grid steps late (most {:.2} ms behind)",
        r.sil_vs_replay_deg,
        r.same_anchor_until_s,
        r.sil_vs_median_latency_deg,
        r.sil_vs_in_process_deg,
        r.late_steps,
        r.max_behind_ms
    );
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(report) => {
            print(&report);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("dyad-sil: {e:#}");
            ExitCode::FAILURE
        }
    }
}
