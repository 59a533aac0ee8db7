//! The condensed MPC controller: built once, one QP (or one matrix–vector product) per step.
//!
//! With the stacked predicted outputs Ŷ = Φ x + Γ U (Φ = [CA; …; CA^{N_p}], Γ block lower
//! triangular with blocks C A^{i−j} B) the cost is
//! (Y_r − Ŷ)ᵀ Q̄ (Y_r − Ŷ) + Uᵀ R̄ U = ½ Uᵀ (2H) U + … with H = ΓᵀQ̄Γ + R̄, and its minimiser
//! without bounds is U = F [x; Y_r] with F = −H⁻¹ [ΓᵀQ̄Φ, −ΓᵀQ̄] (computed once through a
//! Cholesky factor of H). Clarabel holds the QP `min ½UᵀHU + qᵀU s.t. |U|∞ ≤ u_max` with
//! q = ΓᵀQ̄(Φx − Y_r); each step only q changes (`update_q`, the solver is never rebuilt).
//!
//! ```
//! use ilc_mpc::{Mpc, MpcSettings, StepPath};
//! use ilc_model::{Discretization, StateSpace};
//! let nominal = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let mut mpc = Mpc::new(&nominal, MpcSettings::default())?;
//! // At rest, asked to stay at the origin: the optimal input is zero, no bound is active.
//! let preview = vec![0.0; 2 * mpc.horizon()];
//! let mut u = [1.0; 2];
//! let info = mpc.step(&[0.0; 4], &preview, &mut u)?;
//! assert_eq!(info.path, StepPath::Unconstrained);
//! assert!(u.iter().all(|v| v.abs() < 1e-12));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![allow(non_snake_case)]

use crate::{MpcError, MpcSettings};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};
use ilc_model::StateSpace;
use serde::{Deserialize, Serialize};

/// Relative margin under which an applied input counts as saturated: |u_i| ≥ (1 − 1e-6)·u_max.
pub const SATURATION_MARGIN: f64 = 1e-6;

/// Clarabel's termination status, passed through faithfully (plus two outcomes of this crate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum QpStatus {
    /// Solved to the requested accuracy.
    Solved,
    /// Solved to reduced accuracy.
    AlmostSolved,
    /// The bound set is empty (cannot happen for a box around 0; reported if clarabel says so).
    PrimalInfeasible,
    /// The QP is unbounded (cannot happen with H ≻ 0; reported if clarabel says so).
    DualInfeasible,
    /// Primal infeasible to reduced accuracy.
    AlmostPrimalInfeasible,
    /// Dual infeasible to reduced accuracy.
    AlmostDualInfeasible,
    /// Iteration limit reached.
    MaxIterations,
    /// Time limit reached.
    MaxTime,
    /// Clarabel stopped on a numerical error.
    NumericalError,
    /// Clarabel stopped for lack of progress.
    InsufficientProgress,
    /// Clarabel stopped for another reason (not run, or a callback).
    Other,
    /// Clarabel reported a solution with a non-finite entry.
    NonFiniteSolution,
    /// Clarabel refused the data update of q.
    UpdateRejected,
}

impl QpStatus {
    /// Whether the status comes with a usable minimiser (`Solved` or `AlmostSolved`).
    pub fn has_solution(self) -> bool {
        matches!(self, QpStatus::Solved | QpStatus::AlmostSolved)
    }
}

impl From<SolverStatus> for QpStatus {
    fn from(status: SolverStatus) -> Self {
        match status {
            SolverStatus::Solved => QpStatus::Solved,
            SolverStatus::AlmostSolved => QpStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible => QpStatus::PrimalInfeasible,
            SolverStatus::DualInfeasible => QpStatus::DualInfeasible,
            SolverStatus::AlmostPrimalInfeasible => QpStatus::AlmostPrimalInfeasible,
            SolverStatus::AlmostDualInfeasible => QpStatus::AlmostDualInfeasible,
            SolverStatus::MaxIterations => QpStatus::MaxIterations,
            SolverStatus::MaxTime => QpStatus::MaxTime,
            SolverStatus::NumericalError => QpStatus::NumericalError,
            SolverStatus::InsufficientProgress => QpStatus::InsufficientProgress,
            _ => QpStatus::Other,
        }
    }
}

