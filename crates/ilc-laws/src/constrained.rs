//! Constrained ILC (Liao-McPherson et al.; IterativeLearningControl2.jl's `ConstrainedILC`):
//! every update solves a QP with the actuator's limits inside it.
//!
//! Per iteration, with the nominal lifted G and free response d,
//!
//! v = argmin (v − u)ᵀW(v − u) + α vᵀF,  W = q GᵀG + r I,  F = q Gᵀ(−e) + r u,
//!
//! subject to |v|∞ ≤ u_max (per channel), optionally |v_t − v_{t−1}| ≤ du_max and
//! |G v + d| ≤ y_max on the *predicted* nominal output; then u ← v. With α = 2 the step
//! minimizes q‖ê_{k+1}‖² + r‖v‖² (ê_{k+1} = e − G(v − u), the predicted next error)
//! exactly; α = 1 is the package's default half step.
//!
//! The QP is built once at design and is sparse: besides v its variables are the nominal
//! model's states along the trial (the dynamics as equality constraints), so y = G v is a
//! sparse row per output and clarabel factors a banded KKT system in O(N) — where the dense
//! Hessian 2(q GᵀG + r I) would cost O(N³) per interior-point iteration (≈ 5 s per update at
//! N = 1000 on the seed). An update only replaces the linear term, whose G u is one
//! simulation of the nominal model: the law never builds the dense G. Each solve's
//! status, iterations and time are kept ([`ConstrainedLaw::qp_log`]); a solve without a
//! solution ends the trial loop with `Status::QpFailed` and the history so far. Needs the
//! cargo feature `qp` (on by default).
//!
//! When the bounds are inactive an update is u + (α/2)W⁻¹(q Gᵀe − r u): a relaxed step towards
//! norm-optimal ILC's one-step optimum (not norm-optimal ILC itself), whose *input* iteration
//! is I − (α/2)W⁻¹(r I + q GᵀG_actual). With G_actual = m·G_nominal its eigenvalues are
//! 1 − (α/2)(r + q m s²)/(r + q s²), so it converges when α·max(m, 1) < 4, and its fixed point
//! satisfies the optimality condition of min (q/m)‖r − G_actual v‖² + r‖v‖² over the box: the
//! best feasible input up to the r term, not min ‖r − G_actual v‖ itself. With the bounds
//! active there is no fixed linear operator; `ilc check` certifies the inactive part only.
//!
//! ```
//! use ilc_laws::{ConstrainedParams, Nominal, Plant, Saturating, SimulatedPlant, Status, StopRules, TrialLoop};
//! use ilc_model::{Circle, Discretization, Reference, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let nominal = Nominal::new(zoh(1.0)?, 40, vec![0.0; 4])?;
//! let mut plant = Saturating::new(SimulatedPlant::new(&zoh(0.8)?, 40, &[0.0; 4])?, &[2.0])?;
//! let reference = Reference::circle(&Circle::seed(), 0.05, nominal.window())?;
//! let params = ConstrainedParams { u_max: vec![2.0], ..ConstrainedParams::default() };
//! let mut law = params.design_constrained(&nominal)?;
//! let stop = StopRules { max_iterations: 5, ..StopRules::default() };
//! let outcome = TrialLoop::new(stop).run(&mut law, &mut plant, reference.lifted(), &vec![0.0; 80])?;
//! // Every input the law produced respects the limit; every QP solved.
//! let last = outcome.last().map(|s| s.u.clone()).unwrap_or_default();
//! assert!(last.iter().all(|v| v.abs() <= 2.0 + 1e-6));
//! assert!(law.qp_log().iter().all(|s| s.status.has_solution()));
//! assert_eq!(law.qp_log().len(), outcome.iterations);
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
#![allow(non_snake_case)]
use crate::law::{positive, positive_entries};
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use ilc_model::{LiftedOperator, StateSpaceLifted};
use ilc_opt::{QpMatrix, QpProblem, QpSettings, QpSolver, QpStatus};
use serde::{Deserialize, Serialize};

