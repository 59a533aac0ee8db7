//! Direct collocation: the minimum-effort input through output waypoints, the seed's u_0.
//!
//! min Σ u_kᵀ W u_k over [x_0..x_N, u_0..u_{N−1}] subject to x_0 given, x_{k+1} = A x_k + B u_k,
//! y_s = C x_s + D u_s = position at each waypoint step s (u_N is taken as zero), optionally
//! x_N = x_f and |u_k|∞ ≤ u_max. The dynamics are sparse equalities; clarabel's Hessian is
//! 2W on each u_k block.
//!
//! **Closed-form path.** Eliminating the states, the waypoints and the terminal state are a
//! handful of equality rows M u = b on the inputs alone; row r of M is obtained in O(N·n²) by
//! the adjoint (backward) recursion of the dynamics, never as an N×N matrix. The least-norm
//! solution u = W⁻¹Mᵀ(M W⁻¹ Mᵀ)⁻¹ b minimises the strictly convex cost on these equalities;
//! when it also satisfies the input bound it *is* the QP's unique optimum, and [`Collocation::solve`]
//! returns it without calling clarabel ([`CollocationMethod::ClosedForm`], 0 iterations).
//! Otherwise (an active bound, dependent rows) the QP goes to clarabel
//! ([`CollocationMethod::InteriorPoint`]).
//!
//! ```
//! use ilc_model::{Discretization, StateSpace, Waypoint};
//! use ilc_opt::Collocation;
//! let model = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let sol = Collocation::new(&model, 40)
//!     .waypoints(vec![Waypoint { step: 20, position: vec![1.0, -1.0] }])
//!     .terminal_state(vec![0.0; 4])
//!     .input_bound(5.0)
//!     .solve()?;
//! // Checked by re-simulating the returned inputs, not read off the QP.
//! assert!(sol.max_waypoint_error < 1e-8);
//! assert!(sol.terminal_error.unwrap() < 1e-8);
//! assert!(sol.max_abs_input <= 5.0);
//! # Ok::<(), ilc_opt::OptError>(())
//! ```
use crate::error::check_finite;
use crate::psd::SYMMETRY_TOL;
use crate::{Infeasibility, OptError, QpMatrix, QpProblem, QpSettings, QpSolver, QpStatus};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use ilc_model::{check_len, DimensionError, ModelError, Simulation, StateSpace, Waypoint};
use std::time::Instant;

/// Builder of a direct-collocation problem on a discrete model (see the module docs).
///
/// | Name | Default | Range |
/// |---|---|---|
/// | `initial_state` | 0 | finite, length n |
/// | `waypoints` | none | steps in 1..=N, distinct; positions finite, length p |
/// | `terminal_state` | none (free) | finite, length n |
/// | `input_bound` | none (unbounded) | finite, > 0 |
/// | `input_weight` W | I | m×m symmetric positive definite |
/// | `settings` | [`QpSettings::default`] | |
/// | `closed_form` | true | try the exact closed form before clarabel (module docs) |
#[derive(Debug, Clone)]
pub struct Collocation {
    model: StateSpace,
    n_steps: usize,
    initial_state: Option<Vec<f64>>,
    waypoints: Vec<Waypoint>,
    terminal_state: Option<Vec<f64>>,
    input_bound: Option<f64>,
    input_weight: Option<Mat<f64>>,
    settings: QpSettings,
    closed_form: bool,
}

/// Which path produced a [`CollocationSolution`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CollocationMethod {
    /// The exact least-norm solution of the equality rows (the input bound is inactive);
    /// clarabel was not called.
    ClosedForm,
    /// clarabel's interior-point method on the full sparse QP.
    InteriorPoint,
}

