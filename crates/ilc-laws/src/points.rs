//! Point-to-point ILC: the task prescribes the outputs at a few steps only (waypoints), and the
//! law learns from the errors at those rows alone. S is the selection of G_nominal's rows that
//! the task prescribes ([`ilc_model::Selection`]); e_P the point errors.
//!
//! - [`PointUpdate::MinimumNorm`]: Δu = γ S⁺ e_P = γ Sᵀ(SSᵀ)⁻¹ e_P, the smallest change that
//!   meets the points on the nominal model. From u = 0 the input stays in the row space of S
//!   and the point errors go e_P ← (I − γ S_a S⁺) e_P (S_a: the actual plant's rows).
//! - [`PointUpdate::Weighted`]: Δu = argmin q‖e_P − S Δu‖²_W + r‖Δu‖²_R + ρ‖u + Δu‖², with
//!   R = I + λ DᵀD (D: each channel's first difference, from rest): the point weights W,
//!   the input's energy (ρ) and its smoothness (λ).
//! - [`PointUpdate::Bounded`]: u_{k+1} = argmin ‖v‖² s.t. S v = S u_k + e_P, |v| ≤ u_max, a
//!   QP (clarabel); where no input within the bound meets the points on the nominal model
//!   the update says so ([`LawError::QpNotSolved`] with the culprit).
//!
//! ```
//! use ilc_laws::points::{PointToPoint, PointUpdate};
//! use ilc_laws::{LearningLaw, Nominal, SimulatedPlant, TrialLoop, StopRules, Status};
//! use ilc_model::{Discretization, Reference, StateSpace, Waypoint};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let nominal = Nominal::new(zoh(1.0)?, 200, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&zoh(0.8)?, 200, &[0.0; 4])?;
//! let at = |step, x: f64, y: f64| Waypoint { step, position: vec![x, y] };
//! let points = [at(50, -1.0, 1.0), at(100, -2.0, 0.0), at(150, -1.0, -1.0), at(200, 0.0, 0.0)];
//! let task = Reference::points(nominal.window(), 2, &points, None)?;
//! let selection = task.selection().ok_or(ilc_laws::LawError::Unsupported("no points".into()))?;
//! let mut law = PointToPoint::design(&nominal, selection, &PointUpdate::MinimumNorm { gain: 1.0 })?;
//! let outcome = TrialLoop::new(StopRules { tolerance: 1e-9, ..StopRules::default() })
//!     .points(Some(selection.rows().to_vec()))
//!     .run(&mut law, &mut plant, task.lifted(), &vec![0.0; 400])?;
//! assert_eq!(outcome.status, Status::Converged);
//! // the actual plant's minimum-norm input through the points (spec: Σuᵀu = 58.402789)
//! let u = &outcome.snapshots.last().ok_or(ilc_laws::LawError::Unsupported("no trial".into()))?.u;
//! let energy: f64 = u.iter().map(|u| u * u).sum();
//! assert!((energy - 58.402789).abs() < 1e-5);
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::{Llt, Solve};
use faer::{Mat, MatRef, Side};
use ilc_model::Selection;
use serde::{Deserialize, Serialize};

/// How a point-to-point law updates (the three laws of the module's table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointUpdate {
    /// Δu = γ S⁺ e_P.
    MinimumNorm {
        /// Learning gain γ, 0 < γ (converges on an exact model for γ < 2).
        gain: f64,
    },
    /// Δu = argmin q‖e_P − S Δu‖²_W + r‖Δu‖²_R + ρ‖u + Δu‖², R = I + λ DᵀD.
    Weighted {
        /// Point-error weight q > 0 (times each point's own weight).
        q: f64,
        /// Input-change weight r > 0.
        r: f64,
        /// Input-size weight ρ ≥ 0 (a trade-off: the points are no longer met exactly).
        effort: f64,
        /// λ ≥ 0: the change's first differences weighted λ times its size, so the learned
        /// input is the smoothest one through the points (for an exact model).
        smoothness: f64,
    },
    /// u_{k+1} = argmin ‖v‖² s.t. S v = S u_k + e_P, |v| ≤ u_max.
    Bounded {
        /// |v| per input channel (one entry: every channel), > 0.
        u_max: Vec<f64>,
    },
}

/// A point-to-point law designed on a nominal model and a task's selection.
pub struct PointToPoint {
    rows: Vec<usize>,
    n_inputs: usize,
    n_outputs: usize,
    step: Step,
    log: Vec<crate::QpRecord>,
}

