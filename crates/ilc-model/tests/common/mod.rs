//! Helpers shared by the integration tests of ilc-model.
#![allow(dead_code)]

use faer::{Mat, MatRef};
use ilc_model::{Discretization, StateSpace, TimeDomain};

/// Machine epsilon, for tolerances that scale with eps·N.
pub const EPS: f64 = f64::EPSILON;

/// max |a_ij|.
pub fn max_abs(a: MatRef<'_, f64>) -> f64 {
    let mut out = 0.0_f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            out = out.max(a[(i, j)].abs());
        }
    }
    out
}

/// max |a_ij − b_ij| (the shapes must agree).
pub fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    assert_eq!(
        (a.nrows(), a.ncols()),
        (b.nrows(), b.ncols()),
        "shapes differ"
    );
    let mut out = 0.0_f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            out = out.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    out
}

/// max |a − b| / max |b|: the relative deviation of `a` from the reference `b`.
pub fn rel_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    max_abs_diff(a, b) / max_abs(b).max(f64::MIN_POSITIVE)
}

/// max |a_i − b_i| for slices.
pub fn vec_max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// max |a_i|.
pub fn vec_max_abs(a: &[f64]) -> f64 {
    a.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

/// Euclidean inner product.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Euclidean norm.
pub fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Frobenius norm.
pub fn norm_fro(a: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += a[(i, j)] * a[(i, j)];
        }
    }
    s.sqrt()
}

/// y = M x for a dense matrix and a slice.
pub fn matvec(m: MatRef<'_, f64>, x: &[f64]) -> Vec<f64> {
    assert_eq!(m.ncols(), x.len());
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * x[j]).sum())
        .collect()
}

/// The seed plant (planar double integrator, velocity gain `m`) sampled by ZOH.
pub fn seed_zoh(m: f64, dt: f64) -> StateSpace {
    StateSpace::double_integrator_2d(m)
        .and_then(|s| s.discretize(dt, Discretization::ZeroOrderHold))
        .expect("the seed plant is valid")
}

/// A small deterministic generator (SplitMix64) for fixed-seed test data.
pub struct Rng(u64);

impl Rng {
    /// A generator with a fixed seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Uniform in [−1, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    /// A vector of `len` entries uniform in [−1, 1).
    pub fn vec(&mut self, len: usize) -> Vec<f64> {
        (0..len).map(|_| self.next()).collect()
    }
    /// A matrix with entries uniform in [−1, 1).
    pub fn mat(&mut self, rows: usize, cols: usize) -> Mat<f64> {
        Mat::from_fn(rows, cols, |_, _| self.next())
    }
}

/// A random discrete plant with ‖A‖₂ ≤ ‖A‖_F = `radius` (so ρ(A) ≤ `radius`), random B, C and
/// optionally a random D.
pub fn random_stable_plant(
    rng: &mut Rng,
    n: usize,
    m: usize,
    p: usize,
    radius: f64,
    with_d: bool,
) -> StateSpace {
    let raw = rng.mat(n, n);
    let scale = radius / norm_fro(raw.as_ref()).max(1e-300);
    let a = Mat::from_fn(n, n, |i, j| raw[(i, j)] * scale);
    let b = rng.mat(n, m);
    let c = rng.mat(p, n);
    let d = with_d.then(|| rng.mat(p, m));
    StateSpace::new(a, b, c, d, TimeDomain::Discrete { dt: 0.1 }).expect("valid random plant")
}

/// Outputs y_r … y_{r+N−1} of a simulation from `x0` with `u` (N steps) padded by zeros, i.e.
/// what the lifted y = G u + d must reproduce.
pub fn simulated_window(sys: &StateSpace, x0: &[f64], u: &[f64], r: usize) -> Vec<f64> {
    let (m, p) = (sys.n_inputs(), sys.n_outputs());
    let n_steps = u.len() / m;
    let mut padded = u.to_vec();
    padded.resize((n_steps + r) * m, 0.0);
    let sim = sys
        .simulate(x0, &padded)
        .expect("simulation of a valid plant");
    sim.outputs()[r * p..(r + n_steps) * p].to_vec()
}
