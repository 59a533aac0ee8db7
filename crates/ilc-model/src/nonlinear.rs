//! Discrete nonlinear plants x⁺ = f(x, u), y = h(x), their linearization along a trajectory,
//! and the lifted operator of the resulting linear time-varying (LTV) system — what Newton-type
//! and norm-optimal ILC use in place of G on a nonlinear plant (issue 15's first part).
//!
//! [`Unicycle`] is the seed's robot as a differential-drive base: state [p_x, p_y, θ], input
//! [v, ω], output [p_x, p_y], discretized exactly for inputs held over dt, with analytic
//! Jacobians (checked against central differences in the tests).
//!
//! ```
//! use ilc_model::nonlinear::{linearize, NonlinearModel, Unicycle};
//! use ilc_model::LiftedOperator;
//! let robot = Unicycle::new(0.05, 1.0, 1.0)?;
//! let u = vec![0.6; 2 * 20];
//! let (ltv, y) = linearize(&robot, &[0.0, 0.0, std::f64::consts::FRAC_PI_2], &u)?;
//! assert_eq!((ltv.n_inputs(), ltv.n_outputs(), y.len()), (40, 40, 40));
//! // A constant turn rate drives the robot on a circle of radius v/ω = 1 about (−1, 0).
//! let r = ((y[38] + 1.0).powi(2) + y[39].powi(2)).sqrt();
//! assert!((r - 1.0).abs() < 1e-12);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::kernel::dot_onto;
use crate::lift::LiftedOperator;
use crate::{check, ModelError};
use faer::Mat;
use num_dual::{Dual64, DualNum};
use std::fmt;
use std::sync::Arc;

/// A discrete nonlinear plant with its Jacobians. Matrices are written row-major into the
/// given slices (A: n×n, B: n×m, C: p×n).
pub trait NonlinearModel: fmt::Debug + Send + Sync {
    /// (states n, inputs m, outputs p).
    fn dims(&self) -> (usize, usize, usize);
    /// The sample time.
    fn dt(&self) -> f64;
    /// x⁺ = f(x, u).
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]);
    /// y = h(x).
    fn output(&self, x: &[f64], y: &mut [f64]);
    /// A = ∂f/∂x and B = ∂f/∂u at (x, u).
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut [f64], b: &mut [f64]);
    /// C = ∂h/∂x at x.
    fn output_jacobian(&self, x: &[f64], c: &mut [f64]);
}

impl<T: NonlinearModel + ?Sized> NonlinearModel for Arc<T> {
    fn dims(&self) -> (usize, usize, usize) {
        (**self).dims()
    }
    fn dt(&self) -> f64 {
        (**self).dt()
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        (**self).step(x, u, x_next);
    }
    fn output(&self, x: &[f64], y: &mut [f64]) {
        (**self).output(x, y);
    }
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut [f64], b: &mut [f64]) {
        (**self).jacobians(x, u, a, b);
    }
    fn output_jacobian(&self, x: &[f64], c: &mut [f64]) {
        (**self).output_jacobian(x, c);
    }
}

/// A discrete nonlinear plant written once, generic over the number type, so that its
/// Jacobians come by forward-mode automatic differentiation ([`AutoDiff`]) instead of being
/// derived by hand. `D` is `f64` for a simulation and a dual number (num-dual's
/// [`Dual64`]) for a derivative: write `f` with `D`'s arithmetic and functions (`sin_cos`,
/// `exp`, …) and branch on `x.re()` where a formula has a removable singularity.
pub trait DifferentiableModel: fmt::Debug + Send + Sync {
    /// (states n, inputs m, outputs p).
    fn size(&self) -> (usize, usize, usize);
    /// The sample time.
    fn sample_time(&self) -> f64;
    /// x⁺ = f(x, u).
    fn transition<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], x_next: &mut [D]);
    /// y = h(x).
    fn measure<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], y: &mut [D]);
}

