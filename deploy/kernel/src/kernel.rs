//! The eight LSTMs over a window: normalise, run the steps (every block of every model), and
//! read the heads at the rows asked for. The recurrence is causal, so a row needs only the
//! steps up to it.

use crate::error::KernelError;
use crate::pack::{flat, Lanes, Packed, GATE_LANES, ROW_BLOCKS, UNIT_BLOCKS};
use crate::scalar;
use dyad_lstm_weights::{LstmWeights, GROUPS, HIDDEN, INPUTS, STEPS};

/// Which implementation of the step runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// 8-lane AVX2 with fused multiply-add (x86-64 CPUs since 2013).
    Avx2Fma,
    /// Plain Rust, any CPU.
    Portable,
}

/// The environment variable that picks the instruction set for [`NativeLstm::new`]: unset or
/// `auto` runs the fastest this CPU has; `portable` forces the plain-Rust path on any CPU (the
/// test suite runs the kernel and node tests once more with it, so the path a CPU without
/// AVX2 takes is tested on every machine); `avx2+fma` (or `avx2`) insists on the vector path
/// and fails where the CPU lacks it.
pub const KERNEL_VAR: &str = "DYAD_KERNEL";

impl Isa {
    /// The fastest step this CPU runs.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        if crate::x86::available() {
            return Isa::Avx2Fma;
        }
        Isa::Portable
    }

    /// The instruction set [`KERNEL_VAR`] asks for (see there); `None` (unset) is `auto`.
    pub fn from_setting(setting: Option<&str>) -> Result<Isa, KernelError> {
        let isa = match setting.map(str::trim) {
            None | Some("") | Some("auto") => return Ok(Isa::detect()),
            Some("portable") => Isa::Portable,
            Some("avx2+fma" | "avx2") => Isa::Avx2Fma,
            Some(other) => {
                return Err(KernelError::Setting {
                    value: other.to_string(),
                })
            }
        };
        if !isa.available() {
            return Err(KernelError::Unsupported { isa: isa.name() });
        }
        Ok(isa)
    }

    /// [`Isa::from_setting`] of this process's [`KERNEL_VAR`].
    pub fn from_env() -> Result<Isa, KernelError> {
        match std::env::var(KERNEL_VAR) {
            Ok(v) => Isa::from_setting(Some(&v)),
            Err(std::env::VarError::NotPresent) => Isa::from_setting(None),
            Err(std::env::VarError::NotUnicode(v)) => Err(KernelError::Setting {
                value: v.to_string_lossy().into_owned(),
            }),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx2Fma => "avx2+fma",
            Isa::Portable => "portable",
        }
    }

    /// Whether this CPU runs `self`.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma => crate::x86::available(),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2Fma => false,
            Isa::Portable => true,
        }
    }
}

/// The kernel with its weights packed and its state buffers made once, so the per-sample
/// call ([`NativeLstm::row_into`]) allocates nothing.
pub struct NativeLstm {
    packed: Packed,
    isa: Isa,
    /// The normalised window, (STEPS, INPUTS).
    x: Vec<f32>,
    /// Every step's input projections plus biases, (STEPS, G, ROW_BLOCKS) × LANES.
    xp: Vec<Lanes>,
    /// One model's gate pre-activations, (ROW_BLOCKS + 1) × LANES (the tail stays 0).
    gates: Vec<Lanes>,
    /// Per model two hidden-state buffers, (2, G, UNIT_BLOCKS) × LANES: step t reads one and
    /// writes the other.
    h: Vec<Lanes>,
    /// Per model the cell state, (G, UNIT_BLOCKS) × LANES.
    c: Vec<Lanes>,
    /// The raw window the state belongs to, the steps run on it and the last step's outputs:
    /// a later call on the same window carries on from there (see [`NativeLstm::run`]).
    seen: Vec<f32>,
    ran: usize,
    y: [f32; GROUPS],
    /// Steps of the recurrence run since start, every model counted once per step.
    steps_run: u64,
}

impl NativeLstm {
    /// The kernel on the instruction set [`KERNEL_VAR`] picks (by default the fastest this CPU
    /// runs).
    pub fn new(weights: &LstmWeights) -> Result<NativeLstm, KernelError> {
        NativeLstm::with_isa(weights, Isa::from_env()?)
    }

