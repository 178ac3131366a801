//! One group (one LSTM and its head) on a batch: the forward pass keeping what the backward
//! pass needs, then the backward pass through time. Buffers are laid out step first,
//! (T, B, ·), so each step's rows are contiguous for the GEMMs.

use crate::gemm::{gemm, View};
use crate::packed::Packed;
use crate::{Dims, GroupGrads, GroupParams};

/// A thread's buffers, reused across its groups; sized for the largest batch it has had, a
/// smaller one using the front of each.
pub(crate) struct Workspace {
    d: Dims,
    steps: usize,
    windows: usize,
    /// (T, B, 4H): the gates' pre-activations, then their activations (i, f, g, o).
    gates: Vec<f32>,
    /// (T + 1, B, H): the hidden states, step 0 the zero initial state.
    h: Vec<f32>,
    /// (T + 1, B, H): the cell states, likewise.
    c: Vec<f32>,
    /// (T, B, H): tanh of the cell states.
    tanh_c: Vec<f32>,
    /// (T, B, 4H): the gradient of the pre-activations.
    dz: Vec<f32>,
    /// (T, B, I + H): each step's inputs beside the hidden state before it, for the weights'
    /// gradients ([`weight_grads`]).
    xh: Vec<f32>,
    /// (I + H, 4H): [`weight_grads`]' product, the transpose of [`W_ih` `W_hh`]'s gradient.
    dw: Vec<f32>,
    /// (4H): the two biases added.
    bias: Vec<f32>,
    /// (B): one step's head outputs.
    out: Vec<f32>,
    /// (B, H): the gradients of h and c flowing back from the next step.
    dh: Vec<f32>,
    dc: Vec<f32>,
    /// (4H): 1 on the σ gates, 2 on the cell gate ([`activate`]).
    gate_scale: Vec<f32>,
    /// The weights packed once a batch ([`pack`]) where the CPU runs [`Packed`]'s products;
    /// else all three go through [`gemm`].
    packed: Option<Panels>,
    /// Whether [`pack`] packed the backward product's panels too.
    backward_packed: bool,
}

impl Workspace {
    /// Whether it holds a batch of `b` windows of `t` steps of this model.
    pub fn fits(&self, d: Dims, b: usize, t: usize) -> bool {
        self.d == d && self.steps == t && self.windows >= b
    }

    pub fn new(d: Dims, b: usize, t: usize) -> Workspace {
        let (h, h4) = (d.hidden, d.gates());
        Workspace {
            d,
            steps: t,
            windows: b,
            gates: vec![0.0; t * b * h4],
            h: vec![0.0; (t + 1) * b * h],
            c: vec![0.0; (t + 1) * b * h],
            tanh_c: vec![0.0; t * b * h],
            dz: vec![0.0; t * b * h4],
            xh: vec![0.0; t * b * (d.inputs + h)],
            dw: vec![0.0; (d.inputs + h) * h4],
            bias: vec![0.0; h4],
            out: vec![0.0; b],
            dh: vec![0.0; b * h],
            dc: vec![0.0; b * h],
            gate_scale: (0..h4).map(|k| if k / h == 2 { 2.0 } else { 1.0 }).collect(),
            packed: Packed::available().then(|| Panels {
                input: Packed::new(),
                forward: Packed::new(),
                backward: Packed::new(),
            }),
            backward_packed: false,
        }
    }
}

/// A group's weights as [`Packed`] panels for its products.
pub(crate) struct Panels {
    /// `W_ih`ᵀ: every step's input part at once.
    input: Packed,
    /// `W_hh`ᵀ: a step's recurrent part.
    forward: Packed,
    /// `W_hh`: dh from a step's dz.
    backward: Packed,
}

/// (B, T, W) → (T, B, W) into `out`.
pub(crate) fn steps_first(x: &[f32], (b, t, w): (usize, usize, usize), out: &mut [f32]) {
    for bi in 0..b {
        for ti in 0..t {
            out[(ti * b + bi) * w..(ti * b + bi + 1) * w]
                .copy_from_slice(&x[(bi * t + ti) * w..(bi * t + ti + 1) * w]);
        }
    }
}

