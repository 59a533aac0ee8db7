//! The TC kernel prior on the (integrated) impulse response and its marginal likelihood.
//!
//! The prior per output channel is θ_c ~ N(0, λ K ⊗ I_m) with K = Sᵈ K_TC Sᵈᵀ, K_TC[i, j] =
//! α^max(i,j) (lags 1 … L) and S the running sum: the TC kernel on the d-th difference of the
//! Markov sequence (d = 0 for stable plants; 1, 2 for plants with integrators, whose blocks
//! grow). With K = R Rᵀ and A = (R ⊗ I)ᵀ ΦᵀΦ (R ⊗ I) = V Λ Vᵀ, the noise variance σ² and
//! γ = σ²/λ enter only through Λ: −2 log p(Z) = n·p·log σ̂²(γ) + p Σ log(1 + Λᵢ/γ) + const with
//! σ̂²(γ) = Σ_c (z_cᵀz_c − Σᵢ c_{ci}²/(Λᵢ + γ)) / (n·p), c_c = Vᵀ(R ⊗ I)ᵀΦᵀz_c. So one
//! eigendecomposition per (d, α) and a 1-D search in γ.
use crate::IdentError;
use faer::{Mat, Side};

/// α from x = −log10(1 − α).
pub(crate) fn alpha_of(x: f64) -> f64 {
    1.0 - 10f64.powf(-x)
}

/// Golden-section minimum of `f` on [lo, hi] with `iterations` steps.
pub(crate) fn golden(
    mut lo: f64,
    mut hi: f64,
    iterations: usize,
    mut f: impl FnMut(f64) -> f64,
) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut fa, mut fb) = (f(a), f(b));
    for _ in 0..iterations {
        if fa < fb {
            hi = b;
            b = a;
            fb = fa;
            a = hi - r * (hi - lo);
            fa = f(a);
        } else {
            lo = a;
            a = b;
            fa = fb;
            b = lo + r * (hi - lo);
            fb = f(b);
        }
    }
    if fa < fb {
        a
    } else {
        b
    }
}

/// A factor R (L×L) with R Rᵀ = Sᵈ K_TC Sᵈᵀ.
pub(crate) fn factor(l: usize, alpha: f64, integrators: usize) -> Mat<f64> {
    // K_TC = R Rᵀ with R upper triangular, R[i, q] = a_q for q ≥ i, a_q² = α^(q+1) − α^(q+2)
    // (q < L − 1), a_{L−1}² = α^L: Cov(h_i, h_j) = Σ_{q ≥ max(i,j)} a_q² = α^(max+1).
    let a: Vec<f64> = (0..l)
        .map(|q| {
            let lag = (q + 1) as f64;
            if q + 1 < l {
                (alpha.powf(lag) * (1.0 - alpha)).sqrt()
            } else {
                alpha.powf(lag).sqrt()
            }
        })
        .collect();
    let mut r = Mat::from_fn(l, l, |i, q| if q >= i { a[q] } else { 0.0 });
    for _ in 0..integrators {
        for q in 0..l {
            for i in 1..l {
                let prev = r[(i - 1, q)];
                r[(i, q)] += prev;
            }
        }
    }
    r
}

/// One (d, α): its objective at the best γ, and what the posterior needs.
pub(crate) struct Evaluated {
    pub objective: f64,
    pub integrators: usize,
    pub alpha: f64,
    pub gamma: f64,
    pub sigma2: f64,
    rf: Mat<f64>,
    v: Mat<f64>,
    lambda: Vec<f64>,
    c: Mat<f64>,
}

impl Evaluated {
    /// The posterior mean θ (L·m × p) and W with Cov(θ_c) = σ² W Wᵀ: two O((L·m)³) products,
    /// computed for the chosen hyperparameters only, not for every one the search tries.
    pub(crate) fn posterior(&self) -> (Mat<f64>, Mat<f64>) {
        let (lm, p) = (self.c.nrows(), self.c.ncols());
        let scale = |i: usize| (self.lambda[i] + self.gamma).sqrt();
        let scaled = Mat::from_fn(lm, lm, |i, j| self.v[(i, j)] / scale(j));
        let w = &self.rf * &scaled;
        let coef = Mat::from_fn(lm, p, |i, col| self.c[(i, col)] / scale(i));
        (&w * &coef, w)
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate(
    gram: &Mat<f64>,
    b: &Mat<f64>,
    zz: &[f64],
    rows: usize,
    m: usize,
    l: usize,
    integrators: usize,
    alpha: f64,
) -> Result<Evaluated, IdentError> {
    let p = zz.len();
    let r = factor(l, alpha, integrators);
    let lm = l * m;
    let rf = Mat::from_fn(lm, lm, |row, col| {
        if row % m == col % m {
            r[(row / m, col / m)]
        } else {
            0.0
        }
    });
    let a = rf.transpose() * (gram * &rf);
    let a = Mat::from_fn(lm, lm, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let eig = a.self_adjoint_eigen(Side::Lower).map_err(|e| {
        IdentError::Numerical(format!(
            "eigendecomposition of the prior-weighted Gram matrix: {e:?}"
        ))
    })?;
    let lambda: Vec<f64> = eig.S().column_vector().iter().map(|x| x.max(0.0)).collect();
    let v = eig.U();
    let c = v.transpose() * (rf.transpose() * b);
    let n_tot = (rows * p) as f64;
    let lmax = lambda
        .iter()
        .copied()
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let objective = |log_gamma: f64| {
        let gamma = 10f64.powf(log_gamma);
        let mut q = 0.0;
        for (col, zc) in zz.iter().enumerate() {
            let fit: f64 = (0..lm)
                .map(|i| c[(i, col)].powi(2) / (lambda[i] + gamma))
                .sum();
            q += zc - fit;
        }
        let q = q.max(f64::MIN_POSITIVE);
        let logdet: f64 = lambda.iter().map(|li| (li / gamma).ln_1p()).sum();
        n_tot * (q / n_tot).ln() + p as f64 * logdet
    };
    let top = lmax.log10();
    // γ below 1e−11·Λ_max would divide round-off in c by round-off in Λ.
    let grid: Vec<f64> = (0..=60)
        .map(|i| top - 11.0 + 17.0 * i as f64 / 60.0)
        .collect();
    let (ibest, _) = grid
        .iter()
        .map(|&g| objective(g))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, f64::INFINITY));
    let lo = grid[ibest.saturating_sub(1)];
    let hi = grid[(ibest + 1).min(grid.len() - 1)];
    let log_gamma = golden(lo, hi, 30, objective);
    let gamma = 10f64.powf(log_gamma);
    let mut q = 0.0;
    for (col, zc) in zz.iter().enumerate() {
        q += zc
            - (0..lm)
                .map(|i| c[(i, col)].powi(2) / (lambda[i] + gamma))
                .sum::<f64>();
    }
    let sigma2 = (q / n_tot).max(0.0);
    Ok(Evaluated {
        objective: objective(log_gamma),
        integrators,
        alpha,
        gamma,
        sigma2,
        rf,
        v: v.to_owned(),
        lambda,
        c,
    })
}
