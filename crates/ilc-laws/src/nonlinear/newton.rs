//! Newton-type ILC on a nonlinear plant: u⁺ = u + γ J(u)⁻¹ e, with J the Jacobian of the
//! *nominal* model's lifted map y(u) at the current input — re-linearized every iteration
//! along the nominal model simulated with u_k — and J⁻¹e by the plant-inversion recursion of
//! that linear time-varying system, O(N·n²), no dense J.
//! See [`crate::nonlinear`] for the recursion.
//!
//! Under measurement noise the exact inverse is what throws Newton off: J⁻¹ amplifies the
//! noise through J's small singular values (for the unicycle, ω reaches the position only
//! through v·dt²), the next trial's input is far from the last linearization, and the run
//! diverges within a few trials. `damping` μ > 0 makes the step the Levenberg–Marquardt one,
//! δu = γ (JᵀJ + μI)⁻¹ Jᵀe, by the LQ sweep of [`super::lq_tracking_step`]: directions with
//! s_i² ≪ μ are not inverted. With `backtrack`, a trial whose measured error is above the best
//! one so far is not learned from: the next step is taken again from the best input, with μ
//! four times larger (and halved again, down to `damping`, after each trial that improved).
//! At the noise floor about every other trial is "worse" by chance, so μ grows and the steps
//! shrink: the input settles on the best one instead of random-walking.
use super::Along;
use crate::law::positive;
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use ilc_model::kernel::dot_onto;
use ilc_model::nonlinear::{linearize, NonlinearModel};
use serde::{Deserialize, Serialize};

/// Parameters of Newton ILC.
///
/// | key | default | range |
/// |---|---|---|
/// | `gain` | 1 | γ > 0 (1: the full Newton step) |
/// | `damping` | 0 | μ ≥ 0 (0: the exact inverse J⁻¹; > 0: (JᵀJ + μI)⁻¹Jᵀ) |
/// | `backtrack` | false | retake the step from the best input, with 4μ, after a trial that got worse (needs μ > 0) |
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonParams {
    /// The step γ.
    pub gain: f64,
    /// μ of the Levenberg–Marquardt step; 0 is Newton's exact inverse.
    pub damping: f64,
    /// Return to the best input and raise μ after a trial whose error grew.
    pub backtrack: bool,
}

impl Default for NewtonParams {
    fn default() -> Self {
        Self {
            gain: 1.0,
            damping: 0.0,
            backtrack: false,
        }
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
        crate::Checked::check(self)?;
        Ok(NewtonLaw {
            along: Along::new(model, x0, n_steps)?,
            gain: self.gain,
            floor: self.damping,
            backtrack: self.backtrack,
            state: Backtrack {
                mu: self.damping,
                ..Backtrack::default()
            },
        })
    }
}

/// Newton ILC designed on a nominal nonlinear model.
#[derive(Debug)]
pub struct NewtonLaw<M: NonlinearModel> {
    along: Along<M>,
    gain: f64,
    /// μ as designed: the smallest the adaptation goes.
    floor: f64,
    backtrack: bool,
    state: Backtrack,
}

/// What a damped, backtracking Newton law carries between trials (`ilc learn` resumes it).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Backtrack {
    /// μ now.
    mu: f64,
    /// The best trial so far: its input, measured error and ‖e‖₂.
    best_u: Vec<f64>,
    best_e: Vec<f64>,
    best_norm: Option<f64>,
    /// Trials not learned from.
    rejected: usize,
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
        if self.floor == 0.0 {
            self.step(trial.u, trial.e, next)?;
            for (n, u) in next.iter_mut().zip(trial.u) {
                *n += u;
            }
            return Ok(UpdateInfo::default());
        }
        let worse = self
            .state
            .best_norm
            .is_some_and(|best| trial.error_norm.is_nan() || trial.error_norm > best);
        let retake = self.backtrack && worse;
        if retake {
            self.state.mu *= 4.0;
            self.state.rejected += 1;
        } else if self.backtrack {
            self.state.best_u.clear();
            self.state.best_u.extend_from_slice(trial.u);
            self.state.best_e.clear();
            self.state.best_e.extend_from_slice(trial.e);
            self.state.best_norm = Some(trial.error_norm);
            self.state.mu = (0.5 * self.state.mu).max(self.floor);
        }
        let (u, e) = if retake {
            (&self.state.best_u[..], &self.state.best_e[..])
        } else {
            (trial.u, trial.e)
        };
        let (ltv, _) = linearize(&self.along.model, &self.along.x0, u)?;
        super::lq_tracking_step(&ltv, e, 1.0, self.state.mu, next)?;
        for (n, u) in next.iter_mut().zip(u) {
            *n = u + self.gain * *n;
        }
        Ok(UpdateInfo::default())
    }

    fn memory(&self) -> serde_json::Value {
        if self.backtrack && self.state.best_norm.is_some() {
            serde_json::to_value(&self.state).unwrap_or_default()
        } else {
            serde_json::Value::Null
        }
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        if memory.is_null() {
            return Ok(());
        }
        let state: Backtrack = serde_json::from_value(memory.clone())
            .map_err(|e| LawError::Unsupported(format!("Newton ILC memory: {e}")))?;
        let (_, m, p) = self.along.model.dims();
        let n = self.along.n_steps;
        if state.best_u.len() != n * m || state.best_e.len() != n * p {
            return Err(LawError::Unsupported(format!(
                "Newton ILC memory is for another trial length ({} inputs, the law {})",
                state.best_u.len(),
                n * m
            )));
        }
        self.state = state;
        Ok(())
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        if self.floor > 0.0 {
            map.insert("damping_last".into(), self.state.mu.into());
        }
        if self.backtrack {
            map.insert("rejected_trials".into(), self.state.rejected.into());
        }
        map
    }
}

