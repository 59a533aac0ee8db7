//! Lifting a discrete plant over a trial of N steps: y = G u + d, time-major.
//!
//! With relative degree r, input u_j first shows in y_{j+r}, so the output window is
//! y_r … y_{r+N−1} and block (i, j) of G is the Markov parameter h_{i−j+r}
//! (h_0 = D, h_k = C A^{k−1} B), zero above the diagonal. For the seed plant with ZOH,
//! r = 1 and this is exactly the spec's G with blocks C A^{i−j} B; with forward Euler,
//! C·B = 0 and r = 2 shifts the window instead of leaving a singular G.
//!
//! ```
//! use ilc_model::{DenseLifted, Discretization, LiftedOperator, StateSpace, StateSpaceLifted};
//! let plant = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let dense = DenseLifted::new(&plant, 10, &[0.0; 4])?;
//! let free = StateSpaceLifted::new(&plant, 10, &[0.0; 4])?;
//! assert_eq!(dense.window().relative_degree, 1);
//! let u: Vec<f64> = (0..20).map(|i| (i as f64).sin()).collect();
//! let (mut y1, mut y2) = (vec![0.0; 20], vec![0.0; 20]);
//! dense.apply(&u, &mut y1)?;
//! free.apply(&u, &mut y2)?;
//! assert!(y1.iter().zip(&y2).all(|(a, b)| (a - b).abs() < 1e-12));
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::kernel::{dot, dot_onto, row_major};
use crate::{ModelError, StateSpace};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// Which output samples a lifted trial covers: y_r … y_{r+N−1} for inputs u_0 … u_{N−1}.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutputWindow {
    /// Trial length N (number of input samples).
    pub n_steps: usize,
    /// Relative degree r: the index of the first non-zero Markov parameter. The window is
    /// shifted by r − 1 relative to the usual y_1 … y_N whenever r ≠ 1.
    pub relative_degree: usize,
}

impl OutputWindow {
    /// The first output sample index of the window (= r).
    pub fn first_step(&self) -> usize {
        self.relative_degree
    }
    /// The output sample index of lifted block `i` (= r + i).
    pub fn step(&self, i: usize) -> usize {
        self.relative_degree + i
    }
    /// Whether the window had to be shifted away from the usual y_1 … y_N.
    pub fn is_shifted(&self) -> bool {
        self.relative_degree != 1
    }
}

/// A lifted plant as a linear operator: the narrow interface the learning laws need.
///
/// Vectors are time-major slices: u has `n_inputs()` = N·m entries, y has
/// `n_outputs()` = N·p entries.
pub trait LiftedOperator: Send + Sync + std::fmt::Debug {
    /// N·m, the length of a lifted input.
    fn n_inputs(&self) -> usize;
    /// N·p, the length of a lifted output.
    fn n_outputs(&self) -> usize;
    /// y = G u (the forced response; the free response d is not included).
    ///
    /// # Errors
    /// [`ModelError::Dimension`] when a slice has the wrong length.
    fn apply(&self, u: &[f64], y: &mut [f64]) -> Result<(), ModelError>;
    /// g = Gᵀ e.
    ///
    /// # Errors
    /// [`ModelError::Dimension`] when a slice has the wrong length.
    fn apply_transpose(&self, e: &[f64], g: &mut [f64]) -> Result<(), ModelError>;
    /// The dense matrix G, by applying the operator to unit vectors (O(N²) memory).
    fn to_dense(&self) -> Mat<f64> {
        let (rows, cols) = (self.n_outputs(), self.n_inputs());
        let mut g = Mat::zeros(rows, cols);
        let mut unit = vec![0.0; cols];
        let mut col = vec![0.0; rows];
        for j in 0..cols {
            unit[j] = 1.0;
            if self.apply(&unit, &mut col).is_ok() {
                for (i, v) in col.iter().enumerate() {
                    g[(i, j)] = *v;
                }
            }
            unit[j] = 0.0;
        }
        g
    }
}

