//! The recurrent products with their weights packed once a batch (issue 23): c (m × n) += a
//! (m × k) · B, where B is `W_hh` or its transpose and a is a step's hidden states or gate
//! gradients, read in place. matrixmultiply packs both operands at every call, and with chunks
//! of 64 windows the 10 000 weights were packed again for every 64-row product (a fifth of the
//! native engine's time). On AVX-512F (16 lanes) or AVX2 + FMA (8 lanes), found at run time;
//! elsewhere the callers use [`crate::gemm::gemm`]. Each output is the sum over k in order, by
//! fused multiply-adds from zero (in blocks of 256 of k), then added to c: matrixmultiply's own
//! arithmetic on both (its AVX-512 and its FMA kernels), so both paths give the same bits (a
//! test checks it on the CPU it runs on).

/// B (k × n) as panels of `lanes` columns (one vector), each k rows of `lanes` values, zero
/// padded.
pub(crate) struct Packed {
    lanes: usize,
    k: usize,
    n: usize,
    panels: Vec<f32>,
}

/// matrixmultiply's block of k (`S_KC`, the same for all its f32 kernels): both widths sum k
/// in blocks of it, each from zero and then added to c.
#[cfg(target_arch = "x86_64")]
const KC: usize = 256;

/// The panel width this CPU's packed products run at: 16 with AVX-512F, 8 with AVX2 + FMA.
fn lanes_here() -> Option<usize> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return Some(16);
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Some(8);
        }
    }
    None
}

impl Packed {
    /// Panels for this CPU's products ([`Packed::available`]).
    pub fn new() -> Packed {
        Packed {
            lanes: lanes_here().unwrap_or(8),
            k: 0,
            n: 0,
            panels: Vec::new(),
        }
    }

    /// Whether this CPU runs the packed products.
    pub fn available() -> bool {
        lanes_here().is_some()
    }

    /// Packs B (k × n) given by `at(row, col)`.
    fn pack(&mut self, k: usize, n: usize, at: impl Fn(usize, usize) -> f32) {
        let lanes = self.lanes;
        let panels = n.div_ceil(lanes);
        self.panels.clear();
        self.panels.resize(panels * k * lanes, 0.0);
        for p in 0..panels {
            for r in 0..k {
                for l in 0..lanes.min(n - p * lanes) {
                    self.panels[(p * k + r) * lanes + l] = at(r, p * lanes + l);
                }
            }
        }
        (self.k, self.n) = (k, n);
    }

    /// B = w (k × n, row-major).
    pub fn rows(&mut self, w: &[f32], k: usize, n: usize) {
        assert_eq!(w.len(), k * n);
        self.pack(k, n, |r, c| w[r * n + c]);
    }

    /// B = wᵀ for w (n × k, row-major).
    pub fn transposed(&mut self, w: &[f32], k: usize, n: usize) {
        assert_eq!(w.len(), k * n);
        self.pack(k, n, |r, c| w[c * k + r]);
    }