/// A [`DifferentiableModel`] as a [`NonlinearModel`]: A, B and C by forward-mode automatic
/// differentiation with num-dual's dual numbers, one pass of f per state and input
/// direction (n + m passes; exact to round-off, unlike finite differences).
///
/// ```
/// use ilc_model::nonlinear::{AutoDiff, NonlinearModel, Unicycle};
/// let robot = Unicycle::new(0.05, 0.8, 0.9)?;
/// let (x, u) = ([0.3, -0.2, 0.7], [0.6, 0.4]);
/// let (mut a, mut b, mut a_ad, mut b_ad) = ([0.0; 9], [0.0; 6], [0.0; 9], [0.0; 6]);
/// robot.jacobians(&x, &u, &mut a, &mut b);
/// AutoDiff(robot).jacobians(&x, &u, &mut a_ad, &mut b_ad);
/// assert!(a.iter().chain(&b).zip(a_ad.iter().chain(&b_ad)).all(|(p, q)| (p - q).abs() < 1e-14));
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoDiff<M>(pub M);

/// The duals of `v` with unit derivative in direction `dir` (None: none).
fn seeded(v: &[f64], dir: Option<usize>) -> Vec<Dual64> {
    v.iter()
        .enumerate()
        .map(|(i, &re)| Dual64::new(re, if dir == Some(i) { 1.0 } else { 0.0 }))
        .collect()
}

impl<M: DifferentiableModel> NonlinearModel for AutoDiff<M> {
    fn dims(&self) -> (usize, usize, usize) {
        self.0.size()
    }
    fn dt(&self) -> f64 {
        self.0.sample_time()
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        self.0.transition(x, u, x_next);
    }
    fn output(&self, x: &[f64], y: &mut [f64]) {
        self.0.measure(x, y);
    }
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut [f64], b: &mut [f64]) {
        let (n, m, _) = self.0.size();
        let mut out = vec![Dual64::new(0.0, 0.0); n];
        // Direction k < n is state k, n + j is input j: one column of [A B] per pass.
        for k in 0..n + m {
            let xd = seeded(x, (k < n).then_some(k));
            let ud = seeded(u, k.checked_sub(n));
            self.0.transition(&xd, &ud, &mut out);
            for (i, o) in out.iter().enumerate() {
                if k < n {
                    a[i * n + k] = o.eps;
                } else {
                    b[i * m + (k - n)] = o.eps;
                }
            }
        }
    }
    fn output_jacobian(&self, x: &[f64], c: &mut [f64]) {
        let (n, _, p) = self.0.size();
        let mut out = vec![Dual64::new(0.0, 0.0); p];
        for k in 0..n {
            self.0.measure(&seeded(x, Some(k)), &mut out);
            for (i, o) in out.iter().enumerate() {
                c[i * n + k] = o.eps;
            }
        }
    }
}

/// The unicycle, exactly discretized for inputs held over dt:
/// θ⁺ = θ + ω dt, p⁺ = p + (v/ω)(sin θ⁺ − sin θ, cos θ − cos θ⁺), and v dt (cos θ, sin θ) in the
/// limit ω → 0 (computed through sin φ/φ and (1 − cos φ)/φ, φ = ω dt, continuous there).
/// `speed_gain` and `turn_gain` scale v and ω (wheel-radius and track-width errors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unicycle {
    dt: f64,
    speed_gain: f64,
    turn_gain: f64,
}

/// Below this |φ| the series of sin φ/φ and (1 − cos φ)/φ are exact to round-off.
const SERIES: f64 = 1e-4;

/// (sin φ/φ, (1 − cos φ)/φ) and their derivatives in φ.
fn kernels(phi: f64) -> (f64, f64, f64, f64) {
    if phi.abs() < SERIES {
        let p2 = phi * phi;
        (
            1.0 - p2 / 6.0,
            phi / 2.0 - phi * p2 / 24.0,
            -phi / 3.0 + phi * p2 / 30.0,
            0.5 - p2 / 8.0,
        )
    } else {
        let (s, c) = phi.sin_cos();
        let p2 = phi * phi;
        (
            s / phi,
            (1.0 - c) / phi,
            (phi * c - s) / p2,
            (phi * s - (1.0 - c)) / p2,
        )
    }
}

/// sin φ/φ and (1 − cos φ)/φ for any number type (the same branch as [`kernels`]).
fn kernels_of<D: DualNum<Primitive = f64> + Copy>(phi: D) -> (D, D) {
    if phi.re().abs() < SERIES {
        let p2 = phi * phi;
        (D::from(1.0) - p2 / 6.0, phi / 2.0 - phi * p2 / 24.0)
    } else {
        let (s, c) = phi.sin_cos();
        (s / phi, (D::from(1.0) - c) / phi)
    }
}