/// The input before sample 0, for the rate limit of the first sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PreviousInput {
    /// No rate limit on v_0.
    #[default]
    Free,
    /// |v_0 − u_{−1}| ≤ du_max with this u_{−1} (one value per channel, or one for all).
    Value(Vec<f64>),
}

/// Parameters of the constrained law.
///
/// | key | default | range |
/// |---|---|---|
/// | `q` | 1 | > 0 |
/// | `r` | 1e-6 | > 0 |
/// | `alpha` | 2 | 0 < α ≤ 2 (2: one-step optimal, 1: half step) |
/// | `u_max` | — (required) | > 0, one per input channel or one for all |
/// | `du_max` | none | > 0, per channel or one; needs `previous_input` |
/// | `previous_input` | `free` | the input before sample 0 (within `u_max`) |
/// | `y_max` | none | > 0, per output channel or one; on the predicted nominal output |
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstrainedParams {
    /// Error weight q.
    pub q: f64,
    /// Input weight r.
    pub r: f64,
    /// Step α.
    pub alpha: f64,
    /// |v|∞ bound per input channel (1 entry: every channel).
    pub u_max: Vec<f64>,
    /// Rate bound |v_t − v_{t−1}| per input channel, if any.
    pub du_max: Option<Vec<f64>>,
    /// The input before sample 0 for the rate bound.
    pub previous_input: PreviousInput,
    /// |G v + d| bound per output channel, if any.
    pub y_max: Option<Vec<f64>>,
}

impl Default for ConstrainedParams {
    fn default() -> Self {
        Self {
            q: 1.0,
            r: 1e-6,
            alpha: 2.0,
            u_max: vec![f64::INFINITY],
            du_max: None,
            previous_input: PreviousInput::Free,
            y_max: None,
        }
    }
}

/// One QP solve of an update: status, interior-point iterations, clarabel's time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QpRecord {
    /// How the solve ended.
    pub status: QpStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Solve time, seconds.
    pub seconds: f64,
}

/// Per-channel values (1 entry or `channels` entries), expanded to a lifted, time-major
/// vector of `n_steps · channels` entries.
fn lifted(
    what: &'static str,
    v: &[f64],
    channels: usize,
    n_steps: usize,
) -> Result<Vec<f64>, LawError> {
    if v.len() != 1 && v.len() != channels {
        return Err(LawError::Length {
            what,
            found: v.len(),
            expected: channels,
        });
    }
    Ok((0..n_steps * channels).map(|i| v[i % v.len()]).collect())
}

/// The QP log of the constrained laws (linear and nonlinear) as their memory and report.
pub(crate) struct QpLog;

impl QpLog {
    /// The log without its wall times, so that a stored loop is the same file whatever the
    /// computer's speed.
    pub(crate) fn memory(log: &[QpRecord]) -> serde_json::Value {
        let untimed: Vec<QpRecord> = log
            .iter()
            .map(|r| QpRecord { seconds: 0.0, ..*r })
            .collect();
        serde_json::to_value(untimed).unwrap_or_default()
    }

    /// Takes back [`QpLog::memory`] (`Null`: a fresh law's, left as it is).
    pub(crate) fn restore(
        log: &mut Vec<QpRecord>,
        memory: &serde_json::Value,
    ) -> Result<(), LawError> {
        if !memory.is_null() {
            *log = serde_json::from_value(memory.clone()).map_err(|e| {
                LawError::Unsupported(format!("the constrained law's stored QP log: {e}"))
            })?;
        }
        Ok(())
    }

    /// `qp_solves`, with the times.
    pub(crate) fn report(log: &[QpRecord]) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        map.insert(
            "qp_solves".into(),
            serde_json::to_value(log).unwrap_or_default(),
        );
        map
    }
}