    /// c (m × n, row-major) += a (m × k, row-major) · B, on a CPU where [`Packed::available`].
    pub fn product(&self, a: &[f32], m: usize, c: &mut [f32]) {
        let (k, n) = (self.k, self.n);
        assert!(
            a.len() >= m * k && c.len() >= m * n,
            "operands of the packed product"
        );
        assert_eq!(
            lanes_here(),
            Some(self.lanes),
            "the packed product needs AVX-512F or AVX2 + FMA"
        );
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has the features of the panel width (asserted), and every read and
        // write lies inside `a`, `c` and the panels (their lengths asserted above and built by
        // `pack` for that width).
        unsafe {
            if self.lanes == 16 {
                x86::product(self, a, m, c)
            } else {
                avx2::product(self, a, m, c)
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Packed, KC};
    use std::arch::x86_64::*;

    const LANES: usize = 16;

    /// Rows of a tile; a tile is up to [`ROWS`] rows by two panels (32 columns), its 16 sums in
    /// registers.
    const ROWS: usize = 8;

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn product(b: &Packed, a: &[f32], m: usize, c: &mut [f32]) {
        let panels = b.n.div_ceil(LANES);
        let mut row = 0;
        while row < m {
            let rows = ROWS.min(m - row);
            let mut p = 0;
            while p < panels {
                let two = p + 1 < panels;
                match rows {
                    8 => tile::<8>(b, a, c, row, p, two),
                    7 => tile::<7>(b, a, c, row, p, two),
                    6 => tile::<6>(b, a, c, row, p, two),
                    5 => tile::<5>(b, a, c, row, p, two),
                    4 => tile::<4>(b, a, c, row, p, two),
                    3 => tile::<3>(b, a, c, row, p, two),
                    2 => tile::<2>(b, a, c, row, p, two),
                    _ => tile::<1>(b, a, c, row, p, two),
                }
                p += 2;
            }
            row += rows;
        }
    }

    /// The mask of panel `p`'s columns that lie inside n.
    fn mask(n: usize, p: usize) -> __mmask16 {
        let valid = n.saturating_sub(p * LANES).min(LANES);
        ((1u32 << valid) - 1) as __mmask16
    }

    /// Rows `row..row + R` by panel `p` (and `p + 1` when `two`).
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn tile<const R: usize>(b: &Packed, a: &[f32], c: &mut [f32], row: usize, p: usize, two: bool) {
        let (k, n) = (b.k, b.n);
        let b0 = b.panels.as_ptr().add(p * k * LANES);
        // A lone last panel reads itself twice and stores the second copy nowhere.
        let b1 = if two { b0.add(k * LANES) } else { b0 };
        let a = a.as_ptr().add(row * k);
        let masks = [mask(n, p), if two { mask(n, p + 1) } else { 0 }];
        // matrixmultiply sums k in blocks of [`KC`], each from zero and then added to c.
        for k0 in (0..k).step_by(KC) {
            let mut acc = [[_mm512_setzero_ps(); 2]; R];
            for kk in k0..(k0 + KC).min(k) {
                let v0 = _mm512_loadu_ps(b0.add(kk * LANES));
                let v1 = _mm512_loadu_ps(b1.add(kk * LANES));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*a.add(r * k + kk));
                    acc[0] = _mm512_fmadd_ps(x, v0, acc[0]);
                    acc[1] = _mm512_fmadd_ps(x, v1, acc[1]);
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = c.as_mut_ptr().add((row + r) * n + p * LANES);
                for (j, (sum, m)) in acc.iter().zip(masks).enumerate() {
                    if m != 0 {
                        let at = out.add(j * LANES);
                        let old = _mm512_maskz_loadu_ps(m, at);
                        _mm512_mask_storeu_ps(at, m, _mm512_add_ps(old, *sum));
                    }
                }
            }
        }
    }
}

/// The same products eight lanes wide, for CPUs with AVX2 and FMA but not AVX-512F.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Packed, KC};
    use std::arch::x86_64::*;

    const LANES: usize = 8;

