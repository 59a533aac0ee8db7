//! The trial loop: run the plant, measure the error, ask the law for the next input, stop.
//!
//! ```
//! use ilc_laws::{Design, InverseParams, Nominal, SimulatedPlant, Status, StopRules, TrialLoop};
//! use ilc_model::{Circle, Discretization, Reference, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let nominal = Nominal::new(zoh(1.0)?, 100, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&zoh(0.8)?, 100, &[0.0; 4])?;
//! let reference = Reference::circle(&Circle::seed(), 0.05, nominal.window())?;
//! let mut law = InverseParams::default().design(&nominal)?;
//! let outcome = TrialLoop::new(StopRules::default())
//!     .run(law.as_mut(), &mut plant, reference.lifted(), &vec![0.0; 200])?;
//! assert_eq!(outcome.status, Status::Converged);
//! // ‖I − G_a G_n⁻¹‖ = 0.2: every iteration divides the error by five.
//! let h = &outcome.history.error_2;
//! assert!((h[1] / h[0] - 0.2).abs() < 1e-6);
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// When the loop stops, besides the law failing.
///
/// | key | default | range |
/// |---|---|---|
/// | `tolerance` | 0.01 | > 0: stop when ‖e‖₂ ≤ tolerance |
/// | `max_iterations` | 100 | input updates allowed |
/// | `divergence_factor` | 1e8 | > 1: diverged when ‖e‖₂ > factor · max(‖e₀‖₂, 1) |
/// | `stall_window` | 50 | iterations without progress before "stalled" (0 = never) |
/// | `stall_tolerance` | 1e-6 | relative progress that counts |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopRules {
    /// Stop when ‖e‖₂ ≤ tolerance.
    pub tolerance: f64,
    /// Maximum number of input updates.
    pub max_iterations: usize,
    /// Diverged when ‖e‖₂ exceeds this factor times max(‖e₀‖₂, 1), or is not finite.
    pub divergence_factor: f64,
    /// Stalled when the best ‖e‖₂ of the last `stall_window` iterations is not better, by
    /// `stall_tolerance` relative, than the best before them. 0 disables the test.
    pub stall_window: usize,
    /// Relative improvement that counts as progress.
    pub stall_tolerance: f64,
}

impl Default for StopRules {
    fn default() -> Self {
        Self {
            tolerance: 0.01,
            max_iterations: 100,
            divergence_factor: 1e8,
            stall_window: 50,
            stall_tolerance: 1e-6,
        }
    }
}

/// How a trial loop ended.
///
/// `#[non_exhaustive]`: `Status::QpFailed` exists only with the cargo feature `qp`, so a
/// match needs a wildcard arm. [`Status::as_str`] (and `Display`) give the snake_case name
/// written to result files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Status {
    /// ‖e‖₂ reached the tolerance.
    Converged,
    /// The iteration cap was reached first.
    MaxIterations,
    /// ‖e‖₂ grew past the divergence factor or became non-finite.
    Diverged,
    /// No progress over the stall window.
    Stalled,
    /// The law or the plant reported an error; see [`Outcome::message`].
    Failed,
    /// A QP of the law did not solve (the solver ran, but found no solution): a scientific
    /// outcome, not an error. The history up to the last completed trial is kept.
    #[cfg(feature = "qp")]
    QpFailed {
        /// The solver's final status (never `Solved` or `AlmostSolved`).
        status: ilc_opt::QpStatus,
    },
}

impl Status {
    /// The snake_case name used in result files.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Converged => "converged",
            Status::MaxIterations => "max_iterations",
            Status::Diverged => "diverged",
            Status::Stalled => "stalled",
            Status::Failed => "failed",
            #[cfg(feature = "qp")]
            Status::QpFailed { .. } => "qp_failed",
        }
    }
}

