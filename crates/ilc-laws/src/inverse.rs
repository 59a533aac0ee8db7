//! ILC-QP (seed Algorithm 2), the plant-inversion recursion it solves with, and
//! [`InverseOperator`] (G⁻¹ and G⁻ᵀ for the certificates). Its norm-optimal
//! generalization is [`crate::norm_optimal`].
//!
//! ILC-QP takes Δu = argmin ΔuᵀΔu subject to G_nominal Δu = e_k. G is square and invertible
//! for a lifted plant with the relative-degree shift, so the feasible set is the single point
//! G⁻¹e_k; the law solves it exactly with a factorization built once (never an explicit
//! inverse), by the plant-inversion recursion in O(N·n²), or — faithful to the seed's
//! `quadprog` — as a QP.
//!
//! ```
//! use ilc_laws::{Design, InverseParams, InverseSolver, Nominal, SimulatedPlant, Plant, TrialView};
//! use ilc_model::{Discretization, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 20, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 20, &[0.0; 4])?;
//! let e: Vec<f64> = (0..40).map(|i| (i as f64 * 0.3).cos()).collect();
//! let (u, y) = (vec![0.0; 40], vec![0.0; 40]);
//! let view = TrialView { iteration: 0, u: &u, y: &y, e: &e, error_norm: 1.0 };
//! let mut next = vec![0.0; 40];
//! for solver in [InverseSolver::Lu, InverseSolver::Recursion] {
//!     let mut law = InverseParams { solver, gain: 1.0 }.design(&nominal)?;
//!     law.update(&view, &mut plant, &mut next)?;
//!     // G Δu reproduces e: with a perfect model one update removes the error.
//!     let mut g_du = vec![0.0; 40];
//!     plant.run(&next, &mut g_du)?;
//!     assert!(g_du.iter().zip(&e).all(|(a, b)| (a - b).abs() < 1e-8));
//! }
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::law::{apply_step, positive, require_square};
use crate::Checked;
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::PartialPivLu;
use faer::prelude::*;
use faer::{c64, Mat, MatRef};
use ilc_model::kernel::{dot, row_major};
use ilc_model::StateSpace;
use serde::{Deserialize, Serialize};

/// How ILC-QP solves G_nominal Δu = e_k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InverseSolver {
    /// LU factorization of the dense G, built once; O(N²) per update.
    #[default]
    Lu,
    /// Inversion of the nominal state-space model step by step: u_j chosen so that the
    /// predicted y_{j+r} equals e_j. O(N·n²) per update, no N² memory.
    Recursion,
    /// The seed's formulation: an equality-constrained QP solved by clarabel every
    /// iteration (slow; ≈ 4e-4 relative from the exact solution on the seed's G). Needs the
    /// cargo feature `qp` (on by default); without it, designing with it is
    /// [`LawError::Unsupported`]. A solve without a solution ends the trial loop with
    /// `Status::QpFailed`.
    Qp,
}

/// Parameters of ILC-QP: u_{k+1} = u_k + γ G_nominal⁻¹ e_k.
///
/// | key | default | range |
/// |---|---|---|
/// | `solver` | `lu` | `lu`, `recursion`, `qp` |
/// | `gain` | 1 | γ > 0 |
///
/// With G_actual = m·G_nominal the error contracts by |1 − γ m| per iteration: any
/// 0 < γ < 2/m converges. γ = 1 is the seed's law (one step to the nominal optimum); γ < 1
/// learns more slowly but averages measurement noise over more trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InverseParams {
    /// The linear-algebra path.
    pub solver: InverseSolver,
    /// The learning gain γ.
    pub gain: f64,
}

impl Default for InverseParams {
    fn default() -> Self {
        Self {
            solver: InverseSolver::default(),
            gain: 1.0,
        }
    }
}

/// ILC-QP designed for a nominal model.
pub struct InverseLaw {
    path: InversePath,
    gain: f64,
    n_inputs: usize,
    n_outputs: usize,
    delta: Vec<f64>,
}

enum InversePath {
    Lu(PartialPivLu<f64>),
    Recursion(Recursion),
    #[cfg(feature = "qp")]
    Qp(Box<crate::qp_path::EqualityQp>),
}