    pub fn with_isa(weights: &LstmWeights, isa: Isa) -> Result<NativeLstm, KernelError> {
        weights.check()?;
        if !isa.available() {
            return Err(KernelError::Unsupported { isa: isa.name() });
        }
        Ok(NativeLstm {
            packed: Packed::new(weights),
            isa,
            x: vec![0.0; STEPS * INPUTS],
            xp: vec![Lanes::default(); STEPS * GROUPS * ROW_BLOCKS],
            gates: vec![Lanes::default(); GATE_LANES],
            h: vec![Lanes::default(); 2 * GROUPS * UNIT_BLOCKS],
            c: vec![Lanes::default(); GROUPS * UNIT_BLOCKS],
            seen: vec![0.0; STEPS * INPUTS],
            ran: 0,
            y: [0.0; GROUPS],
            steps_run: 0,
        })
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Steps of the recurrence run since start: what a call that carries on from the last one
    /// saves shows here.
    pub fn steps_run(&self) -> u64 {
        self.steps_run
    }

    /// Windows (B, 50, 8), row-major and oldest sample first, in raw units → predictions
    /// (B, 50, 8) in raw units: what the TorchScript window module returns.
    pub fn forward(&mut self, windows: &[f32]) -> Result<Vec<f32>, KernelError> {
        let per = check_windows(windows)?;
        let mut out = vec![0.0; windows.len()];
        for (w, o) in windows.chunks_exact(per).zip(out.chunks_exact_mut(per)) {
            self.run(w, 0, STEPS, |t, y, _| {
                o[t * GROUPS..(t + 1) * GROUPS].copy_from_slice(y)
            });
        }
        Ok(out)
    }

    /// Windows (B, 50, 8) in raw units → every model's hidden state after every step,
    /// (B, 50, 8, HIDDEN): what a patient's heads are refit on and applied to.
    pub fn hidden(&mut self, windows: &[f32]) -> Result<Vec<f32>, KernelError> {
        let per = check_windows(windows)?;
        let per_out = STEPS * GROUPS * HIDDEN;
        let mut out = vec![0.0; windows.len() / per * per_out];
        for (w, o) in windows.chunks_exact(per).zip(out.chunks_exact_mut(per_out)) {
            // From step 0 always: a resumed state would not hand over the earlier steps.
            self.ran = 0;
            self.run(w, 0, STEPS, |t, _, h| {
                for g in 0..GROUPS {
                    let at = (t * GROUPS + g) * HIDDEN;
                    o[at..at + HIDDEN]
                        .copy_from_slice(&flat(&h[g * UNIT_BLOCKS..(g + 1) * UNIT_BLOCKS])[..HIDDEN]);
                }
            });
        }
        Ok(out)
    }

    /// Output row `row` only, (B, 8), from steps 0..=row: what a row module returns.
    pub fn row(&mut self, windows: &[f32], row: usize) -> Result<Vec<f32>, KernelError> {
        let per = check_windows(windows)?;
        if row >= STEPS {
            return Err(KernelError::Row { row });
        }
        let mut out = vec![0.0; windows.len() / per * GROUPS];
        for (w, o) in windows.chunks_exact(per).zip(out.chunks_exact_mut(GROUPS)) {
            self.run(w, row, row + 1, |t, y, _| {
                if t == row {
                    o.copy_from_slice(y)
                }
            });
        }
        Ok(out)
    }

    /// One window (exactly 50 × 8 values) → its row `row` into `out`, allocating nothing: the
    /// node's per-sample call.
    pub fn row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; GROUPS],
    ) -> Result<(), KernelError> {
        if window.len() != STEPS * INPUTS {
            return Err(KernelError::Window { got: window.len() });
        }
        if row >= STEPS {
            return Err(KernelError::Row { row });
        }
        self.run(window, row, row + 1, |t, y, _| {
            if t == row {
                out.copy_from_slice(y)
            }
        });
        Ok(())
    }

    /// One window (exactly 50 × 8 values) → its rows `first..first + out.len() / 8` into `out`,
    /// row after row, allocating nothing: the predicted trajectory from a horizon on. The steps
    /// after the last row asked for are not run, and right after [`NativeLstm::row_into`] of
    /// the same window for row `first` (the node's prediction, then its trajectory) neither
    /// are the steps before it.
    pub fn rows_into(&mut self, window: &[f32], first: usize, out: &mut [f32]) -> Result<(), KernelError> {
        if window.len() != STEPS * INPUTS {
            return Err(KernelError::Window { got: window.len() });
        }
        let rows = out.len() / GROUPS;
        if rows == 0 || !out.len().is_multiple_of(GROUPS) || first + rows > STEPS {
            return Err(KernelError::Row {
                row: first + rows.max(1) - 1,
            });
        }
        self.run(window, first, first + rows, |t, y, _| {
            if t >= first {
                out[(t - first) * GROUPS..(t - first + 1) * GROUPS].copy_from_slice(y)
            }
        });
        Ok(())
    }

    /// Steps 0..steps on one window, calling `emit(t, outputs, hidden)` for every step from
    /// `first` on, outputs in raw units, hidden every model's state after the step (G ×
    /// UNIT_BLOCKS lanes). When the last call was on the same window (bit for bit) and stopped no
    /// later than row `first`, its state carries on instead of the steps being run again: the
    /// recurrence is deterministic, so the outputs are the same to the last bit.
    fn run(
        &mut self,
        window: &[f32],
        first: usize,
        steps: usize,
        mut emit: impl FnMut(usize, &[f32; GROUPS], &[Lanes]),
    ) {
        let half = GROUPS * UNIT_BLOCKS;
        let from = if self.resumes(window, first) {
            if self.ran == first + 1 {
                // Step t wrote the half (t + 1) % 2 of the state buffers.
                let written = self.ran % 2;
                emit(first, &self.y, &self.h[written * half..(written + 1) * half]);
            }
            self.ran
        } else {
            self.start(window);
            0
        };
        self.project(from, steps);
        let (p, n) = (&self.packed, &self.packed.src);
        let (mut cur, mut next) = self.h.split_at_mut(half);
        if from % 2 == 1 {
            // Step t reads the half step t − 1 wrote.
            std::mem::swap(&mut cur, &mut next);
        }
        for t in from..steps {
            for (g, y) in self.y.iter_mut().enumerate() {
                let units = g * UNIT_BLOCKS..(g + 1) * UNIT_BLOCKS;
                let xp = &self.xp[(t * GROUPS + g) * ROW_BLOCKS..(t * GROUPS + g + 1) * ROW_BLOCKS];
                let (h, h_next, c) = (&cur[units.clone()], &mut next[units.clone()], &mut self.c[units]);
                let gates = &mut self.gates;
                match self.isa {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: Avx2Fma is only ever chosen after `available()` said yes.
                    Isa::Avx2Fma => unsafe {
                        crate::x86::preact(p.w_h(g), h, xp, gates);
                        crate::x86::cell(gates, c, h_next);
                    },
                    _ => {
                        scalar::preact(p.w_h(g), h, xp, gates);
                        scalar::cell(gates, c, h_next);
                    }
                }
                let dot: f32 = flat(h_next)
                    .iter()
                    .zip(&n.head_w[g * HIDDEN..(g + 1) * HIDDEN])
                    .map(|(h, w)| h * w)
                    .sum();
                *y = (dot + n.head_b[g]) * n.output_std[g] + n.output_mean[g];
            }
            if t >= first {
                emit(t, &self.y, next);
            }
            std::mem::swap(&mut cur, &mut next);
        }
        self.steps_run += (steps - from) as u64;
        self.ran = steps;
    }

    /// Whether the state holds the steps before row `first` (and at most row `first` itself)
    /// of this very window.
    fn resumes(&self, window: &[f32], first: usize) -> bool {
        self.ran > 0
            && self.ran <= first + 1
            && self
                .seen
                .iter()
                .zip(window)
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// A new window: normalised, its copy kept, the state zeroed.
    fn start(&mut self, window: &[f32]) {
        let n = &self.packed.src;
        for (t, (x, w)) in self.x.iter_mut().zip(window).enumerate() {
            let i = t % INPUTS;
            *x = (w - n.input_mean[i]) / n.input_std[i];
        }
        self.seen.copy_from_slice(window);
        self.ran = 0;
        self.c.fill(Lanes::default());
        self.h.fill(Lanes::default());
    }

    /// The input projections of steps `from..to`.
    fn project(&mut self, from: usize, to: usize) {
        if from >= to {
            return;
        }
        let p = &self.packed;
        let stride = GROUPS * ROW_BLOCKS;
        let (x, steps) = (&self.x[from * INPUTS..], to - from);
        for g in 0..GROUPS {
            for b in 0..ROW_BLOCKS {
                let (w_x, bias) = p.w_x(g, b);
                let out = &mut self.xp[from * stride + g * ROW_BLOCKS + b..];
                match self.isa {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: as in `run`.
                    Isa::Avx2Fma => unsafe { crate::x86::project(w_x, bias, x, steps, out, stride) },
                    _ => scalar::project(w_x, bias, x, steps, out, stride),
                }
            }
        }
    }
}

fn check_windows(windows: &[f32]) -> Result<usize, KernelError> {
    let per = STEPS * INPUTS;
    if windows.is_empty() || !windows.len().is_multiple_of(per) {
        return Err(KernelError::Window { got: windows.len() });
    }
    Ok(per)
}
