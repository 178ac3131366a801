//! The node's fault campaign: one session of the real engine, guard and engine-thread code
//! ([`Driver`], with the input queue between reader and engine) on the authors' model under
//! the default robot limits, with the faults of issue 19 one after the other — NaN storms
//! (solid and intermittent), a stale publisher (silent, then frozen on one stamp), 1 kHz,
//! 500 Hz and 250 Hz publishers, a burst of 1,000 queued samples and a sign-flipped model.
//! Throughout, every published output must lie within the joint limits and the velocity
//! clamp, differ from the previous published output by at most the step limits, and say
//! whether it is held; per fault, the status must say what happened. Prints a table (fault |
//! what must hold | what held) and fails on any miss. Runs on the session's own clock (no
//! sleeping): a few seconds.

mod common;

use common::authors;
use dyad_node::driver::{Arrival, Driver};
use dyad_node::mailbox::{Mailbox, QUEUE_CAPACITY};
use dyad_node::msg::{Header, JointState, Time, HELD_FRAME_ID};
use dyad_node::{Bundle, Engine, Features64, Limits, Mode, Modules, Params, Predictor, Source};
use dyad_torchscript::{FEATURES, WINDOW};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The bundle's modules, with a switch that flips the sign of every prediction and a count of
/// predictions made.
struct Campaign {
    inner: Modules,
    flip: bool,
    calls: usize,
}

impl Predictor for Campaign {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        self.calls += 1;
        let mut out = self.inner.predict(window)?;
        if self.flip {
            out.iter_mut().for_each(|v| *v = -*v);
        }
        Ok(out)
    }

    fn predict_row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; FEATURES],
    ) -> Option<Result<(), String>> {
        self.calls += 1;
        let r = self.inner.predict_row_into(window, row, out)?;
        if self.flip {
            out.iter_mut().for_each(|v| *v = -*v);
        }
        Some(r)
    }

    fn kernel(&self) -> String {
        self.inner.kernel()
    }
}

const T0_NS: i64 = 100_000_000_000;
const P333_NS: i64 = 3_003_003;

/// A gait-like patient state at time `t_s`: positions (rad) then velocities (rad/s).
fn gait(t_s: f64) -> Features64 {
    let w = 2.0 * std::f64::consts::PI / 1.2;
    let amp = [0.4, 0.5, 0.4, 0.5];
    let mid = [0.3, -0.6, 0.3, -0.6];
    let phase = [0.0, 1.0, std::f64::consts::PI, std::f64::consts::PI + 1.0];
    std::array::from_fn(|f| {
        let j = f % 4;
        if f < 4 {
            mid[j] + amp[j] * (w * t_s + phase[j]).sin()
        } else {
            amp[j] * w * (w * t_s + phase[j]).cos()
        }
    })
}

/// One row of the table.
struct Row {
    fault: &'static str,
    must: String,
    held: Result<String, String>,
}

struct Session {
    driver: Driver<Campaign>,
    mailbox: Mailbox<Arrival>,
    batch: VecDeque<Arrival>,
    start: Instant,
    limits: Limits,
    /// Stamp of the next sample (ns, sender's clock = arrival clock here).
    t_ns: i64,
    last_published: Option<[f64; 8]>,
    /// Violations of the global rules (limits, step, held marking), with where.
    violations: Vec<String>,
    published: usize,
    held: usize,
    /// Modes after each message, for the current phase.
    modes: Vec<Mode>,
    /// The mode the current phase started in.
    phase_mode: Mode,
    rows: Vec<Row>,
}

struct Sent {
    output: Option<[f64; 8]>,
    held: bool,
}

impl Session {
    fn new() -> Session {
        let bundle = Bundle::open(&Source::Model {
            path: authors().join("stacked_future_model.pt"),
            golden: None,
            target_offset: -24,
        })
        .unwrap();
        // The robot's defaults: joint limits, velocity clamp, steps of 0.015 rad (hips), 0.024
        // rad (knees) and 2 rad/s, 20 ms stale timeout; horizon 1.
        let valid = Params::default().validate(&bundle.layout).unwrap();
        let kernel = bundle.resolve_kernel(valid.params.kernel).unwrap();
        let modules = Modules {
            native: match kernel {
                dyad_node::Kernel::Native => bundle.native.map(|n| n.kernel),
                _ => None,
            },
            window: bundle.model,
            rows: bundle.rows,
        };
        let engine = Engine::new(
            Campaign {
                inner: modules,
                flip: false,
                calls: 0,
            },
            bundle.layout,
            &valid,
        );
        let start = Instant::now();
        let mailbox = Mailbox::new(QUEUE_CAPACITY);
        Session {
            driver: Driver::new(engine, start, "faults"),
            batch: mailbox.buffer(),
            mailbox,
            start,
            limits: valid.limits,
            t_ns: T0_NS,
            last_published: None,
            violations: Vec::new(),
            published: 0,
            held: 0,
            modes: Vec::new(),
            phase_mode: Mode::Filling,
            rows: Vec::new(),
        }
    }

