//! Closed-loop trials: the MPC on the nominal model drives the actual plant over N steps.
//!
//! At step k = 0..N−1 the MPC measures the actual state x_k, computes u_k from the nominal
//! prediction and the reference preview r_{k+1..k+N_p} (r_s = r_N past the end), and the actual
//! plant moves: x_{k+1} = A_act x_k + B_act u_k, y_{k+1} = C x_{k+1}. The error is
//! e = y_ref − y over steps 1..N.
//!
//! ```
//! use ilc_mpc::{Mpc, MpcSettings, MpcStatus};
//! use ilc_model::{Circle, Discretization, OutputWindow, Reference, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let reference = Reference::circle(&Circle::seed(), 0.05, OutputWindow { n_steps: 40, relative_degree: 1 })?;
//! let mut mpc = Mpc::new(&zoh(1.0)?, MpcSettings::default())?;
//! let trial = mpc.run_trial(&zoh(0.8)?, &[0.0; 4], &reference)?;
//! assert_eq!(trial.status, MpcStatus::Completed);
//! assert_eq!(trial.errors.len(), 2 * 40);
//! assert!(trial.inputs.iter().all(|u| u.abs() <= 2.0));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::controller::{check_finite, has_feedthrough};
use crate::{Mpc, MpcError, QpStatus, StepPath};
use ilc_model::plant::InputLimit;
use ilc_model::{DimensionError, Reference, StateSpace};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum MpcStatus {
    /// All N steps ran and every input was the QP's minimiser.
    Completed,
    /// All N steps ran, but on `count` steps the QP gave no solution and the unconstrained
    /// minimiser clipped to the bound was applied instead.
    QpFailed {
        /// The first step (0-based) whose QP failed.
        first_step: usize,
        /// Clarabel's status on that step.
        status: QpStatus,
        /// The number of steps whose QP failed.
        count: usize,
    },
    /// The actual state became non-finite at x_`step`; the trial stopped there.
    NonFiniteState {
        /// The index k of the first non-finite state x_k.
        step: usize,
    },
}

/// How many steps took which path, and with which outcome.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatusCounts {
    /// Steps solved by the unconstrained fast path.
    pub unconstrained: usize,
    /// Steps solved by the active-set method (KKT-checked).
    #[serde(default)]
    pub active_set: usize,
    /// Steps the active-set method handed to clarabel (counted again under clarabel's status).
    #[serde(default)]
    pub fallbacks: usize,
    /// Steps solved by clarabel with status `Solved`.
    pub solved: usize,
    /// Steps solved by clarabel with status `AlmostSolved`.
    pub almost_solved: usize,
    /// Steps whose QP gave no solution.
    pub failed: usize,
}

/// What a trial's surroundings do to the loop at step k: the state the controller measures
/// and the input the plant receives. [`Ideal`] changes nothing.
pub trait Environment {
    /// Writes the measured state for the true state `x` (e.g. `x` plus sensor noise).
    fn measure(&mut self, step: usize, x: &[f64], measured: &mut [f64]) {
        let _ = step;
        measured.copy_from_slice(x);
    }
    /// Perturbs the commanded input in place (e.g. actuator noise), before the actuator's
    /// limit clamps it.
    fn actuate(&mut self, step: usize, u: &mut [f64]) {
        let _ = (step, u);
    }
}

/// Exact measurements and actuation.
#[derive(Debug, Clone, Copy, Default)]
pub struct Ideal;

impl Environment for Ideal {}