fn check_io(
    op: &dyn LiftedOperator,
    input: &[f64],
    input_len: usize,
    output: &[f64],
    output_len: usize,
) -> Result<(), ModelError> {
    let _ = op;
    check::len("operator input", input, input_len)?;
    check::len("operator output", output, output_len)
}

/// Free response d_i = C A^{i+r} x_0 over the window (D u does not depend on x_0).
fn free_response(
    sys: &StateSpace,
    window: OutputWindow,
    x0: &[f64],
) -> Result<Vec<f64>, ModelError> {
    let steps = window.n_steps + window.relative_degree;
    let zeros = vec![0.0; steps * sys.n_inputs()];
    let sim = sys.simulate(x0, &zeros)?;
    let p = sys.n_outputs();
    Ok(sim.outputs()[window.first_step() * p..(window.first_step() + window.n_steps) * p].to_vec())
}

fn prepare(sys: &StateSpace, n_steps: usize, x0: &[f64]) -> Result<OutputWindow, ModelError> {
    sys.require_discrete("lifting")?;
    check::len("x0", x0, sys.n_states())?;
    check::finite_slice("x0", x0)?;
    if n_steps == 0 {
        return Err(ModelError::InvalidParameter {
            what: "number of steps",
            expected: "at least 1",
            value: 0.0,
        });
    }
    Ok(OutputWindow {
        n_steps,
        relative_degree: sys.relative_degree()?,
    })
}

/// The block lower-triangular Toeplitz matrix of Markov parameters over `n_steps` steps:
/// block (i, j) is h_{i−j+shift} for i ≥ j (h_0 = D, h_k = C A^{k−1} B) and zero above the
/// diagonal, so the matrix is (n_steps·p) × (n_steps·m).
///
/// With `shift` = the relative degree this is the lifted G of [`DenseLifted::new`]; with
/// `shift = 1` it is the prediction matrix Γ of a condensed MPC (blocks C A^{i−j} B).
///
/// ```
/// use ilc_model::{markov_toeplitz, Discretization, StateSpace};
/// let plant = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
/// let gamma = markov_toeplitz(&plant, 3, 1)?;
/// assert_eq!(gamma.shape(), (6, 6));
/// assert_eq!(gamma[(0, 2)], 0.0); // causal: zero above the block diagonal
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
///
/// # Errors
/// [`ModelError::WrongTimeDomain`] for a continuous model.
pub fn markov_toeplitz(
    sys: &StateSpace,
    n_steps: usize,
    shift: usize,
) -> Result<Mat<f64>, ModelError> {
    let (p, m) = (sys.n_outputs(), sys.n_inputs());
    let markov = sys.markov_parameters(n_steps + shift)?;
    let mut g = Mat::zeros(n_steps * p, n_steps * m);
    for j in 0..n_steps {
        for i in j..n_steps {
            let h = &markov[i - j + shift];
            g.as_mut()
                .submatrix_mut(i * p, j * m, p, m)
                .copy_from(h.as_ref());
        }
    }
    Ok(g)
}

/// The dense lifted matrix G (block lower-triangular Toeplitz) with the free response d.
#[derive(Debug, Clone)]
pub struct DenseLifted {
    g: Mat<f64>,
    d: Vec<f64>,
    window: OutputWindow,
    block: (usize, usize),
}

impl DenseLifted {
    /// Lifts a discrete model over `n_steps` from initial state `x0`.
    ///
    /// # Errors
    /// [`ModelError::WrongTimeDomain`] for a continuous model, [`ModelError::NoInputToOutput`]
    /// when no output shift gives a non-singular G, [`ModelError::Dimension`] for a wrong `x0`.
    pub fn new(sys: &StateSpace, n_steps: usize, x0: &[f64]) -> Result<Self, ModelError> {
        let window = prepare(sys, n_steps, x0)?;
        let (p, m) = (sys.n_outputs(), sys.n_inputs());
        let g = markov_toeplitz(sys, n_steps, window.relative_degree)?;
        Ok(Self {
            d: free_response(sys, window, x0)?,
            g,
            window,
            block: (p, m),
        })
    }