/// How the input of one step was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "path")]
pub enum StepPath {
    /// The precomputed unconstrained minimiser, which satisfied the bound (so it is the QP's
    /// minimiser too).
    Unconstrained,
    /// Clarabel's QP.
    Qp {
        /// Clarabel's termination status. Without a solution, the applied input is the
        /// unconstrained minimiser clipped to the bound.
        status: QpStatus,
        /// Interior-point iterations.
        iterations: u32,
        /// The interior-point solution was polished: the free inputs were re-solved exactly
        /// on clarabel's active set, and the result passed the KKT checks.
        polished: bool,
    },
}

/// What happened in one MPC step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Fast path or QP, with the QP's status.
    pub path: StepPath,
    /// The unconstrained minimiser violated the bound somewhere in the horizon, so the
    /// constrained minimiser has at least one active bound.
    pub bound_active: bool,
    /// The applied input u_k has a channel at the bound (within [`SATURATION_MARGIN`]).
    pub saturated: bool,
}

impl StepInfo {
    /// Whether the applied input is the QP's minimiser (fast path, or a QP with a solution).
    pub fn is_ok(&self) -> bool {
        match self.path {
            StepPath::Unconstrained => true,
            StepPath::Qp { status, .. } => status.has_solution(),
        }
    }
}

/// The condensed linear MPC on a nominal discrete model (see the module docs for the math).
///
/// Built once by [`Mpc::new`]; [`Mpc::step`] computes one input and [`Mpc::run_trial`] closes
/// the loop around an actual plant. No allocation happens per step.
pub struct Mpc {
    settings: MpcSettings,
    n: usize,
    m: usize,
    p: usize,
    horizon: usize,
    dt: f64,
    /// F = −H⁻¹[ΓᵀQ̄Φ, −ΓᵀQ̄], column-major, (N_p·m) × (n + N_p·p).
    gain: Vec<f64>,
    /// [ΓᵀQ̄Φ, −ΓᵀQ̄], column-major, (N_p·m) × (n + N_p·p): q = grad·[x; Y_r].
    grad: Vec<f64>,
    /// H = ΓᵀQ̄Γ + R̄ (kept for cost evaluation in tests and diagnostics).
    hessian: Mat<f64>,
    /// H again, column-major and contiguous, for the polish.
    h: Vec<f64>,
    unconstrained: Vec<f64>,
    planned: Vec<f64>,
    q: Vec<f64>,
    /// Polish workspace: active flags (+1 upper, −1 lower, 0 free), the candidate sequence,
    /// the free indices, the reduced matrix and right-hand side.
    active: Vec<i8>,
    candidate: Vec<f64>,
    free: Vec<usize>,
    reduced: Vec<f64>,
    rhs: Vec<f64>,
    solver: DefaultSolver<f64>,
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("settings", &self.settings)
            .field("n_states", &self.n)
            .field("n_inputs", &self.m)
            .field("n_outputs", &self.p)
            .field("dt", &self.dt)
            .finish_non_exhaustive()
    }
}

/// Copies a faer matrix into a contiguous column-major vector.
fn to_col_major(a: MatRef<'_, f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(a.nrows() * a.ncols());
    for j in 0..a.ncols() {
        out.extend((0..a.nrows()).map(|i| a[(i, j)]));
    }
    out
}

/// out = M [x; r] for a column-major M with `out.len()` rows.
#[inline]
fn apply_map(map: &[f64], x: &[f64], r: &[f64], out: &mut [f64]) {
    let rows = out.len();
    out.fill(0.0);
    for (col, &zj) in map.chunks_exact(rows).zip(x.iter().chain(r.iter())) {
        for (o, &mij) in out.iter_mut().zip(col) {
            *o += mij * zj;
        }
    }
}

fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), MpcError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(MpcError::Dimension {
            what,
            got: v.len(),
            expected,
        })
    }
}

pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<(), MpcError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(MpcError::NonFinite {
            what,
            index,
            value: v[index],
        }),
    }
}