impl DifferentiableModel for Unicycle {
    fn size(&self) -> (usize, usize, usize) {
        (3, 2, 2)
    }
    fn sample_time(&self) -> f64 {
        self.dt
    }
    fn transition<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], x_next: &mut [D]) {
        let (v, w) = (u[0] * self.speed_gain, u[1] * self.turn_gain);
        let phi = w * self.dt;
        let (s1, c1) = kernels_of(phi);
        let (st, ct) = x[2].sin_cos();
        let a = v * self.dt;
        x_next[0] = x[0] + a * (ct * s1 - st * c1);
        x_next[1] = x[1] + a * (ct * c1 + st * s1);
        x_next[2] = x[2] + phi;
    }
    fn measure<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], y: &mut [D]) {
        y[0] = x[0];
        y[1] = x[1];
    }
}

impl Unicycle {
    /// A unicycle sampled at `dt` with the given gains on v and ω.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a `dt` or a gain that is not finite and > 0.
    pub fn new(dt: f64, speed_gain: f64, turn_gain: f64) -> Result<Self, ModelError> {
        for (what, v) in [
            ("dt", dt),
            ("speed_gain", speed_gain),
            ("turn_gain", turn_gain),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::InvalidParameter {
                    what,
                    expected: "finite and > 0",
                    value: v,
                });
            }
        }
        Ok(Self {
            dt,
            speed_gain,
            turn_gain,
        })
    }
}

impl NonlinearModel for Unicycle {
    fn dims(&self) -> (usize, usize, usize) {
        (3, 2, 2)
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        self.transition(x, u, x_next);
    }
    fn output(&self, x: &[f64], y: &mut [f64]) {
        y[0] = x[0];
        y[1] = x[1];
    }
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut [f64], b: &mut [f64]) {
        let (v, w) = (self.speed_gain * u[0], self.turn_gain * u[1]);
        let phi = w * self.dt;
        let (s1, c1, ds1, dc1) = kernels(phi);
        let (st, ct) = x[2].sin_cos();
        let step = v * self.dt;
        let (dx, dy) = (step * (ct * s1 - st * c1), step * (ct * c1 + st * s1));
        a.copy_from_slice(&[1.0, 0.0, -dy, 0.0, 1.0, dx, 0.0, 0.0, 1.0]);
        let dv = self.speed_gain * self.dt;
        let dphi = self.turn_gain * self.dt;
        b.copy_from_slice(&[
            dv * (ct * s1 - st * c1),
            step * (ct * ds1 - st * dc1) * dphi,
            dv * (ct * c1 + st * s1),
            step * (ct * dc1 + st * ds1) * dphi,
            0.0,
            dphi,
        ]);
    }
    fn output_jacobian(&self, _x: &[f64], c: &mut [f64]) {
        c.copy_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    }
}

/// Simulates `model` from `x0` under the lifted input `u` (N·m): the outputs y_1..y_N (N·p)
/// and the states x_0..x_N ((N + 1)·n).
///
/// # Errors
/// [`ModelError::Dimension`] for lengths that do not fit, [`ModelError::NonFinite`] when the
/// trajectory leaves the finite numbers.
pub fn simulate(
    model: &dyn NonlinearModel,
    x0: &[f64],
    u: &[f64],
) -> Result<(Vec<f64>, Vec<f64>), ModelError> {
    let (n, m, p) = model.dims();
    check::len("x0", x0, n)?;
    if m == 0 || u.len() % m != 0 {
        return Err(ModelError::Dimension {
            what: "u",
            rows: u.len(),
            cols: 1,
            expected: format!("a multiple of the {m} inputs"),
        });
    }
    let steps = u.len() / m;
    let mut xs = Vec::with_capacity((steps + 1) * n);
    xs.extend_from_slice(x0);
    let mut ys = vec![0.0; steps * p];
    let mut next = vec![0.0; n];
    for (t, (ut, yt)) in u.chunks_exact(m).zip(ys.chunks_exact_mut(p)).enumerate() {
        model.step(&xs[t * n..(t + 1) * n], ut, &mut next);
        model.output(&next, yt);
        if let Some(i) = next.iter().chain(yt.iter()).position(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                what: "the nonlinear trajectory",
                row: t + 1,
                col: i,
                value: f64::NAN,
            });
        }
        xs.extend_from_slice(&next);
    }
    Ok((ys, xs))
}