    /// Wraps a given dense matrix (no free response), e.g. a matrix measured on a machine.
    ///
    /// # Errors
    /// [`ModelError::NonFinite`] for non-finite entries, [`ModelError::InvalidParameter`] for
    /// an empty window, [`ModelError::Dimension`] when the number of rows or columns is not a
    /// multiple of the window length N (G must consist of N×N blocks of size p×m).
    pub fn from_matrix(g: Mat<f64>, window: OutputWindow) -> Result<Self, ModelError> {
        let n = window.n_steps;
        if n == 0 {
            return Err(ModelError::InvalidParameter {
                what: "number of steps",
                expected: "at least 1",
                value: 0.0,
            });
        }
        if g.nrows() % n != 0 || g.ncols() % n != 0 {
            return Err(ModelError::Dimension {
                what: "G",
                rows: g.nrows(),
                cols: g.ncols(),
                expected: format!("(N·p)×(N·m) with N = {n}"),
            });
        }
        check::finite_mat("G", g.as_ref())?;
        let block = (g.nrows() / n, g.ncols() / n);
        Ok(Self {
            d: vec![0.0; g.nrows()],
            g,
            window,
            block,
        })
    }

    /// G itself.
    pub fn matrix(&self) -> MatRef<'_, f64> {
        self.g.as_ref()
    }
    /// The free response d of x_0 over the window.
    pub fn free_response(&self) -> &[f64] {
        &self.d
    }
    /// The output window (and the relative-degree shift applied).
    pub fn window(&self) -> OutputWindow {
        self.window
    }
    /// Block size (p, m).
    pub fn block(&self) -> (usize, usize) {
        self.block
    }
}

impl LiftedOperator for DenseLifted {
    fn n_inputs(&self) -> usize {
        self.g.ncols()
    }
    fn n_outputs(&self) -> usize {
        self.g.nrows()
    }
    fn apply(&self, u: &[f64], y: &mut [f64]) -> Result<(), ModelError> {
        check_io(self, u, self.g.ncols(), y, self.g.nrows())?;
        let uc = MatRef::from_column_major_slice(u, u.len(), 1);
        let prod = &self.g * uc;
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = prod[(i, 0)];
        }
        Ok(())
    }
    fn apply_transpose(&self, e: &[f64], g: &mut [f64]) -> Result<(), ModelError> {
        check_io(self, e, self.g.nrows(), g, self.g.ncols())?;
        let ec = MatRef::from_column_major_slice(e, e.len(), 1);
        let prod = self.g.transpose() * ec;
        for (i, gi) in g.iter_mut().enumerate() {
            *gi = prod[(i, 0)];
        }
        Ok(())
    }
    fn to_dense(&self) -> Mat<f64> {
        self.g.clone()
    }
}

/// out = M x for a row-major `rows`×`cols` matrix.
#[inline]
fn gemv(m: &[f64], cols: usize, x: &[f64], out: &mut [f64]) {
    if cols == 0 {
        // A p×0 matrix (a static gain has no state): M x = 0.
        out.fill(0.0);
        return;
    }
    for (row, o) in m.chunks_exact(cols).zip(out.iter_mut()) {
        *o = dot(row, x);
    }
}

/// A row-major `N`×`N` matrix as a stack array, so the fixed-size kernels keep it in registers.
#[inline(always)]
fn fixed_square<const N: usize>(m: &[f64]) -> [[f64; N]; N] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[i * N + j]))
}