pub(crate) fn has_feedthrough(sys: &StateSpace) -> bool {
    let d = sys.d();
    (0..d.nrows()).any(|i| (0..d.ncols()).any(|j| d[(i, j)].abs() > 0.0))
}

impl Mpc {
    /// Builds the condensed MPC on a nominal discrete model: prediction matrices, the
    /// Cholesky factor of the condensed Hessian, the unconstrained solution map and the
    /// clarabel solver (presolve off, so that `update_q` is allowed).
    ///
    /// # Errors
    /// [`MpcError::ContinuousModel`] for a continuous model, [`MpcError::Feedthrough`] for
    /// D ≠ 0, [`MpcError::InvalidSetting`] / [`MpcError::Dimension`] for bad settings,
    /// [`MpcError::Hessian`] if the Hessian is not positive definite and
    /// [`MpcError::Solver`] if clarabel rejects the problem.
    pub fn new(model: &StateSpace, settings: MpcSettings) -> Result<Self, MpcError> {
        let dt = model.dt().ok_or(MpcError::ContinuousModel)?;
        settings.validate()?;
        if has_feedthrough(model) {
            return Err(MpcError::Feedthrough { which: "nominal" });
        }
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        if m == 0 || p == 0 {
            return Err(MpcError::Dimension {
                what: if m == 0 {
                    "model inputs"
                } else {
                    "model outputs"
                },
                got: 0,
                expected: 1,
            });
        }
        let q_diag = settings.q.diagonal("q", p)?;
        let r_diag = settings.r.diagonal("r", m)?;
        let np = settings.horizon;
        let (A, B, C) = (model.a(), model.b(), model.c());

        // Φ (block i = C A^{i+1}) and the Markov blocks C A^i B.
        let mut phi = Mat::<f64>::zeros(np * p, n);
        let mut markov = Vec::with_capacity(np);
        let mut a_pow_b = B.to_owned();
        let mut c_a_pow = C.to_owned();
        for i in 0..np {
            markov.push(C * &a_pow_b);
            a_pow_b = A * &a_pow_b;
            c_a_pow = &c_a_pow * A;
            phi.as_mut()
                .submatrix_mut(i * p, 0, p, n)
                .copy_from(c_a_pow.as_ref());
        }
        let mut gamma = Mat::<f64>::zeros(np * p, np * m);
        for i in 0..np {
            for j in 0..=i {
                gamma
                    .as_mut()
                    .submatrix_mut(i * p, j * m, p, m)
                    .copy_from(markov[i - j].as_ref());
            }
        }
        // ΓᵀQ̄ and H = ΓᵀQ̄Γ + R̄.
        let gtq = Mat::from_fn(np * m, np * p, |i, j| gamma[(j, i)] * q_diag[j % p]);
        let mut hessian = &gtq * &gamma;
        for i in 0..np * m {
            hessian[(i, i)] += r_diag[i % m];
        }
        // Symmetrise against round-off.
        let hessian = Mat::from_fn(np * m, np * m, |i, j| {
            0.5 * (hessian[(i, j)] + hessian[(j, i)])
        });
        let gtq_phi = &gtq * &phi;
        let grad = Mat::from_fn(np * m, n + np * p, |i, j| {
            if j < n {
                gtq_phi[(i, j)]
            } else {
                -gtq[(i, j - n)]
            }
        });
        let llt = hessian.llt(Side::Lower).map_err(|_| MpcError::Hessian)?;
        let gain = -llt.solve(grad.as_ref());
        let (gain, grad) = (to_col_major(gain.as_ref()), to_col_major(grad.as_ref()));
        if gain.iter().any(|g| !g.is_finite()) {
            return Err(MpcError::Hessian);
        }

        let solver = build_solver(hessian.as_ref(), settings.u_max, settings.qp_max_iter)?;
        let nu = np * m;
        let h = to_col_major(hessian.as_ref());
        Ok(Self {
            settings,
            n,
            m,
            p,
            horizon: np,
            dt,
            gain,
            grad,
            hessian,
            h,
            unconstrained: vec![0.0; nu],
            planned: vec![0.0; nu],
            q: vec![0.0; nu],
            active: vec![0; nu],
            candidate: vec![0.0; nu],
            free: Vec::with_capacity(nu),
            reduced: vec![0.0; nu * nu],
            rhs: vec![0.0; nu],
            solver,
        })
    }