/// The snake_case name of [`Status::as_str`]; `qp_failed` adds the solver's status, e.g.
/// `qp_failed (MaxIterations)`.
impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            #[cfg(feature = "qp")]
            Status::QpFailed { status } => write!(f, "{} ({status:?})", self.as_str()),
            _ => f.write_str(self.as_str()),
        }
    }
}

/// Per-iteration record: entry k belongs to u_k (entry 0 to the initial input).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct History {
    /// ‖e_k‖₂.
    pub error_2: Vec<f64>,
    /// ‖e_k‖∞.
    pub error_inf: Vec<f64>,
    /// Plant trials used up to and including the trial of u_k.
    pub trials: Vec<usize>,
    /// Step size of the update that produced u_k (None for entry 0 and step-free laws).
    pub step: Vec<Option<f64>>,
    /// Wall time of the update that produced u_k plus its trial, seconds (entry 0: the trial
    /// of u_0 alone).
    pub seconds: Vec<f64>,
}

/// A stored trial (input and output) for plotting.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    /// Iteration k.
    pub iteration: usize,
    /// u_k.
    pub u: Vec<f64>,
    /// y_k.
    pub y: Vec<f64>,
}

/// The result of a trial loop: a status, the full history and the last trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// How the loop ended.
    pub status: Status,
    /// Input updates applied (= `history.error_2.len() − 1`).
    pub iterations: usize,
    /// Plant trials used in all.
    pub trials: usize,
    /// Why it failed or diverged, in words.
    pub message: Option<String>,
    /// The per-iteration record.
    pub history: History,
    /// Trials 0, 1 and the last one (u, y), for figures; every trial with
    /// [`TrialLoop::keep_every_snapshot`].
    pub snapshots: Vec<Snapshot>,
}

impl Outcome {
    /// ‖e‖₂ of the last trial.
    pub fn final_error(&self) -> f64 {
        self.history.error_2.last().copied().unwrap_or(f64::NAN)
    }
    /// The last snapshot (the final input and output).
    pub fn last(&self) -> Option<&Snapshot> {
        self.snapshots.last()
    }
}

/// The loop that owns the stopping rules and the history (argmin's executor).
#[derive(Debug, Clone, Copy, Default)]
pub struct TrialLoop {
    rules: StopRules,
    every_snapshot: bool,
}

fn norms(e: &[f64]) -> (f64, f64) {
    let two = e.iter().map(|x| x * x).sum::<f64>().sqrt();
    let inf = e.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    // A NaN anywhere must not hide behind max().
    if e.iter().any(|x| !x.is_finite()) {
        (f64::NAN, f64::NAN)
    } else {
        (two, inf)
    }
}

impl TrialLoop {
    /// A loop with the given stopping rules.
    pub fn new(rules: StopRules) -> Self {
        Self {
            rules,
            every_snapshot: false,
        }
    }
    /// Keeps (u, y) of every trial instead of trials 0, 1 and the last (N·(m + p) numbers per
    /// iteration), e.g. for a figure of every iteration's trajectory.
    pub fn keep_every_snapshot(mut self, every: bool) -> Self {
        self.every_snapshot = every;
        self
    }
    /// The stopping rules.
    pub fn rules(&self) -> &StopRules {
        &self.rules
    }

    /// Runs from `u0` until a stopping rule fires. See [`TrialLoop::run_observed`].
    ///
    /// # Errors
    /// [`LawError::Length`] when `reference` or `u0` do not fit the plant.
    pub fn run(
        &self,
        law: &mut dyn LearningLaw,
        plant: &mut dyn Plant,
        reference: &[f64],
        u0: &[f64],
    ) -> Result<Outcome, LawError> {
        self.run_observed(law, plant, reference, u0, &mut |_, _| {})
    }