    /// Tiles are up to 6 rows by two panels (16 columns) or, for the last panel when their
    /// count is odd, up to 12 rows by one: 12 sums, the panels' rows and the broadcast fill 15
    /// of the 16 vector registers.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn product(b: &Packed, a: &[f32], m: usize, c: &mut [f32]) {
        let panels = b.n.div_ceil(LANES);
        let mut row = 0;
        while row < m {
            let rows = [6, 4, 2, 1].into_iter().find(|&r| r <= m - row).unwrap_or(1);
            for p in (0..panels / 2).map(|q| 2 * q) {
                match rows {
                    6 => tile::<6, 2>(b, a, c, row, p),
                    4 => tile::<4, 2>(b, a, c, row, p),
                    2 => tile::<2, 2>(b, a, c, row, p),
                    _ => tile::<1, 2>(b, a, c, row, p),
                }
            }
            row += rows;
        }
        if panels % 2 == 1 {
            let p = panels - 1;
            let mut row = 0;
            while row < m {
                let rows = [12, 8, 4, 2, 1].into_iter().find(|&r| r <= m - row).unwrap_or(1);
                match rows {
                    12 => tile::<12, 1>(b, a, c, row, p),
                    8 => tile::<8, 1>(b, a, c, row, p),
                    4 => tile::<4, 1>(b, a, c, row, p),
                    2 => tile::<2, 1>(b, a, c, row, p),
                    _ => tile::<1, 1>(b, a, c, row, p),
                }
                row += rows;
            }
        }
    }

    /// c[..valid] += sum, loading and storing only the valid lanes of a short panel.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn add_into(at: *mut f32, sum: __m256, valid: usize) {
        if valid == LANES {
            _mm256_storeu_ps(at, _mm256_add_ps(_mm256_loadu_ps(at), sum));
        } else {
            let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            let m = _mm256_cmpgt_epi32(_mm256_set1_epi32(valid as i32), lane);
            let old = _mm256_maskload_ps(at, m);
            _mm256_maskstore_ps(at, m, _mm256_add_ps(old, sum));
        }
    }

    /// Rows `row..row + R` by panels `p..p + P`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn tile<const R: usize, const P: usize>(
        b: &Packed,
        a: &[f32],
        c: &mut [f32],
        row: usize,
        p: usize,
    ) {
        let (k, n) = (b.k, b.n);
        let panel = |j: usize| b.panels.as_ptr().add((p + j) * k * LANES);
        let a = a.as_ptr().add(row * k);
        // matrixmultiply sums k in blocks of [`KC`], each from zero and then added to c.
        for k0 in (0..k).step_by(KC) {
            let mut acc = [[_mm256_setzero_ps(); P]; R];
            for kk in k0..(k0 + KC).min(k) {
                let mut v = [_mm256_setzero_ps(); P];
                for (j, v) in v.iter_mut().enumerate() {
                    *v = _mm256_loadu_ps(panel(j).add(kk * LANES));
                }
                for (r, acc) in acc.iter_mut().enumerate() {
                    let x = _mm256_set1_ps(*a.add(r * k + kk));
                    for (acc, v) in acc.iter_mut().zip(&v) {
                        *acc = _mm256_fmadd_ps(x, *v, *acc);
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = c.as_mut_ptr().add((row + r) * n + p * LANES);
                for (j, sum) in acc.iter().enumerate() {
                    let valid = n.saturating_sub((p + j) * LANES).min(LANES);
                    add_into(out.add(j * LANES), *sum, valid);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gemm::{gemm, View};

    /// The packed products are matrixmultiply's to the bit, on the recurrent shapes and on
    /// tails of rows and columns.
    #[test]
    fn packed_products_are_matrixmultiplys_bit_for_bit() {
        if !Packed::available() {
            eprintln!("neither AVX-512F nor AVX2 + FMA here: the packed products are not used");
            return;
        }
        let value = |i: usize, s: usize| ((i * s) % 1013) as f32 / 507.0 - 1.0;
        for (m, k, n) in [
            (64, 50, 200),
            (64, 200, 50),
            (43, 50, 200),
            (7, 200, 50),
            (1, 3, 17),
            (3200, 8, 200),
            (9, 600, 50),
        ] {
            let a: Vec<f32> = (0..m * k).map(|i| value(i, 7919)).collect();
            let w: Vec<f32> = (0..k * n).map(|i| value(i, 104_729)).collect();
            let c0: Vec<f32> = (0..m * n).map(|i| value(i, 31)).collect();
            // B as rows.
            let mut want = c0.clone();
            gemm(
                1.0,
                (&a, View::rows(m, k)),
                (&w, View::rows(k, n)),
                1.0,
                (&mut want, View::rows(m, n)),
            );
            let mut packed = Packed::new();
            packed.rows(&w, k, n);
            let mut got = c0.clone();
            packed.product(&a, m, &mut got);
            assert_eq!(bits(&got), bits(&want), "{m} x {k} x {n}, rows");
            // B as the transpose of an n × k matrix.
            let mut want = c0.clone();
            gemm(
                1.0,
                (&a, View::rows(m, k)),
                (&w, View::transposed(n, k)),
                1.0,
                (&mut want, View::rows(m, n)),
            );
            packed.transposed(&w, k, n);
            let mut got = c0.clone();
            packed.product(&a, m, &mut got);
            assert_eq!(bits(&got), bits(&want), "{m} x {k} x {n}, transposed");
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }
}
