//! The intersample error of a zero-order-hold input: how far the continuous output y(t) of a
//! continuous-time LTI plant strays from the reference *between* the samples.
//!
//! A sampled ILC result looks at the output only at the sample instants. Under a held input a
//! continuous plant can move a lot in between: an input alternating ±a every sample makes a
//! double integrator with acceleration gain m bulge by m·a·dt²/8 between two samples and come
//! back, while the sampled error stays zero. [`intersample_error`] measures that, exactly (ZOH
//! discretization is exact for a held input), on a grid of substeps per sample interval, and
//! reports it next to its sampled counterpart; [`intersample_trace`] returns the evaluated
//! instants themselves (for a plot).
//!
//! # What is measured
//!
//! Reference sample i (`reference[i·p..(i+1)·p]`) is the output wanted at t = `window.step(i)`·dt.
//! On every interval [s·dt, (s+1)·dt] whose two ends s and s+1 are both steps of the window, the
//! reference is interpolated linearly, r̂(t) = (1 − λ) r_s + λ r_{s+1} at t = (s + λ)·dt, and
//! the deviation e(t) = ‖y(t) − r̂(t)‖₂ (Euclidean over the p outputs) is evaluated at the
//! substep instants λ = j / S, j = 0, …, S (S = [`IntersampleSettings::substeps`]). The
//! sample instants (λ = 0 and 1) are included, so the intersample maximum is never below the
//! sampled one.
//!
//! * The output is y(t) = C x(t) + D u(t) with the held input u(t) = u_k on [k·dt, (k+1)·dt);
//!   at a sample instant that is the new input, as in the sampled y_k = C x_k + D u_k of
//!   [`StateSpace::simulate`]. With D ≠ 0 the output jumps at the samples and the left limit
//!   C x + D u_{k−1} is not evaluated. Inputs after the trial (k ≥ N, reached by a window
//!   with relative degree ≥ 2) are zero, as in the lifting's free response.
//! * The reference between its samples is the *chord*: a curved reference has its own chord
//!   error, part of the measured value. A plant that followed a circle of radius R exactly,
//!   sampled every Δθ, would show R(1 − cos(Δθ/2)) ≈ R·Δθ²/8 at mid-interval; for the seed
//!   circle (R = 1, once round in N = 200 samples, Δθ = 2π/200) that is 1.23·10⁻⁴, i.e.
//!   0.123 mm — the floor below which the measure cannot tell a good intersample behaviour
//!   from a perfect one.
//! * The substep grid gives a lower bound of the supremum over continuous time, exact when
//!   the maximum falls on a grid instant (the midpoint λ = 1/2 for an even S) and converging
//!   as O(1/S²) otherwise (a smooth peak is flat to first order).
//!
//! # How it is computed
//!
//! The samples are stepped with the ZOH model at dt (the same state sequence as
//! `sys.discretize(dt, ZeroOrderHold)?.simulate(..)`), and each interval is walked from its
//! starting sample with the ZOH model at dt/S, so the substep grid adds no drift across the
//! trial. Cost O(N·S·n·(n + m)) and O(n) memory for [`intersample_error`].
//!
//! ```
//! use ilc_model::intersample::{intersample_error, IntersampleSettings};
//! use ilc_model::{OutputWindow, StateSpace};
//! // The seed plant (ṗ = m v, v̇ = u per axis), u_x = ±a alternating from v_x(0) = −a·dt/2:
//! // the sampled position stays 0, the continuous one bulges by m·a·dt²/8 in between.
//! let (m, a, dt, n) = (0.8, 31.9, 0.05, 200);
//! let sys = StateSpace::double_integrator_2d(m)?;
//! let u: Vec<f64> = (0..n).flat_map(|k| [if k % 2 == 0 { a } else { -a }, 0.0]).collect();
//! let window = OutputWindow { n_steps: n, relative_degree: 1 };
//! let reference = vec![0.0; 2 * n];
//! let x0 = [0.0, -a * dt / 2.0, 0.0, 0.0];
//! let e = intersample_error(&sys, dt, &x0, &u, &reference, window, &IntersampleSettings::default())?;
//! assert!(e.sampled_max < 1e-15);
//! assert!((e.max - m * a * dt * dt / 8.0).abs() < 1e-12 * e.max); // 7.975 mm
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::{Discretization, ModelError, OutputWindow, StateSpace};
use serde::{Deserialize, Serialize};