/// The lifted plant without the N² matrix: G u by forward simulation and Gᵀ e by the
/// reverse-time adjoint recursion, O(N·n²) time and O(n) extra memory per product.
///
/// The products allocate nothing per time step. For n ≤ 8 states they run a kernel
/// specialised to n (state in registers, loops unrolled); both paths perform the same floating
/// point operations in the same order, so their results are identical.
#[derive(Debug, Clone)]
pub struct StateSpaceLifted {
    /// A, row-major.
    a: Vec<f64>,
    /// Aᵀ, row-major (column j of A is contiguous).
    a_t: Vec<f64>,
    /// A^{r−1} B for r ≥ 1, B for r = 0, row-major.
    b_eff: Vec<f64>,
    /// (A^{r−1} B)ᵀ, row-major.
    b_eff_t: Vec<f64>,
    /// C, row-major.
    c: Vec<f64>,
    /// Cᵀ, row-major.
    c_t: Vec<f64>,
    /// D, row-major.
    d: Vec<f64>,
    /// Dᵀ, row-major.
    d_t: Vec<f64>,
    dims: (usize, usize, usize),
    window: OutputWindow,
    free: Vec<f64>,
}

impl StateSpaceLifted {
    /// Prepares the matrix-free lifting of a discrete model over `n_steps` from `x0`.
    ///
    /// # Errors
    /// As [`DenseLifted::new`].
    pub fn new(sys: &StateSpace, n_steps: usize, x0: &[f64]) -> Result<Self, ModelError> {
        let window = prepare(sys, n_steps, x0)?;
        let r = window.relative_degree;
        let b_eff = sys.lead_input(r);
        Ok(Self {
            a: row_major(sys.a()),
            a_t: row_major(sys.a().transpose()),
            b_eff: row_major(b_eff.as_ref()),
            b_eff_t: row_major(b_eff.as_ref().transpose()),
            c: row_major(sys.c()),
            c_t: row_major(sys.c().transpose()),
            d: row_major(sys.d()),
            d_t: row_major(sys.d().transpose()),
            dims: (sys.n_states(), sys.n_inputs(), sys.n_outputs()),
            window,
            free: free_response(sys, window, x0)?,
        })
    }
    /// The free response d of x_0 over the window.
    pub fn free_response(&self) -> &[f64] {
        &self.free
    }
    /// The output window (and the relative-degree shift applied).
    pub fn window(&self) -> OutputWindow {
        self.window
    }

    /// y = G u for any n.
    ///
    /// r ≥ 1: w_{k+1} = A w_k + A^{r−1}B u_k and y_{k+r} = C w_{k+1}.
    /// r = 0: y_k = C w_k + D u_k, then w_{k+1} = A w_k + B u_k.
    fn apply_dyn(&self, u: &[f64], y: &mut [f64]) {
        let (n, m, p) = self.dims;
        let direct = self.window.relative_degree == 0;
        let (mut w, mut next) = (vec![0.0; n], vec![0.0; n]);
        for (uk, yk) in u.chunks_exact(m).zip(y.chunks_exact_mut(p)) {
            if direct {
                for (i, yi) in yk.iter_mut().enumerate() {
                    *yi =
                        dot(&self.c[i * n..(i + 1) * n], &w) + dot(&self.d[i * m..(i + 1) * m], uk);
                }
            }
            for (i, xi) in next.iter_mut().enumerate() {
                *xi =
                    dot(&self.a[i * n..(i + 1) * n], &w) + dot(&self.b_eff[i * m..(i + 1) * m], uk);
            }
            std::mem::swap(&mut w, &mut next);
            if !direct {
                gemv(&self.c, n, &w, yk);
            }
        }
    }

    /// y = G u with the state dimension `N` known at compile time.
    fn apply_fixed<const N: usize>(&self, u: &[f64], y: &mut [f64]) {
        let (_, m, p) = self.dims;
        let direct = self.window.relative_degree == 0;
        let a = fixed_square::<N>(&self.a);
        let b = &self.b_eff[..N * m];
        let c = &self.c[..p * N];
        let mut w = [0.0; N];
        for (uk, yk) in u.chunks_exact(m).zip(y.chunks_exact_mut(p)) {
            if direct {
                for (i, yi) in yk.iter_mut().enumerate() {
                    *yi = dot(&c[i * N..(i + 1) * N], &w) + dot(&self.d[i * m..(i + 1) * m], uk);
                }
            }
            let next: [f64; N] =
                std::array::from_fn(|i| dot(&a[i], &w) + dot(&b[i * m..(i + 1) * m], uk));
            w = next;
            if !direct {
                for (i, yi) in yk.iter_mut().enumerate() {
                    *yi = dot(&c[i * N..(i + 1) * N], &w);
                }
            }
        }
    }