impl crate::Checked for NewtonParams {
    fn check(&self) -> Result<(), LawError> {
        positive("gain", self.gain)?;
        let mu = crate::law::non_negative("damping", self.damping)?;
        if self.backtrack && mu == 0.0 {
            return Err(LawError::InvalidParameter {
                what: "backtrack",
                expected: "a damping μ > 0 to raise after a worse trial",
                value: mu,
            });
        }
        Ok(())
    }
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
        let law = NewtonParams {
            gain: 0.7,
            ..NewtonParams::default()
        }
        .design(model, &x0, n)
        .unwrap();
        let mut du = vec![0.0; 2 * n];
        law.step(&u, &e, &mut du).unwrap();
        let (ltv, _) = linearize(&model, &x0, &u).unwrap();
        let mut jdu = vec![0.0; 2 * n];
        ltv.apply(&du, &mut jdu).unwrap();
        for (a, b) in jdu.iter().zip(&e) {
            assert!((a - 0.7 * b).abs() < 1e-9, "{a} vs {}", 0.7 * b);
        }
    }

    /// After a trial worse than the best, the next input is the best one plus the damped step
    /// from its error with 4μ: the LQ sweep called directly on the best trial gives it. The
    /// memory carries that state over (`ilc learn`).
    #[test]
    fn a_worse_trial_steps_again_from_the_best_input() {
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let x0 = [0.0, 0.0, 1.0];
        let n = 20;
        let mu = 1e-3;
        let params = NewtonParams {
            damping: mu,
            backtrack: true,
            ..NewtonParams::default()
        };
        let mut law = params.design(model, &x0, n).unwrap();
        let mut plant = crate::SimulatedPlant::new(
            &ilc_model::StateSpace::double_integrator_2d(1.0)
                .and_then(|s| s.discretize(0.05, ilc_model::Discretization::ZeroOrderHold))
                .unwrap(),
            n,
            &[0.0; 4],
        )
        .unwrap();
        let ua: Vec<f64> = (0..2 * n).map(|i| 0.6 + 0.01 * i as f64).collect();
        let ea: Vec<f64> = (0..2 * n).map(|i| 0.1 * (i as f64 * 0.3).sin()).collect();
        let ub = vec![0.7; 2 * n];
        let eb = vec![0.5; 2 * n];
        fn view<'a>(u: &'a [f64], e: &'a [f64], error_norm: f64) -> TrialView<'a> {
            TrialView {
                iteration: 0,
                u,
                y: u,
                e,
                error_norm,
            }
        }
        let (ua, ea, ub, eb) = (&ua[..], &ea[..], &ub[..], &eb[..]);
        let mut next = vec![0.0; 2 * n];
        law.update(&view(ua, ea, 1.0), &mut plant, &mut next)
            .unwrap();
        let memory = law.memory();
        law.update(&view(ub, eb, 2.0), &mut plant, &mut next)
            .unwrap();
        let (ltv, _) = linearize(&model, &x0, ua).unwrap();
        let mut want = vec![0.0; 2 * n];
        crate::nonlinear::lq_tracking_step(&ltv, ea, 1.0, 4.0 * mu, &mut want).unwrap();
        for ((g, w), u) in next.iter().zip(&want).zip(ua) {
            assert!((g - (u + w)).abs() < 1e-12, "{g} vs {}", u + w);
        }
        assert_eq!(law.report()["rejected_trials"], 1);
        // A law restored from the memory after trial A does the same.
        let mut resumed = params.design(model, &x0, n).unwrap();
        resumed.restore(&memory).unwrap();
        let mut again = vec![0.0; 2 * n];
        resumed
            .update(&view(ub, eb, 2.0), &mut plant, &mut again)
            .unwrap();
        assert_eq!(again, next);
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
}
