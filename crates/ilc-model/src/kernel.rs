//! Small dense kernels shared by the allocation-free inner loops of this crate and of
//! `ilc-laws` (matrix-free products, the plant-inversion recursion, the gradient law).
//!
//! For the few-state matrices of a plant a call into a BLAS-like kernel per time step costs
//! more than it saves, so these loops are written out; their summation order is fixed (left
//! to right), which the bit-identity tests of the callers rely on.
//!
//! ```
//! use ilc_model::kernel::{dot, dot_onto, row_major};
//! let m = faer::mat![[1.0, 2.0], [3.0, 4.0]];
//! assert_eq!(row_major(m.as_ref()), vec![1.0, 2.0, 3.0, 4.0]);
//! assert_eq!(dot(&[1.0, 2.0], &[3.0, 4.0]), 11.0);
//! assert_eq!(dot_onto(1.0, &[1.0, 2.0], &[3.0, 4.0]), 12.0);
//! ```
use faer::MatRef;

/// Row-major copy of a (small) matrix: entry (i, j) at `i·ncols + j`.
pub fn row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

/// Σ a_i x_i, accumulated left to right from −0.0 (the neutral element of `Iterator::sum`,
/// so `dot(a, x)` is bit-identical to `a.iter().zip(x).map(|(a, x)| a * x).sum()`).
/// Extra entries of the longer slice are ignored.
#[inline(always)]
pub fn dot(a: &[f64], x: &[f64]) -> f64 {
    dot_onto(-0.0, a, x)
}

/// `acc + Σ a_i x_i`, accumulated left to right onto `acc`.
#[inline(always)]
pub fn dot_onto(mut acc: f64, a: &[f64], x: &[f64]) -> f64 {
    for (ai, xi) in a.iter().zip(x) {
        acc += ai * xi;
    }
    acc
}
