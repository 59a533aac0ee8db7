//! Kalman-filter-based ILC (Butcher, Karimi & Longchamp 2008; Norrlöf 2002): the input that
//! zeroes the error, x = u*, is estimated from the noisy trials, and the next input is the
//! estimate. Trial k measures z_k = e_k + G u_k = G x + n_k, n ~ N(0, σ²I); x drifts by
//! w ~ N(0, qI) per trial (q = 0: it does not). The learning gain comes from the propagated
//! covariance P_k: K_k = P_k Gᵀ(G P_k Gᵀ + σ²I)⁻¹, u_{k+1} = u_k + K_k e_k,
//! P_{k+1} = (I − K_k G)P_k + qI.
//!
//! With P_0 and qI isotropic, P_k stays diagonal in the basis of G's right singular vectors
//! (G = U S Vᵀ), so the filter is one scalar Riccati recursion per singular direction:
//! w_i = s_i² p_i (the prior variance of the error along u_i), gain g_i = w_i/(w_i + σ²),
//! Δu = V diag(g_i/s_i) Uᵀ e, w_i ← w_i σ²/(w_i + σ²) + s_i² q. One SVD at design (O(N³), once),
//! then two matrix-vector products per update: O(N²), like ILC-QP's own update.
//!
//! With q = 0 and a prior much wider than σ², g_i → 1/(k + 1) in every direction: the
//! harmonic gain schedule γ_k = 1/(k + 1) ([`crate::schedule`]) is Kalman ILC on the nominal
//! model. The prior P_0 = p0·I on the input: `p0` given, or (the default) the larger of u_0's
//! mean square (a model that may be wrong by as much as the input itself) and the variance
//! that explains the first trial's error, E‖e_0‖² = p0 Σ s_i² + nσ² (for u_0 = 0). Directions
//! where G is small (s_i² p0 ≪ σ²: the sampling zero's) then learn little, so the noise does
//! not random-walk the input there as it does under ILC-QP's full inverse.
//!
//! The filter trusts its model; where the trials disagree with it by more than `gate` standard
//! deviations, the variance is re-estimated from the measurement (see [`KalmanParams::gate`]).
//!
//! σ given, or estimated: the law's first update runs u_0 `repeats − 1` more times and takes
//! the spread of the repeats ([`crate::noise_level::from_repeats`]); the mean of the repeats
//! is its first measurement, with variance σ²/R.
//!
//! ```
//! use ilc_laws::kalman::{KalmanParams, Sigma};
//! use ilc_laws::{Design, LearningLaw, Nominal, SimulatedPlant, TrialView};
//! use ilc_model::{Discretization, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 10, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 10, &[0.0; 4])?;
//! // σ given, a prior much wider than σ²: the first step is ILC-QP's full step.
//! let params = KalmanParams { sigma: Sigma::Given(1e-3), p0: Some(1e12), ..KalmanParams::default() };
//! let mut law = params.design(&nominal)?;
//! let (u, e) = (vec![0.0; 20], vec![1.0; 20]);
//! let mut next = vec![0.0; 20];
//! let view = TrialView { iteration: 0, u: &u, y: &u, e: &e, error_norm: 20f64.sqrt() };
//! law.update(&view, &mut plant, &mut next)?;
//! let mut y = vec![0.0; 20];
//! use ilc_laws::Plant;
//! plant.run(&next, &mut y)?; // the exact model: one step reaches the reference
//! assert!(y.iter().all(|y| (y - 1.0).abs() < 1e-6));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::law::{positive, Checked, Design, LearningLaw, Nominal, TrialView, UpdateInfo};
use crate::noise_level::{self, NoiseEstimate};
use crate::{LawError, Plant};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// σ, the measurement noise per output sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sigma {
    /// Known.
    Given(f64),
    /// Estimated from `repeats` trials of u_0 (≥ 2).
    Repeats(usize),
}

