//! The largest singular value of an operator known only by its products (A x and Aᵀ y), by
//! Golub–Kahan–Lanczos bidiagonalization with full reorthogonalization: what certifies a lifted
//! system at N = 10⁵, where a dense SVD is out of reach, from two simulations per step.
//!
//! The estimate is a lower bound that converges from below; the stated `residual` bounds its
//! distance to a singular value of the operator (|σ − σ_true| ≤ residual for the Ritz value),
//! and iteration stops once it is ≤ `tolerance`·σ.
//!
//! ```
//! use ilc_model::spectral::{largest_singular_value, Lanczos};
//! use faer::Mat;
//! // A diagonal operator with singular values 1..=50: σ_max = 50.
//! let d: Vec<f64> = (1..=50).map(f64::from).collect();
//! let mut apply = |x: &[f64], y: &mut [f64]| y.iter_mut().zip(x).zip(&d).for_each(|((y, x), d)| *y = d * x);
//! let mut apply_t = |x: &[f64], y: &mut [f64]| y.iter_mut().zip(x).zip(&d).for_each(|((y, x), d)| *y = d * x);
//! let est = largest_singular_value(50, 50, &mut apply, &mut apply_t, &Lanczos::default())?;
//! assert!((est.value - 50.0).abs() < 1e-8 && est.converged);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::ModelError;
use faer::Mat;
use serde::{Deserialize, Serialize};

/// Settings of [`largest_singular_value`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lanczos {
    /// Relative tolerance on the Ritz residual: stop when residual ≤ tolerance·σ.
    pub tolerance: f64,
    /// At most this many bidiagonalization steps (two products each).
    pub max_iterations: usize,
}

impl Default for Lanczos {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 300,
        }
    }
}

/// An iterative estimate of a largest singular value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SingularEstimate {
    /// The estimate σ (a lower bound of σ_max).
    pub value: f64,
    /// Bidiagonalization steps taken.
    pub iterations: usize,
    /// The Ritz residual: a singular value of the operator lies within it of `value`.
    pub residual: f64,
    /// Whether residual ≤ tolerance·value was reached (else the step limit stopped it).
    pub converged: bool,
}

/// The largest singular value of the `rows × cols` operator given by `apply` (y = A x) and
/// `apply_t` (x = Aᵀ y), from a fixed start vector (deterministic).
///
/// # Errors
/// [`ModelError::NonFinite`] when a product returns a non-finite value (an unstable
/// recursion, say), [`ModelError::NoConvergence`] if the small bidiagonal SVD fails.
pub fn largest_singular_value(
    rows: usize,
    cols: usize,
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    apply_t: &mut dyn FnMut(&[f64], &mut [f64]),
    settings: &Lanczos,
) -> Result<SingularEstimate, ModelError> {
    let zero = SingularEstimate {
        value: 0.0,
        iterations: 0,
        residual: 0.0,
        converged: true,
    };
    if rows == 0 || cols == 0 {
        return Ok(zero);
    }
    let k_max = settings.max_iterations.clamp(1, rows.min(cols));
    // A start with every component non-zero and no structure (not orthogonal to any mode).
    let mut v: Vec<f64> = (0..cols)
        .map(|i| 1.0 + 0.5 * ((i as f64 + 1.0) * 0.618_033_988_749_895).fract())
        .collect();
    normalize(&mut v);
    let (mut us, mut vs): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (Vec::new(), vec![v]);
    let (mut alpha, mut beta) = (Vec::new(), Vec::new());
    let mut u = vec![0.0; rows];
    let mut w = vec![0.0; cols];
    let mut best = zero;
    for k in 0..k_max {
        apply(&vs[k], &mut u);
        if let Some(prev) = us.last() {
            let b = beta[k - 1];
            u.iter_mut()
                .zip(prev)
                .for_each(|(x, p): (&mut f64, &f64)| *x -= b * p);
        }
        reorthogonalize(&mut u, &us);
        let a = finite_norm(&u, "A·v in the Lanczos iteration")?;
        if a == 0.0 {
            alpha.push(0.0);
            best.iterations = k + 1;
            break;
        }
        u.iter_mut().for_each(|x| *x /= a);
        alpha.push(a);
        us.push(u.clone());
        apply_t(&us[k], &mut w);
        w.iter_mut().zip(&vs[k]).for_each(|(x, p)| *x -= a * p);
        reorthogonalize(&mut w, &vs);
        let b = finite_norm(&w, "Aᵀ·u in the Lanczos iteration")?;
        beta.push(b);
        // The top Ritz triplet of the k+1 square bidiagonal: every step while small, then
        // every fifth (its SVD is O(k³)).
        let last = k + 1 == k_max || b == 0.0;
        if k < 40 || k % 5 == 0 || last {
            let (sigma, x_last) = top_ritz(&alpha, &beta)?;
            best = SingularEstimate {
                value: sigma,
                iterations: k + 1,
                residual: b * x_last.abs(),
                converged: false,
            };
            if best.residual <= settings.tolerance * sigma {
                best.converged = true;
                return Ok(best);
            }
        }
        if b == 0.0 {
            best.converged = true;
            return Ok(best);
        }
        w.iter_mut().for_each(|x| *x /= b);
        vs.push(w.clone());
    }
    Ok(best)
}