/// The linear time-varying system δx_{t+1} = A_t δx_t + B_t δu_t, δy_{t+1} = C_{t+1} δx_{t+1},
/// δx_0 = 0, lifted over N steps: the Jacobian J = ∂y/∂u of a nonlinear plant's lifted map
/// along a trajectory (lifted index t ↔ output sample t + 1). Matrix-free: O(N·n²) per
/// product, with the adjoint by the reverse-time recursion.
#[derive(Clone)]
pub struct LtvLifted {
    dims: (usize, usize, usize),
    /// A_t, B_t (t = 0..N−1) and C_{t+1}, row-major, concatenated.
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    steps: usize,
}

impl fmt::Debug for LtvLifted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LtvLifted")
            .field("dims", &self.dims)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

/// Linearizes `model` along its trajectory from `x0` under `u`: the lifted LTV Jacobian J and
/// the outputs y(u) (lifted, N·p).
///
/// # Errors
/// As [`simulate`].
pub fn linearize(
    model: &dyn NonlinearModel,
    x0: &[f64],
    u: &[f64],
) -> Result<(LtvLifted, Vec<f64>), ModelError> {
    let (n, m, p) = model.dims();
    let (y, xs) = simulate(model, x0, u)?;
    let steps = u.len() / m;
    let (mut a, mut b, mut c) = (
        vec![0.0; steps * n * n],
        vec![0.0; steps * n * m],
        vec![0.0; steps * p * n],
    );
    for t in 0..steps {
        let x = &xs[t * n..(t + 1) * n];
        model.jacobians(
            x,
            &u[t * m..(t + 1) * m],
            &mut a[t * n * n..(t + 1) * n * n],
            &mut b[t * n * m..(t + 1) * n * m],
        );
        model.output_jacobian(
            &xs[(t + 1) * n..(t + 2) * n],
            &mut c[t * p * n..(t + 1) * p * n],
        );
    }
    Ok((
        LtvLifted {
            dims: (n, m, p),
            a,
            b,
            c,
            steps,
        },
        y,
    ))
}

impl LtvLifted {
    /// Trial length N.
    pub fn n_steps(&self) -> usize {
        self.steps
    }
    /// (states, inputs, outputs).
    pub fn dims(&self) -> (usize, usize, usize) {
        self.dims
    }
    /// The dense J (N·p × N·m), for small N and for checking.
    pub fn dense(&self) -> Mat<f64> {
        self.to_dense()
    }
    /// This system followed in time by `later`: N₁ + N₂ steps, the state carrying over from
    /// step N₁ − 1 into `later`'s first step (the Jacobian of a trial made of two segments,
    /// `later` linearized from where this one ends).
    ///
    /// # Errors
    /// [`ModelError::Dimension`] when the two have different (states, inputs, outputs).
    pub fn concat(&self, later: &LtvLifted) -> Result<LtvLifted, ModelError> {
        if self.dims != later.dims {
            return Err(ModelError::Dimension {
                what: "the later LTV segment",
                rows: later.dims.0,
                cols: later.dims.1,
                expected: format!("(states, inputs, outputs) = {:?}", self.dims),
            });
        }
        let join = |a: &[f64], b: &[f64]| [a, b].concat();
        Ok(LtvLifted {
            dims: self.dims,
            a: join(&self.a, &later.a),
            b: join(&self.b, &later.b),
            c: join(&self.c, &later.c),
            steps: self.steps + later.steps,
        })
    }
    /// (A_t, B_t, C_{t+1}) of step t, row-major.
    pub fn step_matrices(&self, t: usize) -> (&[f64], &[f64], &[f64]) {
        let (n, m, p) = self.dims;
        (
            &self.a[t * n * n..(t + 1) * n * n],
            &self.b[t * n * m..(t + 1) * n * m],
            &self.c[t * p * n..(t + 1) * p * n],
        )
    }
}