/// Kalman-filter ILC's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanParams {
    /// σ, given or estimated.
    pub sigma: Sigma,
    /// Prior variance per input sample of u* − u_0; None: from the first trial's error.
    pub p0: Option<f64>,
    /// Drift variance per input sample and trial of u* (q ≥ 0).
    pub process: f64,
    /// κ of the innovation gate: where a direction's measured error c_i exceeds κ standard
    /// deviations of what the filter predicts, c_i² > κ²(w_i + σ²), the filter's variance
    /// there is reset to the measured one, w_i = c_i² − σ² (covariance matching, Mehra 1972).
    /// The model's error (G_a ≠ G_n) is what the filter did not predict: without the gate
    /// the gain decreases like 1/(k + 1) while the error is still far above the noise.
    /// `f64::INFINITY` switches it off.
    pub gate: f64,
}

impl Default for KalmanParams {
    fn default() -> Self {
        Self {
            sigma: Sigma::Repeats(5),
            p0: None,
            process: 0.0,
            gate: 4.0,
        }
    }
}

impl Checked for KalmanParams {
    fn check(&self) -> Result<(), LawError> {
        match self.sigma {
            Sigma::Given(s) => {
                positive("sigma", s)?;
            }
            Sigma::Repeats(r) if r < 2 => {
                return Err(LawError::InvalidParameter {
                    what: "repeats",
                    expected: "≥ 2 trials of u_0 to estimate σ from (or give sigma)",
                    value: r as f64,
                })
            }
            Sigma::Repeats(_) => {}
        }
        if let Some(p0) = self.p0 {
            positive("p0", p0)?;
        }
        if self.gate.is_nan() || self.gate <= 0.0 {
            return Err(LawError::InvalidParameter {
                what: "gate",
                expected: "κ > 0 standard deviations (inf: no gate)",
                value: self.gate,
            });
        }
        crate::law::non_negative("process", self.process)?;
        Ok(())
    }
}

/// Kalman-filter ILC designed for a nominal model.
#[derive(Clone)]
pub struct KalmanLaw {
    params: KalmanParams,
    /// U of G's thin SVD (N·p × r), V (N·m × r), s (r).
    u: Mat<f64>,
    v: Mat<f64>,
    s: Vec<f64>,
    /// Prior variance of the error along each left singular vector; empty until the first
    /// update sets it.
    w: Vec<f64>,
    /// σ used, once known.
    sigma: Option<f64>,
    estimate: Option<NoiseEstimate>,
    /// Σ_i g_i/r of the last update: the mean gain.
    last_gain: f64,
    /// How often the innovation gate reset a direction's variance, over all updates.
    resets: usize,
    /// The prior variance used (given or from trial 0).
    p0_used: f64,
}

/// What the law carries between updates (`ilc learn` resumes from it).
#[derive(Debug, Serialize, Deserialize)]
struct Memory {
    w: Vec<f64>,
    sigma: f64,
}

impl Design for KalmanParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        self.check()?;
        let g = nominal.dense()?.matrix();
        let svd = g
            .thin_svd()
            .map_err(|e| LawError::Factorization(format!("SVD of G: {e:?}")))?;
        let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
        Ok(Box::new(KalmanLaw {
            params: *self,
            u: svd.U().to_owned(),
            v: svd.V().to_owned(),
            s,
            w: Vec::new(),
            sigma: match self.sigma {
                Sigma::Given(s) => Some(s),
                Sigma::Repeats(_) => None,
            },
            estimate: None,
            last_gain: f64::NAN,
            resets: 0,
            p0_used: f64::NAN,
        }))
    }
}

impl KalmanLaw {
    /// Directions with s_i below this fraction of s_max carry no information (rank).
    const RANK: f64 = 1e-12;

    fn informative(&self, i: usize) -> bool {
        self.s[i] > Self::RANK * self.s.first().copied().unwrap_or(0.0)
    }
}