/// The collocation's result, checked by re-simulating the inputs with
/// [`StateSpace::simulate`].
#[derive(Debug, Clone)]
pub struct CollocationSolution {
    /// The input sequence u_0..u_{N−1}, time-major (length m·N).
    pub inputs: Vec<f64>,
    /// The nominal trajectory of `inputs`, re-simulated from x_0 (states and outputs 0..=N).
    pub trajectory: Simulation,
    /// Σ u_kᵀ W u_k of `inputs`.
    pub objective: f64,
    /// max_k |u_k|∞.
    pub max_abs_input: f64,
    /// The largest |y_s − position|∞ over the waypoints, from the re-simulation (0 if none).
    pub max_waypoint_error: f64,
    /// |x_N − x_f|∞ from the re-simulation, if a terminal state was required.
    pub terminal_error: Option<f64>,
    /// The QP's status (`Solved` or `AlmostSolved`; `Solved` for the closed form).
    pub status: QpStatus,
    /// Interior-point iterations (0 for the closed form).
    pub iterations: u32,
    /// clarabel's solve time in seconds (the closed form's own time on that path).
    pub solve_time: f64,
    /// The path taken: the closed form or clarabel.
    pub method: CollocationMethod,
}

impl Collocation {
    /// A problem over `n_steps` = N steps of the discrete `model` (copied), with the defaults
    /// of the table above.
    pub fn new(model: &StateSpace, n_steps: usize) -> Self {
        Self {
            model: model.clone(),
            n_steps,
            initial_state: None,
            waypoints: Vec::new(),
            terminal_state: None,
            input_bound: None,
            input_weight: None,
            settings: QpSettings::default(),
            closed_form: true,
        }
    }

    /// The initial state x_0 (default 0).
    pub fn initial_state(mut self, x0: Vec<f64>) -> Self {
        self.initial_state = Some(x0);
        self
    }

    /// The output waypoints: y_step = position (replacing earlier ones).
    pub fn waypoints(mut self, waypoints: Vec<Waypoint>) -> Self {
        self.waypoints = waypoints;
        self
    }

    /// Requires the full state x_N = `x_final`.
    pub fn terminal_state(mut self, x_final: Vec<f64>) -> Self {
        self.terminal_state = Some(x_final);
        self
    }

    /// Requires |u_k|∞ ≤ `u_max` for every step.
    pub fn input_bound(mut self, u_max: f64) -> Self {
        self.input_bound = Some(u_max);
        self
    }

    /// The input weight W of the cost Σ u_kᵀ W u_k (default I).
    pub fn input_weight(mut self, w: Mat<f64>) -> Self {
        self.input_weight = Some(w);
        self
    }

    /// The QP solver settings.
    pub fn settings(mut self, settings: QpSettings) -> Self {
        self.settings = settings;
        self
    }

    /// Whether [`Collocation::solve`] may return the exact closed form when the input bound
    /// is inactive (default true); `false` always solves the QP with clarabel.
    pub fn closed_form(mut self, enabled: bool) -> Self {
        self.closed_form = enabled;
        self
    }

    fn x0(&self) -> Vec<f64> {
        self.initial_state
            .clone()
            .unwrap_or_else(|| vec![0.0; self.model.n_states()])
    }

    fn weight(&self) -> Mat<f64> {
        self.input_weight
            .clone()
            .unwrap_or_else(|| Mat::identity(self.model.n_inputs(), self.model.n_inputs()))
    }

