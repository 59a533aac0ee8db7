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
use crate::inverse::Recursion;
use crate::law::{positive, require_square};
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
    /// The model inverse L = γ·G_nominal⁻¹ (non-causal: it looks r samples ahead), applied
    /// exactly in the lifted window by the plant-inversion recursion in O(N·n²), with no
    /// dense G. Needs a square, strictly proper nominal model; a non-minimum-phase one makes
    /// the inverse grow over the trial (see [`crate::inverse::inversion_poles`]).
    Inverse {
        /// Gain γ (1: one step to the nominal model's zero error).
        gamma: f64,
    },
}

impl LearningFunction {
    /// γ of `d2` and `inverse` when not given: 1 inverts the nominal model (at low frequency,
    /// for `d2`'s double integrator).
    pub const DEFAULT_GAMMA: f64 = 1.0;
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
    /// Zero-phase first-order lag: F = ZOH{1/(τ s + 1)} = (1 − p)/(z − p), p = e^(−dt/τ),
    /// run as IterativeLearningControl2.jl runs it — on the time-reversed signal first, then
    /// causally on the result, zero initial conditions both times, no padding. The order and
    /// the lack of padding change the result on a finite trial (scipy's `filtfilt`, with its
    /// padding and steady-state start, makes the servo's input-side case diverge).
    FirstOrder {
        /// Time constant τ in seconds (> 0).
        time_constant: f64,
    },
}

impl QFilter {
    /// The Butterworth filter's order when not given.
    pub const DEFAULT_ORDER: usize = 2;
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
            learning: LearningFunction::D2 {
                gamma: LearningFunction::DEFAULT_GAMMA,
            },
            q_filter: QFilter::Identity,
        }
    }
}