/// Row layout of the QP's inequalities, for naming the culprit of an infeasible QP.
#[derive(Debug, Clone, Copy)]
struct Layout {
    /// The dynamics' equality rows, first in the QP's row order.
    eq_rows: usize,
    rate_rows: usize,
    output_rows: usize,
}

/// The constrained law, designed: the QP built once (sparse, with the model's states as
/// variables), the matrix-free G for the linear term.
pub struct ConstrainedLaw {
    lifted_g: StateSpaceLifted,
    /// y = H z over the QP's variables, as (row, column, coefficient) sorted by row.
    h_rows: Vec<(usize, usize, f64)>,
    n_in: usize,
    n_out: usize,
    solver: QpSolver,
    q: f64,
    r: f64,
    alpha: f64,
    upper: Vec<f64>,
    rate: Option<(Vec<f64>, PreviousInput)>,
    layout: Layout,
    m: usize,
    p: usize,
    gu: Vec<f64>,
    lin: Vec<f64>,
    log: Vec<QpRecord>,
}

impl std::fmt::Debug for ConstrainedLaw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConstrainedLaw")
            .field("q", &self.q)
            .field("r", &self.r)
            .field("alpha", &self.alpha)
            .field("solver", &self.solver)
            .finish_non_exhaustive()
    }
}

impl ConstrainedParams {
    /// Checks the parameters against the model's channel counts.
    fn validate(&self, m: usize, p: usize) -> Result<(), LawError> {
        crate::Checked::check(self)?;
        lifted("u_max", &self.u_max, m, 1)?;
        if let Some(du) = &self.du_max {
            lifted("du_max", du, m, 1)?;
        }
        if let PreviousInput::Value(prev) = &self.previous_input {
            let prev_l = lifted("previous_input", prev, m, 1)?;
            let umax = lifted("u_max", &self.u_max, m, 1)?;
            if let Some((_, v)) = prev_l
                .iter()
                .enumerate()
                .find(|(c, v)| v.abs().partial_cmp(&umax[*c]).is_none_or(|o| o.is_gt()))
            {
                return Err(LawError::InvalidParameter {
                    what: "previous_input",
                    expected: "within ±u_max",
                    value: *v,
                });
            }
        }
        if let Some(y) = &self.y_max {
            lifted("y_max", y, p, 1)?;
        }
        Ok(())
    }

