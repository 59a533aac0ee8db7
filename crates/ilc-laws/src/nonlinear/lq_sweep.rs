//! The LQ tracking sweep of [`super::lq_tracking_step`] with the state size a compile-time
//! constant (1 … 8), as the plant-inversion recursion and `ilc_model`'s lifted products are.
//!
//! Why not faer here: with n = 3 states and m = 2 inputs (the unicycle) one step of the sweep
//! is about 200 flops, while the faer version made a dozen small heap matrices per step and
//! paid a call's overhead for each product: 1.3 ms for 200 steps where the arithmetic is
//! microseconds. The m×m systems S = rI + BᵀMB (m is small: the inputs of one sample) are
//! factored by a Cholesky written out here for the same reason. The faer version stays the
//! path for n > 8 and the reference in the tests.
use crate::LawError;
use ilc_model::nonlinear::LtvLifted;

/// The sweep for n = N states; m, p from `ltv`. Lengths are checked by the caller.
pub(super) fn sweep_fixed<const N: usize>(
    ltv: &LtvLifted,
    e: &[f64],
    q: f64,
    r: f64,
    du: &mut [f64],
) -> Result<(), LawError> {
    let (_, m, p) = ltv.dims();
    let steps = ltv.n_steps();
    // Per step, row-major: K (m × N) then k (m), i.e. m rows of N + 1.
    let width = N + 1;
    let mut gains = vec![0.0; steps * m * width];
    let mut value_p = [[0.0; N]; N];
    let mut value_s = [0.0; N];
    let mut mb = vec![[0.0; N]; m]; // the columns of M B
    let mut schur = vec![0.0; m * m];
    for t in (0..steps).rev() {
        let (a, b, c) = ltv.step_matrices(t);
        let et = &e[t * p..(t + 1) * p];
        // M = q CᵀC + P, symmetric by construction (P's two triangles averaged).
        let mut mm = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..=i {
                let ctc: f64 = (0..p).map(|k| c[k * N + i] * c[k * N + j]).sum();
                let v = q * ctc + 0.5 * (value_p[i][j] + value_p[j][i]);
                mm[i][j] = v;
                mm[j][i] = v;
            }
        }
        let g: [f64; N] = std::array::from_fn(|i| {
            q * (0..p).map(|k| c[k * N + i] * et[k]).sum::<f64>() + value_s[i]
        });
        for (j, col) in mb.iter_mut().enumerate() {
            *col = std::array::from_fn(|i| (0..N).map(|l| mm[i][l] * b[l * m + j]).sum());
        }
        for i in 0..m {
            for j in 0..m {
                let v: f64 = (0..N).map(|l| b[l * m + i] * mb[j][l]).sum();
                schur[i * m + j] = if i == j { v + r } else { v };
            }
        }
        if !cholesky_in_place(&mut schur, m) {
            return Err(LawError::Factorization(format!(
                "r I + BᵀMB of the LQ sweep at step {t}"
            )));
        }
        // Right-hand sides, row i: −((MB)ᵀA)_i· then (Bᵀg)_i; solved in place by S.
        let gain = &mut gains[t * m * width..(t + 1) * m * width];
        for i in 0..m {
            let row = &mut gain[i * width..(i + 1) * width];
            for (j, v) in row[..N].iter_mut().enumerate() {
                *v = -(0..N).map(|l| mb[i][l] * a[l * N + j]).sum::<f64>();
            }
            row[N] = (0..N).map(|l| b[l * m + i] * g[l]).sum();
        }
        cholesky_solve(&schur, m, gain, width);
        // P ← Aᵀ M (A + B K), s ← Aᵀ (g − M B k).
        let closed: [[f64; N]; N] = std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                a[i * N + j]
                    + (0..m)
                        .map(|l| b[i * m + l] * gain[l * width + j])
                        .sum::<f64>()
            })
        });
        let m_closed: [[f64; N]; N] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..N).map(|l| mm[i][l] * closed[l][j]).sum())
        });
        value_p = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..N).map(|l| a[l * N + i] * m_closed[l][j]).sum())
        });
        let residual: [f64; N] = std::array::from_fn(|i| {
            g[i] - (0..m).map(|l| mb[l][i] * gain[l * width + N]).sum::<f64>()
        });
        value_s = std::array::from_fn(|i| (0..N).map(|l| a[l * N + i] * residual[l]).sum());
    }
    let mut x = [0.0; N];
    for t in 0..steps {
        let (a, b, _) = ltv.step_matrices(t);
        let gain = &gains[t * m * width..(t + 1) * m * width];
        let step = &mut du[t * m..(t + 1) * m];
        for (i, v) in step.iter_mut().enumerate() {
            let row = &gain[i * width..(i + 1) * width];
            *v = (0..N).map(|j| row[j] * x[j]).sum::<f64>() + row[N];
        }
        x = std::array::from_fn(|i| {
            (0..N).map(|j| a[i * N + j] * x[j]).sum::<f64>()
                + (0..m).map(|l| b[i * m + l] * step[l]).sum::<f64>()
        });
    }
    Ok(())
}

/// The lower Cholesky factor of the k×k row-major `s`, in place (upper part left as is).
/// False if s is not positive definite (or not finite).
fn cholesky_in_place(s: &mut [f64], k: usize) -> bool {
    for j in 0..k {
        let d = s[j * k + j] - (0..j).map(|l| s[j * k + l] * s[j * k + l]).sum::<f64>();
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        s[j * k + j] = d;
        for i in j + 1..k {
            let v = s[i * k + j] - (0..j).map(|l| s[i * k + l] * s[j * k + l]).sum::<f64>();
            s[i * k + j] = v / d;
        }
    }
    true
}

/// Solves L Lᵀ X = B in place for the k rows of `b` (row-major, `width` columns), L from
/// [`cholesky_in_place`].
fn cholesky_solve(l: &[f64], k: usize, b: &mut [f64], width: usize) {
    for col in 0..width {
        for i in 0..k {
            let v = b[i * width + col]
                - (0..i)
                    .map(|j| l[i * k + j] * b[j * width + col])
                    .sum::<f64>();
            b[i * width + col] = v / l[i * k + i];
        }
        for i in (0..k).rev() {
            let v = b[i * width + col]
                - (i + 1..k)
                    .map(|j| l[j * k + i] * b[j * width + col])
                    .sum::<f64>();
            b[i * width + col] = v / l[i * k + i];
        }
    }
}