    fn validate(&self) -> Result<(), OptError> {
        let (n, m, p) = (
            self.model.n_states(),
            self.model.n_inputs(),
            self.model.n_outputs(),
        );
        let big_n = self.n_steps;
        if self.model.dt().is_none() {
            return Err(ModelError::WrongTimeDomain {
                operation: "direct collocation",
                expected: "discrete",
            }
            .into());
        }
        if big_n == 0 {
            return Err(OptError::InvalidParameter {
                what: "number of steps N",
                expected: "≥ 1",
                value: 0.0,
            });
        }
        if let Some(x0) = &self.initial_state {
            check_len("initial state", x0, n)?;
            check_finite("initial state", x0)?;
        }
        if let Some(xf) = &self.terminal_state {
            check_len("terminal state", xf, n)?;
            check_finite("terminal state", xf)?;
        }
        let mut seen = vec![false; big_n + 1];
        for w in &self.waypoints {
            let bad = |reason: String| OptError::InvalidWaypoint {
                step: w.step,
                reason,
            };
            if !(1..=big_n).contains(&w.step) {
                return Err(bad(format!("the step must lie in 1..={big_n}")));
            }
            if seen[w.step] {
                return Err(bad("the step is given twice".into()));
            }
            seen[w.step] = true;
            if w.position.len() != p {
                return Err(bad(format!(
                    "the position has {} entries, the model has {p} outputs",
                    w.position.len()
                )));
            }
            if let Some(v) = w.position.iter().find(|v| !v.is_finite()) {
                return Err(bad(format!("the position has a non-finite entry {v}")));
            }
        }
        if let Some(u_max) = self.input_bound {
            if !(u_max.is_finite() && u_max > 0.0) {
                return Err(OptError::InvalidParameter {
                    what: "input bound u_max",
                    expected: "finite and > 0",
                    value: u_max,
                });
            }
        }
        if let Some(w) = &self.input_weight {
            let spd = |reason: String| OptError::WeightNotPositiveDefinite { reason };
            for (what, found) in [
                ("rows of the input weight W (= inputs)", w.nrows()),
                ("columns of the input weight W (= inputs)", w.ncols()),
            ] {
                if found != m {
                    return Err(DimensionError {
                        what,
                        expected: m,
                        found,
                    }
                    .into());
                }
            }
            let mut scale = 0.0_f64;
            for j in 0..m {
                for i in 0..m {
                    let v = w[(i, j)];
                    if !v.is_finite() {
                        return Err(OptError::NonFinite {
                            what: "input weight W",
                            row: i,
                            col: j,
                            value: v,
                        });
                    }
                    scale = scale.max(v.abs());
                }
            }
            for j in 0..m {
                for i in 0..j {
                    if (w[(i, j)] - w[(j, i)]).abs() > SYMMETRY_TOL * scale {
                        return Err(spd(format!("W is not symmetric at ({i}, {j})")));
                    }
                }
            }
            if w.llt(Side::Lower).is_err() {
                return Err(spd("its Cholesky factorization fails".into()));
            }
        }
        Ok(())
    }

    /// The QP over z = [x_0..x_N, u_0..u_{N−1}], with or without the bound and terminal state.
    fn qp(&self, with_bound: bool, with_terminal: bool) -> Result<QpProblem, OptError> {
        let (n, m, p) = (
            self.model.n_states(),
            self.model.n_inputs(),
            self.model.n_outputs(),
        );
        let big_n = self.n_steps;
        let n_x = n * (big_n + 1);
        let n_var = n_x + m * big_n;
        let xi = |k: usize, i: usize| k * n + i;
        let ui = |k: usize, j: usize| n_x + k * m + j;
        let (a, b, c, d) = (
            self.model.a(),
            self.model.b(),
            self.model.c(),
            self.model.d(),
        );

        let w = self.weight();
        let mut p_trip = Vec::with_capacity(big_n * m * m);
        for k in 0..big_n {
            for j in 0..m {
                for i in 0..m {
                    if w[(i, j)] != 0.0 {
                        p_trip.push((ui(k, i), ui(k, j), 2.0 * w[(i, j)]));
                    }
                }
            }
        }

        let mut trip = Vec::new();
        let mut rhs = Vec::new();
        // x_0 = given.
        for (i, &v) in self.x0().iter().enumerate() {
            trip.push((i, xi(0, i), 1.0));
            rhs.push(v);
        }
        // x_{k+1} − A x_k − B u_k = 0.
        for k in 0..big_n {
            for i in 0..n {
                let r = rhs.len();
                trip.push((r, xi(k + 1, i), 1.0));
                for j in 0..n {
                    if a[(i, j)] != 0.0 {
                        trip.push((r, xi(k, j), -a[(i, j)]));
                    }
                }
                for j in 0..m {
                    if b[(i, j)] != 0.0 {
                        trip.push((r, ui(k, j), -b[(i, j)]));
                    }
                }
                rhs.push(0.0);
            }
        }
        // C x_s + D u_s = position (u_N = 0).
        for wp in &self.waypoints {
            let s = wp.step;
            for i in 0..p {
                let r = rhs.len();
                for j in 0..n {
                    if c[(i, j)] != 0.0 {
                        trip.push((r, xi(s, j), c[(i, j)]));
                    }
                }
                if s < big_n {
                    for j in 0..m {
                        if d[(i, j)] != 0.0 {
                            trip.push((r, ui(s, j), d[(i, j)]));
                        }
                    }
                }
                rhs.push(wp.position[i]);
            }
        }
        if let (true, Some(xf)) = (with_terminal, &self.terminal_state) {
            for (i, &v) in xf.iter().enumerate() {
                trip.push((rhs.len(), xi(big_n, i), 1.0));
                rhs.push(v);
            }
        }
        let a_eq = QpMatrix::from_triplets(rhs.len(), n_var, &trip)?;
        let mut qp = QpProblem::new(
            QpMatrix::from_triplets(n_var, n_var, &p_trip)?,
            vec![0.0; n_var],
        )
        .with_equalities(a_eq, rhs);
        if let (true, Some(u_max)) = (with_bound, self.input_bound) {
            let mut lower = vec![f64::NEG_INFINITY; n_var];
            let mut upper = vec![f64::INFINITY; n_var];
            lower[n_x..].fill(-u_max);
            upper[n_x..].fill(u_max);
            qp = qp.with_bounds(lower, upper);
        }
        Ok(qp)
    }