    /// g = Gᵀ e for any n, by the reverse-time recursion
    /// λ_j = Cᵀ e_j + Aᵀ λ_{j+1}; g_j = (A^{r−1}B)ᵀ λ_j (r ≥ 1), g_j = Dᵀ e_j + Bᵀ λ_{j+1} (r = 0).
    fn apply_transpose_dyn(&self, e: &[f64], g: &mut [f64]) {
        let (n, m, p) = self.dims;
        let direct = self.window.relative_degree == 0;
        let (mut lam, mut next) = (vec![0.0; n], vec![0.0; n]);
        for (ek, gk) in e.chunks_exact(p).zip(g.chunks_exact_mut(m)).rev() {
            if direct {
                for (j, gj) in gk.iter_mut().enumerate() {
                    let acc = dot_onto(0.0, &self.d_t[j * p..(j + 1) * p], ek);
                    *gj = dot_onto(acc, &self.b_eff_t[j * n..(j + 1) * n], &lam);
                }
            }
            for (j, xj) in next.iter_mut().enumerate() {
                let acc = dot_onto(0.0, &self.a_t[j * n..(j + 1) * n], &lam);
                *xj = dot_onto(acc, &self.c_t[j * p..(j + 1) * p], ek);
            }
            std::mem::swap(&mut lam, &mut next);
            if !direct {
                for (j, gj) in gk.iter_mut().enumerate() {
                    *gj = dot_onto(0.0, &self.b_eff_t[j * n..(j + 1) * n], &lam);
                }
            }
        }
    }

    /// g = Gᵀ e with the state dimension `N` known at compile time.
    fn apply_transpose_fixed<const N: usize>(&self, e: &[f64], g: &mut [f64]) {
        let (_, m, p) = self.dims;
        let direct = self.window.relative_degree == 0;
        let a_t = fixed_square::<N>(&self.a_t);
        let b_t = &self.b_eff_t[..m * N];
        let c_t = &self.c_t[..N * p];
        let mut lam = [0.0; N];
        for (ek, gk) in e.chunks_exact(p).zip(g.chunks_exact_mut(m)).rev() {
            if direct {
                for (j, gj) in gk.iter_mut().enumerate() {
                    let acc = dot_onto(0.0, &self.d_t[j * p..(j + 1) * p], ek);
                    *gj = dot_onto(acc, &b_t[j * N..(j + 1) * N], &lam);
                }
            }
            let next: [f64; N] = std::array::from_fn(|j| {
                let acc = dot_onto(0.0, &a_t[j], &lam);
                dot_onto(acc, &c_t[j * p..(j + 1) * p], ek)
            });
            lam = next;
            if !direct {
                for (j, gj) in gk.iter_mut().enumerate() {
                    *gj = dot_onto(0.0, &b_t[j * N..(j + 1) * N], &lam);
                }
            }
        }
    }
}

/// Dispatches `$self.$fixed::<n>` for n = 1..=8 and `$dyn` otherwise (n = 0 or n > 8).
macro_rules! dispatch_states {
    ($self:ident, $fixed:ident, $dyn:ident, $x:expr, $out:expr) => {
        match $self.dims.0 {
            1 => $self.$fixed::<1>($x, $out),
            2 => $self.$fixed::<2>($x, $out),
            3 => $self.$fixed::<3>($x, $out),
            4 => $self.$fixed::<4>($x, $out),
            5 => $self.$fixed::<5>($x, $out),
            6 => $self.$fixed::<6>($x, $out),
            7 => $self.$fixed::<7>($x, $out),
            8 => $self.$fixed::<8>($x, $out),
            _ => $self.$dyn($x, $out),
        }
    };
}