    fn at(&self, t_ns: i64) -> Instant {
        self.start + Duration::from_nanos((t_ns - T0_NS) as u64)
    }

    fn message(stamp_ns: i64, s: &Features64) -> JointState {
        JointState {
            header: Header {
                stamp: Time::from_nanos(stamp_ns),
                frame_id: String::new(),
            },
            name: common_joints(),
            position: s[..4].to_vec(),
            velocity: s[4..].to_vec(),
            effort: vec![0.0; 4],
        }
    }

    /// Queues `msgs` (arrival, stamp, state; ns), then lets the engine thread take and answer
    /// them all at once (one message, or a backlog after a stall).
    fn deliver(&mut self, msgs: &[(i64, i64, Features64)]) -> Sent {
        for (arrival, stamp, s) in msgs {
            self.mailbox.push(Arrival {
                at: self.at(*arrival),
                msg: Self::message(*stamp, s),
            });
        }
        let taken = self.mailbox.wait_take(&mut self.batch, Duration::ZERO);
        let answer = self.driver.handle(&mut self.batch, taken, 1);
        let mut sent = Sent {
            output: None,
            held: false,
        };
        if let Some(m) = &answer.prediction {
            let m = &m.0;
            let state: [f64; 8] =
                std::array::from_fn(|f| if f < 4 { m.position[f] } else { m.velocity[f - 4] });
            let out = answer.step.output.unwrap();
            self.check(state, out.held, &m.header.frame_id);
            sent.output = Some(state);
            sent.held = out.held;
        }
        drop(answer);
        let now = self.at(msgs.last().map_or(self.t_ns, |m| m.0));
        self.driver.tick(now);
        self.modes.push(self.driver.engine().mode());
        sent
    }

    /// One sample now, at the model's rate unless `period_ns` says otherwise.
    fn send(&mut self, s: &Features64, period_ns: i64) -> Sent {
        let stamp = self.t_ns;
        self.t_ns += period_ns;
        self.deliver(&[(stamp, stamp, *s)])
    }

    /// `n` gait samples; how many fresh (not held) outputs they got.
    fn good(&mut self, n: usize, period_ns: i64) -> usize {
        let mut outputs = 0;
        for _ in 0..n {
            let s = gait((self.t_ns - T0_NS) as f64 / 1e9);
            let sent = self.send(&s, period_ns);
            outputs += (sent.output.is_some() && !sent.held) as usize;
        }
        outputs
    }

    /// No samples for `d`; the watchdog ticks every 5 ms as the node's loop does.
    fn silence(&mut self, d: Duration) {
        let end = self.t_ns + d.as_nanos() as i64;
        while self.t_ns < end {
            self.t_ns += 5_000_000;
            self.driver.tick(self.at(self.t_ns));
            self.modes.push(self.driver.engine().mode());
        }
    }

    /// The global rules, on every published output.
    fn check(&mut self, state: [f64; 8], held: bool, frame_id: &str) {
        let l = &self.limits;
        let n = self.published;
        for j in 0..4 {
            let (p, v) = (state[j], state[4 + j]);
            if !(l.position_min_rad[j] - 1e-12..=l.position_max_rad[j] + 1e-12).contains(&p) {
                self.violations.push(format!(
                    "output {n}: joint {} position {p} outside the limits",
                    j + 1
                ));
            }
            if v.abs() > l.velocity_max_rad_s[j] + 1e-12 {
                self.violations
                    .push(format!("output {n}: joint {} velocity {v} over the clamp", j + 1));
            }
        }
        if let Some(prev) = self.last_published {
            for f in 0..8 {
                let step = if f < 4 {
                    l.max_step_rad[f]
                } else {
                    l.max_step_rad_s
                };
                let d = (state[f] - prev[f]).abs();
                if d > step + 1e-12 {
                    self.violations.push(format!(
                        "output {n}: feature {f} jumped {d:.4} (step limit {step})"
                    ));
                }
            }
        }
        if held != (frame_id == HELD_FRAME_ID) {
            self.violations
                .push(format!("output {n}: held {held} but frame_id {frame_id:?}"));
        }
        self.last_published = Some(state);
        self.published += 1;
        self.held += held as usize;
    }

