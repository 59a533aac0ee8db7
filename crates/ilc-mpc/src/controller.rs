//! The condensed MPC controller: built once, one QP (or one matrix–vector product) per step.
//!
//! With the stacked predicted outputs Ŷ = Φ x + Γ U (Φ = [CA; …; CA^{N_p}], Γ block lower
//! triangular with blocks C A^{i−j} B) the cost is
//! (Y_r − Ŷ)ᵀ Q̄ (Y_r − Ŷ) + Uᵀ R̄ U = ½ Uᵀ (2H) U + … with H = ΓᵀQ̄Γ + R̄, and its minimiser
//! without bounds is U = F [x; Y_r] with F = −H⁻¹ [ΓᵀQ̄Φ, −ΓᵀQ̄] (computed once through a
//! Cholesky factor of H). An [`ilc_opt::QpSolver`] holds the QP
//! `min ½UᵀHU + qᵀU s.t. |U|∞ ≤ u_max` with q = ΓᵀQ̄(Φx − Y_r); each step only q changes
//! (`update_q`, the solver is never rebuilt). Γ is [`ilc_model::markov_toeplitz`] with shift 1.
//!
//! By default that QP goes first to [`ilc_opt::BoxQp`], an active-set method that keeps H⁻¹
//! (−F's left factor, already computed), starts from the previous step's active set shifted
//! by one input and checks its answer against the KKT conditions; clarabel solves the steps it
//! cannot vouch for.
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

use crate::{MpcError, MpcSettings, QpSolverChoice};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::solvers::Solve;
use faer::{Mat, MatMut, MatRef, Par, Side};
use ilc_model::{check_len, markov_toeplitz, DimensionError, StateSpace};
use ilc_opt::{
    ActiveBound, BoxQp, BoxQpSettings, BoxQpStatus, QpMatrix, QpProblem, QpSettings, QpSolver,
};
use serde::{Deserialize, Serialize};

pub use ilc_opt::QpStatus;

/// Relative margin under which an applied input counts as saturated: |u_i| ≥ (1 − 1e-6)·u_max.
pub const SATURATION_MARGIN: f64 = 1e-6;

/// How the input of one step was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "path")]
pub enum StepPath {
    /// The precomputed unconstrained minimiser, which satisfied the bound (so it is the QP's
    /// minimiser too).
    Unconstrained,
    /// The active-set method ([`ilc_opt::BoxQp`]), its answer KKT-checked.
    ActiveSet {
        /// Equality-constrained solves (active-set guesses); 1 when the warm start was right.
        iterations: u32,
        /// Active bounds over the horizon.
        active: u32,
    },
    /// The QP by clarabel (through [`ilc_opt::QpSolver`]).
    Qp {
        /// The QP's termination status ([`QpStatus::UpdateRejected`] if the update of q was
        /// refused). Without a solution, the applied input is the unconstrained minimiser
        /// clipped to the bound.
        status: QpStatus,
        /// Interior-point iterations.
        iterations: u32,
        /// The interior-point solution was polished: the free inputs were re-solved exactly
        /// on clarabel's active set, and the result passed the KKT checks.
        polished: bool,
        /// Why the active-set method handed the step to clarabel (`None`: clarabel was chosen,
        /// [`crate::QpSolverChoice::Clarabel`]).
        fallback: Option<BoxQpStatus>,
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
            StepPath::Unconstrained | StepPath::ActiveSet { .. } => true,
            StepPath::Qp { status, .. } => status.has_solution(),
        }
    }
}

