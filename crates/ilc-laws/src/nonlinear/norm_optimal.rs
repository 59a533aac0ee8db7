//! Norm-optimal ILC on a nonlinear plant, by the finite-horizon LQ tracking problem of the
//! linearized trial.
use super::lq_sweep;
use super::Along;
use crate::law::positive;
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::Solve;
use ilc_model::nonlinear::NonlinearModel;

/// Norm-optimal ILC on a nonlinear plant: δu = argmin q‖e − J δu‖² + r‖δu‖² =
/// (q JᵀJ + r I)⁻¹ q Jᵀ e with J the nominal Jacobian at u_k. The minimization is the
/// finite-horizon LQ tracking problem of the linearized trial, solved exactly by a backward
/// Riccati sweep and a forward pass ([`lq_tracking_step`]): O(N·(n + m)³) per iteration, with
/// no N·m × N·m matrix formed.
#[derive(Debug)]
pub struct NonlinearNormOptimal<M: NonlinearModel> {
    along: Along<M>,
    q: f64,
    r: f64,
}

impl<M: NonlinearModel> NonlinearNormOptimal<M> {
    /// The law for the nominal `model` over `n_steps` from `x0` with weights q, r > 0.
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] for weights that are not finite and > 0,
    /// [`LawError::Model`] for an `x0` of the wrong length.
    pub fn new(model: M, x0: &[f64], n_steps: usize, q: f64, r: f64) -> Result<Self, LawError> {
        let (q, r) = (positive("q", q)?, positive("r", r)?);
        Ok(Self {
            along: Along::new(model, x0, n_steps)?,
            q,
            r,
        })
    }
}

impl<M: NonlinearModel> LearningLaw for NonlinearNormOptimal<M> {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let ltv = self.along.linearize(trial, next)?;
        lq_tracking_step(&ltv, trial.e, self.q, self.r, next)?;
        for (n, u) in next.iter_mut().zip(trial.u) {
            *n += u;
        }
        Ok(UpdateInfo::default())
    }
}