/// The head's output at step `ti` for every window of the batch, into `out` (B): `head_w · h`
/// plus `head_x · (the last inputs)` plus `head_b`, each dot product summed in order from −0.0
/// as `Iterator::sum` does; `x` is (T, B, I), `hs` the step's hidden states (B, H). Eight
/// windows' sums at once: one window's 50 dependent additions waited on each other, 10 % of
/// the native engine's time (BENCHMARKS.md, "Session 23").
fn heads(d: Dims, p: &GroupParams, x: &[f32], (ti, b): (usize, usize), hs: &[f32], out: &mut [f32]) {
    const LANES: usize = 8;
    let (h, i) = (d.hidden, d.inputs);
    for (lane0, out) in (0..b).step_by(LANES).zip(out[..b].chunks_mut(LANES)) {
        let n = out.len();
        let mut acc = [-0.0f32; LANES];
        for (k, w) in p.head_w.iter().enumerate() {
            for (j, a) in acc[..n].iter_mut().enumerate() {
                *a += w * hs[(lane0 + j) * h + k];
            }
        }
        let mut direct = [-0.0f32; LANES];
        for (k, w) in p.head_x.iter().enumerate() {
            for (j, a) in direct[..n].iter_mut().enumerate() {
                *a += w * x[(ti * b + lane0 + j) * i + i - d.direct + k];
            }
        }
        for (j, o) in out.iter_mut().enumerate() {
            *o = p.head_b + acc[j] + direct[j];
        }
    }
}

/// Packs the group's weights where the CPU runs [`Packed`]'s products, once for every chunk of
/// a batch: the input and forward products' panels, and with `backward` the backward
/// product's (validation runs none).
pub(crate) fn pack(d: Dims, p: &GroupParams, ws: &mut Workspace, backward: bool) {
    if let Some(panels) = &mut ws.packed {
        panels.input.transposed(p.w_ih, d.inputs, d.gates());
        panels.forward.transposed(p.w_hh, d.hidden, d.gates());
        if backward {
            panels.backward.rows(p.w_hh, d.gates(), d.hidden);
        }
    }
    ws.backward_packed = backward;
}

/// Group `g`'s forward pass and its sum of squared errors, after [`pack`] of the same weights
/// (with `backward` when `grad` is given); with `grad`, the backward pass too,
/// its gradients written into `grad` (scaled so they are those of the mean: `scale` = 2 /
/// (B·T·G)). `x` is (T, B, I) ([`steps_first`]), `y` (B, T, G).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    d: Dims,
    p: &GroupParams,
    g: usize,
    x: &[f32],
    y: &[f32],
    (b, t): (usize, usize),
    (scale, grad): (f32, Option<(&mut GroupGrads, bool)>),
    ws: &mut Workspace,
) -> f64 {
    let h = d.hidden;
    debug_assert!(
        grad.is_none() || ws.backward_packed,
        "pack(backward) before a backward pass"
    );
    forward(d, p, x, (b, t), ws);
    let Some((grad, add)) = grad else {
        // In the backward pass's order, so both give the same sum.
        let mut sse = 0.0f64;
        for ti in (0..t).rev() {
            let hs = &ws.h[(ti + 1) * b * h..(ti + 2) * b * h];
            heads(d, p, x, (ti, b), hs, &mut ws.out);
            for bi in 0..b {
                let e = ws.out[bi] - y[(bi * t + ti) * d.groups + g];
                sse += (e as f64) * (e as f64);
            }
        }
        return sse;
    };
    backward(d, p, g, (x, y), (b, t), (scale, add), grad, ws)
}