enum Step {
    /// Δu = K e_P, K = γ S⁺ (N·m × points).
    Gain(Mat<f64>),
    /// Δu = H⁻¹(q SᵀW e_P − ρ u).
    Weighted {
        h: Llt<f64>,
        /// q SᵀW (N·m × points).
        qstw: Mat<f64>,
        effort: f64,
    },
    Bounded {
        solver: Box<ilc_opt::QpSolver>,
        /// S (points × N·m).
        s: Mat<f64>,
        lo: Vec<f64>,
        hi: Vec<f64>,
    },
}

fn nonnegative(what: &'static str, value: f64) -> Result<f64, LawError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(LawError::InvalidParameter {
            what,
            expected: "finite and ≥ 0",
            value,
        })
    }
}

impl crate::Checked for PointUpdate {
    fn check(&self) -> Result<(), LawError> {
        match self {
            PointUpdate::MinimumNorm { gain } => crate::law::positive("gain", *gain).map(|_| ()),
            PointUpdate::Weighted {
                q,
                r,
                effort,
                smoothness,
            } => {
                crate::law::positive("q", *q)?;
                crate::law::positive("r", *r)?;
                nonnegative("effort", *effort)?;
                nonnegative("smoothness", *smoothness).map(|_| ())
            }
            PointUpdate::Bounded { u_max } => crate::law::positive_entries("u_max", u_max, false),
        }
    }
}

/// The rows of `g` that `rows` selects.
fn select(g: MatRef<'_, f64>, rows: &[usize]) -> Mat<f64> {
    Mat::from_fn(rows.len(), g.ncols(), |i, j| g[(rows[i], j)])
}

/// Refuses a selection whose rows of G are (numerically) dependent: a point the input cannot
/// reach, e.g. at a step before the input acts.
fn full_rank(s: MatRef<'_, f64>) -> Result<(), LawError> {
    let sv = s
        .singular_values()
        .map_err(|_| LawError::Factorization("SVD of the points' rows of G".into()))?;
    let largest = sv.first().copied().unwrap_or(0.0);
    let rank = sv.iter().filter(|&&v| v > 1e-10 * largest).count();
    if largest > 0.0 && rank == s.nrows() {
        Ok(())
    } else {
        Err(LawError::Unsupported(format!(
            "the points cannot all be reached: the {} prescribed rows of G_nominal have rank {rank} (a point at a step the input does not reach yet, or outputs that cannot move independently)",
            s.nrows()
        )))
    }
}

impl PointToPoint {
    /// Designs the law on the dense lifted G of `nominal` for the task's `selection`.
    ///
    /// # Errors
    /// An invalid parameter; a selection row beyond G; rows of G that are rank deficient
    /// ([`LawError::Unsupported`] with the rank); a bound list of another length than 1 or
    /// the inputs ([`LawError::Length`]); a QP that cannot be set up.
    pub fn design(
        nominal: &Nominal,
        selection: &Selection,
        update: &PointUpdate,
    ) -> Result<Self, LawError> {
        crate::Checked::check(update)?;
        let g = nominal.dense()?.matrix();
        let rows = selection.rows().to_vec();
        if let Some(&row) = rows.iter().find(|&&r| r >= g.nrows()) {
            return Err(LawError::Length {
                what: "a point's row (beyond the trial's outputs)",
                found: row,
                expected: g.nrows(),
            });
        }
        let s = select(g, &rows);
        full_rank(s.as_ref())?;
        let n = g.ncols();
        let step = match update {
            PointUpdate::MinimumNorm { gain } => {
                let sst = &s * s.transpose();
                let llt = sst
                    .llt(Side::Lower)
                    .map_err(|e| LawError::Factorization(format!("S Sᵀ: {e:?}")))?;
                // K = γ Sᵀ (S Sᵀ)⁻¹ = γ ((S Sᵀ)⁻¹ S)ᵀ
                let k = llt.solve(&s);
                Step::Gain(Mat::from_fn(n, rows.len(), |i, j| gain * k[(j, i)]))
            }
            PointUpdate::Weighted {
                q,
                r,
                effort,
                smoothness,
            } => {
                let w = selection.weights();
                let qstw = Mat::from_fn(n, rows.len(), |i, j| q * w[j] * s[(j, i)]);
                let mut h = &qstw * &s;
                let m = nominal.model().n_inputs();
                for i in 0..n {
                    h[(i, i)] += r + effort;
                    if *smoothness > 0.0 {
                        // r λ DᵀD: D u has rows u_t − u_{t−1} per channel (u_{−1} = 0).
                        let c = r * smoothness;
                        h[(i, i)] += if i + m < n { 2.0 * c } else { c };
                        if i + m < n {
                            h[(i, i + m)] -= c;
                            h[(i + m, i)] -= c;
                        }
                    }
                }
                let h = h
                    .llt(Side::Lower)
                    .map_err(|e| LawError::Factorization(format!("q SᵀWS + R: {e:?}")))?;
                Step::Weighted {
                    h,
                    qstw,
                    effort: *effort,
                }
            }
            PointUpdate::Bounded { u_max } => {
                let m = nominal.model().n_inputs();
                if u_max.len() != 1 && u_max.len() != m {
                    return Err(LawError::Length {
                        what: "u_max (one bound, or one per input channel)",
                        found: u_max.len(),
                        expected: m,
                    });
                }
                let hi: Vec<f64> = (0..n)
                    .map(|i| u_max[if u_max.len() == 1 { 0 } else { i % m }])
                    .collect();
                let lo: Vec<f64> = hi.iter().map(|v| -v).collect();
                let identity: Vec<(usize, usize, f64)> = (0..n).map(|i| (i, i, 1.0)).collect();
                let problem = ilc_opt::QpProblem::new(
                    ilc_opt::QpMatrix::from_triplets(n, n, &identity)?,
                    vec![0.0; n],
                )
                .with_equalities(
                    ilc_opt::QpMatrix::from_dense(s.as_ref()),
                    vec![0.0; rows.len()],
                )
                .with_bounds(lo.clone(), hi.clone());
                let solver =
                    ilc_opt::QpSolver::new(&problem, &crate::ConstrainedParams::qp_settings())?;
                Step::Bounded {
                    solver: Box::new(solver),
                    s,
                    lo,
                    hi,
                }
            }
        };
        Ok(Self {
            rows,
            n_inputs: n,
            n_outputs: g.nrows(),
            step,
            log: Vec::new(),
        })
    }