impl LiftedOperator for LtvLifted {
    fn n_inputs(&self) -> usize {
        self.steps * self.dims.1
    }
    fn n_outputs(&self) -> usize {
        self.steps * self.dims.2
    }
    fn apply(&self, u: &[f64], y: &mut [f64]) -> Result<(), ModelError> {
        check::len("operator input", u, self.n_inputs())?;
        check::len("operator output", y, self.n_outputs())?;
        let (n, m, p) = self.dims;
        let (mut x, mut next) = (vec![0.0; n], vec![0.0; n]);
        for t in 0..self.steps {
            let (a, b, c) = self.step_matrices(t);
            let ut = &u[t * m..(t + 1) * m];
            for (i, xi) in next.iter_mut().enumerate() {
                *xi = dot_onto(0.0, &a[i * n..(i + 1) * n], &x)
                    + dot_onto(0.0, &b[i * m..(i + 1) * m], ut);
            }
            std::mem::swap(&mut x, &mut next);
            for (i, yi) in y[t * p..(t + 1) * p].iter_mut().enumerate() {
                *yi = dot_onto(0.0, &c[i * n..(i + 1) * n], &x);
            }
        }
        Ok(())
    }
    fn apply_transpose(&self, e: &[f64], g: &mut [f64]) -> Result<(), ModelError> {
        check::len("operator input", e, self.n_outputs())?;
        check::len("operator output", g, self.n_inputs())?;
        let (n, m, p) = self.dims;
        // λ_{t+1} = A_{t+1}ᵀ λ_{t+2} + C_{t+1}ᵀ e_t, g_t = B_tᵀ λ_{t+1}, backwards from t = N−1.
        let (mut lam, mut prev) = (vec![0.0; n], vec![0.0; n]);
        for t in (0..self.steps).rev() {
            let (a_next, _, _) = if t + 1 < self.steps {
                self.step_matrices(t + 1)
            } else {
                (&[][..], &[][..], &[][..])
            };
            let (_, b, c) = self.step_matrices(t);
            let et = &e[t * p..(t + 1) * p];
            for (k, pk) in prev.iter_mut().enumerate() {
                let mut acc = 0.0;
                if !a_next.is_empty() {
                    for i in 0..n {
                        acc += a_next[i * n + k] * lam[i];
                    }
                }
                for i in 0..p {
                    acc += c[i * n + k] * et[i];
                }
                *pk = acc;
            }
            std::mem::swap(&mut lam, &mut prev);
            for (j, gj) in g[t * m..(t + 1) * m].iter_mut().enumerate() {
                *gj = (0..n).map(|i| b[i * m + j] * lam[i]).sum();
            }
        }
        Ok(())
    }
}

/// A simulated nonlinear plant over N steps from x_0: a trial is [`simulate`].
#[derive(Debug)]
pub struct NonlinearPlant<M: NonlinearModel> {
    model: M,
    x0: Vec<f64>,
    steps: usize,
    trials: usize,
}

impl<M: NonlinearModel> NonlinearPlant<M> {
    /// `model` over `steps` trials steps from `x0`.
    ///
    /// # Errors
    /// [`ModelError::Dimension`] for an `x0` of the wrong length.
    pub fn new(model: M, steps: usize, x0: &[f64]) -> Result<Self, ModelError> {
        check::len("x0", x0, model.dims().0)?;
        Ok(Self {
            model,
            x0: x0.to_vec(),
            steps,
            trials: 0,
        })
    }
}