/// Settings of [`intersample_error`] and [`intersample_trace`].
///
/// ```
/// use ilc_model::intersample::IntersampleSettings;
/// assert_eq!(IntersampleSettings::default().substeps, 32);
/// let fine = IntersampleSettings { substeps: 256 };
/// assert_eq!(fine.substeps, 256);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct IntersampleSettings {
    /// Substeps S per sample interval (≥ 1; 1 evaluates the sample instants only). The
    /// deviation is evaluated at the S + 1 instants (s + j/S)·dt, j = 0..=S. An even S hits
    /// the midpoint exactly. Default 32.
    pub substeps: usize,
}

impl Default for IntersampleSettings {
    fn default() -> Self {
        Self { substeps: 32 }
    }
}

/// The largest intersample deviation of a trial, next to its sampled counterpart.
///
/// ```
/// use ilc_model::intersample::{intersample_error, IntersampleSettings};
/// use ilc_model::{OutputWindow, StateSpace, TimeDomain};
/// // A first-order lag ẋ = −x + u from rest, input 1 over two samples, reference 0.
/// let sys = StateSpace::from_rows(&[vec![-1.0]], &[vec![1.0]], &[vec![1.0]], None,
///                                 TimeDomain::Continuous)?;
/// let window = OutputWindow { n_steps: 2, relative_degree: 1 };
/// let e = intersample_error(&sys, 0.1, &[0.0], &[1.0, 1.0], &[0.0, 0.0], window,
///                           &IntersampleSettings::default())?;
/// // The output rises monotonically: the largest deviation is at the last sample, t = 0.2.
/// assert!((e.max - (1.0 - (-0.2_f64).exp())).abs() < 1e-14);
/// assert!((e.time - 0.2).abs() < 1e-15 && (e.sampled_time - 0.2).abs() < 1e-15);
/// assert_eq!(e.substeps, 32);
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntersampleDeviation {
    /// max ‖y(t) − r̂(t)‖₂ over every evaluated instant (substeps and samples). NaN (or ∞) if
    /// the simulation overflowed (an unstable plant over a long trial).
    pub max: f64,
    /// The time t in seconds of `max` (the first instant attaining it).
    pub time: f64,
    /// max ‖y_k − r_k‖₂ over the sample instants of the window only: the sampled error.
    pub sampled_max: f64,
    /// The time of `sampled_max` in seconds (a sample instant, step·dt).
    pub sampled_time: f64,
    /// The substeps S per interval used.
    pub substeps: usize,
}

/// The evaluated instants of a trial: time, output y(t) and interpolated reference r̂(t).
///
/// Instant k = i·S + j is substep j of the interval that starts at reference sample i, so the
/// sample instants are those with k a multiple of S; there are (N − 1)·S + 1 instants.
///
/// ```
/// use ilc_model::intersample::{intersample_trace, IntersampleSettings};
/// use ilc_model::{OutputWindow, StateSpace, TimeDomain};
/// let sys = StateSpace::from_rows(&[vec![-1.0]], &[vec![1.0]], &[vec![1.0]], None,
///                                 TimeDomain::Continuous)?;
/// let window = OutputWindow { n_steps: 3, relative_degree: 1 };
/// let trace = intersample_trace(&sys, 0.1, &[0.0], &[1.0; 3], &[0.0, 1.0, 2.0], window,
///                               &IntersampleSettings { substeps: 4 })?;
/// assert_eq!(trace.len(), 9);
/// assert!(trace.is_sample(4) && !trace.is_sample(5));
/// assert!((trace.time(6) - 0.25).abs() < 1e-15);
/// assert!((trace.reference(6)[0] - 1.5).abs() < 1e-15); // halfway from r = 1 to r = 2
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct IntersampleTrace {
    substeps: usize,
    n_outputs: usize,
    times: Vec<f64>,
    outputs: Vec<f64>,
    reference: Vec<f64>,
}