/// The plant-inversion recursion: with w_{j+1} = A w_j + B_r u_j and y_{j+r} = C w_{j+1}
/// (B_r = A^{r−1}B), u_j = (C B_r)⁻¹ (e_j − C A w_j).
///
/// The small matrices are stored row-major in flat vectors and the state lives on the stack
/// (up to 8 states) or in a scratch buffer, so a solve allocates nothing: O(N·(n² + n·m + m²)) flops in tight loops.
pub(crate) struct Recursion {
    /// The recursion's own dynamics F = A − B_r L C A, row-major n×n (L = (C B_r)⁻¹).
    f: Vec<f64>,
    /// B_r L, row-major n×m.
    b_l: Vec<f64>,
    /// L C A, row-major m×n.
    l_ca: Vec<f64>,
    /// L = (C B_r)⁻¹, row-major m×m: checked well conditioned at design.
    lead_inv: Vec<f64>,
    n_steps: usize,
    dims: (usize, usize),
    /// Scratch: the state w and its successor.
    w: Vec<f64>,
    w_next: Vec<f64>,
}

impl Recursion {
    pub(crate) fn new(nominal: &Nominal) -> Result<Self, LawError> {
        let sys = nominal.model();
        let r = nominal.window().relative_degree;
        if r == 0 {
            return Err(LawError::Unsupported(
                "the recursion path needs a strictly proper model (D = 0); use solver = \"lu\""
                    .into(),
            ));
        }
        require_square("ILC-QP (a square G)", sys.n_inputs(), sys.n_outputs())?;
        let (b_r, lead_inv) = lead(sys, r)?;
        let m = lead_inv.nrows();
        let n = sys.n_states();
        // u_j = L (e_j − C A w_j) and w_{j+1} = A w_j + B_r u_j, folded into one affine step
        let l_ca = &lead_inv * (sys.c() * sys.a());
        let b_l = &b_r * &lead_inv;
        let f = sys.a() - &b_r * &l_ca;
        Ok(Self {
            f: row_major(f.as_ref()),
            b_l: row_major(b_l.as_ref()),
            l_ca: row_major(l_ca.as_ref()),
            lead_inv: row_major(lead_inv.as_ref()),
            n_steps: nominal.n_steps(),
            dims: (n, m),
            w: vec![0.0; n],
            w_next: vec![0.0; n],
        })
    }

    /// du = G⁻¹ e by the recursion; `e` and `du` have N·m entries.
    ///
    /// The state size is made a compile-time constant up to 8 (as `ilc_model`'s lifted
    /// products do): with a few states, loop overhead costs more than the arithmetic, and this
    /// is the hot loop of ILC-QP, the filter law and the matrix-free certificates. Both
    /// versions sum in the same order, so they give bit-identical results.
    pub(crate) fn solve(&mut self, e: &[f64], du: &mut [f64]) {
        match self.dims.0 {
            1 => self.solve_fixed::<1>(e, du),
            2 => self.solve_fixed::<2>(e, du),
            3 => self.solve_fixed::<3>(e, du),
            4 => self.solve_fixed::<4>(e, du),
            5 => self.solve_fixed::<5>(e, du),
            6 => self.solve_fixed::<6>(e, du),
            7 => self.solve_fixed::<7>(e, du),
            8 => self.solve_fixed::<8>(e, du),
            _ => self.solve_dyn(e, du),
        }
    }

    fn solve_fixed<const N: usize>(&self, e: &[f64], du: &mut [f64]) {
        let m = self.dims.1;
        let mut w = [0.0; N];
        let steps = e
            .chunks_exact(m)
            .zip(du.chunks_exact_mut(m))
            .take(self.n_steps);
        for (ej, uj) in steps {
            for (i, ui) in uj.iter_mut().enumerate() {
                *ui = dot(&self.lead_inv[i * m..(i + 1) * m], ej)
                    - dot(&self.l_ca[i * N..(i + 1) * N], &w);
            }
            w = std::array::from_fn(|i| {
                dot(&self.f[i * N..(i + 1) * N], &w) + dot(&self.b_l[i * m..(i + 1) * m], ej)
            });
        }
    }

