//! Newton-type ILC on a nonlinear plant: u⁺ = u + γ J(u)⁻¹ e, with J the Jacobian of the
//! *nominal* model's lifted map y(u) at the current input — re-linearized every iteration
//! along the nominal model simulated with u_k — and J⁻¹e by the plant-inversion recursion of
//! that linear time-varying system, O(N·n²), no dense J.
//!
//! With w_0 = 0, per step t: δu_t = (C_{t+1} B_t)⁻¹ (γ e_t − C_{t+1} A_t w_t), then
//! w_{t+1} = A_t w_t + B_t δu_t, so that C_{t+1} w_{t+1} = γ e_t (relative degree 1, as the
//! unicycle's lifted map has while v ≠ 0). A singular C_{t+1} B_t — v = 0 makes ω invisible in
//! the position — is an error naming the step, never a NaN.
//!
//! ```
//! use ilc_laws::newton::NewtonParams;
//! use ilc_laws::{StopRules, TrialLoop, Status};
//! use ilc_model::nonlinear::{NonlinearPlant, Unicycle};
//! use ilc_model::{Circle, OutputWindow, Reference};
//! let n = 200;
//! let x0 = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
//! let nominal = Unicycle::new(0.05, 1.0, 1.0)?;
//! let mut robot = NonlinearPlant::new(Unicycle::new(0.05, 0.8, 0.9)?, n, &x0)?;
//! let window = OutputWindow { n_steps: n, relative_degree: 1 };
//! let reference = Reference::circle(&Circle::seed(), 0.05, window)?;
//! let mut law = NewtonParams { gain: 1.0 }.design(nominal, &x0, n)?;
//! let rules = StopRules { tolerance: 0.01, max_iterations: 30, ..StopRules::default() };
//! let out = TrialLoop::new(rules).run(&mut law, &mut robot, reference.lifted(), &vec![0.6; 2 * n])?;
//! assert_eq!((out.status, out.history.error_2.len() - 1), (Status::Converged, 10));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::inverse::positive;
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::Solve;
use ilc_model::kernel::dot_onto;
use ilc_model::nonlinear::{linearize, NonlinearModel};

/// The nominal model with its trial: what every law here linearizes along.
#[derive(Debug)]
struct Along<M: NonlinearModel> {
    model: M,
    x0: Vec<f64>,
    n_steps: usize,
}

impl<M: NonlinearModel> Along<M> {
    fn new(model: M, x0: &[f64], n_steps: usize) -> Result<Self, LawError> {
        ilc_model::check_len("x0", x0, model.dims().0).map_err(ilc_model::ModelError::from)?;
        Ok(Self {
            model,
            x0: x0.to_vec(),
            n_steps,
        })
    }
    /// Checks the trial's lengths and linearizes the nominal model along `trial.u`.
    fn linearize(
        &self,
        trial: &TrialView<'_>,
        next: &[f64],
    ) -> Result<ilc_model::nonlinear::LtvLifted, LawError> {
        let (_, m, p) = self.model.dims();
        trial.check_lengths(next, self.n_steps * m, self.n_steps * p)?;
        Ok(linearize(&self.model, &self.x0, trial.u)?.0)
    }
}

/// Parameters of Newton ILC.
///
/// | key | default | range |
/// |---|---|---|
/// | `gain` | 1 | γ > 0 (1: the full Newton step) |
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonParams {
    /// The step γ.
    pub gain: f64,
}

impl Default for NewtonParams {
    fn default() -> Self {
        Self { gain: 1.0 }
    }
}

impl NewtonParams {
    /// The law for the nominal nonlinear `model` over `n_steps` from `x0`.
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] for a gain that is not finite and > 0,
    /// [`LawError::Model`] for an `x0` of the wrong length.
    pub fn design<M: NonlinearModel>(
        &self,
        model: M,
        x0: &[f64],
        n_steps: usize,
    ) -> Result<NewtonLaw<M>, LawError> {
        let gain = positive("gain", self.gain)?;
        Ok(NewtonLaw {
            along: Along::new(model, x0, n_steps)?,
            gain,
        })
    }
}

/// Newton ILC designed on a nominal nonlinear model.
#[derive(Debug)]
pub struct NewtonLaw<M: NonlinearModel> {
    along: Along<M>,
    gain: f64,
}

