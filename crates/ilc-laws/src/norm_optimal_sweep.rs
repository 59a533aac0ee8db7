//! Norm-optimal ILC for an LTI nominal model by its two-pass Riccati form (the causal /
//! anti-causal implementation of Amann, Owens & Rogers 1996): the same update as the dense
//! law of [`crate::norm_optimal`], Δu = (q GᵀG + (r + ρ) I)⁻¹ (q Gᵀe − ρu), without G.
//!
//! The update is the LQ tracking problem of the lifted trial: minimize
//! q Σ‖e_t − C̃ x_{t+1}‖² + Σ[(r + ρ)‖δu_t‖² + 2ρ u_tᵀδu_t] over x_{t+1} = A x_t + B δu_t,
//! x_0 = 0, with C̃ = C A^{r−1} for the window's relative degree r ≥ 1 (the window's sample t
//! is y_{r+t} = C A^{r−1} x_{t+1}). Its Riccati matrices P_t and feedback gains K_t depend on
//! t only, not on the error, so the design computes them once (O(N·n³)); an update is one
//! anti-causal pass for the adjoint s_t and one causal pass for δu_t, O(N·(n² + n·m + n·p)):
//! at the seed's N = 200 about 13 000 multiply-adds instead of the dense law's 240 000.
//!
//! Backward, with P_N = 0: M_t = q C̃ᵀC̃ + P_{t+1}, S_t = (r + ρ)I + BᵀM_tB,
//! K_t = −S_t⁻¹BᵀM_tA, P_t = AᵀM_t(A + BK_t). An update: s_N = 0, g_t = qC̃ᵀe_t + s_{t+1},
//! k_t = S_t⁻¹(Bᵀg_t − ρu_t), s_t = Aᵀg_t − AᵀM_tB k_t; then from x_0 = 0,
//! δu_t = K_t x_t + k_t, x_{t+1} = A x_t + B δu_t.
//!
//! ```
//! use ilc_laws::norm_optimal::NormOptimalParams;
//! use ilc_laws::{Design, Nominal, SimulatedPlant, TrialView};
//! use ilc_model::{Discretization, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 50, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 50, &[0.0; 4])?;
//! let params = NormOptimalParams { q: 1.0, r: 1e-3, effort: 1e-4 };
//! let (mut sweep, mut dense) = (params.design(&nominal)?, params.design_dense(&nominal)?);
//! let e: Vec<f64> = (0..100).map(|i| (i as f64 * 0.2).sin()).collect();
//! let u: Vec<f64> = (0..100).map(|i| 0.1 * i as f64).collect();
//! let view = TrialView { iteration: 0, u: &u, y: &u, e: &e, error_norm: 1.0 };
//! let (mut a, mut b) = (vec![0.0; 100], vec![0.0; 100]);
//! sweep.update(&view, &mut plant, &mut a)?;
//! dense.update(&view, &mut plant, &mut b)?;
//! assert!(a.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-9 * (1.0 + b.abs())));
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::Solve;
use faer::{Mat, Scale, Side};
use ilc_model::kernel::{dot_onto, row_major};

/// Norm-optimal ILC on an LTI model by the two-pass Riccati form.
#[derive(Clone)]
pub struct SweepNormOptimal {
    dims: (usize, usize, usize),
    steps: usize,
    /// A, B (row-major), Aᵀ and q·C̃ᵀ (row-major, n × p).
    a: Vec<f64>,
    b: Vec<f64>,
    at: Vec<f64>,
    qct: Vec<f64>,
    effort: f64,
    /// Per step t (in time order): K_t (m × n), H_t = S_t⁻¹Bᵀ (m × n), E_t = ρS_t⁻¹
    /// (m × m), W_t = AᵀM_tB (n × m), row-major, one block of `stride` numbers.
    gains: Vec<f64>,
    stride: usize,
    /// The adjoint, the state and the gradient term, reused between updates.
    scratch: (Vec<f64>, Vec<f64>, Vec<f64>),
}

impl SweepNormOptimal {
    /// The law for `nominal` with weights q, r and effort ρ (checked by the caller); None
    /// where the two-pass form does not apply or does not pay (a feedthrough, relative degree
    /// 0; more than 64 states, or n² > N·m): the dense law then runs.
    /// Whether the two-pass form is the law's path on `nominal` (else the dense Cholesky).
    pub(crate) fn applies(nominal: &Nominal) -> bool {
        let rd = nominal.window().relative_degree;
        let model = nominal.model();
        let (n, m) = (model.n_states(), model.n_inputs());
        // Many states (an identified FIR realization has N·m): the sweep's O(N·n³) design
        // and O(N·n²) update would cost more than the dense law.
        rd > 0 && n <= 64 && n * n <= nominal.n_steps() * m
    }