impl LiftedOperator for StateSpaceLifted {
    fn n_inputs(&self) -> usize {
        self.window.n_steps * self.dims.1
    }
    fn n_outputs(&self) -> usize {
        self.window.n_steps * self.dims.2
    }
    fn apply(&self, u: &[f64], y: &mut [f64]) -> Result<(), ModelError> {
        check_io(self, u, self.n_inputs(), y, self.n_outputs())?;
        dispatch_states!(self, apply_fixed, apply_dyn, u, y);
        Ok(())
    }
    fn apply_transpose(&self, e: &[f64], g: &mut [f64]) -> Result<(), ModelError> {
        check_io(self, e, self.n_outputs(), g, self.n_inputs())?;
        dispatch_states!(self, apply_transpose_fixed, apply_transpose_dyn, e, g);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TimeDomain;

    fn pseudo_random(len: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..len)
            .map(|_| {
                s = s
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect()
    }

    /// The fixed-size kernels and the generic loops give bit-identical products.
    #[test]
    fn fixed_kernels_are_bit_identical_to_generic_loops() {
        // Plants that cannot be lifted (n = 0 without D: no input-to-output path) are
        // skipped; count the ones compared so the test cannot pass vacuously.
        let mut compared = 0;
        let mut skipped = Vec::new();
        for n in 0..=9 {
            for (m, p, with_d) in [(1, 1, false), (2, 2, false), (2, 3, true), (3, 1, true)] {
                let seed = (n * 100 + m * 10 + p) as u64;
                let raw = pseudo_random(n * n + n * m + p * n + p * m, seed);
                let (a, rest) = raw.split_at(n * n);
                let (b, rest) = rest.split_at(n * m);
                let (c, d) = rest.split_at(p * n);
                let a = Mat::from_fn(n, n, |i, j| 0.3 * a[i * n + j]);
                let b = Mat::from_fn(n, m, |i, j| b[i * m + j]);
                let c = Mat::from_fn(p, n, |i, j| c[i * n + j]);
                let d = with_d.then(|| Mat::from_fn(p, m, |i, j| d[i * m + j]));
                let Ok(sys) = StateSpace::new(a, b, c, d, TimeDomain::Discrete { dt: 1.0 }) else {
                    skipped.push((n, m, p, with_d));
                    continue;
                };
                let Ok(op) = StateSpaceLifted::new(&sys, 23, &vec![0.0; n]) else {
                    skipped.push((n, m, p, with_d));
                    continue;
                };
                let u = pseudo_random(op.n_inputs(), seed + 1);
                let e = pseudo_random(op.n_outputs(), seed + 2);
                let (mut y1, mut y2) = (vec![0.0; op.n_outputs()], vec![0.0; op.n_outputs()]);
                op.apply(&u, &mut y1).unwrap();
                op.apply_dyn(&u, &mut y2);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&y1), bits(&y2), "apply, n = {n}, m = {m}, p = {p}");
                let (mut g1, mut g2) = (vec![0.0; op.n_inputs()], vec![0.0; op.n_inputs()]);
                op.apply_transpose(&e, &mut g1).unwrap();
                op.apply_transpose_dyn(&e, &mut g2);
                assert_eq!(bits(&g1), bits(&g2), "transpose, n = {n}, m = {m}, p = {p}");
                compared += 1;
            }
        }
        // 10 state dimensions × 4 shapes; only the two n = 0 plants without D may drop out,
        // and every fixed-size kernel (n = 1..=8) must have been exercised.
        assert!(
            compared >= 38 && skipped.iter().all(|&(n, _, _, with_d)| n == 0 && !with_d),
            "compared {compared} cases, skipped {skipped:?}"
        );
    }
}
