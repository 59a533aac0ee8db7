//! ILC with a learning function L(q) and a Q-filter Q(q) (Bristow, Tharayil & Alleyne 2006):
//! u_{k+1}(t) = Q(q)[u_k(t) + L(q) e_k(t)], per output channel, with no lifted matrix.
//!
//! Alignment: input u_t first shows in output sample t + r (r the relative degree), so the
//! taps of L are placed relative to e(t + r): Δu_t = Σ_j `taps[j]` · e(t + r + start + j), with
//! e(s) = 0 outside the trial (in particular e(0) = 0). The D² preset
//! γ(q − 2 + q⁻¹)/dt² uses `start = −2`, i.e. Δu_t = γ(e(t+1) − 2e(t) + e(t−1))/dt² for r = 1:
//! centred on t. Centring it on t + 1 (start = −1) makes the seed's iteration blow up.
//!
//! ```
//! use ilc_laws::{FilterParams, LearningFunction, QFilter};
//! use ilc_model::{Discretization, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let law = FilterParams { learning: LearningFunction::D2 { gamma: 1.0 }, q_filter: QFilter::Identity };
//! // On the actual plant (m = 0.8) the low-frequency factor is |1 − m| = 0.2; the sampling
//! // zero at Nyquist makes the supremum exactly 1 (marginal, reached only at θ = π).
//! let f = law.frequency_criterion(&zoh(0.8)?, 2001)?;
//! assert!((f.at_zero - 0.2).abs() < 1e-6 && (f.sup - 1.0).abs() < 1e-6);
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::inverse::positive;
use crate::law::require_square;
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::prelude::*;
use faer::{c64, Mat};
use ilc_model::{DenseLifted, LiftedOperator, StateSpace};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The learning function L(q), a non-causal FIR filter on the aligned error e(t + r).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum LearningFunction {
    /// P-type: Δu_t = k_p e(t + r).
    P {
        /// Proportional gain.
        kp: f64,
    },
    /// PD-type: L = k_p + k_d (q − 1), Δu_t = k_p e(t+r) + k_d (e(t+r+1) − e(t+r)).
    Pd {
        /// Proportional gain.
        kp: f64,
        /// Derivative gain (per sample).
        kd: f64,
    },
    /// D²-type: L = γ(q − 2 + q⁻¹)/dt², centred on t: the discrete inverse of a double
    /// integrator at low frequency.
    D2 {
        /// Gain γ (1 inverts the nominal double integrator at low frequency).
        gamma: f64,
    },
    /// Arbitrary taps: Δu_t = Σ_j `taps[j]` · e(t + r + start + j).
    Taps {
        /// Filter coefficients.
        taps: Vec<f64>,
        /// Offset of the first tap relative to the aligned sample t + r.
        start: i64,
    },
}

/// The robustness filter Q(q), applied to u_k + L e_k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum QFilter {
    /// No filtering.
    #[default]
    Identity,
    /// Zero-phase Butterworth low-pass: the filter run forward, then backward (|F(e^{iθ})|²,
    /// zero initial conditions at both ends).
    Butterworth {
        /// Order of the one-way filter (1..=8).
        order: usize,
        /// −3 dB cutoff of the one-way filter in Hz (below the Nyquist frequency 1/(2 dt)).
        cutoff_hz: f64,
    },
}

/// Parameters of the L(q)/Q(q) law.
///
/// | key | default | range |
/// |---|---|---|
/// | `learning` | D², γ = 1 | see [`LearningFunction`] |
/// | `q_filter` | identity | see [`QFilter`] |
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FilterParams {
    /// The learning function.
    pub learning: LearningFunction,
    /// The Q-filter.
    pub q_filter: QFilter,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            learning: LearningFunction::D2 { gamma: 1.0 },
            q_filter: QFilter::Identity,
        }
    }
}

