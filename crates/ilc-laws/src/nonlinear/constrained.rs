//! Constrained ILC on a nonlinear plant: one sparse QP in the states of the linearized trial
//! per update (cargo feature `qp`).
use super::Along;
use crate::law::positive;
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use ilc_model::nonlinear::NonlinearModel;

/// Constrained ILC on a nonlinear plant: the QP of [`crate::ConstrainedParams`] with J(u_k),
/// the nominal Jacobian at the current input, in place of G. Per update
/// v = argmin (v − u)ᵀW(v − u) + α vᵀF, W = q JᵀJ + r I, F = q Jᵀ(−e) + r u,
/// s.t. |v| ≤ u_max per channel; u ← v. One clarabel solve per update, posed in the states
/// of the linearized trial (J is never formed, the KKT system is block-banded). With bounds that do not bind and α = 2 the step minimizes
/// q‖e − J(v − u)‖² + r‖v‖²: v = u + W⁻¹(q Jᵀe − r u). Unlike
/// [`NonlinearNormOptimal`](super::NonlinearNormOptimal), which weighs the change
/// r‖v − u‖², it weighs the input itself.
#[derive(Debug)]
pub struct NonlinearConstrained<M: NonlinearModel> {
    along: Along<M>,
    q: f64,
    r: f64,
    alpha: f64,
    upper: Vec<f64>,
    settings: ilc_opt::QpSettings,
    log: Vec<crate::QpRecord>,
}

impl<M: NonlinearModel> NonlinearConstrained<M> {
    /// The law for the nominal `model` over `n_steps` from `x0` with weights q, r > 0, step
    /// 0 < α ≤ 2 and the bound `u_max` per input channel (one entry: every channel).
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] for a weight, α or bound out of range,
    /// [`LawError::Model`] for an `x0` of the wrong length.
    pub fn new(
        model: M,
        x0: &[f64],
        n_steps: usize,
        (q, r, alpha): (f64, f64, f64),
        u_max: &[f64],
    ) -> Result<Self, LawError> {
        let (q, r) = (positive("q", q)?, positive("r", r)?);
        if !(alpha > 0.0 && alpha <= 2.0) {
            return Err(LawError::InvalidParameter {
                what: "alpha",
                expected: "0 < α ≤ 2",
                value: alpha,
            });
        }
        let m = model.dims().1;
        if u_max.is_empty() || (u_max.len() != 1 && u_max.len() != m) {
            return Err(LawError::Unsupported(format!(
                "u_max has {} entries: one per input channel ({m}) or one for all",
                u_max.len()
            )));
        }
        for &b in u_max {
            positive("u_max", b)?;
        }
        let upper = (0..n_steps * m)
            .map(|i| u_max[(i % m) % u_max.len()])
            .collect();
        Ok(Self {
            along: Along::new(model, x0, n_steps)?,
            q,
            r,
            alpha,
            upper,
            settings: crate::ConstrainedParams::qp_settings(),
            log: Vec::new(),
        })
    }
    /// Every QP solve so far: status, interior-point iterations, clarabel's time.
    pub fn qp_log(&self) -> &[crate::QpRecord] {
        &self.log
    }
    /// Refuses a starting input outside `u_max`, naming the first samples.
    ///
    /// # Errors
    /// [`LawError::OutsideBounds`].
    pub fn check_start(&self, u0: &[f64]) -> Result<(), LawError> {
        let m = self.along.model.dims().1;
        let bad: Vec<String> = u0
            .iter()
            .zip(&self.upper)
            .enumerate()
            .filter(|(_, (u, b))| u.abs() > **b)
            .take(5)
            .map(|(i, (u, b))| format!("sample {} channel {}: {u} (bound {b})", i / m, i % m))
            .collect();
        if bad.is_empty() {
            Ok(())
        } else {
            Err(LawError::OutsideBounds {
                bound: "u_max",
                samples: bad.join(", "),
            })
        }
    }
}

