//! Learning-gain schedules (stochastic ILC, Saab 2001): update k applies γ_k of the law's own
//! step, u_{k+1} = u_k + γ_k (u⁺ − u_k), u⁺ the law's update. With γ_k = a/(k + b) the
//! measurement noise that every update feeds into the input is averaged out instead of
//! random-walking: on the seed (σ_y = 0.01, ILC-QP) the true error after 60 updates is 12.5×
//! below the constant gain's (`../shared/spec/real-machines.md` §4).
//!
//! For an additive law (u⁺ = u + Δu) this scales its gain: γ_k Δu. For a law with a Q-filter
//! or a QP it is a relaxation step between u_k and the law's u⁺ (a convex combination for
//! γ_k ≤ 1, so the constrained law's box still holds).
//!
//! ```
//! use ilc_laws::schedule::{GainSchedule, Scheduled};
//! use ilc_laws::{Design, InverseParams, LearningLaw, Nominal, SimulatedPlant, TrialView};
//! use ilc_model::{Discretization, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 10, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 10, &[0.0; 4])?;
//! let harmonic = GainSchedule::Harmonic { a: 1.0, b: 1.0 };
//! let mut law = Scheduled::new(InverseParams::default().design(&nominal)?, harmonic)?;
//! let (u, y, e) = (vec![0.0; 20], vec![0.0; 20], vec![1.0; 20]);
//! let mut next = vec![0.0; 20];
//! let view = |k| TrialView { iteration: k, u: &u, y: &y, e: &e, error_norm: 1.0 };
//! law.update(&view(0), &mut plant, &mut next)?; // γ_0 = 1: the law's own step
//! let full = next.clone();
//! law.update(&view(3), &mut plant, &mut next)?; // γ_3 = 1/4
//! assert!(next.iter().zip(&full).all(|(n, f)| (n - f / 4.0).abs() < 1e-12));
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use serde::{Deserialize, Serialize};

/// γ_k per update k = 0, 1, ….
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GainSchedule {
    /// γ_k = 1: the law as designed.
    #[default]
    Constant,
    /// γ_k = a / (k + b).
    Harmonic {
        /// a > 0.
        a: f64,
        /// b > 0.
        b: f64,
    },
}

impl GainSchedule {
    /// γ_k.
    pub fn gain(&self, k: usize) -> f64 {
        match *self {
            GainSchedule::Constant => 1.0,
            GainSchedule::Harmonic { a, b } => a / (k as f64 + b),
        }
    }
    /// Whether it changes nothing (γ_k = 1 for every k).
    pub fn is_constant(&self) -> bool {
        matches!(self, GainSchedule::Constant)
    }
}

impl crate::Checked for GainSchedule {
    fn check(&self) -> Result<(), LawError> {
        if let GainSchedule::Harmonic { a, b } = *self {
            crate::law::positive("a", a)?;
            crate::law::positive("b", b)?;
        }
        Ok(())
    }
}

/// A law whose steps follow a [`GainSchedule`].
pub struct Scheduled {
    inner: Box<dyn LearningLaw>,
    schedule: GainSchedule,
}

impl Scheduled {
    /// `inner` with its steps scaled by `schedule`.
    ///
    /// # Errors
    /// A schedule with a ≤ 0 or b ≤ 0.
    pub fn new(inner: Box<dyn LearningLaw>, schedule: GainSchedule) -> Result<Self, LawError> {
        crate::Checked::check(&schedule)?;
        Ok(Self { inner, schedule })
    }
}

impl LearningLaw for Scheduled {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let info = self.inner.update(trial, plant, next)?;
        if !self.schedule.is_constant() {
            let gamma = self.schedule.gain(trial.iteration);
            for (n, u) in next.iter_mut().zip(trial.u) {
                *n = u + gamma * (*n - u);
            }
        }
        Ok(info)
    }
    fn memory(&self) -> serde_json::Value {
        self.inner.memory()
    }
    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        self.inner.restore(memory)
    }
    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        Some(Box::new(Self {
            inner: self.inner.clone_law()?,
            schedule: self.schedule,
        }))
    }
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = self.inner.report();
        map.insert(
            "gain_schedule".into(),
            serde_json::to_value(self.schedule).unwrap_or_default(),
        );
        map
    }
}
