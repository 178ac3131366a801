//! C = alpha · A B + beta · C on row-major slices with given strides, through matrixmultiply
//! (its kernels use AVX2 and FMA where the CPU has them, found at run time). The bounds are
//! checked here, so the callers stay safe code.

/// A matrix view: `rows` × `cols` at `offset`, element (r, c) at `offset + r·rs + c·cs`.
#[derive(Clone, Copy)]
pub(crate) struct View {
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl View {
    pub fn rows(rows: usize, cols: usize) -> View {
        View {
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major `rows` × `cols` matrix.
    pub fn transposed(rows: usize, cols: usize) -> View {
        View {
            rows: cols,
            cols: rows,
            rs: 1,
            cs: cols,
        }
    }

    /// One past the last element it reads.
    fn extent(self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            0
        } else {
            (self.rows - 1) * self.rs + (self.cols - 1) * self.cs + 1
        }
    }
}

/// `c` = alpha · `a` `b` + beta · `c`.
pub(crate) fn gemm(alpha: f32, a: (&[f32], View), b: (&[f32], View), beta: f32, c: (&mut [f32], View)) {
    let ((a, va), (b, vb), (c, vc)) = (a, b, c);
    assert_eq!(va.cols, vb.rows, "inner dimensions");
    assert_eq!((vc.rows, vc.cols), (va.rows, vb.cols), "output shape");
    assert!(va.extent() <= a.len() && vb.extent() <= b.len() && vc.extent() <= c.len());
    // SAFETY: every element read or written lies inside its slice (checked above), and `c`
    // does not alias `a` or `b` (it is borrowed mutably).
    unsafe {
        matrixmultiply::sgemm(
            va.rows,
            va.cols,
            vb.cols,
            alpha,
            a.as_ptr(),
            va.rs as isize,
            va.cs as isize,
            b.as_ptr(),
            vb.rs as isize,
            vb.cs as isize,
            beta,
            c.as_mut_ptr(),
            vc.rs as isize,
            vc.cs as isize,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_and_transposes_are_as_written() {
        // Small integers: exact in f32, so not two implementations.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // 2 × 3
        let b = [1.0, 0.0, 2.0, 1.0, 0.0, 3.0]; // 3 × 2
        let mut c = [1.0; 4];
        gemm(
            1.0,
            (&a, View::rows(2, 3)),
            (&b, View::rows(3, 2)),
            1.0,
            (&mut c, View::rows(2, 2)),
        );
        assert_eq!(c, [6.0, 12.0, 15.0, 24.0]);
        let mut t = [0.0; 9];
        gemm(
            1.0,
            (&a, View::transposed(2, 3)),
            (&a, View::rows(2, 3)),
            0.0,
            (&mut t, View::rows(3, 3)),
        );
        assert_eq!(t, [17.0, 22.0, 27.0, 22.0, 29.0, 36.0, 27.0, 36.0, 45.0]);
    }
}