    fn run(
        &self,
        with_bound: bool,
        with_terminal: bool,
    ) -> Result<(QpStatus, u32, f64, Vec<f64>), OptError> {
        let qp = self.qp(with_bound, with_terminal)?;
        let sol = QpSolver::new(&qp, &self.settings)?.solve();
        let n_x = self.model.n_states() * (self.n_steps + 1);
        let inputs = sol.x.get(n_x..).map(<[f64]>::to_vec).unwrap_or_default();
        Ok((sol.status, sol.iterations, sol.solve_time, inputs))
    }

    /// Validates the data, solves the QP and re-simulates the inputs.
    ///
    /// # Errors
    /// - [`OptError::Model`], [`OptError::Dimension`], [`OptError::NonFinite`],
    ///   [`OptError::InvalidWaypoint`], [`OptError::InvalidParameter`],
    ///   [`OptError::WeightNotPositiveDefinite`] for invalid data;
    /// - [`OptError::Infeasible`] when the QP is primal infeasible. The culprit is found by
    ///   re-solving without the input bound, then without the terminal state (a re-solve counts
    ///   as feasible when it ends `Solved`/`AlmostSolved`);
    /// - [`OptError::SolveFailed`] for any other status without a solution.
    pub fn solve(&self) -> Result<CollocationSolution, OptError> {
        self.validate()?;
        if self.closed_form {
            let started = Instant::now();
            if let Some(inputs) = self.least_norm() {
                let within_bound = self
                    .input_bound
                    .is_none_or(|u_max| inputs.iter().all(|v| v.abs() <= u_max));
                if within_bound {
                    let seconds = started.elapsed().as_secs_f64();
                    return self.finish(
                        inputs,
                        QpStatus::Solved,
                        0,
                        seconds,
                        CollocationMethod::ClosedForm,
                    );
                }
            }
        }
        let (status, iterations, solve_time, inputs) = self.run(true, true)?;
        if !status.has_solution() {
            if matches!(
                status,
                QpStatus::PrimalInfeasible | QpStatus::AlmostPrimalInfeasible
            ) {
                return Err(OptError::Infeasible {
                    culprit: self.diagnose()?,
                });
            }
            return Err(OptError::SolveFailed { status, iterations });
        }
        self.finish(
            inputs,
            status,
            iterations,
            solve_time,
            CollocationMethod::InteriorPoint,
        )
    }