/// The frequency-domain monotone-convergence check sup_θ σ_max(Q(e^{iθ})(I − e^{iθr} L(e^{iθ}) P(e^{iθ}))).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrequencyCheck {
    /// The supremum over the grid: < 1 certifies monotone convergence for long trials.
    pub sup: f64,
    /// Where it is reached, θ in [0, π].
    pub theta_at_sup: f64,
    /// The value at θ = 0 (the low-frequency factor).
    pub at_zero: f64,
}

/// Second-order (or first-order) sections of a digital Butterworth low-pass.
#[derive(Debug, Clone)]
struct Sections {
    /// (b0, b1, b2, a1, a2) for y = b0 x + b1 x₋₁ + b2 x₋₂ − a1 y₋₁ − a2 y₋₂.
    sos: Vec<[f64; 5]>,
}

impl Sections {
    fn butterworth(order: usize, cutoff_hz: f64, dt: f64) -> Result<Self, LawError> {
        if !(1..=8).contains(&order) {
            return Err(LawError::InvalidParameter {
                what: "q_filter order",
                expected: "an integer in 1..=8",
                value: order as f64,
            });
        }
        let nyquist = 0.5 / dt;
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < nyquist) {
            return Err(LawError::InvalidParameter {
                what: "q_filter cutoff_hz",
                expected: "in (0, 1/(2 dt)) Hz",
                value: cutoff_hz,
            });
        }
        // Bilinear transform with pre-warping of the analog prototype's poles.
        let wc = 2.0 / dt * (PI * cutoff_hz * dt).tan();
        let mut sos = Vec::new();
        for k in 0..order / 2 {
            let angle = PI * (2 * k + order + 1) as f64 / (2 * order) as f64;
            let s = c64::new(wc * angle.cos(), wc * angle.sin());
            let half = c64::new(dt / 2.0, 0.0);
            let one = c64::new(1.0, 0.0);
            let z = (one + s * half) / (one - s * half);
            let (a1, a2) = (-2.0 * z.re, z.norm_sqr());
            let g = (1.0 + a1 + a2) / 4.0;
            sos.push([g, 2.0 * g, g, a1, a2]);
        }
        if order % 2 == 1 {
            let s = -wc;
            let z = (1.0 + s * dt / 2.0) / (1.0 - s * dt / 2.0);
            let g = (1.0 - z) / 2.0;
            sos.push([g, g, 0.0, -z, 0.0]);
        }
        Ok(Self { sos })
    }

    fn run(&self, x: &mut [f64]) {
        for [b0, b1, b2, a1, a2] in &self.sos {
            let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
            for v in x.iter_mut() {
                let y = b0 * *v + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
                x2 = x1;
                x1 = *v;
                y2 = y1;
                y1 = y;
                *v = y;
            }
        }
    }

    /// Zero-phase: forward, then backward.
    fn run_zero_phase(&self, x: &mut [f64]) {
        self.run(x);
        x.reverse();
        self.run(x);
        x.reverse();
    }

    fn response(&self, z: c64) -> c64 {
        let zi = z.inv();
        self.sos
            .iter()
            .map(|[b0, b1, b2, a1, a2]| {
                (c64::new(*b0, 0.0) + zi * *b1 + zi * zi * *b2)
                    / (c64::new(1.0, 0.0) + zi * *a1 + zi * zi * *a2)
            })
            .product()
    }
}

