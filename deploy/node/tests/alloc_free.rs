//! The node's hot path allocates nothing per message after warm-up: 10,000 messages through
//! the engine thread's code ([`Driver`]: the input queue, input checks, window, the native
//! kernel's prediction, the guard, the prediction and torque messages, latency and the status
//! message), counted by this binary's own global allocator. What stays outside: RustDDS
//! deserialising each input and serialising each output (its own buffers), and libtorch when
//! TorchScript rather than the native kernel computes (its C++ allocator).

mod common;

use common::authors;
use dyad_node::driver::{Arrival, Driver};
use dyad_node::mailbox::{Mailbox, QUEUE_CAPACITY};
use dyad_node::msg::{Header, JointState, Time};
use dyad_node::{Bundle, Kernel, Params, Source};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Count only this thread's allocations, and only while measuring.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded to the system allocator unchanged; counting touches only an
// atomic and a const-initialised thread-local without destructor.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded as given.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded as given.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded as given.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as given.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const WARM_UP: usize = 300;
const MEASURED: usize = 10_000;

fn patient(i: usize) -> [f64; 8] {
    let t = i as f64 / 333.0;
    let w = 2.0 * std::f64::consts::PI / 1.2;
    std::array::from_fn(|f| {
        let (j, ph) = (f % 4, (f % 4) as f64 * 1.3);
        let amp = [0.4, 0.5, 0.4, 0.5][j];
        let mid = [0.3, -0.6, 0.3, -0.6][j];
        if f < 4 {
            mid + amp * (w * t + ph).sin()
        } else {
            amp * w * (w * t + ph).cos()
        }
    })
}

fn message(i: usize) -> JointState {
    let s = patient(i);
    JointState {
        header: Header {
            stamp: Time::from_nanos(100_000_000_000 + i as i64 * 3_003_003),
            frame_id: String::new(),
        },
        name: dyad_formats::ros2::JOINT_NAMES
            .iter()
            .map(|n| n.to_string())
            .collect(),
        position: s[..4].to_vec(),
        velocity: s[4..].to_vec(),
        effort: vec![0.0; 4],
    }
}

#[test]
fn ten_thousand_messages_allocate_nothing_after_warm_up() {
    let bundle = Bundle::open(&Source::Model {
        path: authors().join("stacked_future_model.pt"),
        golden: None,
        target_offset: -24,
    })
    .unwrap();
    let mut p = Params {
        kernel: Kernel::Native,
        ..Params::default()
    };
    p.interaction.publish_torque = true;
    p.interaction.stiffness_nm_per_rad = Some([10.0, 7.0, 10.0, 7.0]);
    p.interaction.damping_nm_s_per_rad = Some([0.5; 4]);
    let valid = p.validate(&bundle.layout).unwrap();
    let engine = bundle.into_engine(&valid).unwrap();
    assert!(engine.kernel().starts_with("native"), "{}", engine.kernel());
    let start = Instant::now();
    let mut driver = Driver::new(engine, start, "alloc_free");
    let mailbox = Mailbox::new(QUEUE_CAPACITY);
    let mut batch = mailbox.buffer();
    // What RustDDS would deliver, made before counting (its deserialiser allocates them).
    let mut inputs: VecDeque<JointState> = (0..WARM_UP + MEASURED).map(message).collect();
    let mut run = |n: usize, driver: &mut Driver<_>| {
        let (mut predictions, mut torques, mut statuses) = (0usize, 0usize, 0usize);
        let mut trajectories = 0usize;
        for _ in 0..n {
            let msg = inputs.pop_front().unwrap();
            let stamp = msg.header.stamp;
            let at = start + Duration::from_nanos((msg.header.stamp.as_nanos() - 100_000_000_000) as u64);
            mailbox.push(Arrival { at, msg });
            let taken = mailbox.wait_take(&mut batch, Duration::ZERO);
            let answer = driver.handle(&mut batch, taken, 1);
            predictions += answer.prediction.is_some() as usize;
            torques += answer.torque.is_some() as usize;
            let ramping = answer.step.output.is_some_and(|o| o.step_limited || o.held);
            // Published here (DDS serialises and drops its handle).
            drop(answer);
            // The window (rows 25..=49) for a fresh output, the one guarded point while ramping.
            let points = driver.trajectory().map(|t| t.0.points.len());
            trajectories += (points == Some(if ramping { 1 } else { 25 })) as usize;
            driver.record_latency(Duration::from_micros(140));
            driver.tick(at);
            // A status for every message, not every 100 ms: the strictest case.
            let active = driver.status().0.get("state") == Some("active");
            // And the /diagnostics array, also for every message.
            let array = driver.diagnostics(stamp);
            statuses += (active && array.0.status[0].get("state") == Some("active")) as usize;
        }
        (predictions, torques, statuses, trajectories)
    };
    let (warm, ..) = run(WARM_UP, &mut driver);
    assert!(warm > 250, "warm-up predicted {warm} times");
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let (predictions, torques, statuses, trajectories) = run(MEASURED, &mut driver);
    COUNTING.with(|c| c.set(false));
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(
        (predictions, torques, statuses, trajectories),
        (MEASURED, MEASURED, MEASURED, MEASURED),
        "every message answered, with torque, status and diagnostics active and its trajectory"
    );
    assert_eq!(
        allocations, 0,
        "{allocations} heap allocations over {MEASURED} messages after warm-up"
    );
    eprintln!(
        "alloc_free: {MEASURED} messages, {predictions} predictions, trajectories, statuses and \
         diagnostics, 0 allocations"
    );
}