    /// Re-simulates `inputs` and fills in the checked figures.
    fn finish(
        &self,
        inputs: Vec<f64>,
        status: QpStatus,
        iterations: u32,
        solve_time: f64,
        method: CollocationMethod,
    ) -> Result<CollocationSolution, OptError> {
        let x0 = self.x0();
        let trajectory = self.model.simulate(&x0, &inputs)?;
        let m = self.model.n_inputs();
        let w = self.weight();
        let objective = inputs
            .chunks_exact(m.max(1))
            .map(|u| {
                let mut acc = 0.0;
                for i in 0..m {
                    for j in 0..m {
                        acc += u[i] * w[(i, j)] * u[j];
                    }
                }
                acc
            })
            .sum();
        let max_abs_input = inputs.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let max_waypoint_error = self
            .waypoints
            .iter()
            .flat_map(|wp| {
                let y = trajectory.output(wp.step);
                wp.position.iter().zip(y).map(|(r, y)| (r - y).abs())
            })
            .fold(0.0_f64, f64::max);
        let terminal_error = self.terminal_state.as_ref().map(|xf| {
            let x_n = trajectory.state(self.n_steps);
            xf.iter()
                .zip(x_n)
                .map(|(r, x)| (r - x).abs())
                .fold(0.0_f64, f64::max)
        });
        Ok(CollocationSolution {
            inputs,
            trajectory,
            objective,
            max_abs_input,
            max_waypoint_error,
            terminal_error,
            status,
            iterations,
            solve_time,
            method,
        })
    }

    /// The equality rows M u = b on the inputs alone (states eliminated): per waypoint the
    /// p output rows, then the n terminal-state rows. Row-major M (rows × N·m), and b.
    ///
    /// Row r is the linear functional ℓᵀ x_s (+ dᵀ u_s) of one step s; its coefficient on
    /// u_k (k < s) is Bᵀ (Aᵀ)^{s−1−k} ℓ, computed by the backward recursion λ ← Aᵀλ.
    fn equality_rows(&self) -> (Vec<f64>, Vec<f64>, usize) {
        let (n, m, p) = (
            self.model.n_states(),
            self.model.n_inputs(),
            self.model.n_outputs(),
        );
        let big_n = self.n_steps;
        let nu = big_n * m;
        let (a, b, c, d) = (
            self.model.a(),
            self.model.b(),
            self.model.c(),
            self.model.d(),
        );
        // Free states A^s x_0, s = 0..=N.
        let x0 = self.x0();
        let mut free = vec![0.0; (big_n + 1) * n];
        free[..n].copy_from_slice(&x0);
        for k in 0..big_n {
            let (done, rest) = free.split_at_mut((k + 1) * n);
            let x = &done[k * n..];
            for (i, xi) in rest[..n].iter_mut().enumerate() {
                *xi = (0..n).map(|j| a[(i, j)] * x[j]).sum();
            }
        }
        // (functional ℓ, feed-through row of D if any, step s, target).
        let mut specs: Vec<(Vec<f64>, Option<usize>, usize, f64)> = Vec::new();
        for wp in &self.waypoints {
            for i in 0..p {
                let ell = (0..n).map(|j| c[(i, j)]).collect();
                specs.push((ell, Some(i), wp.step, wp.position[i]));
            }
        }
        if let Some(xf) = &self.terminal_state {
            for (i, &v) in xf.iter().enumerate() {
                let mut ell = vec![0.0; n];
                ell[i] = 1.0;
                specs.push((ell, None, big_n, v));
            }
        }
        let rows = specs.len();
        let mut mat = vec![0.0; rows * nu];
        let mut rhs = Vec::with_capacity(rows);
        let (mut lam, mut next) = (vec![0.0; n], vec![0.0; n]);
        for (r, (ell, d_row, s, target)) in specs.iter().enumerate() {
            let row = &mut mat[r * nu..(r + 1) * nu];
            let x_s = &free[s * n..(s + 1) * n];
            let mut value = -target;
            for (l, x) in ell.iter().zip(x_s) {
                value += l * x;
            }
            if let (Some(i), true) = (d_row, *s < big_n) {
                for j in 0..m {
                    row[s * m + j] = d[(*i, j)];
                }
            }
            rhs.push(-value);
            lam.copy_from_slice(ell);
            for k in (0..*s).rev() {
                for j in 0..m {
                    row[k * m + j] = (0..n).map(|i| b[(i, j)] * lam[i]).sum();
                }
                for (j, nj) in next.iter_mut().enumerate() {
                    *nj = (0..n).map(|i| a[(i, j)] * lam[i]).sum();
                }
                std::mem::swap(&mut lam, &mut next);
            }
        }
        (mat, rhs, rows)
    }