/// δu = (q JᵀJ + r I)⁻¹ q Jᵀ e for the lifted LTV Jacobian J of `ltv`, without forming J: the
/// minimizer of q Σ‖e_t − C_{t+1} x_{t+1}‖² + r Σ‖δu_t‖² over x_{t+1} = A_t x_t + B_t δu_t,
/// x_0 = 0. Backward, with V_{t+1}(x) = xᵀP x − 2sᵀx (P = 0, s = 0 after the last step),
/// M = qCᵀC + P and g = qCᵀe_t + s: S = rI + BᵀMB, δu_t = K x_t + k with K = −S⁻¹BᵀMA,
/// k = S⁻¹Bᵀg, then P ← AᵀM(A + BK) and s ← Aᵀ(g − MBk). Forward from x_0 = 0.
///
/// ```
/// use ilc_laws::nonlinear::lq_tracking_step;
/// use ilc_model::nonlinear::{linearize, Unicycle};
/// use ilc_model::LiftedOperator;
/// let n = 20;
/// let u = vec![0.6; 2 * n];
/// let (ltv, _) = linearize(&Unicycle::new(0.05, 1.0, 1.0)?, &[0.0, 0.0, 1.0], &u)?;
/// let e: Vec<f64> = (0..2 * n).map(|i| 0.1 * (i as f64).sin()).collect();
/// let (q, r) = (1.0, 1e-2);
/// let mut du = vec![0.0; 2 * n];
/// lq_tracking_step(&ltv, &e, q, r, &mut du)?;
/// // the normal equations, by the LTV products: q Jᵀ(e − J δu) = r δu
/// let mut jdu = vec![0.0; 2 * n];
/// ltv.apply(&du, &mut jdu)?;
/// let residual: Vec<f64> = e.iter().zip(&jdu).map(|(a, b)| q * (a - b)).collect();
/// let mut g = vec![0.0; 2 * n];
/// ltv.apply_transpose(&residual, &mut g)?;
/// for (gi, di) in g.iter().zip(&du) {
///     assert!((gi - r * di).abs() < 1e-10, "{gi} vs {}", r * di);
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// Up to 8 states the sweep runs on fixed-size arrays (the unicycle's update at N = 200 took
/// 1.3 ms on faer's small matrices); the two give the same δu to rounding (a test checks
/// 1e-12 relative).
///
/// # Errors
/// [`LawError::Factorization`] when an S is not positive definite (a non-finite model).
pub fn lq_tracking_step(
    ltv: &ilc_model::nonlinear::LtvLifted,
    e: &[f64],
    q: f64,
    r: f64,
    du: &mut [f64],
) -> Result<(), LawError> {
    let (n, m, p) = ltv.dims();
    let steps = ltv.n_steps();
    for (what, v, len) in [("error", e, steps * p), ("input step", &*du, steps * m)] {
        if v.len() != len {
            return Err(LawError::Length {
                what,
                found: v.len(),
                expected: len,
            });
        }
    }
    match n {
        1 => lq_sweep::sweep_fixed::<1>(ltv, e, q, r, du),
        2 => lq_sweep::sweep_fixed::<2>(ltv, e, q, r, du),
        3 => lq_sweep::sweep_fixed::<3>(ltv, e, q, r, du),
        4 => lq_sweep::sweep_fixed::<4>(ltv, e, q, r, du),
        5 => lq_sweep::sweep_fixed::<5>(ltv, e, q, r, du),
        6 => lq_sweep::sweep_fixed::<6>(ltv, e, q, r, du),
        7 => lq_sweep::sweep_fixed::<7>(ltv, e, q, r, du),
        8 => lq_sweep::sweep_fixed::<8>(ltv, e, q, r, du),
        _ => sweep_dyn(ltv, e, q, r, du),
    }
}

