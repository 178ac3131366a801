//! The Synthetic Therapist's LSTMs trained on the CPU without libtorch (issue 23): `groups`
//! single-layer LSTMs (`inputs` → `hidden`, zero initial state, PyTorch's gate order input,
//! forget, cell, output) reading the same windows, each with a linear head at every step (on
//! the hidden state and, for the patient's identity, on the last `direct` inputs), and the mean
//! squared error of all their outputs. [`loss_and_grad`] runs the forward pass and the
//! backward pass through time for a batch and returns the loss and every parameter's gradient,
//! laid out as `dyad_lstm::GroupedLstm`'s tensors (PyTorch's per-model `weight_ih_l0` etc.
//! stacked on a group axis), so weights move between the two unchanged; [`Adam`] is libtorch's
//! update. f32 throughout, as libtorch trains; the products are matrixmultiply's GEMM (AVX2 and
//! FMA where the CPU has them, found at run time), those on the weights with the weights packed
//! once a batch where it has AVX2 + FMA or AVX-512F (the same bits), the groups shared out over
//! threads, each group's batch computed [`CHUNK_WINDOWS`] windows at a time so that its pass
//! stays in cache.

mod adam;
mod gemm;
mod group;
mod packed;

pub use adam::Adam;

/// The model's sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    pub groups: usize,
    pub inputs: usize,
    pub hidden: usize,
    /// The last `direct` inputs also go straight to each head (the identity's one-hot: a learnt
    /// bias per patient on every output); 0 for the paper's model.
    pub direct: usize,
}

impl Dims {
    /// The Synthetic Therapist's: eight LSTMs, 8 → 50.
    pub const ST: Dims = Dims {
        groups: 8,
        inputs: 8,
        hidden: 50,
        direct: 0,
    };

    /// The ST model with the patient's identity among `patients` known ones: their one-hot as
    /// more inputs of every gate and of every head.
    pub fn with_identity(patients: usize) -> Dims {
        Dims {
            inputs: Dims::ST.inputs + patients,
            direct: patients,
            ..Dims::ST
        }
    }

    fn gates(self) -> usize {
        4 * self.hidden
    }
}

/// Every parameter (or gradient, or Adam moment) of the model, each group's after the one
/// before: `w_ih` (G, 4H, I), `w_hh` (G, 4H, H), `b_ih` and `b_hh` (G, 4H), `head_w` (G, H),
/// `head_b` (G), `head_x` (G, direct). The first six are `dyad_lstm_weights::LstmWeights`'
/// trainable fields at the robot's sizes; these are any sizes, and the identity's.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub w_ih: Vec<f32>,
    pub w_hh: Vec<f32>,
    pub b_ih: Vec<f32>,
    pub b_hh: Vec<f32>,
    pub head_w: Vec<f32>,
    pub head_b: Vec<f32>,
    pub head_x: Vec<f32>,
}

/// The tensors' names, in [`Params::tensors`]' order.
pub const NAMES: [&str; 7] = ["w_ih", "w_hh", "b_ih", "b_hh", "head_w", "head_b", "head_x"];

impl Params {
    pub fn zeros(d: Dims) -> Params {
        let (g, h4) = (d.groups, d.gates());
        Params {
            w_ih: vec![0.0; g * h4 * d.inputs],
            w_hh: vec![0.0; g * h4 * d.hidden],
            b_ih: vec![0.0; g * h4],
            b_hh: vec![0.0; g * h4],
            head_w: vec![0.0; g * d.hidden],
            head_b: vec![0.0; g],
            head_x: vec![0.0; g * d.direct],
        }
    }

    /// The six tensors in the order above.
    pub fn tensors(&self) -> [&[f32]; 7] {
        [
            &self.w_ih,
            &self.w_hh,
            &self.b_ih,
            &self.b_hh,
            &self.head_w,
            &self.head_b,
            &self.head_x,
        ]
    }

    pub fn tensors_mut(&mut self) -> [&mut Vec<f32>; 7] {
        [
            &mut self.w_ih,
            &mut self.w_hh,
            &mut self.b_ih,
            &mut self.b_hh,
            &mut self.head_w,
            &mut self.head_b,
            &mut self.head_x,
        ]
    }

    fn check(&self, d: Dims, what: &'static str) -> Result<(), BpttError> {
        let want = Params::zeros(d);
        for ((got, want), name) in self.tensors().iter().zip(want.tensors()).zip(NAMES) {
            if got.len() != want.len() {
                return Err(BpttError::Shape {
                    what,
                    name,
                    got: got.len(),
                    want: want.len(),
                });
            }
        }
        Ok(())
    }

    /// Group `g`'s slices.
    fn group(&self, d: Dims, g: usize) -> GroupParams<'_> {
        let (h4, h, i) = (d.gates(), d.hidden, d.inputs);
        GroupParams {
            w_ih: &self.w_ih[g * h4 * i..(g + 1) * h4 * i],
            w_hh: &self.w_hh[g * h4 * h..(g + 1) * h4 * h],
            b_ih: &self.b_ih[g * h4..(g + 1) * h4],
            b_hh: &self.b_hh[g * h4..(g + 1) * h4],
            head_w: &self.head_w[g * h..(g + 1) * h],
            head_b: self.head_b[g],
            head_x: &self.head_x[g * d.direct..(g + 1) * d.direct],
        }
    }
}