    /// The settings the MPC was built with.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }
    /// The prediction horizon N_p.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// Number of states n of the nominal model.
    pub fn n_states(&self) -> usize {
        self.n
    }
    /// Number of inputs m.
    pub fn n_inputs(&self) -> usize {
        self.m
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.p
    }
    /// The sample time of the nominal model.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The condensed Hessian H = ΓᵀQ̄Γ + R̄ (the cost is UᵀHU + 2qᵀU + const).
    pub fn hessian(&self) -> MatRef<'_, f64> {
        self.hessian.as_ref()
    }
    /// The whole input sequence u_k..u_{k+N_p−1} planned at the last step, time-major.
    pub fn planned_sequence(&self) -> &[f64] {
        &self.planned
    }

    /// Fills `preview` with the reference over the horizon of step k: r_{k+1}, …, r_{k+N_p},
    /// time-major, holding the last sample r_N for steps past N.
    ///
    /// # Errors
    /// [`MpcError::Dimension`] if `preview` is not N_p·p long or the reference has another
    /// number of outputs, [`MpcError::ReferenceWindow`] if the reference does not start at
    /// output step 1.
    pub fn fill_preview(
        &self,
        reference: &ilc_model::Reference,
        k: usize,
        preview: &mut [f64],
    ) -> Result<(), MpcError> {
        self.check_reference(reference)?;
        check_len("preview", preview, self.horizon * self.p)?;
        self.fill_preview_unchecked(reference.lifted(), k, preview);
        Ok(())
    }

    pub(crate) fn check_reference(&self, reference: &ilc_model::Reference) -> Result<(), MpcError> {
        if reference.n_outputs() != self.p {
            return Err(MpcError::Dimension {
                what: "reference outputs",
                got: reference.n_outputs(),
                expected: self.p,
            });
        }
        let window = reference.window();
        if window.first_step() != 1 {
            return Err(MpcError::ReferenceWindow {
                first_step: window.first_step(),
            });
        }
        if window.n_steps == 0 {
            return Err(MpcError::Dimension {
                what: "reference steps",
                got: 0,
                expected: 1,
            });
        }
        Ok(())
    }

    /// `lifted` is y_ref over steps 1..N (N ≥ 1), `preview.len()` = N_p·p.
    pub(crate) fn fill_preview_unchecked(&self, lifted: &[f64], k: usize, preview: &mut [f64]) {
        let p = self.p;
        let n_steps = lifted.len() / p;
        for (j, block) in preview.chunks_exact_mut(p).enumerate() {
            let s = (k + j + 1).min(n_steps); // output step, held at N
            block.copy_from_slice(&lifted[(s - 1) * p..s * p]);
        }
    }

    fn check_step_args(&self, x: &[f64], preview: &[f64], u_out: &[f64]) -> Result<(), MpcError> {
        check_len("state", x, self.n)?;
        check_len("preview", preview, self.horizon * self.p)?;
        check_len("input", u_out, self.m)?;
        check_finite("state", x)?;
        check_finite("preview", preview)
    }

    /// One MPC step: the optimal u_k for the measured state `x` and the reference preview
    /// r_{k+1..k+N_p} (time-major, see [`Mpc::fill_preview`]), written into `u_out`.
    ///
    /// Takes the precomputed unconstrained minimiser when it satisfies the bound over the
    /// whole horizon (and `fast_path` is on); otherwise updates q in clarabel and solves the
    /// QP. A failed QP is reported in [`StepInfo::path`] and the unconstrained minimiser,
    /// clipped to the bound, is applied.
    ///
    /// # Errors
    /// [`MpcError::Dimension`] for slices of the wrong length and [`MpcError::NonFinite`] for
    /// a non-finite state or preview.
    pub fn step(
        &mut self,
        x: &[f64],
        preview: &[f64],
        u_out: &mut [f64],
    ) -> Result<StepInfo, MpcError> {
        self.check_step_args(x, preview, u_out)?;
        let force_qp = !self.settings.fast_path;
        Ok(self.step_unchecked(x, preview, u_out, force_qp))
    }

    /// As [`Mpc::step`], but always solves the QP with clarabel (the forced-QP path).
    ///
    /// # Errors
    /// As [`Mpc::step`].
    pub fn step_qp(
        &mut self,
        x: &[f64],
        preview: &[f64],
        u_out: &mut [f64],
    ) -> Result<StepInfo, MpcError> {
        self.check_step_args(x, preview, u_out)?;
        Ok(self.step_unchecked(x, preview, u_out, true))
    }

    pub(crate) fn step_unchecked(
        &mut self,
        x: &[f64],
        preview: &[f64],
        u_out: &mut [f64],
        force_qp: bool,
    ) -> StepInfo {
        apply_map(&self.gain, x, preview, &mut self.unconstrained);
        let u_max = self.settings.u_max;
        // A NaN (cannot arise from finite data, but) also goes to the QP path.
        let bound_active =
            u_max.is_some_and(|b| self.unconstrained.iter().any(|u| u.is_nan() || u.abs() > b));
        let path = if force_qp || bound_active {
            self.solve_qp(x, preview)
        } else {
            self.planned.copy_from_slice(&self.unconstrained);
            StepPath::Unconstrained
        };
        u_out.copy_from_slice(&self.planned[..self.m]);
        let saturated = u_max.is_some_and(|b| {
            u_out
                .iter()
                .any(|u| u.abs() >= b * (1.0 - SATURATION_MARGIN))
        });
        StepInfo {
            path,
            bound_active,
            saturated,
        }
    }

    /// Solves the QP for q = grad·[x; r]; leaves the applied sequence in `planned`.
    fn solve_qp(&mut self, x: &[f64], preview: &[f64]) -> StepPath {
        apply_map(&self.grad, x, preview, &mut self.q);
        let (status, iterations) = if self.solver.update_q(&self.q).is_ok() {
            self.solver.solve();
            let solution = &self.solver.solution;
            let mut status = QpStatus::from(solution.status);
            if status.has_solution() && solution.x.iter().any(|v| !v.is_finite()) {
                status = QpStatus::NonFiniteSolution;
            }
            (status, solution.iterations)
        } else {
            (QpStatus::UpdateRejected, 0)
        };
        let polished = status.has_solution() && self.settings.polish && self.polish();
        if !polished {
            let source = if status.has_solution() {
                &self.solver.solution.x
            } else {
                &self.unconstrained
            };
            self.planned.copy_from_slice(source);
        }
        if let Some(b) = self.settings.u_max {
            // Interior-point iterates may sit a hair outside the box; the fallback may be far.
            for u in &mut self.planned {
                *u = u.clamp(-b, b);
            }
        }
        StepPath::Qp {
            status,
            iterations,
            polished,
        }
    }

    /// Active-set polish of clarabel's solution (as OSQP's `polish`): take the bounds whose
    /// dual exceeds their slack as active, re-solve H_FF U_F = −q_F − H_FA U_A exactly on the
    /// free set, and accept the result (into `planned`) only if it is feasible and the
    /// gradient g = HU + q has the KKT sign on every active bound.
    fn polish(&mut self) -> bool {
        let nu = self.planned.len();
        let b = self.settings.u_max.unwrap_or(f64::INFINITY);
        let solution = &self.solver.solution;
        self.free.clear();
        for i in 0..nu {
            self.active[i] = match self.settings.u_max {
                Some(_) if solution.z[i] > solution.s[i] => 1,
                Some(_) if solution.z[nu + i] > solution.s[nu + i] => -1,
                _ => 0,
            };
            if self.active[i] == 0 {
                self.free.push(i);
            } else {
                self.candidate[i] = f64::from(self.active[i]) * b;
            }
        }
        let nf = self.free.len();
        for (fi, &i) in self.free.iter().enumerate() {
            let mut r = -self.q[i];
            for j in 0..nu {
                if self.active[j] != 0 {
                    r -= self.h[j * nu + i] * self.candidate[j];
                }
            }
            self.rhs[fi] = r;
            for (fj, &j) in self.free.iter().enumerate() {
                self.reduced[fj * nf + fi] = self.h[j * nu + i];
            }
        }
        if !cholesky_solve(&mut self.reduced[..nf * nf], nf, &mut self.rhs[..nf]) {
            return false;
        }
        for (fi, &i) in self.free.iter().enumerate() {
            let u = self.rhs[fi];
            if u.is_nan() || u.abs() > b * (1.0 + 1e-12) {
                return false;
            }
            self.candidate[i] = u;
        }
        let q_scale = self.q.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
        let tol = 1e-9 * q_scale;
        for i in 0..nu {
            if self.active[i] == 0 {
                continue;
            }
            let g = self.q[i]
                + (0..nu)
                    .map(|j| self.h[j * nu + i] * self.candidate[j])
                    .sum::<f64>();
            // At an upper bound the cost must not decrease inwards: g ≤ 0; at a lower, g ≥ 0.
            if f64::from(self.active[i]) * g > tol {
                return false;
            }
        }
        self.planned.copy_from_slice(&self.candidate);
        true
    }
}