/// The backward pass through time after [`forward`]; the sum of squared errors. With `add`
/// the gradients are added to `grad` (a later chunk of the batch), else written.
#[allow(clippy::too_many_arguments)]
fn backward(
    d: Dims,
    p: &GroupParams,
    g: usize,
    (x, y): (&[f32], &[f32]),
    (b, t): (usize, usize),
    (scale, add): (f32, bool),
    grad: &mut GroupGrads,
    ws: &mut Workspace,
) -> f64 {
    let (h, h4, i) = (d.hidden, d.gates(), d.inputs);
    // The head at every step, the error and its gradient; dh starts as the head's share.
    let mut sse = 0.0f64;
    if !add {
        grad.head_w.fill(0.0);
        grad.head_x.fill(0.0);
        *grad.head_b = 0.0;
        grad.b_ih.fill(0.0);
    }
    ws.dh[..b * h].fill(0.0);
    ws.dc[..b * h].fill(0.0);
    for ti in (0..t).rev() {
        heads(
            d,
            p,
            x,
            (ti, b),
            &ws.h[(ti + 1) * b * h..(ti + 2) * b * h],
            &mut ws.out,
        );
        for bi in 0..b {
            let hs = &ws.h[((ti + 1) * b + bi) * h..((ti + 1) * b + bi + 1) * h];
            let e = ws.out[bi] - y[(bi * t + ti) * d.groups + g];
            sse += (e as f64) * (e as f64);
            let dy = scale * e;
            *grad.head_b += dy;
            for (gw, hv) in grad.head_w.iter_mut().zip(hs) {
                *gw += dy * hv;
            }
            let row = (ti * b + bi) * i;
            for (gx, xv) in grad.head_x.iter_mut().zip(&x[row + i - d.direct..row + i]) {
                *gx += dy * xv;
            }
            for (dh, w) in ws.dh[bi * h..(bi + 1) * h].iter_mut().zip(p.head_w) {
                *dh += dy * w;
            }
        }
        step_back(d, ws, ti, b);
        // dh for step ti - 1: the recurrent weights carry dz back (dh = dz · W_hh).
        let dz_t = &ws.dz[ti * b * h4..(ti + 1) * b * h4];
        match &ws.packed {
            Some(panels) => panels.backward.product(dz_t, b, &mut ws.dh[..b * h]),
            None => gemm(
                1.0,
                (dz_t, View::rows(b, h4)),
                (p.w_hh, View::rows(h4, h)),
                1.0,
                (&mut ws.dh[..b * h], View::rows(b, h)),
            ),
        }
    }
    // The weights' gradients over every step at once: dW = dzᵀ · (inputs of that step).
    weight_grads(d, x, (b, t), add, grad, ws);
    add_rows(grad.b_ih, &ws.dz[..t * b * h4]);
    grad.b_hh.copy_from_slice(grad.b_ih);
    sse
}

fn forward(d: Dims, p: &GroupParams, x: &[f32], (b, t): (usize, usize), ws: &mut Workspace) {
    let (h, h4, i) = (d.hidden, d.gates(), d.inputs);
    // Every step's input part at once, with both biases: gates = x · W_ihᵀ + b.
    for ((v, bi), bh) in ws.bias.iter_mut().zip(p.b_ih).zip(p.b_hh) {
        *v = bi + bh;
    }
    for row in ws.gates[..t * b * h4].chunks_exact_mut(h4) {
        row.copy_from_slice(&ws.bias);
    }
    match &ws.packed {
        Some(panels) => panels.input.product(x, t * b, &mut ws.gates),
        None => gemm(
            1.0,
            (x, View::rows(t * b, i)),
            (p.w_ih, View::transposed(h4, i)),
            1.0,
            (&mut ws.gates, View::rows(t * b, h4)),
        ),
    }
    ws.h[..b * h].fill(0.0);
    ws.c[..b * h].fill(0.0);
    for ti in 0..t {
        let (done, rest) = ws.h.split_at_mut((ti + 1) * b * h);
        let h_prev = &done[ti * b * h..];
        let gates = &mut ws.gates[ti * b * h4..(ti + 1) * b * h4];
        match &ws.packed {
            Some(panels) => panels.forward.product(h_prev, b, gates),
            None => gemm(
                1.0,
                (h_prev, View::rows(b, h)),
                (p.w_hh, View::transposed(h4, h)),
                1.0,
                (gates, View::rows(b, h4)),
            ),
        }
        let (c_done, c_rest) = ws.c.split_at_mut((ti + 1) * b * h);
        let c_prev = &c_done[ti * b * h..];
        let (h_next, c_next) = (&mut rest[..b * h], &mut c_rest[..b * h]);
        let tanh_c = &mut ws.tanh_c[ti * b * h..(ti + 1) * b * h];
        let cells = Cells {
            c_prev,
            c: c_next,
            tanh_c,
            h: h_next,
        };
        activate(gates, cells, &ws.gate_scale);
    }
}

