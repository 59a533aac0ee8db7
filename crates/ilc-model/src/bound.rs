//! Bounds on the 2-norm of an iteration operator that are bounds: a [`Certificate`] is an
//! interval `[lower, upper]` with the method that produced each end, and a `kind` that says
//! whether `upper` is proved ([`BoundKind::UpperBound`]) or only estimated
//! ([`BoundKind::Estimate`], e.g. Lanczos, which converges from *below*).
//!
//! Three ways to an upper end:
//! - [`dense_norm`]: a dense SVD, σ₁ widened by a backward-error margin of the SVD
//!   (`SVD_MARGIN`·n·ε·‖M‖_F, which exceeds the perturbation a backward-stable SVD can hide);
//! - [`toeplitz_bound`]: for a block lower-triangular Toeplitz operator (an LTI law on a lifted
//!   LTI plant, e.g. ILC-QP's I − γ G_a G_n⁻¹), the ℓ₁ sum Σ_k ‖m_k‖₂ of its Markov blocks:
//!   the finite section of a convolution is bounded by the ℓ₁ norm of its kernel at every N,
//!   from the first block column alone (O(N·p²), no N² matrix);
//! - [`norm_at_most`]: a Cholesky test of c²(1 − η)·I − MᵀM ≻ 0, which proves ‖M‖₂ ≤ c at the
//!   cost of one product and one factorization, for verdicts on many plants.
//!
//! ```
//! use ilc_model::bound::{dense_norm, toeplitz_bound, BoundKind};
//! use faer::Mat;
//! // M = 0.2·I, as Toeplitz blocks (m_0 = 0.2, m_k = 0) and densely.
//! let blocks = vec![Mat::from_fn(1, 1, |_, _| 0.2), Mat::zeros(1, 1), Mat::zeros(1, 1)];
//! let t = toeplitz_bound(&blocks)?;
//! let d = dense_norm((Mat::<f64>::identity(3, 3) * faer::Scale(0.2)).as_ref())?;
//! assert_eq!(t.kind, BoundKind::UpperBound);
//! assert!(t.upper >= 0.2 && t.upper < 0.2 + 1e-12);
//! assert!(d.lower <= 0.2 && 0.2 <= d.upper && d.upper - d.lower < 1e-12);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::ModelError;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Side};
use serde::{Deserialize, Serialize};

/// What the upper end of a [`Certificate`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundKind {
    /// `upper` is proved: the operator's norm is at most `upper`.
    UpperBound,
    /// `upper` is an estimate (it may be exceeded), e.g. a Lanczos value or a grid supremum.
    Estimate,
    /// Nothing is known (the law is not a fixed linear map, the plant is nonlinear, …).
    None,
}

/// An interval for ‖M‖₂ of an iteration operator, and how each end was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    /// Whether `upper` is proved.
    pub kind: BoundKind,
    /// A value the norm is at least (an attained ‖M v‖/‖v‖ or a Ritz value); 0 if none.
    pub lower: f64,
    /// A value the norm is at most when `kind` is [`BoundKind::UpperBound`]; infinite if none.
    pub upper: f64,
    /// How, in words, e.g. `"dense SVD + backward-error margin"`.
    pub method: String,
}

impl Certificate {
    /// No certificate, with why.
    pub fn none(why: impl Into<String>) -> Self {
        Self {
            kind: BoundKind::None,
            lower: 0.0,
            upper: f64::INFINITY,
            method: why.into(),
        }
    }
    /// Whether a proved upper bound is < 1: the error (or input distance) contracts.
    pub fn certifies_contraction(&self) -> bool {
        self.kind == BoundKind::UpperBound && self.upper < 1.0
    }
    /// The tighter of two intervals for the same norm (the larger lower end, the smaller
    /// proved upper end); `method` names the method of each end when they differ.
    #[must_use]
    pub fn intersect(self, other: Self) -> Self {
        let proved = |c: &Self| c.kind == BoundKind::UpperBound;
        let upper_of = |c: &Self| c.upper_method().to_string();
        let lower_of = |c: &Self| c.lower_method().to_string();
        let (kind, upper, upper_method) = match (proved(&self), proved(&other)) {
            (true, true) if other.upper < self.upper => {
                (BoundKind::UpperBound, other.upper, upper_of(&other))
            }
            (true, _) => (BoundKind::UpperBound, self.upper, upper_of(&self)),
            (false, true) => (BoundKind::UpperBound, other.upper, upper_of(&other)),
            (false, false) if self.kind == BoundKind::Estimate => {
                (BoundKind::Estimate, self.upper, upper_of(&self))
            }
            (false, false) => (other.kind, other.upper, upper_of(&other)),
        };
        let (lower, lower_method) = if other.lower > self.lower {
            (other.lower, lower_of(&other))
        } else {
            (self.lower, lower_of(&self))
        };
        // Two computations of one norm agree to their round-off; a lower end above the
        // proved upper one by that much is the upper one.
        let lower = if kind == BoundKind::UpperBound {
            lower.min(upper)
        } else {
            lower
        };
        let method = if lower_method == upper_method {
            upper_method
        } else {
            format!("upper: {upper_method}; lower: {lower_method}")
        };
        Self {
            kind,
            lower,
            upper,
            method,
        }
    }

    fn upper_method(&self) -> &str {
        self.split().0
    }

    fn lower_method(&self) -> &str {
        self.split().1
    }

    /// (upper end's method, lower end's method) of `method`.
    fn split(&self) -> (&str, &str) {
        match self
            .method
            .strip_prefix("upper: ")
            .and_then(|rest| rest.split_once("; lower: "))
        {
            Some((u, l)) => (u, l),
            None => (&self.method, &self.method),
        }
    }
}