    fn status(&mut self, key: &str) -> String {
        let s = self.driver.status();
        s.0.get(key).unwrap_or("?").to_string()
    }

    /// The modes since the last call (from the one the phase started in), and how many
    /// changes.
    fn mode_changes(&mut self) -> (usize, Vec<Mode>) {
        let mut seq = vec![self.phase_mode];
        for m in self.modes.drain(..) {
            if seq.last() != Some(&m) {
                seq.push(m);
            }
        }
        self.phase_mode = *seq.last().unwrap();
        (seq.len() - 1, seq)
    }

    fn row(&mut self, fault: &'static str, must: impl Into<String>, held: Result<String, String>) {
        self.rows.push(Row {
            fault,
            must: must.into(),
            held,
        });
    }

    fn expect_status(&mut self, fault: &'static str, pairs: &[(&str, &str)]) {
        let got: Vec<(String, String)> = pairs
            .iter()
            .map(|(k, _)| (k.to_string(), self.status(k)))
            .collect();
        let must = pairs
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        let seen = got
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        let ok = pairs.iter().zip(&got).all(|((_, want), (_, v))| v == want);
        self.row(
            fault,
            format!("status {must}"),
            if ok { Ok(seen) } else { Err(seen) },
        );
    }

    fn counter(&mut self, key: &str) -> u64 {
        self.status(key).parse().unwrap_or(u64::MAX)
    }
}

fn common_joints() -> Vec<String> {
    dyad_formats::ros2::JOINT_NAMES
        .iter()
        .map(|s| s.to_string())
        .collect()
}

fn check(cond: bool, held: String) -> Result<String, String> {
    if cond {
        Ok(held)
    } else {
        Err(held)
    }
}

