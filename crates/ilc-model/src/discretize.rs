//! Discretization: zero-order hold through a real matrix exponential, and forward Euler.
//!
//! ```
//! use ilc_model::{expm, StateSpace, Discretization};
//! use faer::mat;
//! // exp of a nilpotent matrix is a finite series.
//! let e = expm(mat![[0.0, 2.0], [0.0, 0.0]].as_ref())?;
//! assert!((e[(0, 1)] - 2.0).abs() < 1e-15);
//! let d = StateSpace::double_integrator_2d(0.8)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! assert!((d.a()[(0, 1)] - 0.8 * 0.05).abs() < 1e-15);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::{ModelError, StateSpace, TimeDomain};
use faer::prelude::*;
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// How a continuous model is turned into a discrete one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Discretization {
    /// Exact for piecewise-constant inputs: [A_d B_d; 0 I] = exp([A B; 0 0]·dt).
    #[default]
    ZeroOrderHold,
    /// A_d = I + A·dt, B_d = B·dt (first order; C·B_d = 0 for a double integrator).
    ForwardEuler,
}

impl StateSpace {
    /// Samples a continuous model with period `dt`.
    ///
    /// # Errors
    /// [`ModelError::WrongTimeDomain`] if the model is already discrete,
    /// [`ModelError::InvalidParameter`] if `dt` is not finite and positive.
    pub fn discretize(&self, dt: f64, method: Discretization) -> Result<StateSpace, ModelError> {
        if self.dt().is_some() {
            return Err(ModelError::WrongTimeDomain {
                operation: "discretize",
                expected: "continuous",
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ModelError::InvalidParameter {
                what: "dt",
                expected: "finite and > 0",
                value: dt,
            });
        }
        let (n, m) = (self.n_states(), self.n_inputs());
        let (ad, bd) = match method {
            Discretization::ZeroOrderHold => {
                let aug = Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
                    (true, true) => self.a()[(i, j)] * dt,
                    (true, false) => self.b()[(i, j - n)] * dt,
                    _ => 0.0,
                });
                let e = expm(aug.as_ref())?;
                (
                    e.as_ref().submatrix(0, 0, n, n).to_owned(),
                    e.as_ref().submatrix(0, n, n, m).to_owned(),
                )
            }
            Discretization::ForwardEuler => (
                Mat::from_fn(n, n, |i, j| {
                    f64::from(u8::from(i == j)) + self.a()[(i, j)] * dt
                }),
                Mat::from_fn(n, m, |i, j| self.b()[(i, j)] * dt),
            ),
        };
        StateSpace::new(
            ad,
            bd,
            self.c().to_owned(),
            Some(self.d().to_owned()),
            TimeDomain::Discrete { dt },
        )
    }
}

// Higham (2005), "The scaling and squaring method for the matrix exponential revisited",
// Table 2.3 (θ_m for double precision) and the Padé coefficients b_j of r_m,
// b_j = (2m − j)! m! / ((2m)! j! (m − j)!), scaled so that b_m = 1 (the integers
// (2m − j)! / (j! (m − j)!) divided by the last one).
const THETA: [(usize, f64); 4] = [
    (3, 1.495_585_217_958_292e-2),
    (5, 2.539_398_330_063_23e-1),
    (7, 9.504_178_996_162_932e-1),
    (9, 2.097_847_961_257_068e0),
];
const THETA_13: f64 = 5.371_920_351_148_152e0;
const B3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const B5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const B7: [f64; 8] = [
    17_297_280.0,
    8_648_640.0,
    1_995_840.0,
    277_200.0,
    25_200.0,
    1_512.0,
    56.0,
    1.0,
];
const B9: [f64; 10] = [
    17_643_225_600.0,
    8_821_612_800.0,
    2_075_673_600.0,
    302_702_400.0,
    30_270_240.0,
    2_162_160.0,
    110_880.0,
    3_960.0,
    90.0,
    1.0,
];
const B13: [f64; 14] = [
    64_764_752_532_480_000.0,
    32_382_376_266_240_000.0,
    7_771_770_303_897_600.0,
    1_187_353_796_428_800.0,
    129_060_195_264_000.0,
    10_559_470_521_600.0,
    670_442_572_800.0,
    33_522_128_640.0,
    1_323_241_920.0,
    40_840_800.0,
    960_960.0,
    16_380.0,
    182.0,
    1.0,
];