    /// Designs the law with its concrete type (default clarabel settings).
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] / [`LawError::Length`] for bad parameters,
    /// [`LawError::Qp`] if the QP cannot be set up, [`LawError::Model`] if G cannot be built.
    pub fn design_constrained(&self, nominal: &Nominal) -> Result<ConstrainedLaw, LawError> {
        self.design_with_qp_settings(nominal, &Self::qp_settings())
    }

    /// The clarabel settings the law uses by default: clarabel's, with the static KKT
    /// regularization lowered from 1e-8 to 1e-10. In the sparse QP the input block of the
    /// Hessian is only 2r (2e-3 in the servo case, against 2q = 2000 on the outputs), and a
    /// regularization of 1e-8 moves the solution: the servo's CON case ends at 4.454417
    /// instead of 4.454408 (the dense formulation's and the spec's), with 1e-10 at 4.454408
    /// in 13 interior-point iterations per update instead of 20.
    pub fn qp_settings() -> QpSettings {
        QpSettings {
            static_regularization_constant: 1e-10,
            ..QpSettings::default()
        }
    }

    /// As [`ConstrainedParams::design_constrained`] with the given clarabel settings (start
    /// from [`ConstrainedParams::qp_settings`]).
    ///
    /// # Errors
    /// As [`ConstrainedParams::design_constrained`].
    pub fn design_with_qp_settings(
        &self,
        nominal: &Nominal,
        settings: &QpSettings,
    ) -> Result<ConstrainedLaw, LawError> {
        self.design_with_offset(nominal, None, settings)
    }

    /// As [`ConstrainedParams::design_with_qp_settings`] for a nominal output
    /// y = G v + d + `offset`: a known response added to the model's own (e.g. a feedback
    /// loop's response to its reference, G_r r), which the output bounds `y_max` must see.
    ///
    /// # Errors
    /// As [`ConstrainedParams::design_constrained`]; [`LawError::Length`] for an offset that
    /// is not N·p long.
    pub fn design_with_offset(
        &self,
        nominal: &Nominal,
        offset: Option<&[f64]>,
        settings: &QpSettings,
    ) -> Result<ConstrainedLaw, LawError> {
        let sys = nominal.model();
        let (n, m, p) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
        self.validate(m, p)?;
        let n_steps = nominal.n_steps();
        let r_deg = nominal.window().relative_degree;
        // G u by simulation from the zero state; d (x_0's response) from the same lifting.
        let lifted_g = StateSpaceLifted::new(sys, n_steps, &vec![0.0; n])?;
        let mut d = StateSpaceLifted::new(sys, n_steps, nominal.x0())?
            .free_response()
            .to_vec();
        if let Some(off) = offset {
            if off.len() != d.len() {
                return Err(LawError::Length {
                    what: "output offset",
                    found: off.len(),
                    expected: d.len(),
                });
            }
            d.iter_mut().zip(off).for_each(|(d, o)| *d += o);
        }
        let (n_in, n_out) = (n_steps * m, n_steps * p);
        // Variables z = [v (N·m); w_1..w_N (N·n)]: the input and the states of the lifting's
        // recursion w_{t+1} = A w_t + B_r v_t (w_0 = 0, B_r = A^{r−1}B), whose output is
        // y_t = C w_{t+1} (r ≥ 1) or C w_t + D v_t (r = 0). The QP is sparse and banded,
        // O(N) to factor, instead of the dense N·m × N·m Hessian of G.
        let n_z = n_in + n_steps * n;
        let w_col = |t: usize, i: usize| n_in + t * n + i; // w_{t+1}
        let b_r = sys.lead_input(r_deg);
        let (a, c, dm) = (sys.a(), sys.c(), sys.d());
        // Output rows as triplets (row, column, coefficient): y = H z.
        let mut h_rows: Vec<(usize, usize, f64)> = Vec::new();
        for t in 0..n_steps {
            for i in 0..p {
                let row = t * p + i;
                let state = if r_deg >= 1 {
                    Some(t)
                } else {
                    t.checked_sub(1)
                };
                if let Some(s) = state {
                    for k in 0..n {
                        if c[(i, k)] != 0.0 {
                            h_rows.push((row, w_col(s, k), c[(i, k)]));
                        }
                    }
                }
                if r_deg == 0 {
                    for j in 0..m {
                        if dm[(i, j)] != 0.0 {
                            h_rows.push((row, t * m + j, dm[(i, j)]));
                        }
                    }
                }
            }
        }
        // P = 2(q HᵀH + r I_v), both triangles (the QP layer wants a symmetric P).
        let mut p_trip: Vec<(usize, usize, f64)> =
            (0..n_in).map(|i| (i, i, 2.0 * self.r)).collect();
        let mut start = 0;
        while start < h_rows.len() {
            let row = h_rows[start].0;
            let end = start + h_rows[start..].iter().take_while(|e| e.0 == row).count();
            for &(_, ci, vi) in &h_rows[start..end] {
                for &(_, cj, vj) in &h_rows[start..end] {
                    p_trip.push((ci, cj, 2.0 * self.q * vi * vj));
                }
            }
            start = end;
        }
        let hess = QpMatrix::from_triplets(n_z, n_z, &p_trip)?;
        let eq = dynamics_equalities((n_steps, n, m), |_, i, k| a[(i, k)], |_, i, j| b_r[(i, j)]);
        let eq_rows = n_steps * n;
        let upper = lifted("u_max", &self.u_max, m, n_steps)?;
        let (mut lo, mut hi) = (vec![f64::NEG_INFINITY; n_z], vec![f64::INFINITY; n_z]);
        for (i, u) in upper.iter().enumerate() {
            (lo[i], hi[i]) = (-u, *u);
        }
        let mut problem = QpProblem::new(hess, vec![0.0; n_z])
            .with_equalities(
                QpMatrix::from_triplets(eq_rows, n_z, &eq)?,
                vec![0.0; eq_rows],
            )
            .with_bounds(lo, hi);
        let mut triplets = Vec::new();
        let mut h = Vec::new();
        let mut rate = None;
        if let Some(du) = &self.du_max {
            let du_l = lifted("du_max", du, m, n_steps)?;
            let prev = match &self.previous_input {
                PreviousInput::Free => None,
                PreviousInput::Value(v) => Some(lifted("previous_input", v, m, 1)?),
            };
            for (i, du_i) in du_l.iter().enumerate() {
                let (t, c) = (i / m, i % m);
                // ±(v_i − v_{i−m}) ≤ du (+ ∓u_{−1} for t = 0).
                let (prev_j, shift) = match (t, &prev) {
                    (0, None) => continue,
                    (0, Some(pv)) => (None, pv[c]),
                    _ => (Some(i - m), 0.0),
                };
                for sign in [1.0, -1.0] {
                    let row = h.len();
                    triplets.push((row, i, sign));
                    if let Some(j) = prev_j {
                        triplets.push((row, j, -sign));
                    }
                    h.push(du_i + sign * shift);
                }
            }
            rate = Some((du.clone(), self.previous_input.clone()));
        }
        let rate_rows = h.len();
        if let Some(y) = &self.y_max {
            let y_l = lifted("y_max", y, p, n_steps)?;
            for sign in [1.0, -1.0] {
                let base = h.len();
                for &(row, col, v) in &h_rows {
                    triplets.push((base + row, col, sign * v));
                }
                for i in 0..n_out {
                    h.push(y_l[i] - sign * d[i]);
                }
            }
        }
        let layout = Layout {
            eq_rows,
            rate_rows,
            output_rows: h.len() - rate_rows,
        };
        if !h.is_empty() {
            problem =
                problem.with_inequalities(QpMatrix::from_triplets(h.len(), n_z, &triplets)?, h);
        }
        let solver = QpSolver::new(&problem, settings)?;
        Ok(ConstrainedLaw {
            lifted_g,
            h_rows,
            n_in,
            n_out,
            solver,
            q: self.q,
            r: self.r,
            alpha: self.alpha,
            upper,
            rate,
            layout,
            m,
            p,
            gu: vec![0.0; n_out],
            lin: vec![0.0; n_z],
            log: Vec::new(),
        })
    }
}

