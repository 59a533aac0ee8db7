//! ILC-MF (seed Algorithm 4): model-free gradient descent on ½‖e‖².
//!
//! The gradient Gᵀe is *measured*: one extra trial with the time-reversed error gives
//! G τe, and τ G τ e = Gᵀe when every Markov block is symmetric (τ reverses the order of
//! the N time blocks). The law uses linearity, y(u_k + τe) − y(u_k) = G τe, so it needs
//! neither the plant's model nor its free response.
//!
//! ```
//! use ilc_laws::{Design, GradientParams, Nominal, Plant, SimulatedPlant, StepRule, TrialView};
//! use ilc_model::{DenseLifted, Discretization, LiftedOperator, StateSpace};
//! let sys = StateSpace::double_integrator_2d(0.8)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 30, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 30, &[0.0; 4])?;
//! let e: Vec<f64> = (0..60).map(|i| (i as f64).sin()).collect();
//! let (u, mut y) = (vec![0.0; 60], vec![0.0; 60]);
//! plant.run(&u, &mut y)?;
//! let view = TrialView { iteration: 0, u: &u, y: &y, e: &e, error_norm: 1.0 };
//! let mut law = GradientParams { step: StepRule::Fixed { alpha: 1.0 } }.design(&nominal)?;
//! let mut next = vec![0.0; 60];
//! let info = law.update(&view, &mut plant, &mut next)?;
//! assert_eq!(info.extra_trials, 1);
//! // The measured gradient equals Gᵀe of the (unknown to the law) plant.
//! let mut gte = vec![0.0; 60];
//! DenseLifted::new(&sys, 30, &[0.0; 4])?.apply_transpose(&e, &mut gte)?;
//! assert!(next.iter().zip(&gte).all(|(a, b)| (a - b).abs() < 1e-9));
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::law::{positive, require_square};
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use ilc_model::kernel::dot;
use serde::{Deserialize, Serialize};

/// How the gradient law picks its step α in u_{k+1} = u_k + α Gᵀe_k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "rule")]
pub enum StepRule {
    /// The seed's Barzilai–Borwein rule: with Δh = g_k − g_{k−1}, Δu = u_k − u_{k−1}
    /// (u_{−1} = 0, g_{−1} = 0), α = fallback if Δhᵀ Δu ≥ 0, else −Δhᵀ Δu / Δhᵀ Δh.
    /// Two trials per iteration; not monotone.
    BarzilaiBorwein {
        /// α used when the BB quotient is not usable.
        fallback: f64,
    },
    /// A fixed α: monotone for 0 < α < 2 / σ_max(G)². Two trials per iteration.
    Fixed {
        /// The step.
        alpha: f64,
    },
    /// Barzilai–Borwein, safeguarded: one more trial measures G g_k, which predicts the next
    /// error exactly for a linear plant; a step that would raise ‖e‖ is replaced by the exact
    /// line-search step α* = eᵀGg / ‖Gg‖². Monotone; three trials per iteration.
    Safeguarded {
        /// α used when the BB quotient is not usable.
        fallback: f64,
    },
}

impl StepRule {
    /// The step of the Barzilai–Borwein rules when the curvature estimate is unusable (its
    /// first iteration among them): `fallback_step`'s default.
    pub const DEFAULT_FALLBACK: f64 = 0.01;
}

/// Parameters of the model-free gradient law.
///
/// | key | default | range |
/// |---|---|---|
/// | `step` | BB, fallback 0.01 | see [`StepRule`] |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GradientParams {
    /// The step rule.
    pub step: StepRule,
}

impl Default for GradientParams {
    fn default() -> Self {
        Self {
            step: StepRule::BarzilaiBorwein {
                fallback: StepRule::DEFAULT_FALLBACK,
            },
        }
    }
}

/// The model-free gradient law (holds the previous gradient and input for BB).
pub struct GradientLaw {
    step: StepRule,
    block: usize,
    g: Vec<f64>,
    g_prev: Vec<f64>,
    u_prev: Vec<f64>,
    probe: Vec<f64>,
    y_probe: Vec<f64>,
}

