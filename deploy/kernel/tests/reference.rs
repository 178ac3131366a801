//! The kernel against a direct f64 transcription of PyTorch's LSTM equations, on seeded random
//! weights of the size the Synthetic Therapist uses (libtorch's own numbers are checked by the
//! node, through the bundles' golden vectors, and by dyad-torchscript's tests on the authors'
//! models, on both instruction sets).

use dyad_kernel::{
    Isa, KernelError, LstmWeights, NativeLstm, WeightsError, GROUPS, HIDDEN, INPUTS, KERNEL_VAR, STEPS,
};
use dyad_tolerance::{KERNEL_ISAS, LSTM_OUTPUT};

/// splitmix64: seeded, dependency-free.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 40) as f32 / (1u64 << 24) as f32)
    }

    fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}

fn weights(seed: u64) -> LstmWeights {
    let mut r = Rng(seed);
    // PyTorch's initialisation range, widened so that gates saturate at times too.
    let k = 2.0 / (HIDDEN as f32).sqrt();
    let g4h = GROUPS * 4 * HIDDEN;
    LstmWeights {
        w_ih: r.vec(g4h * INPUTS, -k, k),
        w_hh: r.vec(g4h * HIDDEN, -k, k),
        b_ih: r.vec(g4h, -k, k),
        b_hh: r.vec(g4h, -k, k),
        head_w: r.vec(GROUPS * HIDDEN, -k, k),
        head_b: r.vec(GROUPS, -k, k),
        input_mean: r.vec(INPUTS, -0.5, 0.5),
        input_std: r.vec(INPUTS, 0.2, 3.0),
        output_mean: r.vec(GROUPS, -0.5, 0.5),
        output_std: r.vec(GROUPS, 0.2, 3.0),
    }
}

fn windows(seed: u64, batch: usize) -> Vec<f32> {
    Rng(seed).vec(batch * STEPS * INPUTS, -4.0, 4.0)
}

/// (B, 50, 8) → (B, 50, 8), in f64, exactly as torch.nn.LSTM documents it.
fn reference(w: &LstmWeights, windows: &[f32]) -> Vec<f64> {
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    let mut out = Vec::new();
    for window in windows.chunks_exact(STEPS * INPUTS) {
        let mut y = vec![0.0f64; STEPS * GROUPS];
        for g in 0..GROUPS {
            let (mut h, mut c) = (vec![0.0f64; HIDDEN], vec![0.0f64; HIDDEN]);
            for t in 0..STEPS {
                let x: Vec<f64> = (0..INPUTS)
                    .map(|i| ((window[t * INPUTS + i] - w.input_mean[i]) / w.input_std[i]) as f64)
                    .collect();
                let pre = |row: usize| -> f64 {
                    let r = g * 4 * HIDDEN + row;
                    let mut a = (w.b_ih[r] + w.b_hh[r]) as f64;
                    a += (0..INPUTS)
                        .map(|i| w.w_ih[r * INPUTS + i] as f64 * x[i])
                        .sum::<f64>();
                    a += (0..HIDDEN)
                        .map(|j| w.w_hh[r * HIDDEN + j] as f64 * h[j])
                        .sum::<f64>();
                    a
                };
                let gates: Vec<[f64; 4]> = (0..HIDDEN)
                    .map(|u| [pre(u), pre(HIDDEN + u), pre(2 * HIDDEN + u), pre(3 * HIDDEN + u)])
                    .collect();
                for (u, [i, f, gg, o]) in gates.into_iter().enumerate() {
                    c[u] = sig(f) * c[u] + sig(i) * gg.tanh();
                    h[u] = sig(o) * c[u].tanh();
                }
                let head: f64 = (0..HIDDEN).map(|j| w.head_w[g * HIDDEN + j] as f64 * h[j]).sum();
                y[t * GROUPS + g] =
                    (head + w.head_b[g] as f64) * w.output_std[g] as f64 + w.output_mean[g] as f64;
            }
        }
        out.extend(y);
    }
    out
}

fn max_diff(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - y).abs())
        .fold(0.0, f64::max)
}

/// `#[test]`s `NAME::portable` and `NAME::avx2` running `body(isa)`; the second says it
/// skipped on a CPU without AVX2 + FMA instead of passing silently.
macro_rules! per_isa {
    ($name:ident, $body:expr) => {
        mod $name {
            use super::*;

            #[test]
            fn portable() {
                $body(Isa::Portable);
            }

            #[test]
            fn avx2() {
                match super::avx2_isa() {
                    Some(isa) => $body(isa),
                    None => eprintln!("skipped: no AVX2+FMA on this CPU"),
                }
            }
        }
    };
}

fn avx2_isa() -> Option<Isa> {
    Isa::Avx2Fma.available().then_some(Isa::Avx2Fma)
}