impl FilterParams {
    fn taps(&self, dt: f64) -> Result<(Vec<f64>, i64), LawError> {
        let finite = |what: &'static str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(LawError::InvalidParameter {
                    what,
                    expected: "finite",
                    value: v,
                })
            }
        };
        Ok(match &self.learning {
            LearningFunction::P { kp } => (vec![finite("kp", *kp)?], 0),
            LearningFunction::Pd { kp, kd } => {
                let (kp, kd) = (finite("kp", *kp)?, finite("kd", *kd)?);
                (vec![kp - kd, kd], 0)
            }
            LearningFunction::D2 { gamma } => {
                let g = positive("gamma", *gamma)? / (dt * dt);
                (vec![g, -2.0 * g, g], -2)
            }
            LearningFunction::Taps { taps, start } => {
                if taps.is_empty() {
                    return Err(LawError::InvalidParameter {
                        what: "taps",
                        expected: "at least one coefficient",
                        value: 0.0,
                    });
                }
                for t in taps {
                    finite("taps", *t)?;
                }
                (taps.clone(), *start)
            }
        })
    }

    fn sections(&self, dt: f64) -> Result<Option<Sections>, LawError> {
        match self.q_filter {
            QFilter::Identity => Ok(None),
            QFilter::Butterworth { order, cutoff_hz } => {
                Sections::butterworth(order, cutoff_hz, dt).map(Some)
            }
        }
    }

    /// sup over `grid` points θ ∈ [0, π] of σ_max(Q(e^{iθ}) (I − e^{iθr} L(e^{iθ}) P(e^{iθ})))
    /// for the discrete `plant` (nominal to tune, actual to certify), with the zero-phase
    /// Q entering as |F(e^{iθ})|². Needs as many inputs as outputs.
    ///
    /// # Errors
    /// [`LawError`] for invalid parameters, a continuous plant, or m ≠ p.
    pub fn frequency_criterion(
        &self,
        plant: &StateSpace,
        grid: usize,
    ) -> Result<FrequencyCheck, LawError> {
        let dt = plant.dt().ok_or(LawError::Unsupported(
            "the frequency criterion needs a discrete plant".into(),
        ))?;
        let (n, m, p) = (plant.n_states(), plant.n_inputs(), plant.n_outputs());
        require_square("L(q), which acts per channel,", m, p)?;
        let r = plant.relative_degree()? as i64;
        let (taps, start) = self.taps(dt)?;
        let q = self.sections(dt)?;
        let a = plant.a();
        let (b, c, d) = (plant.b(), plant.c(), plant.d());
        let bc = Mat::<c64>::from_fn(n, m, |i, j| c64::new(b[(i, j)], 0.0));
        let mut best = FrequencyCheck {
            sup: 0.0,
            theta_at_sup: 0.0,
            at_zero: f64::NAN,
        };
        let grid = grid.max(2);
        for g in 0..grid {
            // θ = 0 itself is a pole of integrating plants (P(1) = ∞ while L·P stays finite):
            // take the limit from a small positive frequency instead.
            let theta = (PI * g as f64 / (grid - 1) as f64).max(1e-5);
            let z = c64::new(theta.cos(), theta.sin());
            let zi_a = Mat::<c64>::from_fn(n, n, |i, j| {
                let diag = if i == j { z } else { c64::new(0.0, 0.0) };
                diag - c64::new(a[(i, j)], 0.0)
            });
            let x = zi_a.partial_piv_lu().solve(&bc);
            let lz: c64 = taps
                .iter()
                .enumerate()
                .map(|(j, t)| z.powi((r + start + j as i64) as i32) * *t)
                .sum();
            let qz = q.as_ref().map_or(c64::new(1.0, 0.0), |s| {
                c64::new(s.response(z).norm_sqr(), 0.0)
            });
            let mm = Mat::<c64>::from_fn(p, m, |i, j| {
                let mut pij = c64::new(d[(i, j)], 0.0);
                for k in 0..n {
                    pij += c64::new(c[(i, k)], 0.0) * x[(k, j)];
                }
                let ident = if i == j { 1.0 } else { 0.0 };
                qz * (c64::new(ident, 0.0) - lz * pij)
            });
            let s = mm
                .singular_values()
                .map_err(|_| LawError::Factorization("SVD in the frequency criterion".into()))?
                .first()
                .copied()
                .unwrap_or(0.0);
            if g == 0 {
                best.at_zero = s;
            }
            if s > best.sup {
                best.sup = s;
                best.theta_at_sup = theta;
            }
        }
        Ok(best)
    }

    /// The lifted checks for a dense plant G over a trial: (‖Q(I − L G)‖₂, ‖I − G L‖₂).
    /// The first bounds the input iteration; with Q = I the second is the contraction
    /// factor of the error, e_{k+1} = (I − G L) e_k. Dense, for diagnosis at moderate N.
    ///
    /// # Errors
    /// [`LawError`] for invalid parameters or m ≠ p.
    pub fn lifted_criterion(&self, g: &DenseLifted, dt: f64) -> Result<(f64, f64), LawError> {
        let (p, m) = g.block();
        require_square("L(q), which acts per channel,", m, p)?;
        let nu = g.n_inputs();
        let mut filter = FilterLaw::new(self, g.window().n_steps, m, dt)?;
        // Columns of L and of Q by applying them to unit vectors (the law's own code path).
        let mut l = Mat::<f64>::zeros(nu, nu);
        let mut qm = Mat::<f64>::zeros(nu, nu);
        let mut unit = vec![0.0; nu];
        let mut out = vec![0.0; nu];
        for j in 0..nu {
            unit[j] = 1.0;
            filter.learn(&unit, &mut out);
            for i in 0..nu {
                l[(i, j)] = out[i];
            }
            out.copy_from_slice(&unit);
            filter.q_filter(&mut out);
            for i in 0..nu {
                qm[(i, j)] = out[i];
            }
            unit[j] = 0.0;
        }
        let gm = g.matrix();
        let mut i_lg = Scale(-1.0) * (&l * gm);
        let mut i_gl = Scale(-1.0) * (gm * &l);
        for i in 0..nu {
            i_lg[(i, i)] += 1.0;
            i_gl[(i, i)] += 1.0;
        }
        let top = |mat: Mat<f64>| -> Result<f64, LawError> {
            Ok(mat
                .singular_values()
                .map_err(|_| LawError::Factorization("SVD in the lifted criterion".into()))?
                .first()
                .copied()
                .unwrap_or(0.0))
        };
        Ok((top(&qm * i_lg)?, top(i_gl)?))
    }
}