/// The condensed linear MPC on a nominal discrete model (see the module docs for the math).
///
/// Built once by [`Mpc::new`]; [`Mpc::step`] computes one input and [`Mpc::run_trial`] closes
/// the loop around an actual plant. No allocation happens per step (the polish factorizes in
/// preallocated workspace).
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
    /// Scratch memory of faer's in-place Cholesky factorization of the reduced matrix.
    llt_scratch: MemBuffer,
    solver: QpSolver,
    /// The active-set method, when chosen and there is a bound.
    box_qp: Option<BoxQp>,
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
    /// QP solver ([`ilc_opt::QpSolver`], refreshed by `update_q` each step).
    ///
    /// # Errors
    /// [`MpcError::ContinuousModel`] for a continuous model, [`MpcError::Feedthrough`] for
    /// D ≠ 0, [`MpcError::InvalidSetting`] / [`MpcError::Dimension`] for bad settings,
    /// [`MpcError::Hessian`] if the Hessian is not positive definite and
    /// [`MpcError::Qp`] if the QP layer rejects the problem.
    pub fn new(model: &StateSpace, settings: MpcSettings) -> Result<Self, MpcError> {
        let dt = model.dt().ok_or(MpcError::ContinuousModel)?;
        settings.validate()?;
        if has_feedthrough(model) {
            return Err(MpcError::Feedthrough { which: "nominal" });
        }
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        if m == 0 || p == 0 {
            return Err(DimensionError {
                what: if m == 0 {
                    "model inputs (at least one)"
                } else {
                    "model outputs (at least one)"
                },
                expected: 1,
                found: 0,
            }
            .into());
        }
        let q_diag = settings.q.diagonal("q", p)?;
        let r_diag = settings.r.diagonal("r", m)?;
        let np = settings.horizon;
        let (A, C) = (model.a(), model.c());

        // Φ (block i = C A^{i+1}) and Γ (block (i, j) = C A^{i−j} B).
        let mut phi = Mat::<f64>::zeros(np * p, n);
        let mut c_a_pow = C.to_owned();
        for i in 0..np {
            c_a_pow = &c_a_pow * A;
            phi.as_mut()
                .submatrix_mut(i * p, 0, p, n)
                .copy_from(c_a_pow.as_ref());
        }
        let gamma = markov_toeplitz(model, np, 1)?;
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

        let nu = np * m;
        let solver = build_solver(hessian.as_ref(), settings.u_max, settings.qp_max_iter)?;
        let llt_scratch = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
            nu,
            Par::Seq,
            Default::default(),
        ));
        let box_qp = match (settings.qp_solver, settings.u_max) {
            (QpSolverChoice::ActiveSet, Some(b)) => Some(BoxQp::new(
                hessian.as_ref(),
                &vec![-b; nu],
                &vec![b; nu],
                BoxQpSettings::default(),
            )?),
            _ => None,
        };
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
            llt_scratch,
            solver,
            box_qp,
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
    /// The linear term q of the last step that went to the QP: that QP is
    /// min ½UᵀHU + qᵀU s.t. |U|∞ ≤ u_max with H = [`Mpc::hessian`] (for comparisons with other
    /// solvers on the same QPs). Zero before the first such step.
    pub fn qp_linear_term(&self) -> &[f64] {
        &self.q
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
            return Err(DimensionError {
                what: "reference outputs",
                expected: self.p,
                found: reference.n_outputs(),
            }
            .into());
        }
        let window = reference.window();
        if window.first_step() != 1 {
            return Err(MpcError::ReferenceWindow {
                first_step: window.first_step(),
            });
        }
        if window.n_steps == 0 {
            return Err(DimensionError {
                what: "reference steps (at least one)",
                expected: 1,
                found: 0,
            }
            .into());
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
    /// whole horizon (and `fast_path` is on); otherwise updates q in the QP solver and solves
    /// the QP. A failed QP is reported in [`StepInfo::path`] and the unconstrained minimiser,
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
        let force_qp = !self.settings.fast_path;
        self.step_checked(x, preview, u_out, force_qp)
    }

    /// As [`Mpc::step`], but always solves the QP (the forced-QP path).
    ///
    /// # Errors
    /// As [`Mpc::step`].
    pub fn step_qp(
        &mut self,
        x: &[f64],
        preview: &[f64],
        u_out: &mut [f64],
    ) -> Result<StepInfo, MpcError> {
        self.step_checked(x, preview, u_out, true)
    }

    fn step_checked(
        &mut self,
        x: &[f64],
        preview: &[f64],
        u_out: &mut [f64],
        force_qp: bool,
    ) -> Result<StepInfo, MpcError> {
        self.check_step_args(x, preview, u_out)?;
        Ok(self.step_unchecked(x, preview, u_out, force_qp))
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
            if let Some(b) = self.box_qp.as_mut() {
                // No bound active now: the next constrained step starts from none.
                b.reset_warm_start();
            }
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

    /// Forgets the active-set warm start (a new trial starts from the unconstrained plan).
    pub(crate) fn reset_warm_start(&mut self) {
        if let Some(b) = self.box_qp.as_mut() {
            b.reset_warm_start();
        }
    }

    /// Solves the QP for q = grad·[x; r]; leaves the applied sequence in `planned`.
    fn solve_qp(&mut self, x: &[f64], preview: &[f64]) -> StepPath {
        apply_map(&self.grad, x, preview, &mut self.q);
        let mut fallback = None;
        if let Some(b) = self.box_qp.as_mut() {
            b.shift_warm_start(self.m);
            // q and the unconstrained minimiser are finite here (checked state and preview,
            // finite maps), so an error is impossible; it would still only mean "fall back".
            match b.solve_with_unconstrained(&self.q, &self.unconstrained) {
                Ok(info) if info.status == BoxQpStatus::Solved => {
                    self.planned.copy_from_slice(b.x());
                    let bound = self.settings.u_max.unwrap_or(f64::INFINITY);
                    for u in &mut self.planned {
                        *u = u.clamp(-bound, bound);
                    }
                    return StepPath::ActiveSet {
                        iterations: info.iterations,
                        active: u32::try_from(info.active).unwrap_or(u32::MAX),
                    };
                }
                Ok(info) => fallback = Some(info.status),
                Err(_) => fallback = Some(BoxQpStatus::NotCertified),
            }
        }
        let (status, iterations) = match self.solver.update_q(&self.q) {
            Ok(()) => {
                let info = self.solver.solve_in_place();
                (info.status, info.iterations)
            }
            Err(_) => (QpStatus::UpdateRejected, 0),
        };
        let polished = status.has_solution() && self.settings.polish && self.polish();
        if !polished {
            let source = if status.has_solution() {
                self.solver.x()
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
            fallback,
        }
    }

    /// Active-set polish of the QP's solution (as OSQP's `polish`): take the bounds whose
    /// dual exceeds their slack as active ([`QpSolver::active_bound`]), re-solve H_FF U_F = −q_F − H_FA U_A exactly on the
    /// free set, and accept the result (into `planned`) only if it is feasible and the
    /// gradient g = HU + q has the KKT sign on every active bound.
    fn polish(&mut self) -> bool {
        let nu = self.planned.len();
        let b = self.settings.u_max.unwrap_or(f64::INFINITY);
        self.free.clear();
        for i in 0..nu {
            self.active[i] = match self.solver.active_bound(i) {
                ActiveBound::Upper => 1,
                ActiveBound::Lower => -1,
                ActiveBound::Free => 0,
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
        let mut reduced = MatMut::from_column_major_slice_mut(&mut self.reduced[..nf * nf], nf, nf);
        let stack = MemStack::new(&mut self.llt_scratch);
        if llt::factor::cholesky_in_place(
            reduced.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        )
        .is_err()
        {
            return false;
        }
        llt::solve::solve_in_place(
            reduced.as_ref(),
            MatMut::from_column_major_slice_mut(&mut self.rhs[..nf], nf, 1),
            Par::Seq,
            stack,
        );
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

/// The QP `min ½UᵀHU + qᵀU s.t. −u_max ≤ U ≤ u_max` (no bounds without u_max), q = 0 until
/// the first `update_q`.
fn build_solver(
    hessian: MatRef<'_, f64>,
    u_max: Option<f64>,
    max_iter: u32,
) -> Result<QpSolver, MpcError> {
    let nu = hessian.nrows();
    let mut problem = QpProblem::new(QpMatrix::from_dense(hessian), vec![0.0; nu]);
    if let Some(bound) = u_max {
        problem = problem.with_bounds(vec![-bound; nu], vec![bound; nu]);
    }
    let settings = QpSettings::builder().max_iter(max_iter).build()?;
    Ok(QpSolver::new(&problem, &settings)?)
}