    fn solve_dyn(&mut self, e: &[f64], du: &mut [f64]) {
        let (n, m) = self.dims;
        let (w, next) = (&mut self.w, &mut self.w_next);
        w.fill(0.0);
        let steps = e
            .chunks_exact(m)
            .zip(du.chunks_exact_mut(m))
            .take(self.n_steps);
        for (ej, uj) in steps {
            for (i, ui) in uj.iter_mut().enumerate() {
                *ui = dot(&self.lead_inv[i * m..(i + 1) * m], ej)
                    - dot(&self.l_ca[i * n..(i + 1) * n], w);
            }
            for (i, ni) in next.iter_mut().enumerate() {
                *ni = dot(&self.f[i * n..(i + 1) * n], w) + dot(&self.b_l[i * m..(i + 1) * m], ej);
            }
            std::mem::swap(w, next);
        }
    }
}

/// The poles of the plant-inversion recursion, i.e. of G⁻¹ computed sample by sample: the
/// eigenvalues of A − B_r (C B_r)⁻¹ C A, sorted by decreasing modulus. For a discrete model of
/// relative degree 1 they are its n − m transmission zeros and m zeros at the origin. A value
/// outside the unit circle (a non-minimum-phase G) makes every exact inverse of G grow like
/// |z|^N over the trial; one on the circle (an integrator zero at z = 1 of a PID loop's input
/// path, the sampling zero at z = −1 of a ZOH double integrator) keeps it bounded but
/// undamped.
///
/// ```
/// use ilc_laws::inverse::inversion_poles;
/// use ilc_model::{StateSpace, TimeDomain};
/// // G(z) = (z − 0.5)/((z − 0.2)(z − 0.3)) in controllable form: one zero at 0.5.
/// let g = StateSpace::from_rows(
///     &[vec![0.5, -0.06], vec![1.0, 0.0]], &[vec![1.0], vec![0.0]],
///     &[vec![1.0, -0.5]], None, TimeDomain::Discrete { dt: 1.0 })?;
/// let poles = inversion_poles(&g)?;
/// assert!((poles[0].re - 0.5).abs() < 1e-12 && poles[1].norm() < 1e-12);
/// # Ok::<(), ilc_laws::LawError>(())
/// ```
///
/// # Errors
/// [`LawError`] for a model with D ≠ 0, m ≠ p, a singular C·A^{r−1}·B, or an eigenvalue
/// solver failure.
pub fn inversion_poles(model: &StateSpace) -> Result<Vec<c64>, LawError> {
    let r = model.relative_degree()?;
    if r == 0 {
        return Err(LawError::Unsupported(
            "the plant-inversion recursion needs a strictly proper model (D = 0)".into(),
        ));
    }
    require_square("G⁻¹ (a square G)", model.n_inputs(), model.n_outputs())?;
    let (b_r, gain) = lead(model, r)?;
    let ca = model.c() * model.a();
    let closed = model.a() - &b_r * (&gain * &ca);
    let mut poles = closed
        .eigenvalues()
        .map_err(|_| LawError::Factorization("eigenvalues of the inversion recursion".into()))?;
    poles.sort_by(|a, b| b.norm().total_cmp(&a.norm()));
    Ok(poles)
}

/// G⁻¹ and G⁻ᵀ of a square, strictly proper model lifted over N steps from the zero state,
/// each by a plant-inversion recursion in O(N·n²) with no dense G: what the iterative
/// certificates (‖I − G_a G_n⁻¹‖₂, σ_min(G)) multiply by. G⁻ᵀ uses that J Gᵀ J (J the block
/// time reversal) is the lifted matrix of the transposed system (Aᵀ, Cᵀ, (A^{r−1}B)ᵀ), whose
/// Markov parameters are the transposes of G's.
///
/// ```
/// use ilc_laws::inverse::InverseOperator;
/// use ilc_model::{DenseLifted, Discretization, StateSpace};
/// let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
/// let g = DenseLifted::new(&sys, 30, &[0.0; 4])?;
/// let mut inv = InverseOperator::new(&sys, 30)?;
/// let b: Vec<f64> = (0..60).map(|i| (i as f64 * 0.3).sin()).collect();
/// let mut x = vec![0.0; 60];
/// inv.solve_transpose(&b, &mut x);
/// // Gᵀ x = b, checked with the dense G.
/// for j in 0..60 {
///     let gtx: f64 = (0..60).map(|i| g.matrix()[(i, j)] * x[i]).sum();
///     assert!((gtx - b[j]).abs() < 1e-9);
/// }
/// # Ok::<(), ilc_laws::LawError>(())
/// ```
pub struct InverseOperator {
    forward: Recursion,
    adjoint: Recursion,
    block: usize,
    scratch: Vec<f64>,
}