    /// The least-norm solution of the equality rows, u = W⁻¹Mᵀ(M W⁻¹ Mᵀ)⁻¹ b, or `None` when
    /// the rows are (numerically) dependent or the refined residual is not small; the bound
    /// is not looked at.
    fn least_norm(&self) -> Option<Vec<f64>> {
        let m = self.model.n_inputs();
        let nu = self.n_steps * m;
        let (mat, rhs, rows) = self.equality_rows();
        if rows == 0 {
            return Some(vec![0.0; nu]);
        }
        let w_inv = self
            .weight()
            .llt(Side::Lower)
            .ok()?
            .solve(Mat::<f64>::identity(m, m));
        // Z = W⁻¹ Mᵀ, stored like M (row r holds W⁻¹ applied to each m-block of row r).
        let mut z = vec![0.0; rows * nu];
        for (zr, mr) in z.chunks_exact_mut(nu).zip(mat.chunks_exact(nu)) {
            for (zk, mk) in zr.chunks_exact_mut(m).zip(mr.chunks_exact(m)) {
                for (i, zi) in zk.iter_mut().enumerate() {
                    *zi = (0..m).map(|j| w_inv[(i, j)] * mk[j]).sum();
                }
            }
        }
        let dot = |x: &[f64], y: &[f64]| -> f64 { x.iter().zip(y).map(|(a, b)| a * b).sum() };
        let gram = Mat::from_fn(rows, rows, |i, j| {
            dot(&mat[i * nu..(i + 1) * nu], &z[j * nu..(j + 1) * nu])
        });
        // Jacobi scaling: unit diagonal, so the pivots measure how independent the rows are.
        let scale: Vec<f64> = (0..rows)
            .map(|i| {
                let g = gram[(i, i)];
                if g > 0.0 && g.is_finite() {
                    1.0 / g.sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        if scale.contains(&0.0) {
            return None;
        }
        let scaled = Mat::from_fn(rows, rows, |i, j| scale[i] * gram[(i, j)] * scale[j]);
        let llt = scaled.llt(Side::Lower).ok()?;
        let l = llt.L();
        if (0..rows).any(|i| {
            let pivot = l[(i, i)] * l[(i, i)];
            pivot.is_nan() || pivot <= 1e-10
        }) {
            return None;
        }
        let mut u = vec![0.0; nu];
        let mut residual = rhs.clone();
        let b_inf = rhs.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        // One solve and one step of iterative refinement on the residual b − M u.
        for _ in 0..2 {
            let y = llt.solve(Mat::from_fn(rows, 1, |i, _| scale[i] * residual[i]));
            for r in 0..rows {
                let coef = scale[r] * y[(r, 0)];
                for (ui, zi) in u.iter_mut().zip(&z[r * nu..(r + 1) * nu]) {
                    *ui += coef * zi;
                }
            }
            for (r, res) in residual.iter_mut().enumerate() {
                *res = rhs[r] - dot(&mat[r * nu..(r + 1) * nu], &u);
            }
        }
        let r_inf = residual.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        (u.iter().all(|v| v.is_finite()) && r_inf <= 1e-9 * b_inf.max(1.0)).then_some(u)
    }

    fn diagnose(&self) -> Result<Infeasibility, OptError> {
        if let Some(u_max) = self.input_bound {
            let (status, _, _, inputs) = self.run(false, true)?;
            if status.has_solution() {
                return Ok(Infeasibility::InputBound {
                    u_max,
                    max_abs_input_without_bound: inputs.iter().fold(0.0_f64, |a, v| a.max(v.abs())),
                });
            }
        }
        if self.terminal_state.is_some() {
            let (status, ..) = self.run(false, false)?;
            if status.has_solution() {
                return Ok(Infeasibility::TerminalState);
            }
        }
        Ok(Infeasibility::Waypoints)
    }
}
