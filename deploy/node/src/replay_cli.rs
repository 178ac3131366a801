//! The replay command shared by `dyad replay` and `dyad-node replay` (so a robot PC can
//! measure its own latency): runs it and renders the report as text for the binary to print.

use crate::bundle::Bundle;
use crate::cli::{ModelArgs, ParamArgs};
use crate::error::NodeError;
use crate::latency::{histogram, summarize};
use crate::replay::{self, Options, Report, Rmse};
use std::fmt::Write;
use std::path::PathBuf;

#[derive(Clone, Debug, clap::Args)]
pub struct ReplayArgs {
    /// ROS 2 MCAP of a session (the patient drives, the therapist scores) or a CORC CSV of the
    /// patient's exoskeleton.
    pub input: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub params: ParamArgs,
    /// 1.0 = the recording's pace; 0 = as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Record inputs, outputs, status and the therapist to this MCAP (viewable in Foxglove).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Topic of the recorded therapist's joint states (the truth).
    #[arg(long, default_value = "/X2_SRA_B/joint_states")]
    pub truth_topic: String,
    /// Also score the model on every window in batches, as an offline evaluation does.
    #[arg(long)]
    pub offline_check: bool,
    /// Write every latency (µs, one per output) and the scores as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Runs the replay; `progress` receives one line before the (real-time) run starts.
pub fn replay(args: &ReplayArgs, progress: &dyn Fn(&str)) -> Result<String, NodeError> {
    if !(args.speed.is_finite() && args.speed >= 0.0) {
        return Err(NodeError::param(
            "--speed",
            args.speed,
            "use >= 0 (1 = real time, 0 = as fast as possible)",
        ));
    }
    let mut bundle = Bundle::open(&args.model.source()?)?;
    let valid = args.params.params()?.validate(&bundle.layout)?;
    bundle.select_patient(&valid.params.patient)?;
    let layout = bundle.layout.clone();
    let rec = replay::read(
        &args.input,
        &valid.params.input_topic,
        &args.truth_topic,
        &layout.joints,
    )?;
    let offline = if args.offline_check {
        let heads = bundle.patient.as_ref().and_then(|p| p.heads.as_ref());
        // A patient's heads run in the native kernel only: the offline check runs its own.
        let native = match (heads, &bundle.native) {
            (Some(heads), Some(n)) => Some(n.kernel_with(Some(heads))?),
            _ => None,
        };
        let model = crate::engine::Modules {
            window: dyad_torchscript::Model::load(&bundle.model_path)?,
            rows: Default::default(),
            native,
        };
        let mut model = replay::Corrected {
            model,
            correction: bundle.patient.as_ref().map(|p| p.correction.clone()),
        };
        replay::offline_rmse(
            &mut model,
            &layout,
            &rec,
            valid.params.future_distance,
            valid.stale_timeout,
            64,
        )?
    } else {
        None
    };
    progress(&format!(
        "replay: {} messages ({:.1} s) from {} at speed {}",
        rec.input.len(),
        rec.input.last().map_or(0.0, |l| l.0) - rec.input[0].0,
        args.input.display(),
        args.speed
    ));
    let opts = Options {
        speed: args.speed,
        out: args.out.clone(),
        truth_topic: args.truth_topic.clone(),
    };
    let r = replay::run(bundle, &valid, &rec, &opts)?;
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "input": args.input,
            "speed": args.speed,
            "future_distance": valid.params.future_distance,
            "kernel": r.kernel,
            "latencies_us": r.latencies_us,
            "trajectory_latencies_us": r.trajectory_latencies_us,
            "missed_deadlines": r.missed_deadlines,
            "live_rmse": r.live.map(|x| x.per_feature.to_vec()),
            "model_rmse": r.model.map(|x| x.per_feature.to_vec()),
            "offline_rmse": offline.map(|x| x.per_feature.to_vec()),
            "input_rate_hz": r.input_rate_hz,
            "input_rate": r.input_rate,
            "clamped_limit": r.counters.clamped_limit,
            "clamped_step": r.counters.clamped_step,
            "stamp_errors": r.counters.stamp_errors,
        });
        let bytes = serde_json::to_vec(&json).map_err(|e| NodeError::io(path)(e.into()))?;
        std::fs::write(path, bytes).map_err(NodeError::io(path))?;
    }
    Ok(render(
        &r,
        offline.as_ref(),
        valid.params.future_distance,
        rec.no_truth_reason.as_deref(),
    ))
}