/// The sweep on faer matrices, for any state size (lengths checked by the caller).
fn sweep_dyn(
    ltv: &ilc_model::nonlinear::LtvLifted,
    e: &[f64],
    q: f64,
    r: f64,
    du: &mut [f64],
) -> Result<(), LawError> {
    use faer::{Mat, MatRef, Scale, Side};
    let (n, m, p) = ltv.dims();
    let steps = ltv.n_steps();
    let matrices = |t: usize| {
        let (a, b, c) = ltv.step_matrices(t);
        (
            MatRef::from_row_major_slice(a, n, n),
            MatRef::from_row_major_slice(b, n, m),
            MatRef::from_row_major_slice(c, p, n),
        )
    };
    let mut value_p = Mat::<f64>::zeros(n, n);
    let mut value_s = Mat::<f64>::zeros(n, 1);
    let mut gains = Vec::with_capacity(steps);
    for t in (0..steps).rev() {
        let (a, b, c) = matrices(t);
        let et = MatRef::from_column_major_slice(&e[t * p..(t + 1) * p], p, 1);
        let mut mm = Scale(q) * (c.transpose() * c) + &value_p;
        // M is symmetric in exact arithmetic; keep it so against rounding over N steps
        for i in 0..n {
            for j in 0..i {
                let v = 0.5 * (mm[(i, j)] + mm[(j, i)]);
                (mm[(i, j)], mm[(j, i)]) = (v, v);
            }
        }
        let g = Scale(q) * (c.transpose() * et) + &value_s;
        let mb = &mm * b;
        let mut schur = b.transpose() * &mb;
        for i in 0..m {
            schur[(i, i)] += r;
        }
        let llt = schur.llt(Side::Lower).map_err(|_| {
            LawError::Factorization(format!("r I + BᵀMB of the LQ sweep at step {t}"))
        })?;
        let feedback = -llt.solve(mb.transpose() * a);
        let feedforward = llt.solve(b.transpose() * &g);
        value_p = a.transpose() * (&mm * (a + b * &feedback));
        value_s = a.transpose() * (&g - &mb * &feedforward);
        gains.push((feedback, feedforward));
    }
    let mut x = Mat::<f64>::zeros(n, 1);
    for (t, (feedback, feedforward)) in gains.iter().rev().enumerate() {
        let (a, b, _) = matrices(t);
        let step = feedback * &x + feedforward;
        du[t * m..(t + 1) * m].copy_from_slice(step.col_as_slice(0));
        x = a * &x + b * &step;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ilc_model::nonlinear::{linearize, Unicycle};

    /// The Riccati sweep gives the dense closed form (q JᵀJ + r I)⁻¹ q Jᵀ e, J formed by the
    /// LTV lifting and the system solved by Cholesky: a second algorithm. They differ by up to
    /// 3e-11 of max |δu| (at N = 120, r/q = 1e-5, where cond(q JᵀJ + r I) ≈ 1e7); the bound
    /// 1e-9 is that condition number times ε.
    /// The fixed-size sweep against the faer one, on the unicycle config's trial (N = 200,
    /// dt = 0.05) and on longer ones: the same δu to 1e-12 of max |δu| (the issue's bar).
    #[test]
    fn the_fixed_size_sweep_equals_the_faer_sweep() {
        let x0 = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
        for (n, q, r) in [(200, 1.0, 1e-3), (200, 1.0, 1e-6), (2000, 10.0, 1e-2)] {
            let model = Unicycle::new(10.0 / n as f64, 1.0, 1.0).unwrap();
            let u: Vec<f64> = (0..2 * n)
                .map(|i| 0.6 + 0.2 * (i as f64 * 0.029).sin())
                .collect();
            let e: Vec<f64> = (0..2 * n).map(|i| 0.3 * (i as f64 * 0.013).cos()).collect();
            let (ltv, _) = linearize(&model, &x0, &u).unwrap();
            let (mut fixed, mut faer) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
            lq_tracking_step(&ltv, &e, q, r, &mut fixed).unwrap();
            sweep_dyn(&ltv, &e, q, r, &mut faer).unwrap();
            let scale = faer.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            let worst = fixed
                .iter()
                .zip(&faer)
                .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                worst <= 1e-12 * scale,
                "N = {n}, r = {r}: {worst:e} of {scale}"
            );
        }
    }

    #[test]
    fn the_lq_sweep_equals_the_dense_norm_optimal_step() {
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let x0 = [0.0, 0.0, 1.0];
        for (n, q, r) in [
            (1, 1.0, 1e-3),
            (7, 2.0, 0.5),
            (60, 1.0, 1e-3),
            (120, 10.0, 1e-4),
        ] {
            let u: Vec<f64> = (0..2 * n)
                .map(|i| 0.6 + 0.2 * (i as f64 * 0.29).sin())
                .collect();
            let e: Vec<f64> = (0..2 * n).map(|i| 0.3 * (i as f64 * 0.13).cos()).collect();
            let (ltv, _) = linearize(&model, &x0, &u).unwrap();
            let mut du = vec![0.0; 2 * n];
            lq_tracking_step(&ltv, &e, q, r, &mut du).unwrap();
            let j = ltv.dense();
            let h = crate::norm_optimal::weighted_gram(j.as_ref(), q, r);
            let em = faer::MatRef::from_column_major_slice(&e, e.len(), 1);
            let dense = h
                .llt(faer::Side::Lower)
                .unwrap()
                .solve(faer::Scale(q) * (j.transpose() * em));
            let scale = dense
                .col_as_slice(0)
                .iter()
                .fold(0.0_f64, |m, v| m.max(v.abs()));
            for (a, b) in du.iter().zip(dense.col_as_slice(0)) {
                assert!(
                    (a - b).abs() <= 1e-9 * scale,
                    "N = {n}: sweep {a} vs dense {b}"
                );
            }
        }
    }
}