impl<M: NonlinearModel> NewtonLaw<M> {
    /// δu = γ J(u)⁻¹ e along the nominal trajectory under `u`.
    ///
    /// # Errors
    /// [`LawError::Unsupported`] when C_{t+1} B_t is singular at some step (the step is named),
    /// [`LawError::Model`] when the nominal trajectory is not finite.
    pub fn step(&self, u: &[f64], e: &[f64], du: &mut [f64]) -> Result<(), LawError> {
        let (ltv, _) = linearize(&self.along.model, &self.along.x0, u)?;
        let (n, m, p) = ltv.dims();
        if m != p {
            return Err(LawError::Unsupported(format!(
                "Newton ILC needs as many inputs as outputs, got {m} and {p}"
            )));
        }
        let (mut w, mut next, mut aw) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let (mut cb, mut rhs) = (vec![0.0; m * m], vec![0.0; m]);
        for t in 0..ltv.n_steps() {
            let (a, b, c) = ltv.step_matrices(t);
            for (i, v) in aw.iter_mut().enumerate() {
                *v = dot_onto(0.0, &a[i * n..(i + 1) * n], &w);
            }
            // rhs = γ e_t − C A w, C·B row-major.
            for i in 0..p {
                rhs[i] = self.gain * e[t * p + i] - dot_onto(0.0, &c[i * n..(i + 1) * n], &aw);
                for j in 0..m {
                    cb[i * m + j] = (0..n).map(|k| c[i * n + k] * b[k * m + j]).sum();
                }
            }
            let dut = &mut du[t * m..(t + 1) * m];
            solve_small(&mut cb, &mut rhs, m).map_err(|(lo, hi)| {
                LawError::Unsupported(format!(
                    "the Jacobian J(u) is singular along the trajectory at step {t} (C·B's smallest pivot {lo:.1e} against its largest entry {hi:.1e}): the input there does not reach the output — for the unicycle, v = 0 makes ω invisible"
                ))
            })?;
            dut.copy_from_slice(&rhs);
            for (i, wi) in next.iter_mut().enumerate() {
                *wi = aw[i] + dot_onto(0.0, &b[i * m..(i + 1) * m], dut);
            }
            std::mem::swap(&mut w, &mut next);
        }
        Ok(())
    }
}

/// Solves the m×m system `a` x = `b` in place (x in `b`) by Gaussian elimination with partial
/// pivoting, allocation-free: the per-step solve of the recursion. A pivot below 1e-12 of the
/// largest entry (or NaN) is singular: `Err((smallest pivot, largest entry))`.
fn solve_small(a: &mut [f64], b: &mut [f64], m: usize) -> Result<(), (f64, f64)> {
    let scale = a.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
    for k in 0..m {
        let piv = (k..m)
            .max_by(|&i, &j| a[i * m + k].abs().total_cmp(&a[j * m + k].abs()))
            .unwrap_or(k);
        if piv != k {
            for j in 0..m {
                a.swap(k * m + j, piv * m + j);
            }
            b.swap(k, piv);
        }
        let d = a[k * m + k];
        let invertible = d.abs() > 1e-12 * scale.max(f64::MIN_POSITIVE);
        if !invertible {
            return Err((d.abs(), scale));
        }
        for i in k + 1..m {
            let f = a[i * m + k] / d;
            for j in k..m {
                a[i * m + j] -= f * a[k * m + j];
            }
            b[i] -= f * b[k];
        }
    }
    for k in (0..m).rev() {
        let s: f64 = (k + 1..m).map(|j| a[k * m + j] * b[j]).sum();
        b[k] = (b[k] - s) / a[k * m + k];
    }
    Ok(())
}

impl<M: NonlinearModel> LearningLaw for NewtonLaw<M> {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let (_, m, p) = self.along.model.dims();
        trial.check_lengths(next, self.along.n_steps * m, self.along.n_steps * p)?;
        self.step(trial.u, trial.e, next)?;
        for (n, u) in next.iter_mut().zip(trial.u) {
            *n += u;
        }
        Ok(UpdateInfo::default())
    }
}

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
/// use ilc_laws::newton::lq_tracking_step;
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
/// # Errors
/// [`LawError::Factorization`] when an S is not positive definite (a non-finite model).
pub fn lq_tracking_step(
    ltv: &ilc_model::nonlinear::LtvLifted,
    e: &[f64],
    q: f64,
    r: f64,
    du: &mut [f64],
) -> Result<(), LawError> {
    use faer::{Mat, MatRef, Scale, Side};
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

/// Gradient ILC on a nonlinear plant with the nominal model's gradient: u⁺ = u + α J(u)ᵀ e,
/// J the nominal Jacobian at u_k, Jᵀe by the LTV adjoint recursion (O(N·n²), no dense J).
/// The model-free gradient has no counterpart here: its time-reversal trick measures Gᵀe
/// only because a linear G's adjoint is its time-reversed self.
#[derive(Debug)]
pub struct NonlinearGradient<M: NonlinearModel> {
    along: Along<M>,
    alpha: f64,
}

impl<M: NonlinearModel> NonlinearGradient<M> {
    /// The law for the nominal `model` over `n_steps` from `x0` with step α > 0.
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] for an α that is not finite and > 0,
    /// [`LawError::Model`] for an `x0` of the wrong length.
    pub fn new(model: M, x0: &[f64], n_steps: usize, alpha: f64) -> Result<Self, LawError> {
        let alpha = positive("alpha", alpha)?;
        Ok(Self {
            along: Along::new(model, x0, n_steps)?,
            alpha,
        })
    }
}