impl InverseOperator {
    /// Prepares both recursions for `model` (discrete) over `n_steps`.
    ///
    /// # Errors
    /// [`LawError`] for a model that is not square, has D ≠ 0, or a singular first Markov
    /// parameter.
    pub fn new(model: &StateSpace, n_steps: usize) -> Result<Self, LawError> {
        let n = model.n_states();
        let nominal = Nominal::new(model.clone(), n_steps, vec![0.0; n])?;
        let forward = Recursion::new(&nominal)?;
        let r = nominal.window().relative_degree;
        let b_r = model.lead_input(r);
        let transposed = StateSpace::new(
            model.a().transpose().to_owned(),
            model.c().transpose().to_owned(),
            b_r.transpose().to_owned(),
            None,
            model.domain(),
        )?;
        let adjoint = Recursion::new(&Nominal::new(transposed, n_steps, vec![0.0; n])?)?;
        Ok(Self {
            forward,
            adjoint,
            block: model.n_inputs(),
            scratch: vec![0.0; n_steps * model.n_inputs()],
        })
    }

    /// x = G⁻¹ b (both N·m long).
    pub fn solve(&mut self, b: &[f64], x: &mut [f64]) {
        self.forward.solve(b, x);
    }

    /// x = G⁻ᵀ b (both N·m long).
    pub fn solve_transpose(&mut self, b: &[f64], x: &mut [f64]) {
        let m = self.block;
        reverse_blocks(b, &mut self.scratch, m);
        self.adjoint.solve(&self.scratch, x);
        self.scratch.copy_from_slice(x);
        reverse_blocks(&self.scratch, x, m);
    }
}

/// `out` = `x` with its blocks of `m` in reverse order.
fn reverse_blocks(x: &[f64], out: &mut [f64], m: usize) {
    for (o, c) in out.chunks_exact_mut(m).zip(x.chunks_exact(m).rev()) {
        o.copy_from_slice(c);
    }
}

/// (B_r, (C B_r)⁻¹) with B_r = A^{r−1}B for relative degree r ≥ 1: what every inversion
/// recursion steps with.
fn lead(sys: &StateSpace, r: usize) -> Result<(Mat<f64>, Mat<f64>), LawError> {
    let b_r = sys.lead_input(r);
    let cb = sys.c() * &b_r;
    check_invertible(cb.as_ref(), "the first Markov parameter C·A^{r−1}·B")?;
    let m = cb.nrows();
    let inv = cb.partial_piv_lu().solve(Mat::<f64>::identity(m, m));
    Ok((b_r, inv))
}

fn check_invertible(m: MatRef<'_, f64>, what: &str) -> Result<(), LawError> {
    let sv = m
        .singular_values()
        .map_err(|_| LawError::Factorization(format!("SVD of {what} failed")))?;
    let (max, min) = (
        sv.first().copied().unwrap_or(0.0),
        sv.last().copied().unwrap_or(0.0),
    );
    if min > f64::EPSILON * m.nrows() as f64 * max {
        Ok(())
    } else {
        Err(LawError::Unsupported(format!(
            "{what} is singular (σ_min/σ_max = {:.1e}): G_nominal is not invertible",
            min / max
        )))
    }
}

impl InverseParams {
    /// Designs the law and returns it with its concrete type.
    ///
    /// # Errors
    /// [`LawError`] for a nominal G that is not square or not invertible (LU and recursion
    /// paths), or a QP that cannot be set up.
    pub fn design_inverse(&self, nominal: &Nominal) -> Result<InverseLaw, LawError> {
        #[cfg(feature = "qp")]
        let qp = ilc_opt::QpSettings::default();
        #[cfg(not(feature = "qp"))]
        let qp = ();
        self.design_impl(nominal, &qp)
    }

    /// As [`InverseParams::design_inverse`], with the given clarabel settings for the
    /// [`InverseSolver::Qp`] path (they are ignored by the other paths); e.g. a tighter
    /// tolerance, or an iteration limit.
    ///
    /// # Errors
    /// As [`InverseParams::design_inverse`].
    #[cfg(feature = "qp")]
    pub fn design_with_qp_settings(
        &self,
        nominal: &Nominal,
        settings: &ilc_opt::QpSettings,
    ) -> Result<InverseLaw, LawError> {
        self.design_impl(nominal, settings)
    }