impl<M: NonlinearModel> LearningLaw for NonlinearConstrained<M> {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let ltv = self.along.linearize(trial, next)?;
        let problem = sparse_qp(&ltv, trial, (self.q, self.r, self.alpha), &self.upper)?;
        let sol = problem.solve(&self.settings)?;
        self.log.push(crate::QpRecord {
            status: sol.status,
            iterations: sol.iterations,
            seconds: sol.solve_time,
        });
        if !sol.status.has_solution() {
            return Err(LawError::QpNotSolved {
                status: sol.status,
                iterations: sol.iterations,
                culprit: None,
            });
        }
        // x holds (v, ξ): the update is v
        for ((n, x), b) in next.iter_mut().zip(&sol.x).zip(&self.upper) {
            *n = x.clamp(-b, *b);
        }
        Ok(UpdateInfo {
            qp_iterations: Some(sol.iterations),
            ..UpdateInfo::default()
        })
    }

    /// The QP log without its wall times (the update itself depends on the last trial alone).
    fn memory(&self) -> serde_json::Value {
        crate::constrained::QpLog::memory(&self.log)
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        crate::constrained::QpLog::restore(&mut self.log, memory)
    }

    /// `qp_solves`: every solve's status, iterations and time.
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        crate::constrained::QpLog::report(&self.log)
    }
}

