//! Newton-type ILC on a nonlinear plant: u⁺ = u + γ J(u)⁻¹ e, with J the Jacobian of the
//! *nominal* model's lifted map y(u) at the current input — re-linearized every iteration
//! along the nominal model simulated with u_k — and J⁻¹e by the plant-inversion recursion of
//! that linear time-varying system, O(N·n²), no dense J.
//! See [`crate::nonlinear`] for the recursion.
use super::Along;
use crate::law::positive;
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use ilc_model::kernel::dot_onto;
use ilc_model::nonlinear::{linearize, NonlinearModel};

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
        crate::Checked::check(self)?;
        let gain = self.gain;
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

impl crate::Checked for NewtonParams {
    fn check(&self) -> Result<(), LawError> {
        positive("gain", self.gain).map(drop)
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
}