/// Solves A x = rhs in place for a symmetric positive definite column-major `dim`×`dim` A
/// (overwritten by its Cholesky factor). Returns `false` on a non-positive pivot.
fn cholesky_solve(a: &mut [f64], dim: usize, rhs: &mut [f64]) -> bool {
    // Lower factor L, stored in the lower triangle: a[j*dim + i] = L_ij for i ≥ j.
    for j in 0..dim {
        let mut d = a[j * dim + j];
        for k in 0..j {
            d -= a[k * dim + j] * a[k * dim + j];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * dim + j] = d;
        for i in j + 1..dim {
            let mut v = a[j * dim + i];
            for k in 0..j {
                v -= a[k * dim + i] * a[k * dim + j];
            }
            a[j * dim + i] = v / d;
        }
    }
    // L y = rhs, then Lᵀ x = y.
    for i in 0..dim {
        let mut v = rhs[i];
        for k in 0..i {
            v -= a[k * dim + i] * rhs[k];
        }
        rhs[i] = v / a[i * dim + i];
    }
    for i in (0..dim).rev() {
        let mut v = rhs[i];
        for k in i + 1..dim {
            v -= a[i * dim + k] * rhs[k];
        }
        rhs[i] = v / a[i * dim + i];
    }
    true
}

/// Clarabel's QP `min ½UᵀHU + qᵀU s.t. U ≤ u_max, −U ≤ u_max` (no constraint without a bound),
/// with presolve off so that `update_q` is allowed.
fn build_solver(
    hessian: MatRef<'_, f64>,
    u_max: Option<f64>,
    max_iter: u32,
) -> Result<DefaultSolver<f64>, MpcError> {
    let nu = hessian.nrows();
    // Upper triangle of H, column by column; exact zeros (decoupled channels) are left out.
    let mut colptr = Vec::with_capacity(nu + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..nu {
        for i in 0..=j {
            let h = hessian[(i, j)];
            if h.abs() > 0.0 {
                rowval.push(i);
                nzval.push(h);
            }
        }
        colptr.push(rowval.len());
    }
    let P = CscMatrix::new(nu, nu, colptr, rowval, nzval);
    let (A, b, cones) = match u_max {
        Some(bound) => {
            let colptr = (0..=nu).map(|j| 2 * j).collect();
            let rowval = (0..nu).flat_map(|j| [j, nu + j]).collect();
            let nzval = (0..nu).flat_map(|_| [1.0, -1.0]).collect();
            (
                CscMatrix::new(2 * nu, nu, colptr, rowval, nzval),
                vec![bound; 2 * nu],
                vec![SupportedConeT::NonnegativeConeT(2 * nu)],
            )
        }
        None => (CscMatrix::zeros((0, nu)), Vec::new(), Vec::new()),
    };
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .max_iter(max_iter)
        .build()
        .map_err(|e| MpcError::Solver(e.to_string()))?;
    let q = vec![0.0; nu];
    let solver = DefaultSolver::new(&P, &q, &A, &b, &cones, settings)
        .map_err(|e| MpcError::Solver(e.to_string()))?;
    if !solver.is_data_update_allowed() {
        return Err(MpcError::Solver(
            "data updating is not allowed by the solver settings".into(),
        ));
    }
    Ok(solver)
}