fn norm_1(a: MatRef<'_, f64>) -> f64 {
    (0..a.ncols())
        .map(|j| (0..a.nrows()).map(|i| a[(i, j)].abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

fn lin_comb(terms: &[(f64, &Mat<f64>)], n: usize) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(n, n);
    for (c, m) in terms {
        out += Scale(*c) * *m;
    }
    out
}

/// The matrix exponential e^A by scaling and squaring with a diagonal Padé approximant of
/// degree 3, 5, 7, 9 or 13 (Higham 2005, Algorithm 2.3), for a square finite matrix.
///
/// # Errors
/// [`ModelError::Dimension`] for a non-square matrix, [`ModelError::NonFinite`] for NaN or
/// infinite entries.
pub fn expm(a: MatRef<'_, f64>) -> Result<Mat<f64>, ModelError> {
    let n = a.nrows();
    check::shape("matrix exponential argument", a, n, n)?;
    check::finite_mat("matrix exponential argument", a)?;
    let ident = Mat::<f64>::identity(n, n);
    let a_norm = norm_1(a);
    let a_own = a.to_owned();
    let a2 = &a_own * &a_own;
    for (m, theta) in THETA {
        if a_norm <= theta {
            let coeffs: &[f64] = match m {
                3 => &B3,
                5 => &B5,
                7 => &B7,
                _ => &B9,
            };
            // Even powers A^0, A^2, …, A^{m−1}; U = A Σ b_{2k+1} A^{2k}, V = Σ b_{2k} A^{2k}.
            let mut powers = vec![ident.clone(), a2.clone()];
            while powers.len() < m.div_ceil(2) {
                let next = powers
                    .last()
                    .map(|p| p * &a2)
                    .unwrap_or_else(|| ident.clone());
                powers.push(next);
            }
            let odd: Vec<(f64, &Mat<f64>)> = powers
                .iter()
                .enumerate()
                .map(|(k, p)| (coeffs[2 * k + 1], p))
                .collect();
            let even: Vec<(f64, &Mat<f64>)> = powers
                .iter()
                .enumerate()
                .map(|(k, p)| (coeffs[2 * k], p))
                .collect();
            let u = &a_own * lin_comb(&odd, n);
            let v = lin_comb(&even, n);
            return pade_solve(&u, &v, 0);
        }
    }
    let s = if a_norm > THETA_13 {
        (a_norm / THETA_13).log2().ceil().max(0.0) as i32
    } else {
        0
    };
    let scale = 0.5_f64.powi(s);
    let a1 = Scale(scale) * &a_own;
    let a2 = &a1 * &a1;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let b = &B13;
    let inner_u = lin_comb(&[(b[13], &a6), (b[11], &a4), (b[9], &a2)], n);
    let u = &a1
        * (&a6 * inner_u + lin_comb(&[(b[7], &a6), (b[5], &a4), (b[3], &a2), (b[1], &ident)], n));
    let inner_v = lin_comb(&[(b[12], &a6), (b[10], &a4), (b[8], &a2)], n);
    let v = &a6 * inner_v + lin_comb(&[(b[6], &a6), (b[4], &a4), (b[2], &a2), (b[0], &ident)], n);
    pade_solve(&u, &v, s)
}

/// r = (V − U)⁻¹ (V + U), then s squarings.
fn pade_solve(u: &Mat<f64>, v: &Mat<f64>, squarings: i32) -> Result<Mat<f64>, ModelError> {
    let p = v + u;
    let q = v - u;
    let mut r = q.partial_piv_lu().solve(&p);
    for _ in 0..squarings {
        r = &r * &r;
    }
    check::finite_mat("matrix exponential", r.as_ref())
        .map_err(|_| ModelError::NoConvergence("matrix exponential (overflow)"))?;
    Ok(r)
}