/// The designed L(q)/Q(q) law: taps, filter sections and scratch buffers, O(N) per update.
pub struct FilterLaw {
    taps: Vec<f64>,
    start: i64,
    sections: Option<Sections>,
    n_steps: usize,
    channels: usize,
    scratch: Vec<f64>,
}

impl FilterLaw {
    fn new(
        params: &FilterParams,
        n_steps: usize,
        channels: usize,
        dt: f64,
    ) -> Result<Self, LawError> {
        let (taps, start) = params.taps(dt)?;
        Ok(Self {
            taps,
            start,
            sections: params.sections(dt)?,
            n_steps,
            channels,
            scratch: vec![0.0; n_steps],
        })
    }

    /// out = L e, per channel (lifted e index t ↔ output sample t + r).
    ///
    /// In the interior, where every tap falls inside the trial, the taps run over one
    /// contiguous window of e without bounds tests; only the few edge samples take the checked
    /// loop. Both add the same products in the same order, so the result is bit-identical to
    /// [`FilterLaw::learn_checked`] over the whole trial.
    fn learn(&self, e: &[f64], out: &mut [f64]) {
        let n = self.n_steps as i64;
        let ch = self.channels;
        let k = self.taps.len();
        // t is interior when t + start ≥ 0 and t + start + k − 1 < n.
        let t_lo = (-self.start).clamp(0, n);
        let t_hi = (n - self.start - k as i64 + 1).clamp(t_lo, n);
        self.learn_checked(e, out, 0..t_lo);
        self.learn_checked(e, out, t_hi..n);
        let first = (t_lo + self.start).max(0) as usize;
        let interior = out[t_lo as usize * ch..t_hi as usize * ch].chunks_exact_mut(ch);
        for (i, o) in interior.enumerate() {
            let base = (first + i) * ch;
            let window = &e[base..base + k * ch];
            for (c, oc) in o.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (tap, ej) in self.taps.iter().zip(window[c..].iter().step_by(ch)) {
                    acc += tap * ej;
                }
                *oc = acc;
            }
        }
    }

    /// out = L e for the samples t in `range`, testing every tap against the trial's ends.
    fn learn_checked(&self, e: &[f64], out: &mut [f64], range: std::ops::Range<i64>) {
        let (n, ch) = (self.n_steps as i64, self.channels);
        for t in range {
            for c in 0..ch {
                let mut acc = 0.0;
                for (j, tap) in self.taps.iter().enumerate() {
                    let s = t + self.start + j as i64;
                    if (0..n).contains(&s) {
                        acc += tap * e[s as usize * ch + c];
                    }
                }
                out[t as usize * ch + c] = acc;
            }
        }
    }

    fn q_filter(&mut self, u: &mut [f64]) {
        let Some(sections) = &self.sections else {
            return;
        };
        let ch = self.channels;
        for c in 0..ch {
            for (t, s) in self.scratch.iter_mut().enumerate() {
                *s = u[t * ch + c];
            }
            sections.run_zero_phase(&mut self.scratch);
            for (t, s) in self.scratch.iter().enumerate() {
                u[t * ch + c] = *s;
            }
        }
    }
}