/// The SVD's backward-error factor: σ̂₁ is within `SVD_MARGIN`·n·ε·‖M‖_F of σ₁.
pub const SVD_MARGIN: f64 = 16.0;

fn frobenius(m: MatRef<'_, f64>) -> f64 {
    m.norm_l2()
}

/// ‖M‖₂ by a dense SVD: `[σ̂₁ − δ, σ̂₁ + δ]` with δ = [`SVD_MARGIN`]·n·ε·‖M‖_F, a proved
/// interval up to the SVD's backward stability.
///
/// # Errors
/// [`ModelError::NonFinite`] for a non-finite entry, [`ModelError::NoConvergence`] if the
/// SVD fails.
pub fn dense_norm(m: MatRef<'_, f64>) -> Result<Certificate, ModelError> {
    crate::check::finite_mat("iteration operator", m)?;
    let sigma = m
        .singular_values()
        .map_err(|_| ModelError::NoConvergence("SVD of the iteration operator"))?
        .first()
        .copied()
        .unwrap_or(0.0);
    let delta = SVD_MARGIN * m.nrows().max(m.ncols()) as f64 * f64::EPSILON * frobenius(m);
    Ok(Certificate {
        kind: BoundKind::UpperBound,
        lower: (sigma - delta).max(0.0),
        upper: sigma + delta,
        method: "dense SVD + backward-error margin".into(),
    })
}

/// The ℓ₁ bound Σ_k ‖m_k‖₂ for the block lower-triangular Toeplitz operator whose first block
/// column is `blocks` (m_0, m_1, …, m_{N−1}): an upper bound on its 2-norm at every N ≤
/// `blocks.len()` (Young's inequality for convolutions). Each ‖m_k‖₂ is a p×q SVD widened by
/// its margin; `lower` is max_k ‖m_k‖₂ (each block is a submatrix of the operator).
///
/// # Errors
/// [`ModelError::NonFinite`] / [`ModelError::NoConvergence`] as [`dense_norm`];
/// [`ModelError::Dimension`] when the blocks differ in shape.
pub fn toeplitz_bound(blocks: &[Mat<f64>]) -> Result<Certificate, ModelError> {
    let (p, q) = blocks.first().map_or((0, 0), |b| (b.nrows(), b.ncols()));
    let mut sum = 0.0;
    let mut largest: f64 = 0.0;
    for b in blocks {
        if (b.nrows(), b.ncols()) != (p, q) {
            return Err(ModelError::Dimension {
                what: "Markov block",
                rows: b.nrows(),
                cols: b.ncols(),
                expected: format!("{p}×{q} like the first"),
            });
        }
        let c = dense_norm(b.as_ref())?;
        sum += c.upper;
        largest = largest.max(c.lower);
    }
    // The sum's own rounding: N additions of non-negative terms.
    let upper = sum * (1.0 + blocks.len() as f64 * f64::EPSILON);
    Ok(Certificate {
        kind: BoundKind::UpperBound,
        lower: largest,
        upper,
        method: format!(
            "ℓ₁ sum of the {} Markov blocks of a block-Toeplitz operator (valid at every N)",
            blocks.len()
        ),
    })
}

/// Whether ‖M‖₂ ≤ c is proved: a Cholesky factorization of c²(1 − η)·I − MᵀM with η =
/// [`SVD_MARGIN`]·n·ε·(1 + ‖M‖_F²/c²) succeeds (η covers the rounding of the product and of
/// the factorization). `false` means "not proved", not "greater".
pub fn norm_at_most(m: MatRef<'_, f64>, c: f64) -> bool {
    let n = m.ncols();
    if crate::check::finite_mat("iteration operator", m).is_err() || c.is_nan() || c <= 0.0 {
        return false;
    }
    let mut g = Mat::<f64>::zeros(n, n);
    matmul(
        g.as_mut(),
        Accum::Replace,
        m.transpose(),
        m,
        -1.0,
        faer::get_global_parallelism(),
    );
    let f = frobenius(m);
    let eta = SVD_MARGIN * (n.max(m.nrows()) as f64) * f64::EPSILON * (1.0 + f * f / (c * c));
    let shift = c * c * (1.0 - eta);
    for i in 0..n {
        g[(i, i)] += shift;
    }
    g.llt(Side::Lower).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toeplitz_bound_contains_the_dense_norm() {
        // A scalar FIR kernel 1, −0.5, 0.25: ℓ₁ = 1.75 ≥ the dense norm of its section.
        let k = [1.0, -0.5, 0.25];
        let blocks: Vec<Mat<f64>> = (0..40)
            .map(|i| Mat::from_fn(1, 1, |_, _| k.get(i).copied().unwrap_or(0.0)))
            .collect();
        let t = toeplitz_bound(&blocks).unwrap();
        let dense = Mat::from_fn(40, 40, |i, j| {
            if i >= j {
                k.get(i - j).copied().unwrap_or(0.0)
            } else {
                0.0
            }
        });
        let d = dense_norm(dense.as_ref()).unwrap();
        assert!(d.upper <= t.upper && (t.upper - 1.75).abs() < 1e-12);
        assert!(t.lower <= d.lower, "a block is a submatrix: {t:?} {d:?}");
    }

    #[test]
    fn the_cholesky_test_decides_both_sides_of_the_norm() {
        let m = Mat::from_fn(30, 30, |i, j| ((i * 7 + j * 3) % 11) as f64 / 10.0 - 0.5);
        let d = dense_norm(m.as_ref()).unwrap();
        assert!(norm_at_most(m.as_ref(), d.upper * (1.0 + 1e-9)));
        assert!(!norm_at_most(m.as_ref(), d.lower * (1.0 - 1e-9)));
    }
}