fn rmse_line(label: &str, r: &Rmse) -> String {
    let d = r.per_feature.map(f64::to_degrees);
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    format!(
        "  {label:<8} pos deg {:>6.2} {:>6.2} {:>6.2} {:>6.2} (avg {:>5.2})   vel deg/s {:>6.2} {:>6.2} {:>6.2} {:>6.2} (avg {:>6.2})   n={}",
        d[0],
        d[1],
        d[2],
        d[3],
        mean(&d[..4]),
        d[4],
        d[5],
        d[6],
        d[7],
        mean(&d[4..]),
        r.scored
    )
}

/// The report as a person reads it: counts, latency summary and histogram, rMSE in degrees.
pub fn render(r: &Report, offline: Option<&Rmse>, future_distance: usize, no_truth: Option<&str>) -> String {
    let mut s = String::new();
    let c = &r.counters;
    let _ = writeln!(
        s,
        "replayed {} messages ({:.1} s recorded) in {:.1} s: {} predictions, {} held, {} malformed, \
         {} non-finite in, {} repeated stamps skipped, {} stale events, {} faults, {} clamped to the limits, \
         {} step-limited; input {:.1} Hz ({})",
        r.messages,
        r.recording_s,
        r.wall_s,
        c.predictions,
        c.held,
        c.malformed,
        c.nonfinite_input,
        c.stamp_errors,
        c.stale_events,
        c.fault_events,
        c.clamped_limit,
        c.clamped_step,
        r.input_rate_hz,
        r.input_rate
    );
    let l = &r.latency;
    let _ = writeln!(
        s,
        "latency message in -> prediction out ({}): p50 {:.0} us, p99 {:.0} us, max {:.0} us, mean {:.0} us; \
         {} of {} outputs missed the {:.1} ms deadline",
        r.kernel,
        l.p50_us,
        l.p99_us,
        l.max_us,
        l.mean_us,
        r.missed_deadlines,
        l.count,
        r.period.as_secs_f64() * 1e3
    );
    let bin = ((l.p99_us * 1.25) / 16.0).max(1.0).ceil();
    for (lo, n) in histogram(&r.latencies_us, bin, 17) {
        let bar = "#".repeat((60.0 * n as f64 / l.count.max(1) as f64).ceil() as usize);
        let _ = writeln!(s, "  {lo:>7.0} us {n:>8} {bar}");
    }
    if !r.trajectory_latencies_us.is_empty() {
        let t = summarize(&r.trajectory_latencies_us);
        let _ = writeln!(
            s,
            "latency message in -> trajectory out (after the prediction): p50 {:.0} us, p99 {:.0} us, max {:.0} us",
            t.p50_us, t.p99_us, t.max_us
        );
    }
    match (&r.live, &r.model) {
        (Some(live), Some(model)) => {
            let _ = writeln!(
                s,
                "rMSE vs the recorded therapist, horizon {future_distance} samples:"
            );
            let _ = writeln!(s, "{}", rmse_line("live", live));
            let _ = writeln!(s, "{}", rmse_line("model", model));
            if let Some(off) = offline {
                let _ = writeln!(s, "{}", rmse_line("offline", off));
                let worst = off
                    .per_feature
                    .iter()
                    .zip(&model.per_feature)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let _ = writeln!(s, "  offline vs replayed model: max |diff| {worst:.3e}");
            }
        }
        _ => {
            let _ = writeln!(s, "no rMSE: {}", no_truth.unwrap_or("nothing was scored"));
        }
    }
    if let Some(out) = &r.out {
        let _ = writeln!(s, "recorded {}", out.display());
    }
    s
}