/// `W_ih`'s and `W_hh`'s gradients of a chunk, dzᵀ · [x h] over its T·B rows, as one product:
/// [x h]ᵀ dz (I + H × 4H) in `ws.dw`, then into `grad` (added to it with `add`, which the product
/// does itself, from `grad`'s values, so the sums are the two products' own). Two products were
/// slower: matrixmultiply's kernel is 16 columns wide and `W_ih`'s gradient has 8 (BENCHMARKS.md,
/// "Session 23").
fn weight_grads(
    d: Dims,
    x: &[f32],
    (b, t): (usize, usize),
    add: bool,
    grad: &mut GroupGrads,
    ws: &mut Workspace,
) {
    let (h, h4, i) = (d.hidden, d.gates(), d.inputs);
    let (rows, k) = (t * b, i + h);
    let xh = &mut ws.xh[..rows * k];
    for (r, row) in xh.chunks_exact_mut(k).enumerate() {
        row[..i].copy_from_slice(&x[r * i..(r + 1) * i]);
        row[i..].copy_from_slice(&ws.h[r * h..(r + 1) * h]);
    }
    let dw = &mut ws.dw[..k * h4];
    let (dw_ih, dw_hh) = dw.split_at_mut(i * h4);
    if add {
        transpose_into((&*grad.w_ih, h4, i), dw_ih);
        transpose_into((&*grad.w_hh, h4, h), dw_hh);
    }
    gemm(
        1.0,
        (xh, View::transposed(rows, k)),
        (&ws.dz[..rows * h4], View::rows(rows, h4)),
        if add { 1.0 } else { 0.0 },
        (&mut *dw, View::rows(k, h4)),
    );
    let (dw_ih, dw_hh) = dw.split_at(i * h4);
    transpose_into((dw_ih, i, h4), grad.w_ih);
    transpose_into((dw_hh, h, h4), grad.w_hh);
}