struct GroupParams<'a> {
    w_ih: &'a [f32],
    w_hh: &'a [f32],
    b_ih: &'a [f32],
    b_hh: &'a [f32],
    head_w: &'a [f32],
    head_b: f32,
    head_x: &'a [f32],
}

/// One group's gradients, written by one thread.
struct GroupGrads<'a> {
    w_ih: &'a mut [f32],
    w_hh: &'a mut [f32],
    b_ih: &'a mut [f32],
    b_hh: &'a mut [f32],
    head_w: &'a mut [f32],
    head_b: &'a mut f32,
    head_x: &'a mut [f32],
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum BpttError {
    #[error("{what}.{name} has {got} values, the model's shape needs {want}")]
    Shape {
        what: &'static str,
        name: &'static str,
        got: usize,
        want: usize,
    },
    #[error("the head reads the last {direct} of {inputs} inputs directly: it can read at most all of them")]
    Direct { direct: usize, inputs: usize },
    #[error("{what} has {got} values, a batch of {batch} windows of {steps} steps needs {want}")]
    Batch {
        what: &'static str,
        got: usize,
        batch: usize,
        steps: usize,
        want: usize,
    },
}

/// A batch: `x` (B, T, I) inputs and `y` (B, T, G) targets, both as training sees them
/// (normalised).
pub struct Batch<'a> {
    pub x: &'a [f32],
    pub y: &'a [f32],
    pub windows: usize,
    pub steps: usize,
}

/// The buffers of [`loss_and_grad`] and [`loss`], kept between batches so a training loop
/// allocates (and the kernel zeroes pages) once rather than at every step; a batch smaller than
/// the largest seen so far uses the front of them.
#[derive(Default)]
pub struct Scratch {
    workspaces: Vec<group::Workspace>,
    /// The batch's inputs step first.
    x_steps: Vec<f32>,
}

/// The windows of a batch a group computes at a time. The windows of a batch are independent
/// until their gradients are summed, so a group runs its forward and backward pass on a chunk
/// of them after another, adding up the gradients: what a pass keeps for the backward pass (the
/// gates, their gradient and the states of every step: 7 MB for 64 windows of 50 steps of the
/// ST model, 28 MB for a batch of 256) then stays in the cache rather than streaming from
/// memory. 64 was the fastest of 16–256 (BENCHMARKS.md, "Session 22").
pub const CHUNK_WINDOWS: usize = 64;

/// The batch's chunks: (first window, windows).
fn chunks(b: usize) -> Vec<(usize, usize)> {
    let c = CHUNK_WINDOWS.min(b.max(1));
    (0..b.div_ceil(c)).map(|k| (k * c, c.min(b - k * c))).collect()
}

/// The mean squared error of the model's outputs on the batch (over windows, steps and groups,
/// as `mse_loss(.., Mean)`) and its gradient in `grads` (overwritten), the groups computed on
/// up to `threads` threads.
pub fn loss_and_grad(
    d: Dims,
    p: &Params,
    batch: &Batch,
    grads: &mut Params,
    scratch: &mut Scratch,
    threads: usize,
) -> Result<f64, BpttError> {
    grads.check(d, "grads")?;
    let parts = chunks(batch.windows);
    checked(d, p, batch, &parts, &mut scratch.x_steps)?;
    let x_steps = &scratch.x_steps;
    let (b, t) = (batch.windows, batch.steps);
    let scale = 2.0 / (b * t * d.groups) as f32;
    let items = split_grads(d, grads).into_iter().map(Some).collect();
    let widest = parts.iter().map(|c| c.1).max().unwrap_or(0);
    let sums = over_groups(
        d,
        (widest, t),
        items,
        &mut scratch.workspaces,
        threads,
        &|g, grad, ws| {
            let mut grad = grad.expect("every group has its gradients");
            let mut sse = 0.0;
            group::pack(d, &p.group(d, g), ws, true);
            for (k, &(first, n)) in parts.iter().enumerate() {
                let (x, y) = chunk_of(d, batch, first, n, x_steps);
                sse += group::run(
                    d,
                    &p.group(d, g),
                    g,
                    x,
                    y,
                    (n, t),
                    (scale, Some((&mut grad, k > 0))),
                    ws,
                );
            }
            sse
        },
    );
    Ok(sums.iter().sum::<f64>() / (b * t * d.groups) as f64)
}

/// The chunk's inputs (step first) and targets.
fn chunk_of<'a>(
    d: Dims,
    batch: &'a Batch,
    first: usize,
    n: usize,
    x_steps: &'a [f32],
) -> (&'a [f32], &'a [f32]) {
    let t = batch.steps;
    let x = &x_steps[first * t * d.inputs..(first + n) * t * d.inputs];
    let y = &batch.y[first * t * d.groups..(first + n) * t * d.groups];
    (x, y)
}

