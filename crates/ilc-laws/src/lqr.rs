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
use crate::inverse::positive;
use crate::law::apply_step;
use crate::riccati::{ilc_lqr_gain, ilc_lqr_gain_dare, DareSettings, LqrMode};
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// How the LQR gain is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LqrMethod {
    /// The exact closed form for A = I and scalar weights, through the SVD of G (of the
    /// scalar factor G_s when G = G_s ⊗ I_p). O(N³/p³).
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

/// ILC-LQR designed for a nominal model: the dense gain K.
pub struct LqrLaw {
    k: Mat<f64>,
    modes: Option<(Vec<LqrMode>, usize)>,
}

impl LqrLaw {
    /// The gain K (Δu = −K e).
    pub fn gain(&self) -> MatRef<'_, f64> {
        self.k.as_ref()
    }
    /// The modes of the structured design (of G_s when G = G_s ⊗ I_p, with that p), which
    /// its SVD gives for free; None for the DARE design.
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
        let q = positive("q", self.q)?;
        let r = positive("r", self.r)?;
        let g = nominal.dense()?.matrix();
        Ok(match self.method {
            LqrMethod::Structured => {
                let gain = ilc_lqr_gain(g, q, r)?;
                let modes = Some((gain.modes().to_vec(), gain.block_size()));
                LqrLaw {
                    k: gain.into_k(),
                    modes,
                }
            }
            LqrMethod::Dare => LqrLaw {
                k: ilc_lqr_gain_dare(g, q, r, &DareSettings::default())?.k,
                modes: None,
            },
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
        trial.check_lengths(next, self.k.nrows(), self.k.ncols())?;
        let e = MatRef::from_column_major_slice(trial.e, trial.e.len(), 1);
        let du = &self.k * e;
        apply_step(next, trial.u, du.col_as_slice(0), true);
        Ok(UpdateInfo::default())
    }
}