    /// Runs from `u0`, calling `observe(k, ‖e_k‖₂)` after every trial.
    ///
    /// Numerical trouble ends the loop with a status; only inputs that do not fit the plant
    /// are errors.
    ///
    /// # Errors
    /// [`LawError::Length`] when `reference` or `u0` do not fit the plant.
    pub fn run_observed(
        &self,
        law: &mut dyn LearningLaw,
        plant: &mut dyn Plant,
        reference: &[f64],
        u0: &[f64],
        observe: &mut dyn FnMut(usize, f64),
    ) -> Result<Outcome, LawError> {
        let (ni, no) = (plant.n_inputs(), plant.n_outputs());
        for (what, v, n) in [("initial input", u0, ni), ("reference", reference, no)] {
            if v.len() != n {
                return Err(LawError::Length {
                    what,
                    found: v.len(),
                    expected: n,
                });
            }
        }
        let rules = self.rules;
        let trials_before = plant.trials();
        let mut history = History::default();
        let mut u = u0.to_vec();
        let mut next = vec![0.0; ni];
        let mut y = vec![0.0; no];
        let mut e = vec![0.0; no];
        let mut snapshots = Vec::with_capacity(3);
        let mut message = None;
        let mut info = UpdateInfo::default();
        let mut seconds = 0.0;
        let mut k = 0;
        let status = loop {
            let started = Instant::now();
            if let Err(err) = plant.run(&u, &mut y) {
                message = Some(err.to_string());
                break Status::Failed;
            }
            for ((ei, ri), yi) in e.iter_mut().zip(reference).zip(&y) {
                *ei = ri - yi;
            }
            let (two, inf) = norms(&e);
            seconds += started.elapsed().as_secs_f64();
            history.error_2.push(two);
            history.error_inf.push(inf);
            history.trials.push(plant.trials() - trials_before);
            history.step.push(info.step);
            history.seconds.push(seconds);
            observe(k, two);
            if k <= 1 || self.every_snapshot {
                snapshots.push(Snapshot {
                    iteration: k,
                    u: u.clone(),
                    y: y.clone(),
                });
            }
            let first = history.error_2[0];
            if !two.is_finite() {
                message = Some(format!("non-finite error at iteration {k}"));
                break Status::Diverged;
            }
            if two <= rules.tolerance {
                break Status::Converged;
            }
            if two > rules.divergence_factor * first.max(1.0) {
                message = Some(format!(
                    "‖e‖₂ = {two:.3e} at iteration {k} exceeds {:.0e} × max(‖e₀‖₂, 1)",
                    rules.divergence_factor
                ));
                break Status::Diverged;
            }
            if rules.stall_window > 0 && k >= 2 * rules.stall_window {
                let h = &history.error_2;
                let split = h.len() - rules.stall_window;
                let before = h[..split].iter().copied().fold(f64::INFINITY, f64::min);
                let recent = h[split..].iter().copied().fold(f64::INFINITY, f64::min);
                if recent >= before * (1.0 - rules.stall_tolerance) {
                    message = Some(format!(
                        "no progress in the last {} iterations (best {recent:.3e})",
                        rules.stall_window
                    ));
                    break Status::Stalled;
                }
            }
            if k >= rules.max_iterations {
                break Status::MaxIterations;
            }
            let started = Instant::now();
            let view = TrialView {
                iteration: k,
                u: &u,
                y: &y,
                e: &e,
                error_norm: two,
            };
            match law.update(&view, plant, &mut next) {
                Ok(i) => info = i,
                #[cfg(feature = "qp")]
                Err(err @ LawError::QpNotSolved { status, .. }) => {
                    message = Some(err.to_string());
                    break Status::QpFailed { status };
                }
                Err(err) => {
                    message = Some(err.to_string());
                    break Status::Failed;
                }
            }
            seconds = started.elapsed().as_secs_f64();
            std::mem::swap(&mut u, &mut next);
            k += 1;
        };
        if snapshots.last().map(|s| s.iteration) != Some(k) {
            snapshots.push(Snapshot { iteration: k, u, y });
        }
        Ok(Outcome {
            status,
            iterations: k,
            trials: plant.trials() - trials_before,
            message,
            history,
            snapshots,
        })
    }
}