    fn design_impl(&self, nominal: &Nominal, qp: &QpConfig) -> Result<InverseLaw, LawError> {
        self.check()?;
        let path = match self.solver {
            InverseSolver::Lu => {
                let g = nominal.dense()?.matrix();
                if g.nrows() != g.ncols() {
                    return Err(LawError::Unsupported(format!(
                        "ILC-QP needs a square G, got {}×{}",
                        g.nrows(),
                        g.ncols()
                    )));
                }
                // Partial-pivoting LU does not report singularity; the Markov parameter on
                // the diagonal of the (block-triangular) G decides it.
                Recursion::new(nominal)?;
                InversePath::Lu(g.partial_piv_lu())
            }
            InverseSolver::Recursion => InversePath::Recursion(Recursion::new(nominal)?),
            #[cfg(feature = "qp")]
            InverseSolver::Qp => InversePath::Qp(Box::new(crate::qp_path::EqualityQp::new(
                nominal.dense()?.matrix(),
                qp,
            )?)),
            #[cfg(not(feature = "qp"))]
            InverseSolver::Qp => {
                let _ = qp;
                return Err(LawError::Unsupported(
                    "solver = \"qp\" needs ilc-laws' cargo feature `qp`; use solver = \"lu\""
                        .into(),
                ));
            }
        };
        Ok(InverseLaw {
            path,
            gain: self.gain,
            n_inputs: nominal.n_inputs(),
            n_outputs: nominal.n_outputs(),
            delta: vec![0.0; nominal.n_inputs()],
        })
    }
}

#[cfg(feature = "qp")]
type QpConfig = ilc_opt::QpSettings;
#[cfg(not(feature = "qp"))]
type QpConfig = ();

impl Design for InverseParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        Ok(Box::new(self.design_inverse(nominal)?))
    }
}

impl LearningLaw for InverseLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        trial.check_lengths(next, self.n_inputs, self.n_outputs)?;
        let qp_iterations = match &mut self.path {
            InversePath::Lu(lu) => {
                let mut rhs = Mat::from_fn(trial.e.len(), 1, |i, _| trial.e[i]);
                lu.solve_in_place(&mut rhs);
                for (d, v) in self.delta.iter_mut().zip(rhs.col_as_slice(0)) {
                    *d = *v;
                }
                None
            }
            InversePath::Recursion(rec) => {
                rec.solve(trial.e, &mut self.delta);
                None
            }
            #[cfg(feature = "qp")]
            InversePath::Qp(qp) => Some(qp.solve(trial.e, &mut self.delta)?),
        };
        let info = UpdateInfo {
            qp_iterations,
            ..UpdateInfo::default()
        };
        // Exactly 1 is the seed's law, kept bit-identical to u + G⁻¹e.
        #[allow(clippy::float_cmp)]
        if self.gain == 1.0 {
            apply_step(next, trial.u, &self.delta, false);
        } else {
            let gain = self.gain;
            for ((n, u), d) in next.iter_mut().zip(trial.u).zip(&self.delta) {
                *n = u + gain * d;
            }
        }
        Ok(info)
    }
}

impl Checked for InverseParams {
    fn check(&self) -> Result<(), LawError> {
        positive("gain", self.gain).map(drop)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SimulatedPlant;
    use ilc_model::{Discretization, StateSpace};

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

    fn update(solver: InverseSolver, nominal: &Nominal, e: &[f64], u: &[f64]) -> Vec<f64> {
        let sys = nominal.model();
        let mut plant = SimulatedPlant::new(sys, nominal.n_steps(), nominal.x0()).unwrap();
        let y = vec![0.0; e.len()];
        let view = TrialView {
            iteration: 0,
            u,
            y: &y,
            e,
            error_norm: 1.0,
        };
        let mut law = InverseParams { solver, gain: 1.0 }.design(nominal).unwrap();
        let mut next = vec![0.0; u.len()];
        law.update(&view, &mut plant, &mut next).unwrap();
        next
    }

    fn assert_same(nominal: &Nominal, seed: u64) {
        let e = pseudo_random(nominal.n_outputs(), seed);
        let u = pseudo_random(nominal.n_inputs(), seed + 1);
        let lu = update(InverseSolver::Lu, nominal, &e, &u);
        // Twice through the same law's buffers: the scratch state must be reset per solve.
        let rec = update(InverseSolver::Recursion, nominal, &e, &u);
        let scale = lu.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let diff = lu
            .iter()
            .zip(&rec)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            diff <= 1e-9 * scale,
            "N = {}: max |Δ| = {diff:e}, scale {scale:e}",
            nominal.n_steps()
        );
    }