impl<M: NonlinearModel> crate::plant::Plant for NonlinearPlant<M> {
    fn n_inputs(&self) -> usize {
        self.steps * self.model.dims().1
    }
    fn n_outputs(&self) -> usize {
        self.steps * self.model.dims().2
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), crate::plant::PlantError> {
        check::len("trial input", u, self.n_inputs())?;
        check::len("trial output", y, self.n_outputs())?;
        let (out, _) = simulate(&self.model, &self.x0, u)?;
        y.copy_from_slice(&out);
        self.trials += 1;
        Ok(())
    }
    fn trials(&self) -> usize {
        self.trials
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn robot() -> Unicycle {
        Unicycle::new(0.05, 0.8, 0.9).unwrap()
    }

    /// The analytic Jacobians against central differences (step 1e-6) at generic points,
    /// including ω = 0 and ω small enough for the series branch.
    #[test]
    fn jacobians_equal_central_differences() {
        let model = robot();
        let points = [
            ([0.3, -0.2, 0.7], [0.6, 0.6]),
            ([0.0, 0.0, FRAC_PI_2], [0.6, 0.0]),
            ([1.0, 2.0, -2.0], [1.3, 1e-6]),
            ([-1.0, 0.5, 3.0], [-0.4, -2.5]),
        ];
        let h = 1e-6;
        for (x, u) in points {
            let (mut a, mut b) = ([0.0; 9], [0.0; 6]);
            model.jacobians(&x, &u, &mut a, &mut b);
            let f = |x: &[f64], u: &[f64]| {
                let mut out = [0.0; 3];
                model.step(x, u, &mut out);
                out
            };
            for k in 0..3 {
                let (mut xp, mut xm) = (x, x);
                xp[k] += h;
                xm[k] -= h;
                let (fp, fm) = (f(&xp, &u), f(&xm, &u));
                for i in 0..3 {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    assert!(
                        (a[i * 3 + k] - fd).abs() < 1e-7,
                        "A[{i},{k}] at {x:?}, {u:?}"
                    );
                }
            }
            for k in 0..2 {
                let (mut up, mut um) = (u, u);
                up[k] += h;
                um[k] -= h;
                let (fp, fm) = (f(&x, &up), f(&x, &um));
                for i in 0..3 {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    assert!(
                        (b[i * 2 + k] - fd).abs() < 1e-7,
                        "B[{i},{k}] at {x:?}, {u:?}"
                    );
                }
            }
        }
    }

    /// Forward-mode AD (num-dual) against the analytic Jacobians (to round-off) and against
    /// central differences of the plain f64 step (to 1e-7), at the same points, both branches
    /// of the ω → 0 series included.
    #[test]
    fn autodiff_equals_analytic_and_central_differences() {
        let model = robot();
        let ad = AutoDiff(model);
        let points = [
            ([0.3, -0.2, 0.7], [0.6, 0.6]),
            ([0.0, 0.0, FRAC_PI_2], [0.6, 0.0]),
            ([1.0, 2.0, -2.0], [1.3, 1e-6]),
            ([-1.0, 0.5, 3.0], [-0.4, -2.5]),
            ([2.0, -1.0, 0.1], [0.0, 0.0]),
        ];
        let h = 1e-6;
        for (x, u) in points {
            let (mut a, mut b, mut c) = ([0.0; 9], [0.0; 6], [0.0; 6]);
            let (mut a_ad, mut b_ad, mut c_ad) = ([0.0; 9], [0.0; 6], [0.0; 6]);
            model.jacobians(&x, &u, &mut a, &mut b);
            model.output_jacobian(&x, &mut c);
            ad.jacobians(&x, &u, &mut a_ad, &mut b_ad);
            ad.output_jacobian(&x, &mut c_ad);
            for (p, q) in a
                .iter()
                .chain(&b)
                .chain(&c)
                .zip(a_ad.iter().chain(&b_ad).chain(&c_ad))
            {
                assert!(
                    (p - q).abs() <= 1e-14 * (1.0 + p.abs()),
                    "{p} vs {q} at {x:?}, {u:?}"
                );
            }
            let f = |x: &[f64], u: &[f64]| {
                let mut out = [0.0; 3];
                model.step(x, u, &mut out);
                out
            };
            for k in 0..5 {
                let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
                if k < 3 {
                    xp[k] += h;
                    xm[k] -= h;
                } else {
                    up[k - 3] += h;
                    um[k - 3] -= h;
                }
                let (fp, fm) = (f(&xp, &up), f(&xm, &um));
                for i in 0..3 {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    let exact = if k < 3 {
                        a_ad[i * 3 + k]
                    } else {
                        b_ad[i * 2 + k - 3]
                    };
                    assert!(
                        (exact - fd).abs() < 1e-7,
                        "∂f{i}/∂z{k}: AD {exact}, FD {fd}"
                    );
                }
            }
        }
    }

    /// The step is continuous across the series threshold and at ω = 0 equals v dt (cos θ,
    /// sin θ).
    #[test]
    fn the_omega_to_zero_limit_is_continuous() {
        let model = Unicycle::new(0.05, 1.0, 1.0).unwrap();
        let x = [0.1, 0.2, 0.9];
        let at = |w: f64| {
            let mut out = [0.0; 3];
            model.step(&x, &[0.7, w], &mut out);
            out
        };
        let zero = at(0.0);
        assert!((zero[0] - (0.1 + 0.7 * 0.05 * 0.9f64.cos())).abs() < 1e-15);
        assert!((zero[1] - (0.2 + 0.7 * 0.05 * 0.9f64.sin())).abs() < 1e-15);
        // At the branch switch |φ| = 1e-4 the series equal the closed forms (whose own
        // cancellation error there is ~1e-12, ~1e-8 for the derivatives).
        for phi in [0.999e-4, -0.999e-4, 0.5e-4] {
            let series = kernels(phi);
            let (sn, cs) = phi.sin_cos();
            let closed = (
                sn / phi,
                (1.0 - cs) / phi,
                (phi * cs - sn) / (phi * phi),
                (phi * sn - (1.0 - cs)) / (phi * phi),
            );
            assert!((series.0 - closed.0).abs() < 1e-12 && (series.1 - closed.1).abs() < 1e-11);
            assert!((series.2 - closed.2).abs() < 1e-7 && (series.3 - closed.3).abs() < 1e-7);
        }
    }

    /// J from the LTV lifting against central differences of the nonlinear lifted map, the
    /// dense J against the matrix-free products, and the adjoint's dot-product test.
    #[test]
    fn ltv_lifting_is_the_jacobian_of_the_lifted_map() {
        let model = robot();
        let x0 = [0.0, 0.0, FRAC_PI_2];
        let n = 15;
        let u: Vec<f64> = (0..2 * n)
            .map(|i| 0.6 + 0.1 * (i as f64 * 0.7).sin())
            .collect();
        let (ltv, _) = linearize(&model, &x0, &u).unwrap();
        let j = ltv.dense();
        let h = 1e-6;
        for col in 0..2 * n {
            let (mut up, mut um) = (u.clone(), u.clone());
            up[col] += h;
            um[col] -= h;
            let (yp, _) = simulate(&model, &x0, &up).unwrap();
            let (ym, _) = simulate(&model, &x0, &um).unwrap();
            for row in 0..2 * n {
                let fd = (yp[row] - ym[row]) / (2.0 * h);
                assert!((j[(row, col)] - fd).abs() < 1e-7, "J[{row},{col}]");
            }
        }
        let v: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 1.3).cos()).collect();
        let w: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.4).sin()).collect();
        let (mut jv, mut jtw) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
        ltv.apply(&v, &mut jv).unwrap();
        ltv.apply_transpose(&w, &mut jtw).unwrap();
        let lhs: f64 = w.iter().zip(&jv).map(|(a, b)| a * b).sum();
        let rhs: f64 = v.iter().zip(&jtw).map(|(a, b)| a * b).sum();
        assert!(
            (lhs - rhs).abs() < 1e-12 * lhs.abs().max(1.0),
            "{lhs} vs {rhs}"
        );
        for row in 0..2 * n {
            let dense: f64 = (0..2 * n).map(|k| j[(row, k)] * v[k]).sum();
            assert!((dense - jv[row]).abs() < 1e-12);
        }
    }
    /// Linearizing a trial whole equals linearizing its two halves (the second from the state
    /// where the first ends) and concatenating them: the cross block of J (later outputs,
    /// earlier inputs) comes from the state carried over.
    #[test]
    fn concatenated_segments_equal_the_whole_linearization() {
        let model = robot();
        let x0 = [0.2, -0.1, 0.4];
        let (n1, n2) = (7, 9);
        let u: Vec<f64> = (0..2 * (n1 + n2))
            .map(|i| 0.6 + 0.3 * (i as f64 * 0.7).sin())
            .collect();
        let (whole, _) = linearize(&model, &x0, &u).unwrap();
        let (first, _) = linearize(&model, &x0, &u[..2 * n1]).unwrap();
        let (_, xs) = simulate(&model, &x0, &u[..2 * n1]).unwrap();
        let (second, _) = linearize(&model, &xs[3 * n1..3 * n1 + 3], &u[2 * n1..]).unwrap();
        let joined = first.concat(&second).unwrap();
        let (a, b) = (whole.dense(), joined.dense());
        assert_eq!((b.nrows(), b.ncols()), (2 * (n1 + n2), 2 * (n1 + n2)));
        let mut cross = 0.0_f64;
        for i in 0..a.nrows() {
            for j in 0..a.ncols() {
                assert!((a[(i, j)] - b[(i, j)]).abs() < 1e-12, "({i}, {j})");
                if i >= 2 * n1 && j < 2 * n1 {
                    cross = cross.max(b[(i, j)].abs());
                }
            }
        }
        assert!(
            cross > 1e-3,
            "the state must carry over: cross block {cross}"
        );
        let other = LtvLifted {
            dims: (2, 1, 1),
            ..first.clone()
        };
        assert!(first.concat(&other).is_err());
    }
}