#[cfg(test)]
fn reverse_blocks(src: &[f64], block: usize, dst: &mut [f64]) {
    for (d, s) in dst
        .chunks_exact_mut(block)
        .zip(src.chunks_exact(block).rev())
    {
        d.copy_from_slice(s);
    }
}

impl GradientParams {
    /// The model-free law for a trial of `n_steps` samples with `n_inputs` inputs and
    /// `n_outputs` outputs per sample, without any model: the plant is only ever run.
    ///
    /// The law measures τ G τ e, which is the gradient Gᵀe only when every Markov block of
    /// the plant is symmetric (e.g. decoupled axes, or collocated actuators and sensors).
    /// [`Design::design`] checks that on the nominal model; here it is the caller's promise.
    ///
    /// ```
    /// use ilc_laws::{GradientParams, LearningLaw, StepRule};
    /// let law = GradientParams { step: StepRule::Fixed { alpha: 0.5 } }.design_model_free(200, 2, 2)?;
    /// // The time-reversal adjoint pairs input and output channels one to one.
    /// assert!(GradientParams::default().design_model_free(200, 2, 3).is_err());
    /// # Ok::<(), ilc_laws::LawError>(())
    /// ```
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] for a non-positive step or `n_steps = 0`,
    /// [`LawError::Unsupported`] when `n_inputs ≠ n_outputs`.
    pub fn design_model_free(
        &self,
        n_steps: usize,
        n_inputs: usize,
        n_outputs: usize,
    ) -> Result<GradientLaw, LawError> {
        crate::Checked::check(self)?;
        require_square("the time-reversal adjoint", n_inputs, n_outputs)?;
        if n_steps == 0 || n_inputs == 0 {
            return Err(LawError::InvalidParameter {
                what: "trial length × channels",
                expected: "at least 1",
                value: 0.0,
            });
        }
        let n = n_steps * n_inputs;
        Ok(GradientLaw {
            step: self.step,
            block: n_outputs,
            g: vec![0.0; n],
            g_prev: vec![0.0; n],
            u_prev: vec![0.0; n],
            probe: vec![0.0; n],
            y_probe: vec![0.0; n_steps * n_outputs],
        })
    }
}

impl Design for GradientParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        let sys = nominal.model();
        let (m, p) = (sys.n_inputs(), sys.n_outputs());
        // Parameters and shape first (as before the symmetry test, which needs m = p).
        let law = self.design_model_free(nominal.n_steps(), m, p)?;
        // Two systems of order ≤ n with the same first 2n Markov parameters are equal, so
        // symmetry of h_0..h_{2n} means the transposed plant is the plant: τGτ = Gᵀ.
        let markov = sys.markov_parameters(2 * sys.n_states() + 1)?;
        for (k, h) in markov.iter().enumerate() {
            let scale = h.norm_max().max(f64::MIN_POSITIVE);
            let asym = (h - h.transpose()).norm_max();
            if asym > 1e-10 * scale {
                return Err(LawError::Unsupported(format!(
                    "the model-free gradient needs symmetric Markov blocks (τGτ = Gᵀ), but \
                     block h_{k} of the nominal model is not symmetric (‖h − hᵀ‖ = {asym:.2e})"
                )));
            }
        }
        Ok(Box::new(law))
    }
}

impl GradientLaw {
    /// Measures G v = y(u + v) − y(u) with one trial, into `y_probe`.
    fn measure(&mut self, plant: &mut dyn Plant, u: &[f64], y: &[f64]) -> Result<(), LawError> {
        for (pi, ui) in self.probe.iter_mut().zip(u) {
            *pi += ui;
        }
        plant.run(&self.probe, &mut self.y_probe)?;
        for (gi, yi) in self.y_probe.iter_mut().zip(y) {
            *gi -= yi;
        }
        Ok(())
    }

    fn bb(&self, u: &[f64], fallback: f64) -> f64 {
        let (mut hu, mut hh) = (0.0, 0.0);
        for ((g, gp), (ui, up)) in self
            .g
            .iter()
            .zip(&self.g_prev)
            .zip(u.iter().zip(&self.u_prev))
        {
            let dh = g - gp;
            hu += dh * (ui - up);
            hh += dh * dh;
        }
        if hu >= 0.0 || hh <= 0.0 {
            fallback
        } else {
            -hu / hh
        }
    }
}