/// σ_max of the upper bidiagonal B (diagonal `alpha`, superdiagonal `beta[..k−1]`) and the last
/// component of its left singular vector.
fn top_ritz(alpha: &[f64], beta: &[f64]) -> Result<(f64, f64), ModelError> {
    let k = alpha.len();
    let b = Mat::<f64>::from_fn(k, k, |i, j| {
        if i == j {
            alpha[i]
        } else if j == i + 1 {
            beta[i]
        } else {
            0.0
        }
    });
    let svd = b
        .svd()
        .map_err(|_| ModelError::NoConvergence("SVD of the Lanczos bidiagonal"))?;
    let s = svd.S().column_vector();
    let (mut top, mut idx) = (f64::NEG_INFINITY, 0);
    for i in 0..k {
        if s[i] > top {
            (top, idx) = (s[i], i);
        }
    }
    Ok((top, svd.U()[(k - 1, idx)]))
}

/// Removes the components along `basis` (twice: classical Gram–Schmidt repeated is as stable as
/// modified Gram–Schmidt and keeps the Lanczos vectors orthogonal to working precision).
fn reorthogonalize(x: &mut [f64], basis: &[Vec<f64>]) {
    for _ in 0..2 {
        for q in basis {
            let d: f64 = x.iter().zip(q).map(|(a, b)| a * b).sum();
            x.iter_mut().zip(q).for_each(|(a, b)| *a -= d * b);
        }
    }
}

fn normalize(x: &mut [f64]) {
    let n = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 {
        x.iter_mut().for_each(|v| *v /= n);
    }
}

fn finite_norm(x: &[f64], what: &'static str) -> Result<f64, ModelError> {
    let n = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n.is_finite() {
        Ok(n)
    } else {
        let row = x.iter().position(|v| !v.is_finite()).unwrap_or(0);
        Err(ModelError::NonFinite {
            what,
            row,
            col: 0,
            value: x.get(row).copied().unwrap_or(f64::NAN),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against faer's dense SVD on a random-looking non-symmetric matrix and on an
    /// ill-conditioned lower-triangular Toeplitz one (the lifted double integrator's shape).
    #[test]
    fn matches_the_dense_svd() {
        let n = 120;
        let cases = [
            Mat::<f64>::from_fn(n, n, |i, j| ((i * 31 + j * 17) as f64 * 0.37).sin()),
            Mat::<f64>::from_fn(n, n, |i, j| {
                if i >= j {
                    0.01 * ((i - j) as f64 + 0.5)
                } else {
                    0.0
                }
            }),
        ];
        for a in cases {
            let dense = a.singular_values().unwrap()[0];
            let mut apply = |x: &[f64], y: &mut [f64]| {
                for i in 0..n {
                    y[i] = (0..n).map(|j| a[(i, j)] * x[j]).sum();
                }
            };
            let mut apply_t = |x: &[f64], y: &mut [f64]| {
                for j in 0..n {
                    y[j] = (0..n).map(|i| a[(i, j)] * x[i]).sum();
                }
            };
            let est = largest_singular_value(n, n, &mut apply, &mut apply_t, &Lanczos::default())
                .unwrap();
            assert!(est.converged, "{est:?}");
            assert!(
                (est.value - dense).abs() <= 1e-9 * dense,
                "Lanczos {} vs SVD {dense}",
                est.value
            );
            assert!(est.residual <= 1e-10 * est.value);
        }
    }
}