/// The update's QP in the states of the linearized trial instead of the dense J: variables
/// (v, ξ) with ξ_t = δx_{t+1} the state after step t driven by v, ξ_t = A_t ξ_{t−1} + B_t v_t
/// (ξ_{−1} = 0) as equalities, so that z = J v is C_{t+1} ξ_t step by step. The objective
/// ½vᵀ(2W)v + (αF − 2Wu)ᵀv with W = qJᵀJ + rI and F = −qJᵀe + ru becomes
/// q Σ‖C ξ_t‖² + r‖v‖² + Σ ξ_tᵀC_{t+1}ᵀ(−αq e_t − 2q (Ju)_t) + (α − 2) r uᵀv, the same
/// function of v. Its KKT system is block-banded, so clarabel's sparse LDL factors it in
/// O(N·(n + m)³) instead of the O((N·m)³) of the dense N·m × N·m W (0.21 s per solve at
/// N = 200 on the unicycle, and cubic in N).
fn sparse_qp(
    ltv: &ilc_model::nonlinear::LtvLifted,
    trial: &TrialView<'_>,
    (q, r, alpha): (f64, f64, f64),
    upper: &[f64],
) -> Result<ilc_opt::QpProblem, LawError> {
    use ilc_model::LiftedOperator;
    let (n, m, p) = ltv.dims();
    let steps = ltv.n_steps();
    let (nv, nx) = (steps * m, steps * n);
    let mut ju = vec![0.0; steps * p];
    ltv.apply(trial.u, &mut ju)?;
    let mut hessian = Vec::with_capacity(nv + steps * n * n);
    let mut linear = vec![0.0; nv + nx];
    for (i, (l, u)) in linear.iter_mut().zip(trial.u).enumerate() {
        hessian.push((i, i, 2.0 * r));
        *l = (alpha - 2.0) * r * u;
    }
    let equalities = crate::constrained::dynamics_equalities(
        (steps, n, m),
        |t, i, k| ltv.step_matrices(t).0[i * n + k],
        |t, i, j| ltv.step_matrices(t).1[i * m + j],
    );
    for t in 0..steps {
        let c = ltv.step_matrices(t).2;
        let xi = nv + t * n;
        let w: Vec<f64> = (0..p)
            .map(|k| -alpha * q * trial.e[t * p + k] - 2.0 * q * ju[t * p + k])
            .collect();
        for i in 0..n {
            // 2q CᵀC and Cᵀw, C = C_{t+1} row-major p×n
            for j in 0..n {
                let cc: f64 = (0..p).map(|k| c[k * n + i] * c[k * n + j]).sum();
                if cc.abs() > 0.0 {
                    hessian.push((xi + i, xi + j, 2.0 * q * cc));
                }
            }
            linear[xi + i] = (0..p).map(|k| c[k * n + i] * w[k]).sum();
        }
    }
    let (mut lower, mut up) = (
        vec![f64::NEG_INFINITY; nv + nx],
        vec![f64::INFINITY; nv + nx],
    );
    for ((lo, hi), b) in lower.iter_mut().zip(up.iter_mut()).zip(upper) {
        (*lo, *hi) = (-b, *b);
    }
    Ok(ilc_opt::QpProblem::new(
        ilc_opt::QpMatrix::from_triplets(nv + nx, nv + nx, &hessian)?,
        linear,
    )
    .with_equalities(
        ilc_opt::QpMatrix::from_triplets(nx, nv + nx, &equalities)?,
        vec![0.0; nx],
    )
    .with_bounds(lower, up))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ilc_model::nonlinear::{linearize, Unicycle};
    use ilc_model::LiftedOperator;

    /// With bounds that do not bind and α = 2, the constrained QP (clarabel, interior point)
    /// gives the closed-form minimizer of q‖e − J(v − u)‖² + r‖v‖²,
    /// v = u + (q JᵀJ + r I)⁻¹(q Jᵀe − r u), by a Cholesky solve; with bounds that bind,
    /// every entry stays within them and the objective is no better than the closed form's.
    #[test]
    fn the_constrained_step_is_the_regularized_minimizer() {
        use faer::linalg::solvers::Solve;
        use ilc_model::nonlinear::NonlinearPlant;
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let x0 = [0.0, 0.0, 1.0];
        let n = 25;
        let u: Vec<f64> = (0..2 * n)
            .map(|i| 0.5 + 0.2 * (i as f64 * 0.3).cos())
            .collect();
        let e: Vec<f64> = (0..2 * n).map(|i| 0.3 * (i as f64 * 0.11).sin()).collect();
        let (q, r) = (1.0, 1e-3);
        let view = first_trial(&u, &e);
        let mut plant = NonlinearPlant::new(model, n, &x0).unwrap();
        let (ltv, _) = linearize(&model, &x0, &u).unwrap();
        let j = ltv.dense();
        let mut w = faer::Scale(q) * (j.transpose() * &j);
        for i in 0..w.nrows() {
            w[(i, i)] += r;
        }
        let um = faer::MatRef::from_column_major_slice(&u, u.len(), 1);
        let em = faer::MatRef::from_column_major_slice(&e, e.len(), 1);
        let rhs = faer::Scale(q) * (j.transpose() * em) - faer::Scale(r) * um;
        let step = w.llt(faer::Side::Lower).unwrap().solve(&rhs);
        let closed: Vec<f64> = u
            .iter()
            .zip(step.col_as_slice(0))
            .map(|(a, b)| a + b)
            .collect();
        let mut loose = NonlinearConstrained::new(model, &x0, n, (q, r, 2.0), &[50.0]).unwrap();
        let mut next = vec![0.0; 2 * n];
        loose.update(&view, &mut plant, &mut next).unwrap();
        let scale = closed.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for (a, b) in next.iter().zip(&closed) {
            assert!((a - b).abs() < 1e-6 * scale, "QP {a} vs closed form {b}");
        }
        let bound = 0.55;
        let mut tight =
            NonlinearConstrained::new(model, &x0, n, (q, r, 2.0), &[bound, bound]).unwrap();
        tight.update(&view, &mut plant, &mut next).unwrap();
        assert!(next.iter().all(|v| v.abs() <= bound));
        assert!(
            closed.iter().any(|v| v.abs() > bound),
            "the bound must bind"
        );
        let objective = |v: &[f64]| {
            let dv: Vec<f64> = v.iter().zip(&u).map(|(a, b)| a - b).collect();
            let mut jdv = vec![0.0; 2 * n];
            ltv.apply(&dv, &mut jdv).unwrap();
            q * e
                .iter()
                .zip(&jdv)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                + r * v.iter().map(|x| x * x).sum::<f64>()
        };
        assert!(objective(&next) >= objective(&closed) - 1e-12);
    }

    /// Iteration 0 with input `u` and error `e` (the output is not read by these laws).
    fn first_trial<'a>(u: &'a [f64], e: &'a [f64]) -> TrialView<'a> {
        TrialView {
            iteration: 0,
            u,
            y: e,
            e,
            error_norm: 1.0,
        }
    }

    /// The QP in the states gives the update of the same QP posed with the dense J
    /// (v = argmin ½vᵀ(2W)v + (αF − 2Wu)ᵀv, |v| ≤ u_max): a second formulation, here with
    /// bounds that bind and α ≠ 2.
    #[test]
    fn the_state_qp_equals_the_dense_qp() {
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let x0 = [0.0, 0.0, 1.0];
        let n = 30;
        let (q, r, alpha, bound) = (1.0, 1e-3, 1.5, 0.7);
        let u: Vec<f64> = (0..2 * n)
            .map(|i| 0.5 + 0.15 * (i as f64 * 0.37).sin())
            .collect();
        let e: Vec<f64> = (0..2 * n).map(|i| 0.3 * (i as f64 * 0.21).cos()).collect();
        let view = first_trial(&u, &e);
        let mut plant = ilc_model::nonlinear::NonlinearPlant::new(model, n, &x0).unwrap();
        let mut law = NonlinearConstrained::new(model, &x0, n, (q, r, alpha), &[bound]).unwrap();
        let mut next = vec![0.0; 2 * n];
        law.update(&view, &mut plant, &mut next).unwrap();

        let (ltv, _) = linearize(&model, &x0, &u).unwrap();
        let j = ltv.dense();
        let w = crate::norm_optimal::weighted_gram(j.as_ref(), q, r);
        let um = faer::MatRef::from_column_major_slice(&u, u.len(), 1);
        let em = faer::MatRef::from_column_major_slice(&e, e.len(), 1);
        let f = faer::Scale(-q) * (j.transpose() * em) + faer::Scale(r) * um;
        let lin = faer::Scale(alpha) * &f - faer::Scale(2.0) * (&w * um);
        let p = faer::Scale(2.0) * &w;
        let dense = ilc_opt::QpProblem::new(
            ilc_opt::QpMatrix::from_dense(p.as_ref()),
            lin.col_as_slice(0).to_vec(),
        )
        .with_bounds(vec![-bound; 2 * n], vec![bound; 2 * n])
        .solve(&crate::ConstrainedParams::qp_settings())
        .unwrap();
        assert!(dense.status.has_solution(), "{:?}", dense.status);
        let binding = dense.x.iter().filter(|v| v.abs() > bound - 1e-6).count();
        assert!(binding > 0, "the bound must bind");
        // Both are interior-point solutions, each optimal to its own tolerance: they meet in
        // the objective (2.6e-10 relative here) and the state QP's v satisfies the dense
        // problem's optimality conditions (5.6e-7), while v itself differs by up to 3e-5: W
        // has eigenvalues down to 2r = 2e-3, so v is far less determined than the objective.
        let objective = |v: &[f64]| {
            let vm = faer::MatRef::from_column_major_slice(v, v.len(), 1);
            0.5 * (vm.transpose() * &p * vm)[(0, 0)] + (lin.transpose() * vm)[(0, 0)]
        };
        let (ours, theirs) = (objective(&next), objective(&dense.x));
        assert!(
            (ours - theirs).abs() <= 1e-9 * theirs.abs(),
            "{ours} vs {theirs}"
        );
        let vm = faer::MatRef::from_column_major_slice(&next, next.len(), 1);
        let grad = &p * vm + &lin;
        let gscale = lin
            .col_as_slice(0)
            .iter()
            .fold(0.0_f64, |m, v| m.max(v.abs()));
        let mut kkt = 0.0_f64;
        for (v, g) in next.iter().zip(grad.col_as_slice(0)) {
            let residual = if *v >= bound - 1e-6 {
                g.max(0.0) // at the upper bound only a descent out of the box may remain
            } else if *v <= -bound + 1e-6 {
                (-g).max(0.0)
            } else {
                g.abs()
            };
            kkt = kkt.max(residual / gscale);
        }
        assert!(
            kkt < 1e-6,
            "the state QP's v is not optimal for the dense QP: {kkt:e}"
        );
    }
}