#[test]
fn the_node_survives_the_fault_campaign() {
    let began = Instant::now();
    let mut s = Session::new();

    // Warm-up: 2 s of gait.
    let out = s.good(666, P333_NS);
    s.mode_changes();
    s.expect_status(
        "warm-up",
        &[("state", "active"), ("input_rate", "native"), ("fault", "none")],
    );
    s.row(
        "warm-up",
        "one output per sample once the window is full",
        check(out == 666 - 49, format!("{out} outputs")),
    );

    // 1. NaN storm: 1 s of NaN positions, then gait again.
    let mut nan = gait(0.0);
    nan[1] = f64::NAN;
    let before_held = s.held;
    for _ in 0..333 {
        s.send(&nan, P333_NS);
    }
    let (changes, seq) = s.mode_changes();
    s.row(
        "NaN storm (1 s)",
        "one fault state: active -> holding -> fault, no flapping, no stale",
        check(
            seq == [Mode::Active, Mode::Holding, Mode::Fault],
            format!("{changes} changes: {seq:?}"),
        ),
    );
    let held = s.held - before_held;
    s.row(
        "NaN storm (1 s)",
        "held outputs only while fresh (<= 20 ms: at most 7)",
        check((1..=7).contains(&held), format!("{held} held outputs")),
    );
    s.expect_status(
        "NaN storm (1 s)",
        &[
            ("state", "fault"),
            ("active", "false"),
            ("fault", "nonfinite_input"),
        ],
    );
    let first = s.last_published;
    let recovered = s.good(200, P333_NS);
    s.row(
        "NaN storm (1 s)",
        "recovers after a fresh window (151 of 200 samples answered)",
        check(recovered == 200 - 49, format!("{recovered} outputs")),
    );
    s.expect_status("NaN storm (1 s)", &[("state", "active"), ("fault", "none")]);
    s.row(
        "NaN storm (1 s)",
        "the output after recovery ramps from the last published value",
        check(
            first.is_some() && s.violations.is_empty(),
            "checked on every output".into(),
        ),
    );
    s.mode_changes();

    // 2. Intermittent NaN: every third sample for 1 s.
    for k in 0..333 {
        if k % 3 == 0 {
            s.send(&nan, P333_NS);
        } else {
            let g = gait((s.t_ns - T0_NS) as f64 / 1e9);
            s.send(&g, P333_NS);
        }
    }
    let (changes, seq) = s.mode_changes();
    s.row(
        "intermittent NaN (every 3rd, 1 s)",
        "no flapping: at most active -> holding -> fault",
        check(
            changes <= 2 && !seq.contains(&Mode::Stale),
            format!("{changes} changes: {seq:?}"),
        ),
    );
    s.expect_status(
        "intermittent NaN (every 3rd, 1 s)",
        &[("state", "fault"), ("active", "false")],
    );
    s.good(200, P333_NS);
    s.expect_status("intermittent NaN (every 3rd, 1 s)", &[("state", "active")]);
    s.mode_changes();

    // 3. Stale publisher: silent for 300 ms, then back.
    let stale_before = s.counter("stale_events");
    s.silence(Duration::from_millis(300));
    s.expect_status(
        "stale publisher (silent 300 ms)",
        &[("state", "stale"), ("active", "false")],
    );
    let stale = s.counter("stale_events") - stale_before;
    s.row(
        "stale publisher (silent 300 ms)",
        "one stale event",
        check(stale == 1, format!("{stale}")),
    );
    let out = s.good(200, P333_NS);
    s.row(
        "stale publisher (silent 300 ms)",
        "refills the window, then ramps from the last published value",
        check(out == 200 - 49, format!("{out} outputs")),
    );
    s.expect_status("stale publisher (silent 300 ms)", &[("state", "active")]);
    s.mode_changes();

    // 4. Frozen publisher: the same message (same stamp) 100 times.
    let stamp = s.t_ns - P333_NS;
    let frozen = gait((stamp - T0_NS) as f64 / 1e9);
    let errors_before = s.counter("stamp_errors");
    for _ in 0..100 {
        // Arriving at 333 Hz, every one stamped as the last real sample.
        let arrival = s.t_ns;
        s.t_ns += P333_NS;
        s.deliver(&[(arrival, stamp, frozen)]);
    }
    let errors = s.counter("stamp_errors") - errors_before;
    s.row(
        "frozen publisher (one stamp x100)",
        "every repeat skipped as a bad stamp, then a fault that says so",
        check(errors == 100, format!("{errors}")),
    );
    s.expect_status(
        "frozen publisher (one stamp x100)",
        &[("state", "fault"), ("fault", "input_stamp")],
    );
    s.good(200, P333_NS);
    s.expect_status(
        "frozen publisher (one stamp x100)",
        &[("state", "active"), ("fault", "none")],
    );
    s.mode_changes();

    // 4b. Duplicates: every 10th message arrives twice, for 1 s.
    let (held_before, errors_before) = (s.held, s.counter("stamp_errors"));
    let mut fresh = 0;
    for k in 0..333 {
        let stamp = s.t_ns;
        let g = gait((stamp - T0_NS) as f64 / 1e9);
        let sent = s.send(&g, P333_NS);
        fresh += (sent.output.is_some() && !sent.held) as usize;
        if k % 10 == 0 {
            let again = s.t_ns;
            s.deliver(&[(again, stamp, g)]);
        }
    }
    let (changes, _) = s.mode_changes();
    let errors = s.counter("stamp_errors") - errors_before;
    let held = s.held - held_before;
    s.row(
        "duplicated messages (every 10th, 1 s)",
        "each repeat skipped and counted: no hold, no mode change",
        check(
            errors == 34 && held == 0 && changes == 0 && fresh == 333,
            format!("{errors} skipped, {held} held, {changes} mode changes, {fresh} fresh outputs"),
        ),
    );

    // 5. 1 kHz, 500 Hz and 250 Hz publishers, 3 s each, then 333 Hz again.
    for (label, period, hz) in [
        ("1 kHz publisher (3 s)", 1_000_000i64, 1000.0),
        ("500 Hz publisher (3 s)", 2_000_000, 500.0),
    ] {
        let calls = s.driver.engine_mut().predictor_mut().calls;
        let n = (3e9 / period as f64) as usize;
        let out = s.good(n, period);
        let made = s.driver.engine_mut().predictor_mut().calls - calls;
        // 3 s on the model's grid is 999 samples, less a refill when the rate changes.
        s.row(
            label,
            "resampled onto 333 Hz: 930..=1000 outputs in 3 s, one prediction each",
            check(
                (930..=1000).contains(&out) && made == out,
                format!("{out} outputs, {made} predictions"),
            ),
        );
        s.expect_status(
            label,
            &[
                ("state", "active"),
                ("input_rate", "resampled"),
                ("fault", "none"),
            ],
        );
        let measured: f64 = s.status("input_rate_hz").parse().unwrap();
        s.row(
            label,
            format!("status measures {hz} Hz"),
            check((measured - hz).abs() < 1.0, format!("{measured} Hz")),
        );
    }
    // The rate is known after 8 intervals (until then the samples are interpolated).
    s.good(10, 4_000_000);
    let out = s.good(656, 4_000_000);
    s.row(
        "250 Hz publisher (2.7 s)",
        "refused once measured: nothing fresh published",
        check(out == 0, format!("{out} outputs")),
    );
    s.expect_status(
        "250 Hz publisher (2.7 s)",
        &[
            ("state", "fault"),
            ("input_rate", "refused"),
            ("fault", "input_rate"),
        ],
    );
    s.good(400, P333_NS);
    s.expect_status(
        "back to 333 Hz",
        &[("state", "active"), ("input_rate", "native"), ("fault", "none")],
    );
    s.mode_changes();

    // 6. A burst of 1,000 queued samples: the engine stalled for 3 s while the reader queued.
    let calls = s.driver.engine_mut().predictor_mut().calls;
    let skipped_before = s.counter("skipped");
    let dropped_before = s.counter("dropped");
    let burst: Vec<(i64, i64, Features64)> = (0..1000)
        .map(|k| {
            let t = s.t_ns + k * P333_NS;
            (t, t, gait((t - T0_NS) as f64 / 1e9))
        })
        .collect();
    s.t_ns += 1000 * P333_NS;
    let sent = s.deliver(&burst);
    let made = s.driver.engine_mut().predictor_mut().calls - calls;
    let dropped = s.counter("dropped") - dropped_before;
    let skipped = s.counter("skipped") - skipped_before;
    let kept = QUEUE_CAPACITY as u64;
    s.row(
        "burst of 1,000 queued samples",
        format!(
            "bounded: {} dropped, 1 prediction for the newest, {} full windows skipped",
            1000 - kept,
            kept - WINDOW as u64
        ),
        check(
            dropped == 1000 - kept && skipped == kept - WINDOW as u64 && made == 1 && sent.output.is_some(),
            format!("{dropped} dropped, {made} predictions, {skipped} skipped"),
        ),
    );
    s.good(100, P333_NS);
    s.expect_status("burst of 1,000 queued samples", &[("state", "active")]);
    s.mode_changes();

    // 7. A sign-flipped model for 2 s, then the right one again.
    let clamped_before = s.counter("clamped_limit");
    s.driver.engine_mut().predictor_mut().flip = true;
    s.good(600, P333_NS);
    let clamped = s.counter("clamped_limit") - clamped_before;
    s.row(
        "sign-flipped model (2 s)",
        "outputs clamped to the joint limits, ramping at the step limit",
        check(clamped > 100, format!("{clamped} of 600 outputs clamped")),
    );
    s.expect_status(
        "sign-flipped model (2 s)",
        &[("state", "active"), ("output", "clamped")],
    );
    s.driver.engine_mut().predictor_mut().flip = false;
    s.good(600, P333_NS);
    let limited = s.counter("clamped_limit");
    s.good(300, P333_NS);
    let clamped = s.counter("clamped_limit") - limited;
    s.row(
        "model restored",
        "clamping back to the model's own rate (< 10 % of outputs)",
        check(clamped < 30, format!("{clamped} of 300 outputs clamped")),
    );
    s.expect_status("model restored", &[("state", "active"), ("fault", "none")]);

    // The rules on every output of the session.
    let violations = std::mem::take(&mut s.violations);
    let published = s.published;
    s.row(
        "whole session",
        "every output within limits and step limits, held ones marked held",
        if violations.is_empty() {
            Ok(format!("{published} outputs, {} held", s.held))
        } else {
            Err(format!(
                "{} violations, first: {}",
                violations.len(),
                violations[0]
            ))
        },
    );

    let w = s.rows.iter().map(|r| r.fault.len()).max().unwrap_or(5);
    let m = s.rows.iter().map(|r| r.must.len()).max().unwrap_or(4);
    println!("{:<w$} | {:<m$} | what held", "fault", "what must hold");
    println!("{}-|-{}-|-{}", "-".repeat(w), "-".repeat(m), "-".repeat(9));
    let mut misses = 0;
    for r in &s.rows {
        let held = match &r.held {
            Ok(h) => format!("yes: {h}"),
            Err(h) => {
                misses += 1;
                format!("MISS: {h}")
            }
        };
        println!("{:<w$} | {:<m$} | {held}", r.fault, r.must);
    }
    println!(
        "faults: {} checks, {} held, {misses} missed, {published} outputs, {:.1} s",
        s.rows.len(),
        s.rows.len() - misses,
        began.elapsed().as_secs_f64()
    );
    assert_eq!(misses, 0, "the campaign missed {misses} checks (table above)");
}