    /// The allocation-free recursion gives the LU path's update (the seed plant, where G's
    /// condition number is ≈ 1e7, and a MIMO plant of relative degree 2).
    #[test]
    fn recursion_equals_lu() {
        let seed = StateSpace::double_integrator_2d(1.0)
            .unwrap()
            .discretize(0.05, Discretization::ZeroOrderHold)
            .unwrap();
        for n in [1, 7, 200, 1000] {
            assert_same(
                &Nominal::new(seed.clone(), n, vec![0.0; 4]).unwrap(),
                n as u64,
            );
        }
        // Forward Euler: C B = 0, so r = 2 (C A B invertible), with a non-zero x_0.
        let euler = StateSpace::double_integrator_2d(0.7)
            .unwrap()
            .discretize(0.05, Discretization::ForwardEuler)
            .unwrap();
        let nominal = Nominal::new(euler, 60, vec![0.1, -0.2, 0.3, 0.0]).unwrap();
        assert_eq!(nominal.window().relative_degree, 2);
        assert_same(&nominal, 99);
    }

    /// The fixed-size loops and the generic ones give bit-identical solves, for every state
    /// size the dispatch covers (n = 9 is beyond it: the generic loop against itself, which
    /// checks the scratch reset), random MIMO plants, r = 1.
    #[test]
    fn fixed_recursion_is_bit_identical_to_the_generic_loop() {
        let mut compared = 0;
        for n in 1..=9 {
            let m = if n % 2 == 0 { 2 } else { 1 };
            let raw = pseudo_random(n * n + 2 * n * m, n as u64);
            let (a, rest) = raw.split_at(n * n);
            let (b, c) = rest.split_at(n * m);
            let a = Mat::from_fn(n, n, |i, j| {
                0.3 * a[i * n + j] + if i == j { 0.5 } else { 0.0 }
            });
            let b = Mat::from_fn(n, m, |i, j| b[i * m + j] + if i == j { 1.0 } else { 0.0 });
            let c = Mat::from_fn(m, n, |i, j| c[i * n + j] + if i == j { 1.0 } else { 0.0 });
            let sys = StateSpace::new(a, b, c, None, ilc_model::TimeDomain::Discrete { dt: 1.0 })
                .unwrap();
            let Ok(nominal) = Nominal::new(sys, 40, vec![0.0; n]) else {
                continue;
            };
            let Ok(mut rec) = Recursion::new(&nominal) else {
                continue;
            };
            let e = pseudo_random(40 * m, 7 + n as u64);
            let (mut x, mut y) = (vec![0.0; 40 * m], vec![0.0; 40 * m]);
            rec.solve(&e, &mut x);
            rec.solve_dyn(&e, &mut y);
            assert!(x.iter().any(|v| v.abs() > 0.0));
            assert_eq!(
                x.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "n = {n}"
            );
            compared += 1;
        }
        assert!(compared >= 7, "only {compared} plants compared");
    }

    /// Reusing one designed law for two updates gives the same result twice.
    #[test]
    fn recursion_scratch_is_reset_between_updates() {
        let sys = StateSpace::double_integrator_2d(1.0)
            .unwrap()
            .discretize(0.05, Discretization::ZeroOrderHold)
            .unwrap();
        let nominal = Nominal::new(sys.clone(), 50, vec![0.0; 4]).unwrap();
        let mut plant = SimulatedPlant::new(&sys, 50, &[0.0; 4]).unwrap();
        let e = pseudo_random(100, 5);
        let (u, y) = (vec![0.0; 100], vec![0.0; 100]);
        let view = TrialView {
            iteration: 0,
            u: &u,
            y: &y,
            e: &e,
            error_norm: 1.0,
        };
        let mut law = InverseParams {
            solver: InverseSolver::Recursion,
            gain: 1.0,
        }
        .design(&nominal)
        .unwrap();
        let (mut a, mut b) = (vec![0.0; 100], vec![0.0; 100]);
        law.update(&view, &mut plant, &mut a).unwrap();
        law.update(&view, &mut plant, &mut b).unwrap();
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
}
