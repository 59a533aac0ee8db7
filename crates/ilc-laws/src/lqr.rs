//! ILC-LQR (seed Algorithm 3): the iteration-domain system e_{k+1} = e_k − G Δu_k, i.e.
//! A = I, B = −G_nominal, with weights Q = q·I, R = r·I; Δu_k = −K e_k with K from the
//! discrete algebraic Riccati equation.
//!
//! On the nominal model each singular direction of G contracts by r / (r + s_i² p_i) per
//! iteration ([`crate::riccati::ilc_lqr_modal_factors`]); the seed's smallest singular values
//! make that factor close to 1, which is why q = 10, r = 0.1 needs about 100 iterations.
//!
//! ```
//! use ilc_laws::{Design, LqrMethod, LqrParams, Nominal};
//! use ilc_model::{Discretization, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys, 40, vec![0.0; 4])?;
//! let law = LqrParams { q: 10.0, r: 0.1, method: LqrMethod::Structured }.design(&nominal)?;
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::law::{apply_step, positive};
use crate::riccati::{
    ilc_lqr_gain_dare, ilc_lqr_gain_factor, ilc_lqr_gain_factor_of_markov, kron_identity,
    kronecker_identity_factor, DareSettings, LqrMode,
};
use faer::linalg::matmul::matmul;

/// The scalar Markov parameters h with G = T(h) ⊗ I_p (T(h) lower-triangular Toeplitz) when
/// every Markov parameter of the nominal model is a multiple of I_p: one channel (p = 1), or
/// p identical, decoupled channels, as the seed's two axes. From the parameters alone: the
/// N·p × N·p G is never formed. The same test and the same numbers as
/// [`kronecker_identity_factor`] on the dense G, whose blocks are these parameters.
fn scalar_markov(nominal: &Nominal) -> Result<Option<(Vec<f64>, usize)>, LawError> {
    let sys = nominal.model();
    let (p, m) = (sys.n_outputs(), sys.n_inputs());
    if p != m {
        return Ok(None);
    }
    let n = nominal.n_steps();
    let shift = nominal.window().relative_degree;
    let h = sys.markov_parameters(n + shift)?;
    if p == 1 {
        return Ok(Some((h[shift..].iter().map(|b| b[(0, 0)]).collect(), 1)));
    }
    let stacked = Mat::from_fn(n * p, p, |i, j| h[shift + i / p][(i % p, j)]);
    let Some((hs, block)) = kronecker_identity_factor(stacked.as_ref()) else {
        return Ok(None);
    };
    if block != p {
        return Ok(None);
    }
    Ok(Some((hs.col(0).iter().copied().collect(), p)))
}
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::{Accum, Mat, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};

/// How the LQR gain is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LqrMethod {
    /// The exact closed form for A = I and scalar weights, through the SVD of G (of the
    /// scalar factor G_s when G = G_s ⊗ I_p), which for an LTI model with symmetric Markov
    /// blocks is the symmetric eigenproblem of the exchanged G (less than half the flops).
    /// O(N³/p³).
    #[default]
    Structured,
    /// The general DARE solver (structure-preserving doubling) on (I, −G, qI, rI).
    Dare,
}

/// Parameters of ILC-LQR.
///
/// | key | default | range |
/// |---|---|---|
/// | `q` | 10.0 | > 0 |
/// | `r` | 0.1 | > 0 |
/// | `method` | `structured` | `structured`, `dare` |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LqrParams {
    /// Error weight q (Q = q·I).
    pub q: f64,
    /// Input-change weight r (R = r·I).
    pub r: f64,
    /// Gain computation.
    pub method: LqrMethod,
}

impl Default for LqrParams {
    fn default() -> Self {
        Self {
            q: 10.0,
            r: 0.1,
            method: LqrMethod::Structured,
        }
    }
}

/// ILC-LQR designed for a nominal model: the gain K = K_s ⊗ I_p, kept as K_s (p = 1 without
/// that structure; the DARE design keeps the full K with p = 1).
pub struct LqrLaw {
    k_s: Mat<f64>,
    block: usize,
    modes: Option<(Vec<LqrMode>, usize)>,
    /// Δu, column-major p × N (entry t·p + c at (c, t)).
    du: Vec<f64>,
}

impl LqrLaw {
    /// The gain K (Δu = −K e), formed (N·p × N·p; the law itself applies K_s per channel).
    pub fn gain(&self) -> Mat<f64> {
        kron_identity(self.k_s.as_ref(), self.block)
    }
    /// The modes of the structured design (of G_s when G = G_s ⊗ I_p, with that p), which
    /// its decomposition gives for free; None for the DARE design.
    pub fn modes(&self) -> Option<(&[LqrMode], usize)> {
        self.modes.as_ref().map(|(m, p)| (m.as_slice(), *p))
    }
}

impl LqrParams {
    /// Designs the law and returns it with its concrete type (for inspecting K).
    ///
    /// # Errors
    /// [`LawError`] for invalid weights or a Riccati equation without a stabilizing solution.
    pub fn design_lqr(&self, nominal: &Nominal) -> Result<LqrLaw, LawError> {
        crate::Checked::check(self)?;
        let (q, r) = (self.q, self.r);
        let (k_s, block, modes) = match self.method {
            LqrMethod::Structured => {
                let (k_s, block, modes) = match scalar_markov(nominal)? {
                    Some((h, p)) => ilc_lqr_gain_factor_of_markov(&h, p, q, r)?,
                    None => ilc_lqr_gain_factor(nominal.dense()?.matrix(), q, r)?,
                };
                (k_s, block, Some((modes, block)))
            }
            LqrMethod::Dare => {
                let g = nominal.dense()?.matrix();
                (
                    ilc_lqr_gain_dare(g, q, r, &DareSettings::default())?.k,
                    1,
                    None,
                )
            }
        };
        Ok(LqrLaw {
            du: vec![0.0; k_s.nrows() * block],
            k_s,
            block,
            modes,
        })
    }
}

impl Design for LqrParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        Ok(Box::new(self.design_lqr(nominal)?))
    }
}

impl LearningLaw for LqrLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let p = self.block;
        trial.check_lengths(next, self.k_s.nrows() * p, self.k_s.ncols() * p)?;
        // e as the p × N matrix E (entry t·p + c at (c, t)); Δu = −(K_s ⊗ I_p) e is then
        // −E K_sᵀ read the same way.
        let e = MatRef::from_column_major_slice(trial.e, p, self.k_s.ncols());
        let du = MatMut::from_column_major_slice_mut(&mut self.du, p, self.k_s.nrows());
        matmul(du, Accum::Replace, e, self.k_s.transpose(), 1.0, Par::Seq);
        apply_step(next, trial.u, &self.du, true);
        Ok(UpdateInfo::default())
    }
}

impl crate::Checked for LqrParams {
    fn check(&self) -> Result<(), LawError> {
        positive("q", self.q)?;
        positive("r", self.r).map(drop)
    }
}