impl Design for ConstrainedParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        Ok(Box::new(self.design_constrained(nominal)?))
    }
}

/// At most this many violating samples are named in a message.
const NAMED: usize = 5;

impl ConstrainedLaw {
    /// Every QP solve so far, in order (one per update).
    pub fn qp_log(&self) -> &[QpRecord] {
        &self.log
    }

    /// Checks that an initial input respects `u_max` (and `du_max`): the law's iterates
    /// always do, and a start outside the limits cannot be applied by the machine.
    ///
    /// # Errors
    /// [`LawError::OutsideBounds`] naming the first violating samples (t, channel, value),
    /// [`LawError::Length`] for a wrong length.
    pub fn check_start(&self, u0: &[f64]) -> Result<(), LawError> {
        let n = self.upper.len();
        if u0.len() != n {
            return Err(LawError::Length {
                what: "initial input",
                found: u0.len(),
                expected: n,
            });
        }
        let m = self.m;
        let tol = |b: f64| 1e-9 * b.max(1.0);
        let bad: Vec<String> = (0..n)
            .filter(|&i| !within(u0[i], self.upper[i] + tol(self.upper[i])))
            .map(|i| format!("t = {} channel {}: {}", i / m, i % m, u0[i]))
            .collect();
        if !bad.is_empty() {
            return Err(outside("u_max", &bad));
        }
        if let Some((du, prev)) = &self.rate {
            let du = |c: usize| du[c % du.len()];
            let mut bad = Vec::new();
            for i in 0..n {
                let (t, c) = (i / m, i % m);
                let before = match (t, prev) {
                    (0, PreviousInput::Free) => continue,
                    (0, PreviousInput::Value(v)) => v[c % v.len()],
                    _ => u0[i - m],
                };
                let step = u0[i] - before;
                if !within(step, du(c) + tol(du(c))) {
                    bad.push(format!("t = {t} channel {c}: step {step}"));
                }
            }
            if !bad.is_empty() {
                return Err(outside("du_max", &bad));
            }
        }
        Ok(())
    }