/// The mean squared error of the model's outputs on the batch, without gradients (validation).
pub fn loss(
    d: Dims,
    p: &Params,
    batch: &Batch,
    scratch: &mut Scratch,
    threads: usize,
) -> Result<f64, BpttError> {
    let parts = chunks(batch.windows);
    checked(d, p, batch, &parts, &mut scratch.x_steps)?;
    let x_steps = &scratch.x_steps;
    let (b, t) = (batch.windows, batch.steps);
    let widest = parts.iter().map(|c| c.1).max().unwrap_or(0);
    let items: Vec<Option<GroupGrads>> = (0..d.groups).map(|_| None).collect();
    let sums = over_groups(
        d,
        (widest, t),
        items,
        &mut scratch.workspaces,
        threads,
        &|g, _, ws| {
            let mut sse = 0.0;
            group::pack(d, &p.group(d, g), ws, false);
            for &(first, n) in &parts {
                let (x, y) = chunk_of(d, batch, first, n, x_steps);
                sse += group::run(d, &p.group(d, g), g, x, y, (n, t), (0.0, None), ws);
            }
            sse
        },
    );
    Ok(sums.iter().sum::<f64>() / (b * t * d.groups) as f64)
}

/// The shapes checked; each chunk's inputs step first into `x_steps`, one chunk after another.
fn checked(
    d: Dims,
    p: &Params,
    batch: &Batch,
    parts: &[(usize, usize)],
    x_steps: &mut Vec<f32>,
) -> Result<(), BpttError> {
    if d.direct > d.inputs {
        return Err(BpttError::Direct {
            direct: d.direct,
            inputs: d.inputs,
        });
    }
    p.check(d, "params")?;
    let (b, t) = (batch.windows, batch.steps);
    for (what, got, width) in [("x", batch.x.len(), d.inputs), ("y", batch.y.len(), d.groups)] {
        if got != b * t * width {
            return Err(BpttError::Batch {
                what,
                got,
                batch: b,
                steps: t,
                want: b * t * width,
            });
        }
    }
    x_steps.resize(batch.x.len(), 0.0);
    let i = d.inputs;
    for &(first, n) in parts {
        let (from, to) = (first * t * i, (first + n) * t * i);
        group::steps_first(&batch.x[from..to], (n, t, i), &mut x_steps[from..to]);
    }
    Ok(())
}

type GroupFn<'f, T> = dyn Fn(usize, T, &mut group::Workspace) -> f64 + Sync + 'f;

/// `f(g, items[g], workspace)` for every group, the groups shared out in order over up to
/// `threads` threads (each group on one thread, so the result does not depend on how many);
/// each group's returned sum, in group order.
fn over_groups<T: Send>(
    d: Dims,
    (b, t): (usize, usize),
    items: Vec<T>,
    workspaces: &mut Vec<group::Workspace>,
    threads: usize,
    f: &GroupFn<'_, T>,
) -> Vec<f64> {
    let threads = threads.clamp(1, d.groups.max(1));
    let per_thread = d.groups.div_ceil(threads).max(1);
    let used = d.groups.div_ceil(per_thread);
    workspaces.retain(|w| w.fits(d, b, t));
    while workspaces.len() < used {
        workspaces.push(group::Workspace::new(d, b, t));
    }
    let mut sums = vec![0.0f64; d.groups];
    std::thread::scope(|scope| {
        let mut work = items
            .into_iter()
            .zip(sums.iter_mut())
            .enumerate()
            .collect::<Vec<_>>();
        let mut handles = Vec::new();
        for ws in workspaces.iter_mut().take(used) {
            let take = per_thread.min(work.len());
            let chunk: Vec<_> = work.drain(..take).collect();
            handles.push(scope.spawn(move || {
                for (g, (item, sum)) in chunk {
                    *sum = f(g, item, ws);
                }
            }));
        }
        for h in handles {
            h.join().expect("a group's thread panicked");
        }
    });
    sums
}

/// The gradients cut into each group's slices.
fn split_grads(d: Dims, grads: &mut Params) -> Vec<GroupGrads<'_>> {
    let (h4, h, i) = (d.gates(), d.hidden, d.inputs);
    let mut w_ih = grads.w_ih.chunks_mut(h4 * i);
    let mut w_hh = grads.w_hh.chunks_mut(h4 * h);
    let mut b_ih = grads.b_ih.chunks_mut(h4);
    let mut b_hh = grads.b_hh.chunks_mut(h4);
    let mut head_w = grads.head_w.chunks_mut(h);
    let mut head_b = grads.head_b.iter_mut();
    // One chunk per group even when the head reads no input directly.
    let mut head_x = grads.head_x.chunks_mut(d.direct.max(1));
    (0..d.groups)
        .map(|_| GroupGrads {
            w_ih: w_ih.next().expect("checked length"),
            w_hh: w_hh.next().expect("checked length"),
            b_ih: b_ih.next().expect("checked length"),
            b_hh: b_hh.next().expect("checked length"),
            head_w: head_w.next().expect("checked length"),
            head_b: head_b.next().expect("checked length"),
            head_x: head_x.next().unwrap_or_default(),
        })
        .collect()
}