impl LearningLaw for KalmanLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        trial.check_lengths(next, self.v.nrows(), self.u.nrows())?;
        let mut info = UpdateInfo::default();
        // The measurement: this trial's error, or on the first update without σ the mean
        // of u_0's repeats.
        let mut mean = None;
        let mut variance_scale = 1.0;
        if self.sigma.is_none() {
            let Sigma::Repeats(r) = self.params.sigma else {
                return Err(LawError::Unsupported(
                    "σ neither given nor estimated".into(),
                ));
            };
            let mut errors = vec![trial.e.to_vec()];
            let mut y = vec![0.0; trial.y.len()];
            for _ in 1..r {
                plant.run(trial.u, &mut y)?;
                errors.push(
                    trial
                        .e
                        .iter()
                        .zip(trial.y)
                        .zip(&y)
                        .map(|((e, y0), y)| e - (y - y0))
                        .collect(),
                );
            }
            info.extra_trials = r - 1;
            let views: Vec<&[f64]> = errors.iter().map(Vec::as_slice).collect();
            let est = noise_level::from_repeats(&views).ok_or_else(|| {
                LawError::Unsupported("σ: the repeats of u_0 gave no finite spread".into())
            })?;
            if est.sigma <= 0.0 {
                return Err(LawError::Unsupported(
                    "σ: the repeats of u_0 are identical (a noise-free plant): give sigma".into(),
                ));
            }
            mean = Some(
                (0..trial.e.len())
                    .map(|i| errors.iter().map(|x| x[i]).sum::<f64>() / r as f64)
                    .collect::<Vec<f64>>(),
            );
            variance_scale = 1.0 / r as f64;
            self.sigma = Some(est.sigma);
            self.estimate = Some(est);
        }
        let sigma = self.sigma.unwrap_or(f64::NAN);
        let noise = sigma * sigma * variance_scale;
        let e: &[f64] = mean.as_deref().unwrap_or(trial.e);
        let em = MatRef::from_column_major_slice(e, e.len(), 1);
        let c = self.u.transpose() * em;
        if self.w.is_empty() {
            self.w = match self.params.p0 {
                Some(p0) => {
                    self.p0_used = p0;
                    self.s.iter().map(|s| s * s * p0).collect()
                }
                None => {
                    // E‖e_0‖² = Σ s_i² p0 + n σ²/R for u* − u_0 ~ N(0, p0 I); the isotropic
                    // prior this fits is too tight where e_0 is not spread like G's energy
                    // (on the seed it is 100× below u_0's scale), hence the floor at u_0's.
                    let energy: f64 = e.iter().map(|x| x * x).sum();
                    let s2: f64 = self.s.iter().map(|s| s * s).sum();
                    let explained = ((energy - e.len() as f64 * noise) / s2).max(0.0);
                    let scale =
                        trial.u.iter().map(|u| u * u).sum::<f64>() / trial.u.len().max(1) as f64;
                    let p0 = explained.max(scale);
                    self.p0_used = p0;
                    self.s.iter().map(|s| s * s * p0).collect()
                }
            };
        }
        let mut step = Mat::<f64>::zeros(self.s.len(), 1);
        let mut gains = 0.0;
        for i in 0..self.s.len() {
            if !self.informative(i) {
                continue;
            }
            let mut w = self.w[i];
            let ci = c[(i, 0)];
            if ci * ci > self.params.gate * self.params.gate * (w + noise) {
                w = ci * ci - noise;
                self.resets += 1;
            }
            let g = w / (w + noise);
            step[(i, 0)] = g * c[(i, 0)] / self.s[i];
            gains += g;
            self.w[i] = w * noise / (w + noise) + self.s[i] * self.s[i] * self.params.process;
        }
        self.last_gain = gains / self.s.len().max(1) as f64;
        let du = &self.v * &step;
        crate::law::apply_step(next, trial.u, du.col_as_slice(0), false);
        Ok(info)
    }

    fn memory(&self) -> serde_json::Value {
        match self.sigma {
            Some(sigma) if !self.w.is_empty() => serde_json::to_value(Memory {
                w: self.w.clone(),
                sigma,
            })
            .unwrap_or_default(),
            _ => serde_json::Value::Null,
        }
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        if memory.is_null() {
            return Ok(());
        }
        let m: Memory = serde_json::from_value(memory.clone())
            .map_err(|e| LawError::Unsupported(format!("Kalman ILC memory: {e}")))?;
        if m.w.len() != self.s.len() {
            return Err(LawError::Unsupported(format!(
                "Kalman ILC memory has {} directions, the model {}",
                m.w.len(),
                self.s.len()
            )));
        }
        self.w = m.w;
        self.sigma = Some(m.sigma);
        Ok(())
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        if let Some(sigma) = self.sigma {
            map.insert("sigma".into(), sigma.into());
        }
        if let Some(est) = self.estimate {
            map.insert(
                "noise_estimate".into(),
                serde_json::to_value(est).unwrap_or_default(),
            );
        }
        if self.last_gain.is_finite() {
            map.insert("last_mean_gain".into(), self.last_gain.into());
        }
        map.insert("gate_resets".into(), self.resets.into());
        if self.p0_used.is_finite() {
            map.insert("p0".into(), self.p0_used.into());
        }
        map
    }

    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        Some(Box::new(self.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::{GainSchedule, Scheduled};
    use crate::InverseParams;
    use ilc_model::{Discretization, StateSpace};

    /// q = 0 and a wide prior: Kalman ILC is ILC-QP with γ_k = 1/(k + 1), a second
    /// algorithm (the scheduled LU inverse) for the same inputs.
    #[test]
    fn a_wide_prior_is_the_harmonic_schedule() {
        let zoh = |m: f64| {
            StateSpace::double_integrator_2d(m)
                .and_then(|s| s.discretize(0.05, Discretization::ZeroOrderHold))
                .expect("model")
        };
        let nominal = Nominal::new(zoh(1.0), 30, vec![0.0; 4]).expect("nominal");
        let mut actual = crate::SimulatedPlant::new(&zoh(0.8), 30, &[0.0; 4]).expect("plant");
        let kalman = KalmanParams {
            sigma: Sigma::Given(1e-3),
            p0: Some(1e12),
            process: 0.0,
            gate: f64::INFINITY,
        };
        let mut a = kalman.design(&nominal).expect("design");
        let harmonic = GainSchedule::Harmonic { a: 1.0, b: 1.0 };
        let inverse = InverseParams::default().design(&nominal).expect("design");
        let mut b = Scheduled::new(inverse, harmonic).expect("schedule");
        let r: Vec<f64> = (0..60).map(|i| (i as f64 * 0.1).sin()).collect();
        let (mut ua, mut ub) = (vec![0.0; 60], vec![0.0; 60]);
        let mut y = vec![0.0; 60];
        for k in 0..8 {
            for (u, law) in [(&mut ua, &mut a as &mut dyn LearningLaw), (&mut ub, &mut b)] {
                crate::Plant::run(&mut actual, u, &mut y).expect("trial");
                let e: Vec<f64> = r.iter().zip(&y).map(|(r, y)| r - y).collect();
                let view = TrialView {
                    iteration: k,
                    u,
                    y: &y,
                    e: &e,
                    error_norm: e.iter().map(|x| x * x).sum::<f64>().sqrt(),
                };
                let mut next = vec![0.0; 60];
                law.update(&view, &mut actual, &mut next).expect("update");
                *u = next;
            }
            let diff = ua
                .iter()
                .zip(&ub)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let size = ub.iter().map(|b| b.abs()).fold(0.0, f64::max);
            assert!(diff < 1e-7 * size, "iteration {k}: {diff} of {size}");
        }
    }
}