    pub(crate) fn design(
        nominal: &Nominal,
        q: f64,
        r: f64,
        effort: f64,
    ) -> Result<Option<Self>, LawError> {
        if !Self::applies(nominal) {
            return Ok(None);
        }
        let rd = nominal.window().relative_degree;
        let model = nominal.model();
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        let (a, b) = (model.a(), model.b());
        let mut ct = model.c().to_owned();
        for _ in 1..rd {
            ct = &ct * a;
        }
        let ctc = Scale(q) * (ct.transpose() * &ct);
        let steps = nominal.n_steps();
        let stride = 3 * m * n + m * m;
        let mut gains = vec![0.0; steps * stride];
        let mut value = Mat::<f64>::zeros(n, n);
        let identity = Mat::<f64>::identity(m, m);
        for t in (0..steps).rev() {
            let mut mm = &ctc + &value;
            // M is symmetric in exact arithmetic; keep it so against rounding over N steps
            for i in 0..n {
                for j in 0..i {
                    let v = 0.5 * (mm[(i, j)] + mm[(j, i)]);
                    (mm[(i, j)], mm[(j, i)]) = (v, v);
                }
            }
            let mb = &mm * b;
            let mut schur = b.transpose() * &mb;
            for i in 0..m {
                schur[(i, i)] += r + effort;
            }
            let llt = schur.llt(Side::Lower).map_err(|_| {
                LawError::Factorization(format!("(r + ρ)I + BᵀMB of the Riccati sweep at step {t}"))
            })?;
            let inverse = llt.solve(&identity);
            let feedback = -(&inverse * (mb.transpose() * a));
            let h = &inverse * b.transpose();
            let e = Scale(effort) * &inverse;
            let w = a.transpose() * &mb;
            let block = &mut gains[t * stride..(t + 1) * stride];
            let mut at = 0;
            for mat in [feedback.as_ref(), h.as_ref(), e.as_ref(), w.as_ref()] {
                let v = row_major(mat);
                block[at..at + v.len()].copy_from_slice(&v);
                at += v.len();
            }
            value = a.transpose() * (&mm * (a + b * &feedback));
        }
        if gains.iter().any(|g| !g.is_finite()) {
            return Err(LawError::Factorization(
                "the Riccati sweep of norm-optimal ILC is not finite".into(),
            ));
        }
        Ok(Some(Self {
            dims: (n, m, p),
            steps,
            a: row_major(a),
            b: row_major(b),
            at: row_major(a.transpose()),
            qct: row_major((Scale(q) * ct.transpose()).as_ref()),
            effort,
            gains,
            stride,
            scratch: (vec![0.0; n], vec![0.0; n], vec![0.0; n]),
        }))
    }

    /// δu for the error `e` at the input `u`.
    fn step(&mut self, e: &[f64], u: &[f64], du: &mut [f64]) {
        let (n, m, p) = self.dims;
        let (s, x, g) = &mut self.scratch;
        s.fill(0.0);
        // Anti-causal: the adjoint s_t, and k_t into du.
        for t in (0..self.steps).rev() {
            let block = &self.gains[t * self.stride..(t + 1) * self.stride];
            let (h, rest) = block[m * n..].split_at(m * n);
            let (em, w) = rest.split_at(m * m);
            let et = &e[t * p..(t + 1) * p];
            for (gi, (si, row)) in g.iter_mut().zip(s.iter().zip(self.qct.chunks_exact(p))) {
                *gi = dot_onto(*si, row, et);
            }
            let ut = &u[t * m..(t + 1) * m];
            let kt = &mut du[t * m..(t + 1) * m];
            for (ki, (hrow, erow)) in kt.iter_mut().zip(h.chunks_exact(n).zip(em.chunks_exact(m))) {
                *ki = dot_onto(0.0, hrow, g);
                if self.effort > 0.0 {
                    *ki -= dot_onto(0.0, erow, ut);
                }
            }
            for (si, (arow, wrow)) in s
                .iter_mut()
                .zip(self.at.chunks_exact(n).zip(w.chunks_exact(m)))
            {
                *si = dot_onto(0.0, arow, g) - dot_onto(0.0, wrow, kt);
            }
        }
        // Causal: δu_t = K_t x_t + k_t, x_{t+1} = A x_t + B δu_t.
        x.fill(0.0);
        for t in 0..self.steps {
            let k = &self.gains[t * self.stride..t * self.stride + m * n];
            let dut = &mut du[t * m..(t + 1) * m];
            for (d, krow) in dut.iter_mut().zip(k.chunks_exact(n)) {
                *d = dot_onto(*d, krow, x);
            }
            for (gi, (arow, brow)) in g
                .iter_mut()
                .zip(self.a.chunks_exact(n).zip(self.b.chunks_exact(m)))
            {
                *gi = dot_onto(dot_onto(0.0, arow, x), brow, dut);
            }
            x.copy_from_slice(g);
        }
    }
}