    /// Names the constraint an infeasibility certificate weighs most: an output bound
    /// (sample, channel) or a rate bound.
    fn culprit(&self) -> Option<String> {
        let z = self.solver.duals();
        let Layout {
            eq_rows,
            rate_rows,
            output_rows,
        } = self.layout;
        let z = &z[eq_rows.min(z.len())..];
        let best = |range: std::ops::Range<usize>| {
            range
                .filter_map(|r| z.get(r).map(|v| (r, *v)))
                .filter(|(_, v)| v.is_finite() && *v > 0.0)
                .max_by(|a, b| a.1.total_cmp(&b.1))
        };
        let out = best(rate_rows..rate_rows + output_rows);
        let rate = best(0..rate_rows);
        match (out, rate) {
            (Some((row, zo)), r) if r.is_none_or(|(_, zr)| zo >= zr) => {
                let i = (row - rate_rows) % (output_rows / 2).max(1);
                Some(format!(
                    "the output bound y_max at output sample {} channel {} (the largest entry of the infeasibility certificate)",
                    i / self.p,
                    i % self.p
                ))
            }
            (_, Some(_)) => Some("the rate bound du_max with u_max".to_string()),
            _ => None,
        }
    }
}

/// The equalities w_{t+1} − A_t w_t − B_t v_t = 0 (w_0 = 0) of a QP whose variables are the
/// N·m inputs v followed by the states w_1..w_N (n each), as (row, column, value) triplets
/// without the zero entries: the sparse, banded form of the constrained laws, LTI here and
/// re-linearized in [`crate::nonlinear::NonlinearConstrained`]. `a(t, i, k)` and `b(t, i, j)`
/// are the entries of A_t and B_t.
pub(crate) fn dynamics_equalities(
    (n_steps, n, m): (usize, usize, usize),
    a: impl Fn(usize, usize, usize) -> f64,
    b: impl Fn(usize, usize, usize) -> f64,
) -> Vec<(usize, usize, f64)> {
    let w_col = |t: usize, i: usize| n_steps * m + t * n + i; // w_{t+1}
    let mut eq = Vec::with_capacity(n_steps * n * (1 + n + m));
    for t in 0..n_steps {
        for i in 0..n {
            let row = t * n + i;
            eq.push((row, w_col(t, i), 1.0));
            if t > 0 {
                for k in 0..n {
                    let v = a(t, i, k);
                    if v != 0.0 {
                        eq.push((row, w_col(t - 1, k), -v));
                    }
                }
            }
            for j in 0..m {
                let v = b(t, i, j);
                if v != 0.0 {
                    eq.push((row, t * m + j, -v));
                }
            }
        }
    }
    eq
}

/// |x| ≤ bound (false for NaN).
fn within(x: f64, bound: f64) -> bool {
    x.abs() <= bound
}