impl LearningLaw for GradientLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        trial.check_lengths(next, self.g.len(), self.y_probe.len())?;
        // g = τ G τ e, measured: probe = u + τe, one trial, g = τ(y(probe) − y). The block
        // reversals are fused into the additions (one pass each instead of two).
        for ((p, s), u) in self
            .probe
            .chunks_exact_mut(self.block)
            .zip(trial.e.chunks_exact(self.block).rev())
            .zip(trial.u.chunks_exact(self.block))
        {
            for ((pi, si), ui) in p.iter_mut().zip(s).zip(u) {
                *pi = si + ui;
            }
        }
        plant.run(&self.probe, &mut self.y_probe)?;
        for ((g, yp), y) in self
            .g
            .chunks_exact_mut(self.block)
            .zip(self.y_probe.chunks_exact(self.block).rev())
            .zip(trial.y.chunks_exact(self.block).rev())
        {
            for ((gi, ypi), yi) in g.iter_mut().zip(yp).zip(y) {
                *gi = ypi - yi;
            }
        }
        let mut extra_trials = 1;
        let alpha = match self.step {
            StepRule::Fixed { alpha } => alpha,
            StepRule::BarzilaiBorwein { fallback } => self.bb(trial.u, fallback),
            StepRule::Safeguarded { fallback } => {
                let alpha = self.bb(trial.u, fallback);
                self.probe.copy_from_slice(&self.g);
                self.measure(plant, trial.u, trial.y)?;
                extra_trials += 1;
                let gg = &self.y_probe;
                let predicted: f64 = trial
                    .e
                    .iter()
                    .zip(gg)
                    .map(|(e, v)| (e - alpha * v).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let norm_gg = dot(gg, gg);
                if predicted <= trial.error_norm || norm_gg <= 0.0 {
                    alpha
                } else {
                    dot(trial.e, gg) / norm_gg
                }
            }
        };
        for (((n, up), u), g) in next
            .iter_mut()
            .zip(self.u_prev.iter_mut())
            .zip(trial.u)
            .zip(&self.g)
        {
            *n = u + alpha * g;
            *up = *u;
        }
        std::mem::swap(&mut self.g_prev, &mut self.g);
        Ok(UpdateInfo {
            extra_trials,
            step: Some(alpha),
            qp_iterations: None,
        })
    }

    /// The Barzilai–Borwein step's memory: the previous gradient and input.
    fn memory(&self) -> serde_json::Value {
        // A fixed step never reads them: its update is a map of the last trial alone.
        if matches!(self.step, StepRule::Fixed { .. }) {
            return serde_json::Value::Null;
        }
        serde_json::json!({ "g_prev": self.g_prev, "u_prev": self.u_prev })
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        if memory.is_null() {
            return Ok(()); // a fresh law's
        }
        let n = self.g_prev.len();
        for (key, into) in [("g_prev", &mut self.g_prev), ("u_prev", &mut self.u_prev)] {
            let v: Vec<f64> = memory
                .get(key)
                .and_then(|v| serde_json::from_value(v.clone()).ok())
                .filter(|v: &Vec<f64>| v.len() == n)
                .ok_or_else(|| {
                    LawError::Unsupported(format!(
                        "the gradient law's stored memory has no `{key}` of {n} numbers"
                    ))
                })?;
            into.copy_from_slice(&v);
        }
        Ok(())
    }
}