    /// The update's gain K (Δu = K e_P) when it is linear in the point errors alone (the
    /// minimum-norm law; the weighted one without effort), for the point-error iteration
    /// e_P ← (I − S_a K) e_P; None for the bounded law and a weighted one with effort.
    pub fn gain(&self) -> Option<Mat<f64>> {
        match &self.step {
            Step::Gain(k) => Some(k.clone()),
            // effort ≥ 0 (checked): without it the step is linear in e_P alone.
            Step::Weighted { h, qstw, effort } if *effort <= 0.0 => Some(h.solve(qstw)),
            _ => None,
        }
    }

    /// The prescribed lifted rows, ascending.
    pub fn rows(&self) -> &[usize] {
        &self.rows
    }
}

impl LearningLaw for PointToPoint {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        trial.check_lengths(next, self.n_inputs, self.n_outputs)?;
        let ep = Mat::from_fn(self.rows.len(), 1, |i, _| trial.e[self.rows[i]]);
        match &mut self.step {
            Step::Gain(k) => {
                let du = &*k * &ep;
                for (i, n) in next.iter_mut().enumerate() {
                    *n = trial.u[i] + du[(i, 0)];
                }
                Ok(UpdateInfo::default())
            }
            Step::Weighted { h, qstw, effort } => {
                let mut rhs = &*qstw * &ep;
                for (i, u) in trial.u.iter().enumerate() {
                    rhs[(i, 0)] -= *effort * u;
                }
                h.solve_in_place(&mut rhs);
                for (i, n) in next.iter_mut().enumerate() {
                    *n = trial.u[i] + rhs[(i, 0)];
                }
                Ok(UpdateInfo::default())
            }
            Step::Bounded { solver, s, lo, hi } => {
                let u = MatRef::from_column_major_slice(trial.u, trial.u.len(), 1);
                let b = &*s * u + &ep;
                let b: Vec<f64> = (0..b.nrows()).map(|i| b[(i, 0)]).collect();
                if b.iter().any(|v| !v.is_finite()) {
                    return Err(LawError::QpNotSolved {
                        status: ilc_opt::QpStatus::UpdateRejected,
                        iterations: 0,
                        culprit: Some("non-finite point errors or input".into()),
                    });
                }
                solver.update_b(&b)?;
                let info = solver.solve_in_place();
                self.log.push(crate::QpRecord {
                    status: info.status,
                    iterations: info.iterations,
                    seconds: info.solve_time,
                });
                if !info.status.has_solution() {
                    return Err(LawError::QpNotSolved {
                        status: info.status,
                        iterations: info.iterations,
                        culprit: info.status.is_infeasible().then(|| {
                            "no input within u_max meets the points on the nominal model".into()
                        }),
                    });
                }
                // Feasible to clarabel's tolerance: clipped onto the box, so no input beyond
                // u_max reaches the machine.
                for (i, (n, x)) in next.iter_mut().zip(solver.x()).enumerate() {
                    *n = x.clamp(lo[i], hi[i]);
                }
                Ok(UpdateInfo {
                    qp_iterations: Some(info.iterations),
                    ..UpdateInfo::default()
                })
            }
        }
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        if matches!(self.step, Step::Bounded { .. }) {
            map.insert(
                "qp_solves".into(),
                serde_json::to_value(&self.log).unwrap_or_default(),
            );
        }
        map
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{SimulatedPlant, Status, StopRules, TrialLoop};
    use ilc_model::{Discretization, Reference, StateSpace, Waypoint};