/// The frequency-domain monotone-convergence check sup_θ σ_max(Q(e^{iθ})(I − e^{iθr} L(e^{iθ}) P(e^{iθ}))).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrequencyCheck {
    /// The largest value on the grid: an *estimate* of the symbol's H∞ norm from below (a
    /// lightly damped peak between two grid points is missed), not a certificate; the proved
    /// bound on the lifted operator at the trial's N is `ilc check`'s interval.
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
    /// The zero-phase pass order: the anticausal pass first (true) or the causal one.
    backward_first: bool,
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
        Ok(Self {
            sos,
            backward_first: false,
        })
    }

    fn first_order(time_constant: f64, dt: f64) -> Result<Self, LawError> {
        let tau = positive("q_filter time_constant", time_constant)?;
        let p = (-dt / tau).exp();
        Ok(Self {
            sos: vec![[0.0, 1.0 - p, 0.0, -p, 0.0]],
            backward_first: true,
        })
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

    /// Zero-phase: the two passes in the filter's order (|F(e^{iθ})|² in frequency).
    fn run_zero_phase(&self, x: &mut [f64]) {
        if self.backward_first {
            x.reverse();
            self.run(x);
            x.reverse();
            self.run(x);
        } else {
            self.run(x);
            x.reverse();
            self.run(x);
            x.reverse();
        }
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

/// What L(q) is once designed: FIR taps on the aligned error, or the model inverse.
enum Learner {
    Taps {
        taps: Vec<f64>,
        start: i64,
    },
    Inverse {
        gamma: f64,
        recursion: Box<Recursion>,
    },
}

impl FilterParams {
    /// The learning function's taps (its parameters are [`Checked`] before).
    fn taps(&self, dt: f64) -> Result<(Vec<f64>, i64), LawError> {
        Ok(match &self.learning {
            LearningFunction::P { kp } => (vec![*kp], 0),
            LearningFunction::Pd { kp, kd } => (vec![kp - kd, *kd], 0),
            LearningFunction::D2 { gamma } => {
                let g = gamma / (dt * dt);
                (vec![g, -2.0 * g, g], -2)
            }
            LearningFunction::Taps { taps, start } => (taps.clone(), *start),
            LearningFunction::Inverse { .. } => {
                return Err(LawError::Unsupported(
                    "learning = inverse has no taps: it needs the nominal model".into(),
                ))
            }
        })
    }

    fn learner(&self, dt: f64, nominal: &Nominal) -> Result<Learner, LawError> {
        Ok(match &self.learning {
            LearningFunction::Inverse { gamma } => Learner::Inverse {
                gamma: *gamma,
                recursion: Box::new(Recursion::new(nominal)?),
            },
            _ => {
                let (taps, start) = self.taps(dt)?;
                Learner::Taps { taps, start }
            }
        })
    }

    fn sections(&self, dt: f64) -> Result<Option<Sections>, LawError> {
        match self.q_filter {
            QFilter::Identity => Ok(None),
            QFilter::Butterworth { order, cutoff_hz } => {
                Sections::butterworth(order, cutoff_hz, dt).map(Some)
            }
            QFilter::FirstOrder { time_constant } => {
                Sections::first_order(time_constant, dt).map(Some)
            }
        }
    }

    /// sup over `grid` points θ ∈ [0, π] of σ_max(Q(e^{iθ}) (I − e^{iθr} L(e^{iθ}) P(e^{iθ})))
    /// for the discrete `plant` (nominal to tune, actual to certify), with the zero-phase
    /// Q entering as |F(e^{iθ})|². Needs as many inputs as outputs. For
    /// [`LearningFunction::Inverse`] the plant is also the model inverted (so the value is
    /// |Q|²·|1 − γ|); use [`FilterParams::frequency_criterion_on`] to certify a model on
    /// another plant.
    ///
    /// # Errors
    /// [`LawError`] for invalid parameters, a continuous plant, or m ≠ p.
    pub fn frequency_criterion(
        &self,
        plant: &StateSpace,
        grid: usize,
    ) -> Result<FrequencyCheck, LawError> {
        self.frequency_criterion_on(plant, plant, grid)
    }

    /// As [`FilterParams::frequency_criterion`] for the law designed on `nominal` running on
    /// `plant`: with L = γ G_nominal⁻¹ the factor is Q(I − γ P_nominal⁻¹ P) (for a feedback
    /// loop, its discretized closed loop seen from the learned signal). The tap laws ignore
    /// `nominal` but for its relative degree, which must equal the plant's.
    ///
    /// ```
    /// use ilc_laws::{FilterParams, LearningFunction, QFilter};
    /// use ilc_model::{Discretization, StateSpace};
    /// let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
    /// let law = FilterParams {
    ///     learning: LearningFunction::Inverse { gamma: 1.0 },
    ///     q_filter: QFilter::Identity,
    /// };
    /// // G_actual = 0.8·G_nominal: I − G_n⁻¹ G_a = 0.2·I at every frequency.
    /// let f = law.frequency_criterion_on(&zoh(1.0)?, &zoh(0.8)?, 501)?;
    /// assert!((f.sup - 0.2).abs() < 1e-9 && (f.at_zero - 0.2).abs() < 1e-9);
    /// # Ok::<(), ilc_laws::LawError>(())
    /// ```
    ///
    /// # Errors
    /// As [`FilterParams::frequency_criterion`]; also models of different sizes or sample
    /// times.
    pub fn frequency_criterion_on(
        &self,
        nominal: &StateSpace,
        plant: &StateSpace,
        grid: usize,
    ) -> Result<FrequencyCheck, LawError> {
        let dt = plant.dt().ok_or(LawError::Unsupported(
            "the frequency criterion needs a discrete plant".into(),
        ))?;
        let (m, p) = (plant.n_inputs(), plant.n_outputs());
        require_square("L(q), which acts per channel,", m, p)?;
        if nominal.dt() != Some(dt) || (nominal.n_inputs(), nominal.n_outputs()) != (m, p) {
            return Err(LawError::Unsupported(
                "the nominal model and the plant differ in sample time or size".into(),
            ));
        }
        let inverse = match &self.learning {
            LearningFunction::Inverse { gamma } => Some(positive("gamma", *gamma)?),
            _ => None,
        };
        let (taps, start) = match inverse {
            Some(_) => (Vec::new(), 0),
            None => self.taps(dt)?,
        };
        let r = plant.relative_degree()? as i64;
        let q = self.sections(dt)?;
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
            let pz = frequency_response(plant, z);
            let qz = q.as_ref().map_or(c64::new(1.0, 0.0), |s| {
                c64::new(s.response(z).norm_sqr(), 0.0)
            });
            let lp = match inverse {
                Some(gamma) => {
                    let pn = frequency_response(nominal, z);
                    Scale(c64::new(gamma, 0.0)) * pn.partial_piv_lu().solve(&pz)
                }
                None => {
                    let lz: c64 = taps
                        .iter()
                        .enumerate()
                        .map(|(j, t)| z.powi((r + start + j as i64) as i32) * *t)
                        .sum();
                    Scale(lz) * &pz
                }
            };
            let mm = Mat::<c64>::from_fn(p, m, |i, j| {
                let ident = if i == j { 1.0 } else { 0.0 };
                qz * (c64::new(ident, 0.0) - lp[(i, j)])
            });
            let s = mm
                .singular_values()
                .map_err(|_| LawError::Factorization("SVD in the frequency criterion".into()))?
                .first()
                .copied()
                .unwrap_or(0.0);
            if !s.is_finite() {
                return Err(LawError::Factorization(format!(
                    "the frequency criterion is not finite at θ = {theta:.4} (a zero of the nominal model on the unit circle?)"
                )));
            }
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

    /// The lifted checks of the law designed on `nominal`, on a dense plant G over a trial:
    /// (‖Q(I − L G)‖₂, ‖I − G L‖₂). The first bounds the input iteration; with Q = I the
    /// second is the contraction factor of the error, e_{k+1} = (I − G L) e_k. Dense, for
    /// diagnosis at moderate N.
    ///
    /// # Errors
    /// [`LawError`] for invalid parameters, m ≠ p, or a G whose size is not the nominal's.
    pub fn lifted_criterion(
        &self,
        nominal: &Nominal,
        g: &DenseLifted,
    ) -> Result<(f64, f64), LawError> {
        let (p, m) = g.block();
        require_square("L(q), which acts per channel,", m, p)?;
        let nu = g.n_inputs();
        if nu != nominal.n_inputs() || g.n_outputs() != nominal.n_outputs() {
            return Err(LawError::Unsupported(format!(
                "the lifted plant is {}×{}, the nominal model's {}×{}",
                g.n_outputs(),
                nu,
                nominal.n_outputs(),
                nominal.n_inputs()
            )));
        }
        let mut filter = FilterLaw::designed(self, nominal)?;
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

/// P(z) = C (zI − A)⁻¹ B + D of a discrete model, p×m.
fn frequency_response(sys: &StateSpace, z: c64) -> Mat<c64> {
    let (n, m, p) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let (a, b, c, d) = (sys.a(), sys.b(), sys.c(), sys.d());
    let zi_a = Mat::<c64>::from_fn(n, n, |i, j| {
        let diag = if i == j { z } else { c64::new(0.0, 0.0) };
        diag - c64::new(a[(i, j)], 0.0)
    });
    let bc = Mat::<c64>::from_fn(n, m, |i, j| c64::new(b[(i, j)], 0.0));
    let x = zi_a.partial_piv_lu().solve(&bc);
    Mat::<c64>::from_fn(p, m, |i, j| {
        let mut pij = c64::new(d[(i, j)], 0.0);
        for k in 0..n {
            pij += c64::new(c[(i, k)], 0.0) * x[(k, j)];
        }
        pij
    })
}

/// The designed L(q)/Q(q) law: taps (or the inversion recursion), filter sections and
/// scratch buffers, O(N) per update.
pub struct FilterLaw {
    learner: Learner,
    sections: Option<Sections>,
    n_steps: usize,
    channels: usize,
    scratch: Vec<f64>,
}

impl FilterLaw {
    fn designed(params: &FilterParams, nominal: &Nominal) -> Result<Self, LawError> {
        crate::Checked::check(params)?;
        let sys = nominal.model();
        let dt = sys.dt().ok_or(LawError::Unsupported(
            "the filter law needs a discrete model".into(),
        ))?;
        require_square(
            "L(q), which acts per channel,",
            sys.n_inputs(),
            sys.n_outputs(),
        )?;
        Ok(Self {
            learner: params.learner(dt, nominal)?,
            sections: params.sections(dt)?,
            n_steps: nominal.n_steps(),
            channels: sys.n_inputs(),
            scratch: vec![0.0; nominal.n_steps()],
        })
    }

    /// out = L e, per channel (lifted e index t ↔ output sample t + r).
    fn learn(&mut self, e: &[f64], out: &mut [f64]) {
        match &mut self.learner {
            Learner::Taps { taps, start } => {
                learn_taps(taps, *start, self.n_steps, self.channels, e, out);
            }
            Learner::Inverse { gamma, recursion } => {
                recursion.solve(e, out);
                let g = *gamma;
                out.iter_mut().for_each(|v| *v *= g);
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

/// out = L e for FIR taps, per channel.
///
/// In the interior, where every tap falls inside the trial, the taps run over one contiguous
/// window of e without bounds tests; only the few edge samples take the checked loop. Both
/// add the same products in the same order, so the result is bit-identical to
/// [`learn_taps_checked`] over the whole trial.
fn learn_taps(taps: &[f64], start: i64, n_steps: usize, ch: usize, e: &[f64], out: &mut [f64]) {
    let n = n_steps as i64;
    let k = taps.len();
    // t is interior when t + start ≥ 0 and t + start + k − 1 < n.
    let t_lo = (-start).clamp(0, n);
    let t_hi = (n - start - k as i64 + 1).clamp(t_lo, n);
    learn_taps_checked(taps, start, n_steps, ch, e, out, 0..t_lo);
    learn_taps_checked(taps, start, n_steps, ch, e, out, t_hi..n);
    let first = (t_lo + start).max(0) as usize;
    let interior = out[t_lo as usize * ch..t_hi as usize * ch].chunks_exact_mut(ch);
    for (i, o) in interior.enumerate() {
        let base = (first + i) * ch;
        let window = &e[base..base + k * ch];
        for (c, oc) in o.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (tap, ej) in taps.iter().zip(window[c..].iter().step_by(ch)) {
                acc += tap * ej;
            }
            *oc = acc;
        }
    }
}

/// out = L e for the samples t in `range`, testing every tap against the trial's ends.
fn learn_taps_checked(
    taps: &[f64],
    start: i64,
    n_steps: usize,
    ch: usize,
    e: &[f64],
    out: &mut [f64],
    range: std::ops::Range<i64>,
) {
    let n = n_steps as i64;
    for t in range {
        for c in 0..ch {
            let mut acc = 0.0;
            for (j, tap) in taps.iter().enumerate() {
                let s = t + start + j as i64;
                if (0..n).contains(&s) {
                    acc += tap * e[s as usize * ch + c];
                }
            }
            out[t as usize * ch + c] = acc;
        }
    }
}

impl Design for FilterParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        Ok(Box::new(FilterLaw::designed(self, nominal)?))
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

/// The ranges of the learning function's and the Q-filter's keys (the cutoff against the
/// Nyquist frequency, which needs dt, is the design's).
impl crate::Checked for FilterParams {
    fn check(&self) -> Result<(), LawError> {
        match &self.learning {
            LearningFunction::P { kp } => {
                crate::law::finite("kp", *kp)?;
            }
            LearningFunction::Pd { kp, kd } => {
                crate::law::finite("kp", *kp)?;
                crate::law::finite("kd", *kd)?;
            }
            LearningFunction::D2 { gamma } | LearningFunction::Inverse { gamma } => {
                positive("gamma", *gamma)?;
            }
            LearningFunction::Taps { taps, .. } => {
                if taps.is_empty() {
                    return Err(LawError::InvalidParameter {
                        what: "taps",
                        expected: "at least one coefficient",
                        value: 0.0,
                    });
                }
                if let Some(index) = taps.iter().position(|t| !t.is_finite()) {
                    return Err(LawError::InvalidEntry {
                        what: "taps",
                        index,
                        expected: "finite",
                        value: taps[index],
                    });
                }
            }
        }
        match self.q_filter {
            QFilter::Identity => {}
            QFilter::Butterworth { order, cutoff_hz } => {
                if !(1..=8).contains(&order) {
                    return Err(LawError::InvalidParameter {
                        what: "order",
                        expected: "in 1..=8",
                        value: order as f64,
                    });
                }
                positive("cutoff_hz", cutoff_hz)?;
            }
            QFilter::FirstOrder { time_constant } => {
                positive("time_constant", time_constant)?;
            }
        }
        Ok(())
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
                    let len = n_steps * channels;
                    let e: Vec<f64> = (0..len).map(|i| ((i * 7 + 3) as f64).sin()).collect();
                    let (mut fast, mut slow) = (vec![f64::NAN; len], vec![f64::NAN; len]);
                    learn_taps(taps, *start, n_steps, channels, &e, &mut fast);
                    let all = 0..n_steps as i64;
                    learn_taps_checked(taps, *start, n_steps, channels, &e, &mut slow, all);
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

    /// The zero-phase first-order Q against its lifted matrix: with F the lower-triangular
    /// Toeplitz matrix of (1 − p)/(z − p) (impulse response 0, (1 − p), (1 − p)p, …) and J the
    /// reversal, backward-then-forward is F·J·F·J.
    #[test]
    fn first_order_zero_phase_is_f_j_f_j() {
        let (dt, tau, n) = (0.02, 0.05, 40);
        let s = Sections::first_order(tau, dt).unwrap();
        let p = (-dt / tau).exp();
        let h = |k: usize| {
            if k == 0 {
                0.0
            } else {
                (1.0 - p) * p.powi(k as i32 - 1)
            }
        };
        let f = Mat::<f64>::from_fn(n, n, |i, j| if i >= j { h(i - j) } else { 0.0 });
        let j = Mat::<f64>::from_fn(n, n, |i, k| if i + k == n - 1 { 1.0 } else { 0.0 });
        let q = &f * &j * &f * &j;
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() + 0.5).collect();
        let mut y = x.clone();
        s.run_zero_phase(&mut y);
        for i in 0..n {
            let want: f64 = (0..n).map(|k| q[(i, k)] * x[k]).sum();
            assert!(
                (y[i] - want).abs() < 1e-14,
                "y[{i}] = {}, F J F J x = {want}",
                y[i]
            );
        }
        // |F(e^{iθ})|² is 1 at θ = 0: the zero-phase filter keeps constants (in the interior).
        assert!((s.response(c64::new(1.0, 0.0)).norm_sqr() - 1.0).abs() < 1e-14);
    }

    /// L = γ G⁻¹ by the recursion: G (L e) = γ e with the dense G, an independent product.
    #[test]
    fn inverse_learning_inverts_the_dense_g() {
        use ilc_model::{Discretization, StateSpace};
        let sys = StateSpace::double_integrator_2d(1.0)
            .unwrap()
            .discretize(0.05, Discretization::ZeroOrderHold)
            .unwrap();
        let n = 30;
        let nominal = Nominal::new(sys, n, vec![0.0; 4]).unwrap();
        let params = FilterParams {
            learning: LearningFunction::Inverse { gamma: 0.5 },
            q_filter: QFilter::Identity,
        };
        let mut law = FilterLaw::designed(&params, &nominal).unwrap();
        let e: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.21).cos()).collect();
        let mut le = vec![0.0; 2 * n];
        law.learn(&e, &mut le);
        let g = nominal.dense().unwrap().matrix();
        for i in 0..2 * n {
            let gle: f64 = (0..2 * n).map(|k| g[(i, k)] * le[k]).sum();
            assert!(
                (gle - 0.5 * e[i]).abs() < 1e-9,
                "row {i}: {gle} vs {}",
                0.5 * e[i]
            );
        }
    }
}