impl IntersampleTrace {
    /// Number of instants, (N − 1)·S + 1.
    pub fn len(&self) -> usize {
        self.times.len()
    }
    /// Whether there is no instant (never, for a trace that was built).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
    /// Substeps S per interval.
    pub fn substeps(&self) -> usize {
        self.substeps
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    /// Whether instant `k` is a sample instant (k a multiple of S).
    pub fn is_sample(&self, k: usize) -> bool {
        k % self.substeps == 0
    }
    /// The time of instant `k`, seconds. Panics if `k ≥ len()`.
    pub fn time(&self, k: usize) -> f64 {
        self.times[k]
    }
    /// y(t) at instant `k` (p values). Panics if `k ≥ len()`.
    pub fn output(&self, k: usize) -> &[f64] {
        &self.outputs[k * self.n_outputs..(k + 1) * self.n_outputs]
    }
    /// r̂(t) at instant `k` (p values). Panics if `k ≥ len()`.
    pub fn reference(&self, k: usize) -> &[f64] {
        &self.reference[k * self.n_outputs..(k + 1) * self.n_outputs]
    }
    /// ‖y(t) − r̂(t)‖₂ at instant `k`. Panics if `k ≥ len()`.
    pub fn deviation(&self, k: usize) -> f64 {
        distance(self.output(k), self.reference(k))
    }
    /// All times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }
    /// All outputs, time-major (instant-major).
    pub fn outputs(&self) -> &[f64] {
        &self.outputs
    }
    /// All interpolated references, time-major (instant-major).
    pub fn references(&self) -> &[f64] {
        &self.reference
    }
}

/// ‖a − b‖₂.
fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The largest deviation ‖y(t) − r̂(t)‖₂ between the continuous output of `sys` under the held
/// input `u` and the linearly interpolated reference, over the substep instants of every
/// interval between two consecutive reference samples (see the [module documentation](self)
/// for exactly what is measured), with the sampled maximum beside it.
///
/// * `sys`: the continuous-time plant (A, B, C, D), n states, m inputs, p outputs.
/// * `dt`: the sample time in seconds.
/// * `x0`: the state at t = 0 (n values).
/// * `u`: the lifted input, time-major, u[k·m + j] = input j held over [k·dt, (k+1)·dt),
///   N = `window.n_steps` samples.
/// * `reference`, `window`: the lifted reference, time-major, p values per step; sample i is
///   the output wanted at t = `window.step(i)`·dt (the window of the lifted model, e.g.
///   `Reference::lifted()` with `Reference::window()`).
///
/// ```
/// use ilc_model::intersample::{intersample_error, IntersampleSettings};
/// use ilc_model::{OutputWindow, StateSpace};
/// // A constant input from rest: p(t) = m·a·t²/2 and the chord of a parabola lies above it
/// // by m·a·dt²/8 at mid-interval, on every interval.
/// let (m, a, dt) = (0.8_f64, 2.0, 0.1);
/// let sys = StateSpace::double_integrator_2d(m)?;
/// let window = OutputWindow { n_steps: 10, relative_degree: 1 };
/// let u: Vec<f64> = (0..10).flat_map(|_| [a, 0.0]).collect();
/// let r: Vec<f64> = (1..=10).flat_map(|s| [m * a * (s as f64 * dt).powi(2) / 2.0, 0.0]).collect();
/// let e = intersample_error(&sys, dt, &[0.0; 4], &u, &r, window, &IntersampleSettings::default())?;
/// assert!(e.sampled_max < 1e-15);
/// assert!((e.max - m * a * dt * dt / 8.0).abs() < 1e-12);
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
///
/// # Errors
/// [`ModelError::WrongTimeDomain`] for a discrete model; [`ModelError::InvalidParameter`] for a
/// `dt` that is not finite and positive, zero substeps or an empty window;
/// [`ModelError::Dimension`] when `x0`, `u` or `reference` has the wrong length;
/// [`ModelError::NonFinite`] for a non-finite entry of `x0`, `u` or `reference`;
/// [`ModelError::NoConvergence`] if the matrix exponential overflows (‖A‖·dt far too large).
/// An overflow of the simulation itself is no error: the result is then NaN or ∞.
pub fn intersample_error(
    sys: &StateSpace,
    dt: f64,
    x0: &[f64],
    u: &[f64],
    reference: &[f64],
    window: OutputWindow,
    settings: &IntersampleSettings,
) -> Result<IntersampleDeviation, ModelError> {
    let substeps = settings.substeps;
    let mut out = IntersampleDeviation {
        max: f64::NEG_INFINITY,
        time: f64::NAN,
        sampled_max: f64::NEG_INFINITY,
        sampled_time: f64::NAN,
        substeps,
    };
    // Larger wins; the first NaN wins over everything and stays.
    let better = |d: f64, best: f64| d > best || (d.is_nan() && !best.is_nan());
    validate(sys, dt, x0, u, reference, window, substeps)?;
    walk(sys, dt, x0, u, reference, window, substeps, |k, t, y, r| {
        let d = distance(y, r);
        if better(d, out.max) {
            out.max = d;
            out.time = t;
        }
        if k % substeps == 0 && better(d, out.sampled_max) {
            out.sampled_max = d;
            out.sampled_time = t;
        }
    })?;
    Ok(out)
}

/// The instants [`intersample_error`] evaluates, with y(t) and r̂(t) at each: the same
/// arguments, the same computation, kept instead of reduced to the maximum
/// ((N − 1)·S + 1 instants, each with 2p values).
///
/// ```
/// use ilc_model::intersample::{intersample_error, intersample_trace, IntersampleSettings};
/// use ilc_model::{OutputWindow, StateSpace};
/// let sys = StateSpace::double_integrator_2d(1.0)?;
/// let window = OutputWindow { n_steps: 20, relative_degree: 1 };
/// let u: Vec<f64> = (0..40).map(|i| (i as f64).sin()).collect();
/// let r = vec![0.0; 40];
/// let settings = IntersampleSettings { substeps: 8 };
/// let trace = intersample_trace(&sys, 0.05, &[0.0; 4], &u, &r, window, &settings)?;
/// let e = intersample_error(&sys, 0.05, &[0.0; 4], &u, &r, window, &settings)?;
/// let max = (0..trace.len()).map(|k| trace.deviation(k)).fold(0.0, f64::max);
/// assert_eq!(max.to_bits(), e.max.to_bits());
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
///
/// # Errors
/// As [`intersample_error`], plus [`ModelError::InvalidParameter`] for so many substeps that
/// the trace does not fit in memory.
pub fn intersample_trace(
    sys: &StateSpace,
    dt: f64,
    x0: &[f64],
    u: &[f64],
    reference: &[f64],
    window: OutputWindow,
    settings: &IntersampleSettings,
) -> Result<IntersampleTrace, ModelError> {
    let substeps = settings.substeps;
    let p = sys.n_outputs();
    let too_many = ModelError::InvalidParameter {
        what: "substeps",
        expected: "small enough for the trace to fit in memory",
        value: substeps as f64,
    };
    let count = window
        .n_steps
        .saturating_sub(1)
        .checked_mul(substeps)
        .and_then(|c| c.checked_add(1))
        .ok_or_else(|| too_many.clone())?;
    let values = count.checked_mul(p).ok_or_else(|| too_many.clone())?;
    let mut trace = IntersampleTrace {
        substeps,
        n_outputs: p,
        times: Vec::new(),
        outputs: Vec::new(),
        reference: Vec::new(),
    };
    // Validate before reserving, so a wrong argument is reported as such.
    validate(sys, dt, x0, u, reference, window, substeps)?;
    trace
        .times
        .try_reserve_exact(count)
        .and_then(|()| trace.outputs.try_reserve_exact(values))
        .and_then(|()| trace.reference.try_reserve_exact(values))
        .map_err(|_| too_many)?;
    walk(sys, dt, x0, u, reference, window, substeps, |_, t, y, r| {
        trace.times.push(t);
        trace.outputs.extend_from_slice(y);
        trace.reference.extend_from_slice(r);
    })?;
    Ok(trace)
}

/// The argument checks shared by both entry points.
fn validate(
    sys: &StateSpace,
    dt: f64,
    x0: &[f64],
    u: &[f64],
    reference: &[f64],
    window: OutputWindow,
    substeps: usize,
) -> Result<(), ModelError> {
    if sys.dt().is_some() {
        return Err(ModelError::WrongTimeDomain {
            operation: "intersample_error",
            expected: "continuous",
        });
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ModelError::InvalidParameter {
            what: "dt",
            expected: "finite and > 0",
            value: dt,
        });
    }
    if substeps == 0 {
        return Err(ModelError::InvalidParameter {
            what: "substeps",
            expected: "at least 1",
            value: 0.0,
        });
    }
    let n_steps = window.n_steps;
    if n_steps == 0 {
        return Err(ModelError::InvalidParameter {
            what: "number of steps",
            expected: "at least 1",
            value: 0.0,
        });
    }
    if window.relative_degree.checked_add(n_steps).is_none() {
        return Err(ModelError::InvalidParameter {
            what: "output window relative degree",
            expected: "such that the window's last step is addressable",
            value: window.relative_degree as f64,
        });
    }
    let (m, p) = (sys.n_inputs(), sys.n_outputs());
    let lifted = |per_step: usize| {
        n_steps
            .checked_mul(per_step)
            .ok_or(ModelError::InvalidParameter {
                what: "number of steps",
                expected: "small enough for the lifted vectors to be addressable",
                value: n_steps as f64,
            })
    };
    check::len("x0", x0, sys.n_states())?;
    check::len("u", u, lifted(m)?)?;
    check::len("reference", reference, lifted(p)?)?;
    check::finite_slice("x0", x0)?;
    check::finite_slice("u", u)?;
    check::finite_slice("reference", reference)?;
    Ok(())
}