    fn zoh(m: f64) -> StateSpace {
        StateSpace::double_integrator_2d(m)
            .and_then(|s| s.discretize(0.05, Discretization::ZeroOrderHold))
            .unwrap_or_else(|e| panic!("{e}"))
    }

    fn seed_task(nominal: &Nominal) -> Reference {
        let at = |step, x: f64, y: f64| Waypoint {
            step,
            position: vec![x, y],
        };
        let points = [
            at(50, -1.0, 1.0),
            at(100, -2.0, 0.0),
            at(150, -1.0, -1.0),
            at(200, 0.0, 0.0),
        ];
        Reference::points(nominal.window(), 2, &points, None).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The outcome, and the last trial's (u, y).
    fn run(update: &PointUpdate, iterations: usize) -> (Done, Reference) {
        let nominal = Nominal::new(zoh(1.0), 200, vec![0.0; 4]).unwrap_or_else(|e| panic!("{e}"));
        let mut plant =
            SimulatedPlant::new(&zoh(0.8), 200, &[0.0; 4]).unwrap_or_else(|e| panic!("{e}"));
        let task = seed_task(&nominal);
        let sel = task.selection().unwrap_or_else(|| panic!("points"));
        let mut law = PointToPoint::design(&nominal, sel, update).unwrap_or_else(|e| panic!("{e}"));
        let rules = StopRules {
            tolerance: 1e-9,
            max_iterations: iterations,
            ..StopRules::default()
        };
        let out = TrialLoop::new(rules)
            .points(Some(sel.rows().to_vec()))
            .run(&mut law, &mut plant, task.lifted(), &[0.0; 400])
            .unwrap_or_else(|e| panic!("{e}"));
        let last = out
            .snapshots
            .last()
            .cloned()
            .unwrap_or_else(|| panic!("a trial"));
        (
            Done {
                status: out.status,
                message: out.message,
                errors: out.history.error_2,
                u: last.u,
                y: last.y,
            },
            task,
        )
    }

    struct Done {
        status: Status,
        message: Option<String>,
        errors: Vec<f64>,
        u: Vec<f64>,
        y: Vec<f64>,
    }

    /// The spec's first table: the point errors shrink by ρ = |1 − 0.8| = 0.2 per trial
    /// (2√2 at k = 0: the four points' norm), to the actual plant's minimum-norm input.
    #[test]
    fn minimum_norm_meets_the_seed_points_with_the_actual_min_norm_input() {
        let (out, task) = run(&PointUpdate::MinimumNorm { gain: 1.0 }, 50);
        assert_eq!(out.status, Status::Converged);
        let e = &out.errors;
        for (k, want) in [(0, 2.828427), (1, 0.565685), (2, 0.113137)] {
            assert!((e[k] - want).abs() < 1e-6, "‖e_P‖ at {k}: {}", e[k]);
        }
        let energy: f64 = out.u.iter().map(|u| u * u).sum();
        assert!((energy / 58.402789 - 1.0).abs() < 1e-6, "Σuᵀu = {energy}");
        let peak = out.u.iter().fold(0.0f64, |a, u| a.max(u.abs()));
        assert!((peak - 1.0203).abs() < 5e-5, "max|u| = {peak}");
        assert!(task.error_norm(&out.y) < 1e-6);
    }

    /// The weighted law without effort converges to the same input (its steps stay in the
    /// row space of S), and the smoothness weight trades energy for a smoother input that
    /// still meets the points.
    #[test]
    fn weighted_law_reaches_the_points_and_smoothness_smooths() {
        let weighted = |smoothness| PointUpdate::Weighted {
            q: 1.0,
            r: 1e-6,
            effort: 0.0,
            smoothness,
        };
        let (plain, task) = run(&weighted(0.0), 60);
        assert_eq!(plain.status, Status::Converged);
        let energy: f64 = plain.u.iter().map(|u| u * u).sum();
        assert!((energy / 58.402789 - 1.0).abs() < 1e-5, "Σuᵀu = {energy}");
        let lambda = 100.0;
        let (smooth, _) = run(&weighted(lambda), 60);
        assert_eq!(smooth.status, Status::Converged);
        assert!(task.error_norm(&smooth.y) < 1e-6);
        // Independently: the steps stay in the range of R⁻¹S_nᵀ, so the limit on S_a = 0.8 S_n
        // is u* = R⁻¹S_nᵀ(S_n R⁻¹ S_nᵀ)⁻¹ r_P / 0.8, R = I + λ DᵀD.
        let g = ilc_model::DenseLifted::new(&zoh(1.0), 200, &[0.0; 4])
            .unwrap_or_else(|e| panic!("{e}"));
        let sel = task.selection().unwrap_or_else(|| panic!("points"));
        let s_n = Mat::from_fn(sel.rows().len(), 400, |i, j| g.matrix()[(sel.rows()[i], j)]);
        let d = Mat::from_fn(400, 400, |i, j| {
            if i == j {
                1.0
            } else if j + 2 == i {
                -1.0
            } else {
                0.0
            }
        });
        let mut r_mat = (d.transpose() * &d) * faer::Scale(lambda);
        for i in 0..400 {
            r_mat[(i, i)] += 1.0;
        }
        let r_inv_st = r_mat.partial_piv_lu().solve(s_n.transpose());
        let small = &s_n * &r_inv_st;
        let r_p = Mat::from_fn(sel.rows().len(), 1, |i, _| task.lifted()[sel.rows()[i]]);
        let want = &r_inv_st * small.partial_piv_lu().solve(&r_p) * faer::Scale(1.0 / 0.8);
        let gap = (0..400)
            .map(|i| (smooth.u[i] - want[(i, 0)]).abs())
            .fold(0.0, f64::max);
        assert!(gap < 1e-6, "max |u − u*| = {gap}");
        // ‖D u‖² from rest (what R weights): the smooth input starts without the jump.
        let roughness = |u: &[f64]| -> f64 {
            (0..u.len())
                .map(|i| (u[i] - if i >= 2 { u[i - 2] } else { 0.0 }).powi(2))
                .sum()
        };
        let (rough, plain_rough) = (roughness(&smooth.u), roughness(&plain.u));
        assert!(rough < 0.5 * plain_rough, "‖Du‖²: {rough} vs {plain_rough}");
    }

    /// |u| ≤ u_max below the unconstrained peak 1.0203: the points are still met; far below,
    /// the QP reports them infeasible.
    #[test]
    fn bounded_law_keeps_the_bound_or_says_infeasible() {
        let (out, task) = run(&PointUpdate::Bounded { u_max: vec![0.9] }, 60);
        assert_eq!(out.status, Status::Converged, "{:?}", out.message);
        assert!(out.u.iter().all(|u| u.abs() <= 0.9));
        assert!(task.error_norm(&out.y) < 1e-6);
        let (out, _) = run(&PointUpdate::Bounded { u_max: vec![0.05] }, 60);
        assert!(
            matches!(out.status, Status::QpFailed { .. }),
            "{:?}",
            out.status
        );
        assert!(out
            .message
            .as_deref()
            .is_some_and(|m| m.contains("no input within u_max")));
    }

    /// Two outputs that move together (y_1 = 2 y_0) cannot both be prescribed freely: the
    /// rank of the points' rows is named.
    #[test]
    fn dependent_points_are_refused_with_the_rank() {
        let sys = StateSpace::new(
            faer::mat![[1.0, 0.05], [0.0, 1.0]],
            faer::mat![[0.00125], [0.05]],
            faer::mat![[1.0, 0.0], [2.0, 0.0]],
            None,
            ilc_model::TimeDomain::Discrete { dt: 0.05 },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let single = Nominal::new(sys, 20, vec![0.0; 2]).unwrap_or_else(|e| panic!("{e}"));
        let point = Waypoint {
            step: 10,
            position: vec![1.0, 1.0],
        };
        let task =
            Reference::points(single.window(), 2, &[point], None).unwrap_or_else(|e| panic!("{e}"));
        let sel = task.selection().unwrap_or_else(|| panic!("points"));
        let err = PointToPoint::design(&single, sel, &PointUpdate::MinimumNorm { gain: 1.0 });
        assert!(
            matches!(&err, Err(LawError::Unsupported(m)) if m.contains("rank 1")),
            "{:?}",
            err.err()
        );
    }
}