impl Design for FilterParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        let sys = nominal.model();
        let dt = sys.dt().ok_or(LawError::Unsupported(
            "the pd law needs a discrete model".into(),
        ))?;
        require_square(
            "L(q), which acts per channel,",
            sys.n_inputs(),
            sys.n_outputs(),
        )?;
        Ok(Box::new(FilterLaw::new(
            self,
            nominal.n_steps(),
            sys.n_inputs(),
            dt,
        )?))
    }
}

impl LearningLaw for FilterLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let len = self.n_steps * self.channels;
        trial.check_lengths(next, len, len)?;
        self.learn(trial.e, next);
        for (n, u) in next.iter_mut().zip(trial.u) {
            *n += u;
        }
        self.q_filter(next);
        Ok(UpdateInfo::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The interior fast path of `learn` is bit-identical to the checked loop everywhere,
    /// including trials shorter than the filter and taps entirely outside the trial.
    #[test]
    fn learn_fast_path_is_bit_identical_to_the_checked_loop() {
        let cases: &[(Vec<f64>, i64)] = &[
            (vec![1.0, -2.0, 1.0], -2),
            (vec![0.3], 0),
            (vec![0.7, 0.2], 0),
            (vec![0.1, 0.2, 0.3, 0.4, 0.5], -7),
            (vec![0.1, -0.2, 0.3, 0.4], 3),
            (vec![0.5, 0.25], 40),
            (vec![0.5, 0.25], -40),
        ];
        for (taps, start) in cases {
            for n_steps in [1, 2, 3, 5, 17, 64] {
                for channels in [1, 2, 3] {
                    let params = FilterParams {
                        learning: LearningFunction::Taps {
                            taps: taps.clone(),
                            start: *start,
                        },
                        q_filter: QFilter::Identity,
                    };
                    let law = FilterLaw::new(&params, n_steps, channels, 0.05).unwrap();
                    let len = n_steps * channels;
                    let e: Vec<f64> = (0..len).map(|i| ((i * 7 + 3) as f64).sin()).collect();
                    let (mut fast, mut slow) = (vec![f64::NAN; len], vec![f64::NAN; len]);
                    law.learn(&e, &mut fast);
                    law.learn_checked(&e, &mut slow, 0..n_steps as i64);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(&fast),
                        bits(&slow),
                        "taps {taps:?}, start {start}, N {n_steps}, channels {channels}"
                    );
                }
            }
        }
    }

    #[test]
    fn zero_phase_butterworth_matches_scipy_filtfilt_without_padding() {
        // scipy: b, a = butter(2, 8/10); lfilter forward, then on the reversed sequence.
        let s = Sections::butterworth(2, 8.0, 0.05).unwrap();
        let mut x: Vec<f64> = (0..200).map(|i| (i as f64 * 0.1).sin()).collect();
        s.run_zero_phase(&mut x);
        let want = [
            (0, 0.005750133698067872),
            (1, 0.09485992206794225),
            (100, -0.544021072866194),
            (199, 0.5469259592578315),
        ];
        for (i, w) in want {
            assert!((x[i] - w).abs() < 1e-12, "x[{i}] = {}, scipy {w}", x[i]);
        }
    }
}