/// The record of one closed-loop trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MpcTrial {
    /// How the trial ended.
    pub status: MpcStatus,
    /// Applied inputs u_0..u_{N−1}, time-major (N·m entries).
    pub inputs: Vec<f64>,
    /// Actual states x_0..x_N, time-major ((N+1)·n entries).
    pub states: Vec<f64>,
    /// Actual outputs y_1..y_N, time-major (N·p entries).
    pub outputs: Vec<f64>,
    /// Tracking errors e = y_ref − y over steps 1..N, time-major (N·p entries).
    pub errors: Vec<f64>,
    /// ‖e‖₂ of the lifted error (+∞ if the trial stopped early).
    pub error_norm_2: f64,
    /// ‖e‖∞, the largest absolute error entry (+∞ if the trial stopped early).
    pub error_norm_inf: f64,
    /// Steps whose constrained minimiser has an active bound somewhere in the horizon
    /// (the unconstrained minimiser violated it).
    pub bound_active_steps: usize,
    /// Steps whose applied input u_k has a channel at the bound.
    pub saturated_steps: usize,
    /// Which path the steps took, and the QP outcomes.
    pub counts: StatusCounts,
    /// Wall-clock time of each MPC step (the controller only, not the plant), in seconds.
    pub step_seconds: Vec<f64>,
    /// Mean of `step_seconds`.
    pub mean_step_seconds: f64,
    /// Maximum of `step_seconds`.
    pub max_step_seconds: f64,
}

impl Mpc {
    /// Runs one closed-loop trial of N = `reference.window().n_steps` steps on the `actual`
    /// plant from `x0`, measuring its full state each step.
    ///
    /// The MPC learns nothing: the same call gives the same trial. Numerical trouble is a
    /// status in the result ([`MpcStatus`]), not an error.
    ///
    /// # Errors
    /// [`MpcError::SampleTime`] if `actual` is continuous or sampled differently,
    /// [`MpcError::Dimension`] if its dimensions, `x0` or the reference disagree with the
    /// nominal model, [`MpcError::Feedthrough`] for D ≠ 0, [`MpcError::NonFinite`] for a
    /// non-finite `x0`, [`MpcError::ReferenceWindow`] for a reference not starting at step 1.
    pub fn run_trial(
        &mut self,
        actual: &StateSpace,
        x0: &[f64],
        reference: &Reference,
    ) -> Result<MpcTrial, MpcError> {
        self.run_trial_limited(actual, x0, reference, None)
    }

    /// As [`Mpc::run_trial`] on a machine whose actuator clamps every input component to
    /// its channel's `limit` before the dynamics (the inputs recorded are the applied ones).
    /// The MPC itself still plans with its own `u_max`; a limit tighter than that is the
    /// machine's, and the trial shows its effect.
    ///
    /// # Errors
    /// As [`Mpc::run_trial`].
    pub fn run_trial_limited(
        &mut self,
        actual: &StateSpace,
        x0: &[f64],
        reference: &Reference,
        limit: Option<&InputLimit>,
    ) -> Result<MpcTrial, MpcError> {
        self.run_trial_in(actual, x0, reference, limit, &mut Ideal)
    }