impl crate::Checked for GradientParams {
    fn check(&self) -> Result<(), LawError> {
        match self.step {
            StepRule::BarzilaiBorwein { fallback } | StepRule::Safeguarded { fallback } => {
                positive("fallback_step", fallback).map(drop)
            }
            StepRule::Fixed { alpha } => positive("alpha", alpha).map(drop),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SimulatedPlant;
    use ilc_model::{Discretization, StateSpace};

    /// The fused update is bit-identical to the unfused reference: probe = τe, probe += u,
    /// one trial, y_probe −= y, g = τ y_probe, next = u + α g (fixed α, so only g matters).
    #[test]
    fn fused_gradient_is_bit_identical_to_the_reference_sequence() {
        let sys = StateSpace::double_integrator_2d(0.8)
            .unwrap()
            .discretize(0.05, Discretization::ZeroOrderHold)
            .unwrap();
        let n = 37;
        let nominal = Nominal::new(sys.clone(), n, vec![0.0; 4]).unwrap();
        let mut plant = SimulatedPlant::new(&sys, n, &[0.1, 0.0, -0.2, 0.3]).unwrap();
        let u: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.37).sin()).collect();
        let e: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.11).cos()).collect();
        let mut y = vec![0.0; 2 * n];
        plant.run(&u, &mut y).unwrap();
        let alpha = 0.3;
        // Reference.
        let mut probe = vec![0.0; 2 * n];
        reverse_blocks(&e, 2, &mut probe);
        for (p, ui) in probe.iter_mut().zip(&u) {
            *p += ui;
        }
        let mut y_probe = vec![0.0; 2 * n];
        plant.run(&probe, &mut y_probe).unwrap();
        for (a, b) in y_probe.iter_mut().zip(&y) {
            *a -= b;
        }
        let mut g = vec![0.0; 2 * n];
        reverse_blocks(&y_probe, 2, &mut g);
        let want: Vec<u64> = u
            .iter()
            .zip(&g)
            .map(|(ui, gi)| (ui + alpha * gi).to_bits())
            .collect();
        // The law.
        let mut law = GradientParams {
            step: StepRule::Fixed { alpha },
        }
        .design(&nominal)
        .unwrap();
        let view = TrialView {
            iteration: 0,
            u: &u,
            y: &y,
            e: &e,
            error_norm: 1.0,
        };
        let mut next = vec![0.0; 2 * n];
        law.update(&view, &mut plant, &mut next).unwrap();
        let got: Vec<u64> = next.iter().map(|v| v.to_bits()).collect();
        assert_eq!(got, want);
    }
}

/// The model-based gradient law u⁺ = u + α G_nominalᵀ e, with Gᵀe computed matrix-free from
/// the nominal state-space model (a reverse-time adjoint, O(N·n²)), no extra trial.
///
/// | key | default | range |
/// |---|---|---|
/// | `alpha` | — | > 0; monotone on an exact model for α < 2/σ_max(G)² |
///
/// ```
/// use ilc_laws::{Design, NominalGradientParams, Nominal};
/// use ilc_model::{StateSpace, TimeDomain};
/// let sys = StateSpace::from_rows(&[vec![0.5]], &[vec![1.0]], &[vec![1.0]], None,
///                                 TimeDomain::Discrete { dt: 0.1 })?;
/// let law = NominalGradientParams { alpha: 0.5 }.design(&Nominal::new(sys, 10, vec![0.0])?)?;
/// # let _ = law;
/// # Ok::<(), ilc_laws::LawError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NominalGradientParams {
    /// The fixed step α.
    pub alpha: f64,
}

/// [`NominalGradientParams`] designed for a nominal model.
pub struct NominalGradientLaw {
    lifted: ilc_model::StateSpaceLifted,
    alpha: f64,
    g: Vec<f64>,
}

impl Design for NominalGradientParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        crate::Checked::check(self)?;
        let alpha = self.alpha;
        let lifted =
            ilc_model::StateSpaceLifted::new(nominal.model(), nominal.n_steps(), nominal.x0())?;
        let g = vec![0.0; ilc_model::LiftedOperator::n_inputs(&lifted)];
        Ok(Box::new(NominalGradientLaw { lifted, alpha, g }))
    }
}

impl LearningLaw for NominalGradientLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        use ilc_model::LiftedOperator;
        trial.check_lengths(next, self.g.len(), self.lifted.n_outputs())?;
        self.lifted.apply_transpose(trial.e, &mut self.g)?;
        for ((n, u), g) in next.iter_mut().zip(trial.u).zip(&self.g) {
            *n = u + self.alpha * g;
        }
        Ok(UpdateInfo::default())
    }
}

impl crate::Checked for NominalGradientParams {
    fn check(&self) -> Result<(), LawError> {
        positive("alpha", self.alpha).map(drop)
    }
}