fn outside(bound: &'static str, bad: &[String]) -> LawError {
    let mut samples = bad[..bad.len().min(NAMED)].join(", ");
    if bad.len() > NAMED {
        samples.push_str(&format!(" and {} more", bad.len() - NAMED));
    }
    LawError::OutsideBounds { bound, samples }
}

impl LearningLaw for ConstrainedLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let (n_out, n_in) = (self.n_out, self.n_in);
        trial.check_lengths(next, n_in, n_out)?;
        // Over z = [v; w]: q_lin = −q Hᵀ(2 G u + α e) on the states, (α − 2) r u on v.
        self.lifted_g.apply(trial.u, &mut self.gu)?;
        for (w, e) in self.gu.iter_mut().zip(trial.e) {
            *w = 2.0 * *w + self.alpha * e;
        }
        let c = (self.alpha - 2.0) * self.r;
        self.lin.fill(0.0);
        for (l, ui) in self.lin.iter_mut().zip(trial.u) {
            *l = c * ui;
        }
        for &(row, col, v) in &self.h_rows {
            self.lin[col] -= self.q * v * self.gu[row];
        }
        if self.lin.iter().any(|v| !v.is_finite()) {
            return Err(LawError::QpNotSolved {
                status: QpStatus::UpdateRejected,
                iterations: 0,
                culprit: Some("non-finite linear term (from a non-finite error or input)".into()),
            });
        }
        self.solver.update_q(&self.lin)?;
        let info = self.solver.solve_in_place();
        self.log.push(QpRecord {
            status: info.status,
            iterations: info.iterations,
            seconds: info.solve_time,
        });
        if !info.status.has_solution() {
            return Err(LawError::QpNotSolved {
                status: info.status,
                iterations: info.iterations,
                culprit: if info.status.is_infeasible() {
                    self.culprit()
                } else {
                    None
                },
            });
        }
        // The interior point is feasible to clarabel's tolerance; clip it onto the box so
        // that the applied input never exceeds u_max by round-off.
        for ((n, x), b) in next.iter_mut().zip(self.solver.x()).zip(&self.upper) {
            *n = x.clamp(-b, *b);
        }
        Ok(UpdateInfo {
            qp_iterations: Some(info.iterations),
            ..UpdateInfo::default()
        })
    }

    /// The QP log without its wall times (the update itself depends on the last trial alone).
    fn memory(&self) -> serde_json::Value {
        QpLog::memory(&self.log)
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        QpLog::restore(&mut self.log, memory)
    }

    /// `qp_solves`: every solve's status, iterations and time.
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        QpLog::report(&self.log)
    }
}

/// The ranges of the keys; the bounds' lengths against the plant's channels are the design's.
impl crate::Checked for ConstrainedParams {
    fn check(&self) -> Result<(), LawError> {
        positive("q", self.q)?;
        positive("r", self.r)?;
        if !(self.alpha > 0.0 && self.alpha <= 2.0) {
            return Err(LawError::InvalidParameter {
                what: "alpha",
                expected: "in (0, 2] (2: one-step optimal, 1: half step)",
                value: self.alpha,
            });
        }
        positive_entries("u_max", &self.u_max, false)?;
        if let Some(du) = &self.du_max {
            positive_entries("du_max", du, true)?;
        }
        if let Some(y) = &self.y_max {
            positive_entries("y_max", y, false)?;
        }
        if let PreviousInput::Value(prev) = &self.previous_input {
            for (i, &v) in prev.iter().enumerate() {
                let bound = self
                    .u_max
                    .get(i % self.u_max.len().max(1))
                    .copied()
                    .unwrap_or(f64::INFINITY);
                if !v.is_finite() || v.abs() > bound {
                    return Err(LawError::InvalidEntry {
                        what: "previous_input",
                        index: i,
                        expected: "finite and within ±u_max",
                        value: v,
                    });
                }
            }
        }
        Ok(())
    }
}