    /// As [`Mpc::run_trial_limited`] in an [`Environment`] that perturbs what the controller
    /// measures and what the actuator applies (noise on a real machine). The recorded states
    /// and outputs are the true ones, the recorded inputs the applied ones.
    ///
    /// # Errors
    /// As [`Mpc::run_trial`].
    pub fn run_trial_in(
        &mut self,
        actual: &StateSpace,
        x0: &[f64],
        reference: &Reference,
        limit: Option<&InputLimit>,
        env: &mut dyn Environment,
    ) -> Result<MpcTrial, MpcError> {
        let (n, m, p) = (self.n_states(), self.n_inputs(), self.n_outputs());
        let nominal_dt = self.dt();
        match actual.dt() {
            Some(dt) if (dt - nominal_dt).abs() <= 1e-12 * nominal_dt => {}
            other => {
                return Err(MpcError::SampleTime {
                    nominal: nominal_dt,
                    actual: other.unwrap_or(f64::NAN),
                })
            }
        }
        for (what, found, expected) in [
            ("actual plant states", actual.n_states(), n),
            ("actual plant inputs", actual.n_inputs(), m),
            ("actual plant outputs", actual.n_outputs(), p),
            ("x0", x0.len(), n),
        ] {
            if found != expected {
                return Err(DimensionError {
                    what,
                    expected,
                    found,
                }
                .into());
            }
        }
        if has_feedthrough(actual) {
            return Err(MpcError::Feedthrough { which: "actual" });
        }
        check_finite("x0", x0)?;
        self.check_reference(reference)?;

        let y_ref = reference.lifted();
        let n_steps = reference.window().n_steps;
        let mut states = Vec::with_capacity((n_steps + 1) * n);
        states.extend_from_slice(x0);
        let mut inputs = Vec::with_capacity(n_steps * m);
        let mut outputs = Vec::with_capacity(n_steps * p);
        let mut step_seconds = Vec::with_capacity(n_steps);
        let mut preview = vec![0.0; self.horizon() * p];
        let (mut u, mut x_next, mut y) = (vec![0.0; m], vec![0.0; n], vec![0.0; p]);
        let mut status = MpcStatus::Completed;
        let mut counts = StatusCounts::default();
        let (mut bound_active_steps, mut saturated_steps) = (0, 0);
        let force_qp = !self.settings().fast_path;
        self.reset_warm_start();

        let mut measured = vec![0.0; n];
        for k in 0..n_steps {
            let x = &states[k * n..(k + 1) * n];
            env.measure(k, x, &mut measured);
            self.fill_preview_unchecked(y_ref, k, &mut preview);
            let start = Instant::now();
            let info = self.step_unchecked(&measured, &preview, &mut u, force_qp);
            step_seconds.push(start.elapsed().as_secs_f64());

            bound_active_steps += usize::from(info.bound_active);
            saturated_steps += usize::from(info.saturated);
            if matches!(
                info.path,
                StepPath::Qp {
                    fallback: Some(_),
                    ..
                }
            ) {
                counts.fallbacks += 1;
            }
            match info.path {
                StepPath::Unconstrained => counts.unconstrained += 1,
                StepPath::ActiveSet { .. } => counts.active_set += 1,
                StepPath::Qp {
                    status: QpStatus::Solved,
                    ..
                } => counts.solved += 1,
                StepPath::Qp {
                    status: QpStatus::AlmostSolved,
                    ..
                } => counts.almost_solved += 1,
                StepPath::Qp { status: qp, .. } => {
                    counts.failed += 1;
                    status = match status {
                        MpcStatus::QpFailed {
                            first_step,
                            status,
                            count,
                        } => MpcStatus::QpFailed {
                            first_step,
                            status,
                            count: count + 1,
                        },
                        _ => MpcStatus::QpFailed {
                            first_step: k,
                            status: qp,
                            count: 1,
                        },
                    };
                }
            }
            env.actuate(k, &mut u);
            if let Some(l) = limit {
                l.clamp_in_place(&mut u);
            }
            actual.step_into(x, &u, &mut x_next);
            actual.output_into(&x_next, None, &mut y);
            inputs.extend_from_slice(&u);
            states.extend_from_slice(&x_next);
            outputs.extend_from_slice(&y);
            if x_next.iter().any(|v| !v.is_finite()) {
                status = MpcStatus::NonFiniteState { step: k + 1 };
                break;
            }
        }

        let errors: Vec<f64> = y_ref.iter().zip(&outputs).map(|(r, y)| r - y).collect();
        let stopped = matches!(status, MpcStatus::NonFiniteState { .. });
        let (error_norm_2, error_norm_inf) = if stopped {
            (f64::INFINITY, f64::INFINITY)
        } else {
            (
                errors.iter().map(|e| e * e).sum::<f64>().sqrt(),
                errors.iter().fold(0.0_f64, |acc, e| acc.max(e.abs())),
            )
        };
        let total: f64 = step_seconds.iter().sum();
        let mean_step_seconds = total / step_seconds.len().max(1) as f64;
        let max_step_seconds = step_seconds.iter().fold(0.0_f64, |acc, t| acc.max(*t));
        Ok(MpcTrial {
            status,
            inputs,
            states,
            outputs,
            errors,
            error_norm_2,
            error_norm_inf,
            bound_active_steps,
            saturated_steps,
            counts,
            step_seconds,
            mean_step_seconds,
            max_step_seconds,
        })
    }
}