per_isa!(every_row_matches_the_lstm_equations, |isa: Isa| {
    let w = weights(1);
    let x = windows(2, 3);
    let want = reference(&w, &x);
    let mut k = NativeLstm::with_isa(&w, isa).unwrap();
    let got = k.forward(&x).unwrap();
    let d = max_diff(&got, &want);
    eprintln!("{}: max |diff| {d:.2e} from the f64 equations", isa.name());
    assert!(d < f64::from(LSTM_OUTPUT), "{}: max |diff| {d}", isa.name());
    // A second call starts from a zero state again.
    assert_eq!(k.forward(&x).unwrap(), got, "{}", isa.name());
});

per_isa!(a_row_is_the_same_row_of_the_whole_window, |isa: Isa| {
    let w = weights(3);
    let x = windows(4, 2);
    let mut k = NativeLstm::with_isa(&w, isa).unwrap();
    let full = k.forward(&x).unwrap();
    for row in [0usize, 1, 24, 30, 49] {
        let r = k.row(&x, row).unwrap();
        for b in 0..2 {
            let want = &full[(b * STEPS + row) * GROUPS..(b * STEPS + row + 1) * GROUPS];
            assert_eq!(&r[b * GROUPS..(b + 1) * GROUPS], want, "{} row {row}", isa.name());
        }
        let mut one = [0.0; GROUPS];
        k.row_into(&x[..STEPS * INPUTS], row, &mut one).unwrap();
        assert_eq!(&one[..], &r[..GROUPS]);
    }
    // Rows from a horizon on (the trajectory): the same rows of the whole window.
    for (first, rows) in [(0usize, 1usize), (24, 26), (27, 3), (49, 1)] {
        let mut out = vec![0.0; rows * GROUPS];
        k.rows_into(&x[..STEPS * INPUTS], first, &mut out).unwrap();
        assert_eq!(
            out,
            full[first * GROUPS..(first + rows) * GROUPS],
            "{} rows {first}+{rows}",
            isa.name()
        );
    }
});

per_isa!(
    the_trajectory_after_the_prediction_carries_on_from_its_state,
    |isa: Isa| {
        let w = weights(9);
        let x = windows(10, 2);
        let (a, b) = (&x[..STEPS * INPUTS], &x[STEPS * INPUTS..]);
        let fresh = |first: usize, rows: usize, win: &[f32]| {
            let mut out = vec![0.0; rows * GROUPS];
            NativeLstm::with_isa(&w, isa)
                .unwrap()
                .rows_into(win, first, &mut out)
                .unwrap();
            out
        };
        let mut k = NativeLstm::with_isa(&w, isa).unwrap();
        let mut one = [0.0; GROUPS];
        for (row, first) in [(24usize, 24usize), (24, 27), (0, 0), (49, 49), (10, 11)] {
            k.row_into(a, row, &mut one).unwrap();
            let before = k.steps_run();
            let rows = STEPS - first;
            let mut out = vec![0.0; rows * GROUPS];
            k.rows_into(a, first, &mut out).unwrap();
            assert_eq!(
                out,
                fresh(first, rows, a),
                "{} row {row} then rows {first}..",
                isa.name()
            );
            assert_eq!(
                k.steps_run() - before,
                (STEPS - row - 1) as u64,
                "{} steps after row {row}",
                isa.name()
            );
        }
        // Another window, or a first row before the steps already run, starts again from step 0.
        k.row_into(a, 24, &mut one).unwrap();
        let mut out = vec![0.0; 26 * GROUPS];
        k.rows_into(b, 24, &mut out).unwrap();
        assert_eq!(out, fresh(24, 26, b), "{}: another window", isa.name());
        k.row_into(a, 30, &mut one).unwrap();
        let before = k.steps_run();
        k.rows_into(a, 24, &mut out).unwrap();
        assert_eq!(out, fresh(24, 26, a), "{}: an earlier first row", isa.name());
        assert_eq!(k.steps_run() - before, STEPS as u64);
        // A window that differs in one bit only is another window.
        let mut c = a.to_vec();
        c[7] = f32::from_bits(c[7].to_bits() ^ 1);
        k.row_into(a, 24, &mut one).unwrap();
        k.rows_into(&c, 24, &mut out).unwrap();
        assert_eq!(out, fresh(24, 26, &c), "{}: one bit", isa.name());
    }
);

per_isa!(a_non_finite_input_gives_a_non_finite_output, |isa: Isa| {
    let w = weights(7);
    let mut x = windows(8, 1);
    x[10 * INPUTS + 3] = f32::NAN;
    let y = NativeLstm::with_isa(&w, isa).unwrap().row(&x, 49).unwrap();
    assert!(y.iter().all(|v| v.is_nan()), "{}: {y:?}", isa.name());
});

#[test]
fn avx2_and_portable_agree_closely() {
    let Some(fast) = avx2_isa() else {
        eprintln!("skipped: no AVX2+FMA on this CPU");
        return;
    };
    let w = weights(5);
    let x = windows(6, 4);
    let run = |isa| NativeLstm::with_isa(&w, isa).unwrap().forward(&x).unwrap();
    let (portable, fast) = (run(Isa::Portable), run(fast));
    let d = portable
        .iter()
        .zip(&fast)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("portable vs avx2+fma: max |diff| {d:.2e}");
    assert!(d < KERNEL_ISAS, "max |diff| {d}");
}