impl LearningLaw for SweepNormOptimal {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let (_, m, p) = self.dims;
        trial.check_lengths(next, self.steps * m, self.steps * p)?;
        self.step(trial.e, trial.u, next);
        for (n, u) in next.iter_mut().zip(trial.u) {
            *n += u;
        }
        Ok(UpdateInfo::default())
    }
    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        Some(Box::new(self.clone()))
    }
}

#[cfg(test)]
mod tests {
    use crate::norm_optimal::NormOptimalParams;
    use crate::{Design, Nominal, SimulatedPlant, TrialView};
    use ilc_model::{Discretization, StateSpace};

    /// The sweep and the dense Cholesky law against a third algorithm, the SVD of G, on plants
    /// of relative degree 1 (ZOH) and 2 (forward Euler: CB = 0), with and without an effort
    /// weight: the sweep is within 6e-12 of max|Δu|, the Cholesky of the ill-conditioned
    /// qGᵀG + rI (r = 1e-4) within 5e-10.
    #[test]
    fn the_sweep_is_the_dense_law_and_closer_to_the_svd() {
        let zoh = StateSpace::double_integrator_2d(1.0)
            .and_then(|s| s.discretize(0.05, Discretization::ZeroOrderHold))
            .expect("zoh");
        let euler = StateSpace::double_integrator_2d(1.0)
            .and_then(|s| s.discretize(0.05, Discretization::ForwardEuler))
            .expect("euler");
        for (name, sys, rd) in [("zoh", &zoh, 1), ("forward euler", &euler, 2)] {
            for (n, r, effort) in [(200, 1e-4, 0.0), (200, 1e-3, 1e-3), (37, 1.0, 0.5)] {
                let nominal = Nominal::new(sys.clone(), n, vec![0.0; 4]).expect("nominal");
                assert_eq!(nominal.window().relative_degree, rd, "{name}");
                let params = NormOptimalParams { q: 2.0, r, effort };
                let mut sweep = params.design(&nominal).expect("sweep");
                let mut dense = params.design_dense(&nominal).expect("dense");
                let mut plant = SimulatedPlant::new(sys, n, &[0.0; 4]).expect("plant");
                let e: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.17).sin()).collect();
                let u: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.05).cos()).collect();
                let view = TrialView {
                    iteration: 0,
                    u: &u,
                    y: &u,
                    e: &e,
                    error_norm: 1.0,
                };
                let (mut a, mut b) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
                sweep.update(&view, &mut plant, &mut a).expect("sweep");
                dense.update(&view, &mut plant, &mut b).expect("dense");
                // A third algorithm to tell which is closer: the SVD of G,
                // Δu = V diag(1/(q s_i² + r + ρ)) Vᵀ (q Gᵀe − ρu).
                let g = nominal.dense().expect("G").matrix();
                let svd = g.thin_svd().expect("svd");
                let em = faer::MatRef::from_column_major_slice(&e, e.len(), 1);
                let um = faer::MatRef::from_column_major_slice(&u, u.len(), 1);
                let rhs = faer::Scale(2.0) * (g.transpose() * em) - faer::Scale(effort) * um;
                let mut c = svd.V().transpose() * &rhs;
                for (i, s) in svd.S().column_vector().iter().enumerate() {
                    c[(i, 0)] /= 2.0 * s * s + r + effort;
                }
                let exact = svd.V() * &c;
                let exact = exact.col_as_slice(0);
                let off = |x: &[f64]| {
                    x.iter()
                        .zip(&u)
                        .zip(exact)
                        .map(|((x, u), d)| (x - u - d).abs())
                        .fold(0.0, f64::max)
                };
                let step = exact.iter().map(|d| d.abs()).fold(0.0, f64::max);
                let (sweep_off, dense_off) = (off(&a) / step, off(&b) / step);
                eprintln!(
                    "{name}, N = {n}, r = {r}, ρ = {effort}: from the SVD's Δu, sweep {sweep_off:.1e}, dense {dense_off:.1e} of max|Δu|"
                );
                assert!(sweep_off <= 1e-9, "{name}, N = {n}, r = {r}: {sweep_off:e}");
                assert!(
                    sweep_off <= 2.0 * dense_off + 1e-14,
                    "{name}: the sweep is less accurate"
                );
            }
        }
    }
}