/// Walks the trial and calls `visit(k, t, y(t), r̂(t))` at every instant k = i·S + j, in time
/// order. The arguments must have passed [`validate`].
#[allow(clippy::too_many_arguments)]
fn walk(
    sys: &StateSpace,
    dt: f64,
    x0: &[f64],
    u: &[f64],
    reference: &[f64],
    window: OutputWindow,
    substeps: usize,
    mut visit: impl FnMut(usize, f64, &[f64], &[f64]),
) -> Result<(), ModelError> {
    let (n, m, p) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let sample = sys.discretize(dt, Discretization::ZeroOrderHold)?;
    let sub = sys.discretize(dt / substeps as f64, Discretization::ZeroOrderHold)?;
    let zero_input = vec![0.0; m];
    let input = |k: usize| {
        let start = k.checked_mul(m).filter(|&s| s + m <= u.len());
        start.map_or(zero_input.as_slice(), |s| &u[s..s + m])
    };
    let (mut x, mut x_next) = (x0.to_vec(), vec![0.0; n]);
    let (mut z, mut z_next) = (vec![0.0; n], vec![0.0; n]);
    let (mut y, mut r_hat) = (vec![0.0; p], vec![0.0; p]);
    for k in 0..window.first_step() {
        sample.step_into(&x, input(k), &mut x_next);
        std::mem::swap(&mut x, &mut x_next);
    }
    let n_steps = window.n_steps;
    for i in 0..n_steps {
        let s = window.step(i);
        let uk = input(s);
        let r_now = &reference[i * p..(i + 1) * p];
        sample.output_into(&x, Some(uk), &mut y);
        visit(i * substeps, s as f64 * dt, &y, r_now);
        if i + 1 == n_steps {
            break;
        }
        let r_next = &reference[(i + 1) * p..(i + 2) * p];
        z.copy_from_slice(&x);
        for j in 1..substeps {
            sub.step_into(&z, uk, &mut z_next);
            std::mem::swap(&mut z, &mut z_next);
            let lambda = j as f64 / substeps as f64;
            for ((rh, a), b) in r_hat.iter_mut().zip(r_now).zip(r_next) {
                *rh = (1.0 - lambda) * a + lambda * b;
            }
            sub.output_into(&z, Some(uk), &mut y);
            visit(i * substeps + j, (s as f64 + lambda) * dt, &y, &r_hat);
        }
        sample.step_into(&x, uk, &mut x_next);
        std::mem::swap(&mut x, &mut x_next);
    }
    Ok(())
}