impl<M: NonlinearModel> LearningLaw for NonlinearGradient<M> {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        use ilc_model::LiftedOperator;
        let ltv = self.along.linearize(trial, next)?;
        ltv.apply_transpose(trial.e, next)?;
        for (n, u) in next.iter_mut().zip(trial.u) {
            *n = u + self.alpha * *n;
        }
        Ok(UpdateInfo {
            step: Some(self.alpha),
            ..UpdateInfo::default()
        })
    }
}

/// Constrained ILC on a nonlinear plant: the QP of [`crate::ConstrainedParams`] with J(u_k),
/// the nominal Jacobian at the current input, in place of G. Per update
/// v = argmin (v − u)ᵀW(v − u) + α vᵀF, W = q JᵀJ + r I, F = q Jᵀ(−e) + r u,
/// s.t. |v| ≤ u_max per channel; u ← v. One clarabel solve per update, posed in the states
/// of the linearized trial (J is never formed, the KKT system is block-banded). With bounds that do not bind and α = 2 the step minimizes
/// q‖e − J(v − u)‖² + r‖v‖²: v = u + W⁻¹(q Jᵀe − r u). Unlike [`NonlinearNormOptimal`],
/// which weighs the change r‖v − u‖², it weighs the input itself.
#[cfg(feature = "qp")]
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

#[cfg(feature = "qp")]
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

#[cfg(feature = "qp")]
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

    /// The QP log without its wall times, so that a stored loop is the same file whatever the
    /// machine's speed (the update itself depends on the last trial alone).
    fn memory(&self) -> serde_json::Value {
        let untimed: Vec<crate::QpRecord> = self
            .log
            .iter()
            .map(|r| crate::QpRecord { seconds: 0.0, ..*r })
            .collect();
        serde_json::to_value(untimed).unwrap_or_default()
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        if memory.is_null() {
            return Ok(()); // a fresh law's
        }
        self.log = serde_json::from_value(memory.clone()).map_err(|e| {
            LawError::Unsupported(format!("the constrained law's stored QP log: {e}"))
        })?;
        Ok(())
    }

    /// `qp_solves`: every solve's status, iterations and time.
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        map.insert(
            "qp_solves".into(),
            serde_json::to_value(&self.log).unwrap_or_default(),
        );
        map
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
#[cfg(feature = "qp")]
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
    use ilc_model::nonlinear::Unicycle;
    use ilc_model::LiftedOperator;

    /// J δu = γ e with the dense J of the LTV lifting: an independent product.
    #[test]
    fn the_step_inverts_the_dense_jacobian() {
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let x0 = [0.0, 0.0, 1.0];
        let n = 25;
        let u: Vec<f64> = (0..2 * n)
            .map(|i| 0.5 + 0.2 * (i as f64 * 0.3).cos())
            .collect();
        let e: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.11).sin()).collect();
        let law = NewtonParams { gain: 0.7 }.design(model, &x0, n).unwrap();
        let mut du = vec![0.0; 2 * n];
        law.step(&u, &e, &mut du).unwrap();
        let (ltv, _) = linearize(&model, &x0, &u).unwrap();
        let mut jdu = vec![0.0; 2 * n];
        ltv.apply(&du, &mut jdu).unwrap();
        for (a, b) in jdu.iter().zip(&e) {
            assert!((a - 0.7 * b).abs() < 1e-9, "{a} vs {}", 0.7 * b);
        }
    }

    /// v = 0 at some step: a named error, not a NaN.
    #[test]
    fn a_singular_jacobian_is_reported() {
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let law = NewtonParams::default().design(model, &[0.0; 3], 4).unwrap();
        let mut du = vec![0.0; 8];
        let err = law
            .step(&[0.0; 8], &[0.1; 8], &mut du)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("singular along the trajectory at step 0"),
            "{err}"
        );
        assert!(err.contains("v = 0"), "{err}");
    }
    /// With bounds that do not bind and α = 2, the constrained QP (clarabel, interior point)
    /// gives the closed-form minimizer of q‖e − J(v − u)‖² + r‖v‖²,
    /// v = u + (q JᵀJ + r I)⁻¹(q Jᵀe − r u), by a Cholesky solve; with bounds that bind,
    /// every entry stays within them and the objective is no better than the closed form's.
    #[cfg(feature = "qp")]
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
        let w = crate::inverse::weighted_gram(j.as_ref(), q, r);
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

    /// The Riccati sweep gives the dense closed form (q JᵀJ + r I)⁻¹ q Jᵀ e, J formed by the
    /// LTV lifting and the system solved by Cholesky: a second algorithm. They differ by up to
    /// 3e-11 of max |δu| (at N = 120, r/q = 1e-5, where cond(q JᵀJ + r I) ≈ 1e7); the bound
    /// 1e-9 is that condition number times ε.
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
            let h = crate::inverse::weighted_gram(j.as_ref(), q, r);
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