#[test]
fn the_variable_picks_the_instruction_set() {
    assert_eq!(Isa::from_setting(None).unwrap(), Isa::detect());
    assert_eq!(Isa::from_setting(Some("auto")).unwrap(), Isa::detect());
    assert_eq!(Isa::from_setting(Some(" portable ")).unwrap(), Isa::Portable);
    match Isa::from_setting(Some("avx2")) {
        Ok(isa) => assert_eq!(isa, Isa::Avx2Fma),
        Err(e) => assert!(
            !Isa::Avx2Fma.available() && e.to_string().contains("not available"),
            "{e}"
        ),
    }
    let e = Isa::from_setting(Some("sse9")).unwrap_err().to_string();
    assert!(
        e.contains(KERNEL_VAR) && e.contains("\"sse9\"") && e.contains("portable"),
        "{e}"
    );
}

/// Under `DYAD_KERNEL=portable` (the suite's second pass) every kernel made by `new`, the one
/// the node and the package stage use, runs the portable path.
#[test]
fn new_runs_the_instruction_set_the_variable_names() {
    let k = NativeLstm::new(&weights(13)).unwrap();
    assert_eq!(k.isa(), Isa::from_env().unwrap());
    if std::env::var(KERNEL_VAR).as_deref() == Ok("portable") {
        assert_eq!(k.isa(), Isa::Portable);
    }
    eprintln!(
        "{KERNEL_VAR}={:?}: {}",
        std::env::var(KERNEL_VAR).ok(),
        k.isa().name()
    );
}

#[test]
fn bad_weights_and_inputs_are_refused_with_the_field_named() {
    let mut w = weights(9);
    w.w_hh.pop();
    let e = NativeLstm::new(&w).err().unwrap();
    assert!(
        matches!(e, KernelError::Weights(WeightsError::Shape { field: "w_hh", .. })),
        "{e}"
    );
    assert!(e.to_string().contains("(8, 200, 50)"), "{e}");

    let mut w = weights(9);
    w.input_std[2] = 0.0;
    let e = NativeLstm::new(&w).err().unwrap();
    assert!(
        e.to_string().contains("input_std") && e.to_string().contains("index 2"),
        "{e}"
    );

    let mut w = weights(9);
    w.b_ih[7] = f32::INFINITY;
    let e = NativeLstm::new(&w).err().unwrap();
    assert!(
        matches!(
            e,
            KernelError::Weights(WeightsError::NonFinite {
                field: "b_ih",
                index: 7
            })
        ),
        "{e}"
    );

    let mut k = NativeLstm::new(&weights(9)).unwrap();
    assert!(matches!(
        k.forward(&[0.0; 399]),
        Err(KernelError::Window { got: 399 })
    ));
    assert!(matches!(
        k.row(&[0.0; 400], 50),
        Err(KernelError::Row { row: 50 })
    ));
    let mut out = [0.0; GROUPS];
    assert!(k.row_into(&[0.0; 800], 3, &mut out).is_err());
    let mut rows = [0.0; 3 * GROUPS];
    assert!(matches!(
        k.rows_into(&[0.0; 400], 48, &mut rows),
        Err(KernelError::Row { row: 50 })
    ));
    assert!(k.rows_into(&[0.0; 400], 0, &mut rows[..5]).is_err());
}

#[test]
fn identity_normalisation_passes_inputs_through() {
    let mut w = weights(11);
    w.identity_normalisation();
    let x = windows(12, 1);
    let got = NativeLstm::new(&w).unwrap().forward(&x).unwrap();
    assert!(max_diff(&got, &reference(&w, &x)) < f64::from(LSTM_OUTPUT));
}

// The hidden states the kernel hands out are the ones its heads read: each step's outputs
// are the heads on them, even right after a call that left a resumable state.
per_isa!(hidden_states_through_the_heads_give_every_output, |isa: Isa| {
    let w = weights(5);
    let x = windows(6, 2);
    let mut k = NativeLstm::with_isa(&w, isa).unwrap();
    let y = k.forward(&x).unwrap();
    k.row(&x[..STEPS * INPUTS], 3).unwrap();
    let h = k.hidden(&x).unwrap();
    assert_eq!(h.len(), 2 * STEPS * GROUPS * HIDDEN);
    let mut worst = 0.0f64;
    for (r, (h, y)) in h
        .chunks_exact(GROUPS * HIDDEN)
        .zip(y.chunks_exact(GROUPS))
        .enumerate()
    {
        for g in 0..GROUPS {
            let dot: f64 = (0..HIDDEN)
                .map(|j| f64::from(h[g * HIDDEN + j]) * f64::from(w.head_w[g * HIDDEN + j]))
                .sum();
            let want =
                (dot + f64::from(w.head_b[g])) * f64::from(w.output_std[g]) + f64::from(w.output_mean[g]);
            worst = worst.max((want - f64::from(y[g])).abs());
            assert!(
                h[g * HIDDEN..(g + 1) * HIDDEN].iter().all(|v| v.abs() < 1.0),
                "row {r}"
            );
        }
    }
    assert!(worst <= f64::from(LSTM_OUTPUT), "{worst:e}");
});