/// Adds every row of `rows` (each `sum.len()` wide) to `sum`, one after another: 16 columns at
/// a time on AVX-512 where the CPU has it, 8 on AVX2 (the same additions in the same order),
/// else as written, which the compiler makes 4 wide.
fn add_rows(sum: &mut [f32], rows: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { add_rows_avx512(sum, rows) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { add_rows_avx2(sum, rows) };
    }
    add_rows_portable(sum, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_rows_avx2(sum: &mut [f32], rows: &[f32]) {
    add_rows_portable(sum, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn add_rows_avx512(sum: &mut [f32], rows: &[f32]) {
    add_rows_portable(sum, rows)
}

#[inline(always)]
fn add_rows_portable(sum: &mut [f32], rows: &[f32]) {
    for row in rows.chunks_exact(sum.len()) {
        for (s, v) in sum.iter_mut().zip(row) {
            *s += v;
        }
    }
}

/// The transpose of a row-major `rows` × `cols` matrix into `out` (`cols` × `rows`).
fn transpose_into((m, rows, cols): (&[f32], usize, usize), out: &mut [f32]) {
    for (r, row) in m.chunks_exact(cols).take(rows).enumerate() {
        for (c, v) in row.iter().enumerate() {
            out[c * rows + r] = *v;
        }
    }
}

/// One step's cells, every window's after the one before, written by [`activate`].
struct Cells<'a> {
    c_prev: &'a [f32],
    c: &'a mut [f32],
    tanh_c: &'a mut [f32],
    h: &'a mut [f32],
}

/// The gates' activations in place (σ, σ, tanh, σ: `dyad_activations`, the robot kernel's own)
/// and the cell and hidden state from them, for every window of a step: on AVX2 + FMA where the
/// CPU has them (the same operations, only wider; no multiply-add is fused, as Rust never
/// contracts), else as written.
fn activate(z: &mut [f32], cells: Cells, scale: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { activate_avx512(z, cells, scale) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { activate_avx2(z, cells, scale) };
    }
    activate_portable(z, cells, scale)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn activate_avx512(z: &mut [f32], cells: Cells, scale: &[f32]) {
    activate_portable(z, cells, scale)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn activate_avx2(z: &mut [f32], cells: Cells, scale: &[f32]) {
    activate_portable(z, cells, scale)
}

/// `scale` is 1 on the σ gates and 2 on the cell gate: σ(s·x) over a window's 4H gates in one
/// loop (a multiple of the vector width), then tanh(x) = 2σ(2x) − 1 on the cell gate, which is
/// `dyad_activations::tanh`'s arithmetic exactly (doubling is exact); tanh of the new cell
/// states over the whole step at once.
#[inline(always)]
fn activate_portable(z: &mut [f32], cells: Cells, scale: &[f32]) {
    use dyad_activations::{exp, tanh};
    let h4 = scale.len();
    let h = h4 / 4;
    for (zw, (c_prev, c_out)) in z
        .chunks_exact_mut(h4)
        .zip(cells.c_prev.chunks_exact(h).zip(cells.c.chunks_exact_mut(h)))
    {
        let zw = &mut zw[..h4];
        for (v, s) in zw.iter_mut().zip(scale) {
            *v = 1.0 / (1.0 + exp(-(s * *v)));
        }
        let (i, rest) = zw.split_at_mut(h);
        let (f, rest) = rest.split_at_mut(h);
        let (g, _) = rest.split_at_mut(h);
        let (c_prev, c_out) = (&c_prev[..h], &mut c_out[..h]);
        for k in 0..h {
            g[k] = 2.0 * g[k] - 1.0;
            c_out[k] = f[k] * c_prev[k] + i[k] * g[k];
        }
    }
    for (tc, c) in cells.tanh_c.iter_mut().zip(cells.c.iter()) {
        *tc = tanh(*c);
    }
    for (zw, (hs, tc)) in z
        .chunks_exact(h4)
        .zip(cells.h.chunks_exact_mut(h).zip(cells.tanh_c.chunks_exact(h)))
    {
        let o = &zw[3 * h..4 * h];
        for ((hv, o), tc) in hs.iter_mut().zip(o).zip(tc) {
            *hv = o * tc;
        }
    }
}

/// From dh (the head's and the next step's) and dc (the next step's) at step `ti`: the
/// pre-activations' gradient dz, and dc for the step before; dh is then cleared for the
/// recurrent product to fill.
fn step_back(d: Dims, ws: &mut Workspace, ti: usize, b: usize) {
    let (h, h4) = (d.hidden, d.gates());
    let cells = Back {
        a: &ws.gates[ti * b * h4..(ti + 1) * b * h4],
        c_prev: &ws.c[ti * b * h..(ti + 1) * b * h],
        tanh_c: &ws.tanh_c[ti * b * h..(ti + 1) * b * h],
        dh: &mut ws.dh[..b * h],
        dc: &mut ws.dc[..b * h],
        dz: &mut ws.dz[ti * b * h4..(ti + 1) * b * h4],
    };
    back(h, cells);
}

/// One step's cells, every window's after the one before (`a` and `dz` 4H a window, the rest
/// H), for [`back`].
struct Back<'a> {
    a: &'a [f32],
    c_prev: &'a [f32],
    tanh_c: &'a [f32],
    dh: &'a mut [f32],
    dc: &'a mut [f32],
    dz: &'a mut [f32],
}

/// [`back_portable`] on AVX2 + FMA where the CPU has them (only wider: no multiply-add is
/// fused), else as written.
fn back(h: usize, c: Back) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { back_avx2(h, c.a, c.c_prev, c.tanh_c, c.dh, c.dc, c.dz) };
    }
    back_portable(h, c.a, c.c_prev, c.tanh_c, c.dh, c.dc, c.dz)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn back_avx2(
    h: usize,
    a: &[f32],
    c_prev: &[f32],
    tanh_c: &[f32],
    dh: &mut [f32],
    dc: &mut [f32],
    dz: &mut [f32],
) {
    back_portable(h, a, c_prev, tanh_c, dh, dc, dz)
}

/// The slices are parameters, not a struct's fields, so the compiler knows they do not
/// overlap (`&mut` arguments are `noalias`): with them as fields the loop stayed scalar, 15 % of
/// the native engine's time (BENCHMARKS.md, "Session 23"). Each window is sliced to the hidden
/// size first, so the loop has no bounds checks.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn back_portable(
    h: usize,
    a: &[f32],
    c_prev: &[f32],
    tanh_c: &[f32],
    dh: &mut [f32],
    dc: &mut [f32],
    dz: &mut [f32],
) {
    for w in 0..dh.len() / h {
        let j = w * h..(w + 1) * h;
        let g4 = w * 4 * h..(w + 1) * 4 * h;
        back_window(
            &a[g4.clone()],
            (&c_prev[j.clone()], &tanh_c[j.clone()]),
            (&mut dh[j.clone()], &mut dc[j]),
            &mut dz[g4],
        );
    }
}

#[inline(always)]
fn back_window(
    a: &[f32],
    (c_prev, tanh_c): (&[f32], &[f32]),
    (dh, dc): (&mut [f32], &mut [f32]),
    dz: &mut [f32],
) {
    let h = dh.len();
    let (ig, rest) = a.split_at(h);
    let (fg, rest) = rest.split_at(h);
    let (gg, og) = rest.split_at(h);
    let og = &og[..h];
    let (dzi, rest) = dz.split_at_mut(h);
    let (dzf, rest) = rest.split_at_mut(h);
    let (dzg, dzo) = rest.split_at_mut(h);
    let dzo = &mut dzo[..h];
    let (c_prev, tanh_c, dc) = (&c_prev[..h], &tanh_c[..h], &mut dc[..h]);
    for k in 0..h {
        let (i, f, g, o) = (ig[k], fg[k], gg[k], og[k]);
        let tc = tanh_c[k];
        let dhk = dh[k];
        let dck = dc[k] + dhk * o * (1.0 - tc * tc);
        dzi[k] = dck * g * i * (1.0 - i);
        dzf[k] = dck * c_prev[k] * f * (1.0 - f);
        dzg[k] = dck * i * (1.0 - g * g);
        dzo[k] = dhk * tc * o * (1.0 - o);
        dc[k] = dck * f;
        dh[k] = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_activations::{sigmoid, tanh};

    /// Eight windows' head sums at once are each window's own in-order dot products bit for
    /// bit, on a batch that is not a multiple of eight, with the identity's direct inputs.
    #[test]
    fn the_heads_are_each_windows_dot_products_bit_for_bit() {
        let d = Dims::with_identity(3);
        let (b, t, ti) = (13usize, 2usize, 1usize);
        let wave = |n: usize, m: usize| -> Vec<f32> {
            (0..n).map(|k| ((k * m) % 1009) as f32 / 317.0 - 1.5).collect()
        };
        let (head_w, head_x) = (wave(d.hidden, 7919), wave(d.direct, 104_729));
        let p = GroupParams {
            w_ih: &[],
            w_hh: &[],
            b_ih: &[],
            b_hh: &[],
            head_w: &head_w,
            head_b: 0.25,
            head_x: &head_x,
        };
        let x = wave(t * b * d.inputs, 31);
        let hs = wave(b * d.hidden, 613);
        let mut out = vec![f32::NAN; b];
        heads(d, &p, &x, (ti, b), &hs, &mut out);
        let dot = |a: &[f32], c: &[f32]| -> f32 { a.iter().zip(c).map(|(u, v)| u * v).sum() };
        for (bi, got) in out.iter().enumerate() {
            let row = (ti * b + bi) * d.inputs;
            let direct = &x[row + d.inputs - d.direct..row + d.inputs];
            let h_bi = &hs[bi * d.hidden..(bi + 1) * d.hidden];
            let want = p.head_b + dot(&head_w, h_bi) + dot(&head_x, direct);
            assert_eq!(got.to_bits(), want.to_bits(), "window {bi}");
        }
    }

    /// The one-pass gates are `dyad_activations`' σ and tanh bit for bit (tanh as 2σ(2x) − 1
    /// with the doubling exact), on both paths the CPU has.
    #[test]
    fn the_gates_in_one_pass_are_the_activations_bit_for_bit() {
        let (b, h) = (3usize, 50usize);
        let h4 = 4 * h;
        let z0: Vec<f32> = (0..b * h4)
            .map(|k| ((k * 7919) % 2001) as f32 / 100.0 - 10.0)
            .collect();
        let c_prev: Vec<f32> = (0..b * h)
            .map(|k| ((k * 104_729) % 401) as f32 / 100.0 - 2.0)
            .collect();
        let scale: Vec<f32> = (0..h4).map(|k| if k / h == 2 { 2.0 } else { 1.0 }).collect();
        let run = |portable: bool| {
            let mut z = z0.clone();
            let (mut c, mut tc, mut hs) = (vec![0.0; b * h], vec![0.0; b * h], vec![0.0; b * h]);
            let cells = Cells {
                c_prev: &c_prev,
                c: &mut c,
                tanh_c: &mut tc,
                h: &mut hs,
            };
            if portable {
                activate_portable(&mut z, cells, &scale);
            } else {
                activate(&mut z, cells, &scale);
            }
            (z, c, tc, hs)
        };
        for (z, c, tc, hs) in [run(true), run(false)] {
            for w in 0..b {
                for k in 0..h {
                    let at = |gate: usize| z0[w * h4 + gate * h + k];
                    let (i, f, g, o) = (sigmoid(at(0)), sigmoid(at(1)), tanh(at(2)), sigmoid(at(3)));
                    let cell = f * c_prev[w * h + k] + i * g;
                    let want = [i, f, g, o, cell, tanh(cell), o * tanh(cell)];
                    let r = w * h4 + k;
                    let j = w * h + k;
                    let got = [z[r], z[r + h], z[r + 2 * h], z[r + 3 * h], c[j], tc[j], hs[j]];
                    assert_eq!(
                        got.map(f32::to_bits),
                        want.map(f32::to_bits),
                        "window {w}, unit {k}"
                    );
                }
            }
        }
    }
}
