//! Learning-gain schedules (stochastic ILC, Saab 2001): update k applies γ_k of the law's own
//! step, u_{k+1} = u_k + γ_k (u⁺ − u_k), u⁺ the law's update. With γ_k = a/(k + b) the
//! measurement noise that every update feeds into the input is averaged out instead of
//! random-walking: on the seed (σ_y = 0.01, ILC-QP) the true error after 60 updates is 12.5×
//! below the constant gain's (`../shared/spec/real-machines.md` §4).
//!
//! A harmonic gain from the first update also slows the learning of what the model got wrong
//! (on the seed two thirds of the harmonic run's final error is that transient). The
//! noise-floor schedule keeps γ = 1 until the measured error reaches the noise floor,
//! ‖e_k‖² ≤ factor·n·σ̂² (n samples, σ̂ given or estimated from u_0's trial by
//! [`crate::noise_level::from_roughness`]), and decreases from there: γ_k = a/(k − k₀ + b).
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
use crate::noise_level::{from_roughness, NoiseEstimate};
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use serde::{Deserialize, Serialize};

/// γ_k per update k = 0, 1, ….
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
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
    /// γ_k = 1 until ‖e_k‖² ≤ factor·n·σ² (the first such k is k₀), then a / (k − k₀ + b).
    NoiseFloor {
        /// a > 0 (default 1).
        #[serde(default = "one")]
        a: f64,
        /// b > 0 (default 1).
        #[serde(default = "one")]
        b: f64,
        /// The floor in units of the noise's own energy n·σ² (default 2: the measured
        /// error of a converged constant-gain law is n·σ² plus the noise it learned).
        #[serde(default = "two")]
        factor: f64,
        /// σ per output sample; None: estimated from the roughness of u_0's error.
        #[serde(default)]
        sigma: Option<f64>,
    },
}

fn one() -> f64 {
    1.0
}

fn two() -> f64 {
    2.0
}

impl GainSchedule {
    /// γ_k, for a noise-floor schedule with the floor reached at `floor_at` (None: not yet).
    pub fn gain(&self, k: usize, floor_at: Option<usize>) -> f64 {
        match *self {
            GainSchedule::Constant => 1.0,
            GainSchedule::Harmonic { a, b } => a / (k as f64 + b),
            GainSchedule::NoiseFloor { a, b, .. } => match floor_at {
                Some(k0) => a / (k.saturating_sub(k0) as f64 + b),
                None => 1.0,
            },
        }
    }
    /// Whether it changes nothing (γ_k = 1 for every k).
    pub fn is_constant(&self) -> bool {
        matches!(self, GainSchedule::Constant)
    }
}

impl crate::Checked for GainSchedule {
    fn check(&self) -> Result<(), LawError> {
        match *self {
            GainSchedule::Constant => {}
            GainSchedule::Harmonic { a, b } => {
                crate::law::positive("a", a)?;
                crate::law::positive("b", b)?;
            }
            GainSchedule::NoiseFloor {
                a,
                b,
                factor,
                sigma,
            } => {
                crate::law::positive("a", a)?;
                crate::law::positive("b", b)?;
                crate::law::positive("factor", factor)?;
                if let Some(sigma) = sigma {
                    crate::law::positive("sigma", sigma)?;
                }
            }
        }
        Ok(())
    }
}

/// A law whose steps follow a [`GainSchedule`].
pub struct Scheduled {
    inner: Box<dyn LearningLaw>,
    schedule: GainSchedule,
    /// Output channels per step (the roughness estimate differences each channel alone).
    channels: usize,
    floor: FloorState,
}

/// The noise-floor schedule's state between trials (`ilc learn` resumes it).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
struct FloorState {
    sigma: Option<f64>,
    #[serde(skip)]
    estimate: Option<NoiseEstimate>,
    floor_at: Option<usize>,
}

impl Scheduled {
    /// `inner` with its steps scaled by `schedule`.
    ///
    /// # Errors
    /// A schedule with a ≤ 0 or b ≤ 0.
    pub fn new(inner: Box<dyn LearningLaw>, schedule: GainSchedule) -> Result<Self, LawError> {
        crate::Checked::check(&schedule)?;
        let sigma = match schedule {
            GainSchedule::NoiseFloor { sigma, .. } => sigma,
            _ => None,
        };
        Ok(Self {
            inner,
            schedule,
            channels: 1,
            floor: FloorState {
                sigma,
                ..FloorState::default()
            },
        })
    }

    /// The number of output channels per step (default 1), for the noise-floor schedule's
    /// estimate of σ from a time-major error.
    #[must_use]
    pub fn channels(mut self, channels: usize) -> Self {
        self.channels = channels.max(1);
        self
    }

    /// γ of this update; for the noise-floor schedule, first the floor test on this trial.
    fn gamma(&mut self, trial: &TrialView<'_>) -> f64 {
        if let GainSchedule::NoiseFloor { factor, .. } = self.schedule {
            if self.floor.sigma.is_none() {
                self.floor.estimate = from_roughness(trial.e, self.channels);
                self.floor.sigma = self.floor.estimate.map(|e| e.sigma);
            }
            if let (None, Some(sigma)) = (self.floor.floor_at, self.floor.sigma) {
                let floor = factor * trial.e.len() as f64 * sigma * sigma;
                if trial.error_norm * trial.error_norm <= floor {
                    self.floor.floor_at = Some(trial.iteration);
                }
            }
        }
        self.schedule.gain(trial.iteration, self.floor.floor_at)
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
            let gamma = self.gamma(trial);
            for (n, u) in next.iter_mut().zip(trial.u) {
                *n = u + gamma * (*n - u);
            }
        }
        Ok(info)
    }
    fn memory(&self) -> serde_json::Value {
        match self.schedule {
            GainSchedule::NoiseFloor { .. } => serde_json::json!({
                "law": self.inner.memory(),
                "noise_floor": self.floor,
            }),
            _ => self.inner.memory(),
        }
    }
    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        match self.schedule {
            GainSchedule::NoiseFloor { .. } if !memory.is_null() => {
                self.floor =
                    serde_json::from_value(memory["noise_floor"].clone()).map_err(|e| {
                        LawError::Unsupported(format!("noise-floor schedule memory: {e}"))
                    })?;
                self.inner.restore(&memory["law"])
            }
            _ => self.inner.restore(memory),
        }
    }
    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        Some(Box::new(Self {
            inner: self.inner.clone_law()?,
            schedule: self.schedule,
            channels: self.channels,
            floor: self.floor,
        }))
    }
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = self.inner.report();
        map.insert(
            "gain_schedule".into(),
            serde_json::to_value(self.schedule).unwrap_or_default(),
        );
        if let GainSchedule::NoiseFloor { .. } = self.schedule {
            if let Some(est) = self.floor.estimate {
                map.insert(
                    "noise_estimate".into(),
                    serde_json::to_value(est).unwrap_or_default(),
                );
            }
            map.insert(
                "noise_floor_at".into(),
                self.floor
                    .floor_at
                    .map_or(serde_json::Value::Null, Into::into),
            );
        }
        map
    }
}
