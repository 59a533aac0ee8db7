//! Basis-function feedforward (van de Wijdeven & Bosgra 2010; Bolder & Oomen 2015): the input
//! is u = Ψ(r) θ, a few parameters θ times functions of the reference (its derivatives per
//! axis, a user's columns), so what the trials teach carries over to references never seen.
//! The law is norm-optimal ILC in θ over a list of tasks that changes from trial to trial
//! (trial k tracks task k mod R, as a robot drives another path each time):
//!
//! θ_{k+1} = θ_k + γ (Φ_kᵀΦ_k + w I)⁻¹ Φ_kᵀ e_k,  Φ_k = G_nominal Ψ(r_k),
//!
//! and u_{k+1} = Ψ(r_{k+1}) θ_{k+1}. Φ_kᵀΦ_k is n_θ × n_θ (a handful of parameters), so an
//! update costs one product with Φ_kᵀ: O(N·p·n_θ).
//!
//! ```
//! use ilc_laws::basis::{Basis, BasisLaw, BasisSpec, Derivative};
//! use ilc_laws::{Nominal, SimulatedPlant, StopRules, TrialLoop};
//! use ilc_model::{Discretization, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let nominal = Nominal::new(zoh(1.0)?, 200, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&zoh(0.8)?, 200, &[0.0; 4])?;
//! // A smooth rest-to-rest move to (1, 0.5): for the double integrator with gain 0.8, u = a / 0.8.
//! let s7 = |t: f64| t.powi(4) * (35.0 - 84.0 * t + 70.0 * t * t - 20.0 * t.powi(3));
//! let task: Vec<f64> = (1..=200).flat_map(|k| { let s = s7(k as f64 / 200.0); [s, 0.5 * s] }).collect();
//! let spec = BasisSpec::new(vec![Basis::Derivative(Derivative::Acceleration)], 0.05, 2, 2)?;
//! let psi = spec.matrix(&task, &[])?;
//! let mut law = BasisLaw::design(&nominal, spec, vec![psi], 1.0, 0.0)?;
//! let rules = StopRules { tolerance: 0.0, max_iterations: 5, ..StopRules::default() };
//! let outcome = TrialLoop::new(rules).run(&mut law, &mut plant, &task, &vec![0.0; 400])?;
//! let e = &outcome.history.error_2;
//! // 10.09 → 0.040 in five trials; what is left is the ZOH's half-sample delay, which an
//! // acceleration basis alone cannot represent (a jerk basis would).
//! assert!(e[5] < 0.005 * e[0]);
//! assert!((law.theta()[0] - 1.25).abs() < 0.01); // acceleration[x]: 1 / 0.8
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::{Llt, Solve};
use faer::{Mat, Side};
use ilc_model::LiftedOperator;
use serde::{Deserialize, Serialize};

/// A derivative of the reference, one basis column per axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Derivative {
    /// r itself.
    Position,
    /// ṙ.
    Velocity,
    /// r̈.
    Acceleration,
    /// r⃛.
    Jerk,
    /// The fourth derivative.
    Snap,
}

impl Derivative {
    /// Every derivative, in order.
    pub const ALL: [Derivative; 5] = [
        Derivative::Position,
        Derivative::Velocity,
        Derivative::Acceleration,
        Derivative::Jerk,
        Derivative::Snap,
    ];
    /// Its name as written in a config.
    pub fn name(self) -> &'static str {
        match self {
            Derivative::Position => "position",
            Derivative::Velocity => "velocity",
            Derivative::Acceleration => "acceleration",
            Derivative::Jerk => "jerk",
            Derivative::Snap => "snap",
        }
    }
    /// The central finite-difference stencil on r_{t−2} … r_{t+2}, times dt^order.
    fn stencil(self) -> ([f64; 5], i32) {
        match self {
            Derivative::Position => ([0.0, 0.0, 1.0, 0.0, 0.0], 0),
            Derivative::Velocity => ([0.0, -0.5, 0.0, 0.5, 0.0], 1),
            Derivative::Acceleration => ([0.0, 1.0, -2.0, 1.0, 0.0], 2),
            Derivative::Jerk => ([-0.5, 1.0, 0.0, -1.0, 0.5], 3),
            Derivative::Snap => ([1.0, -4.0, 6.0, -4.0, 1.0], 4),
        }
    }
}

/// One basis of u = Ψ(r) θ.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Basis {
    /// A derivative of the reference: input channel c gets the derivative of output c.
    Derivative(Derivative),
    /// Coulomb friction: input channel c gets sign(ṙ_c), the sign of output c's velocity
    /// (0 where it is exactly 0), one parameter per axis (the friction force).
    Coulomb,
    /// A user's column, given with every reference (N values), on one input channel.
    Column {
        /// The column's name (in each reference's data).
        name: String,
        /// The input channel it drives.
        channel: usize,
    },
}

/// The basis definition: what Ψ(r) is, saved with θ so that a learned feedforward is applied
/// to a new reference the way it was learned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasisSpec {
    /// The bases, in θ's order (a derivative contributes one parameter per axis).
    pub bases: Vec<Basis>,
    /// The sample time the derivatives are taken with, seconds.
    pub dt: f64,
    /// Input channels m.
    pub inputs: usize,
    /// Output channels p.
    pub outputs: usize,
}

impl BasisSpec {
    /// A basis definition for a plant with `inputs` = `outputs` channels (derivative bases
    /// pair input c with output c).
    ///
    /// # Errors
    /// No bases, a basis named twice, a non-positive `dt`, derivative bases on a plant with
    /// m ≠ p, a column on a channel that does not exist.
    pub fn new(
        bases: Vec<Basis>,
        dt: f64,
        inputs: usize,
        outputs: usize,
    ) -> Result<Self, LawError> {
        crate::law::positive("dt", dt)?;
        if bases.is_empty() {
            return Err(LawError::Unsupported(
                "no bases: u = Ψ(r) θ needs at least one".into(),
            ));
        }
        for (i, b) in bases.iter().enumerate() {
            if bases[..i].contains(b) {
                return Err(LawError::Unsupported(format!(
                    "basis {} is listed twice",
                    label(b, None)
                )));
            }
            match b {
                Basis::Derivative(_) | Basis::Coulomb if inputs != outputs => {
                    crate::law::require_square("a derivative basis", inputs, outputs)?
                }
                Basis::Column { channel, .. } if *channel >= inputs => {
                    return Err(LawError::Length {
                        what: "a basis column's channel",
                        found: *channel,
                        expected: inputs,
                    })
                }
                _ => {}
            }
        }
        Ok(Self {
            bases,
            dt,
            inputs,
            outputs,
        })
    }

    /// θ's length.
    pub fn n_params(&self) -> usize {
        self.bases
            .iter()
            .map(|b| match b {
                Basis::Derivative(_) | Basis::Coulomb => self.inputs,
                Basis::Column { .. } => 1,
            })
            .sum()
    }

    /// θ's entries by name, e.g. `velocity[0]` (axis 0), `friction` (a column).
    pub fn labels(&self) -> Vec<String> {
        self.bases
            .iter()
            .flat_map(|b| match b {
                Basis::Derivative(_) | Basis::Coulomb => {
                    (0..self.inputs).map(|c| label(b, Some(c))).collect()
                }
                Basis::Column { .. } => vec![label(b, None)],
            })
            .collect()
    }

    /// The user columns the bases need, by name.
    pub fn columns(&self) -> Vec<&str> {
        self.bases
            .iter()
            .filter_map(|b| match b {
                Basis::Column { name, .. } => Some(name.as_str()),
                Basis::Derivative(_) | Basis::Coulomb => None,
            })
            .collect()
    }

    /// Ψ(r): N·m × n_θ, time-major rows like every lifted input. `reference` is the lifted
    /// reference (N·p, output steps 1..N); its derivatives are central differences at the
    /// input samples t = 0..N−1, with the reference held at its first sample before it and at
    /// its last after it (references that start and end at rest). `columns` gives each user
    /// column's N values by name.
    ///
    /// # Errors
    /// A reference that is not N·p long for some N ≥ 1, a non-finite value, a user column
    /// missing or of another length.
    pub fn matrix(
        &self,
        reference: &[f64],
        columns: &[(String, Vec<f64>)],
    ) -> Result<Mat<f64>, LawError> {
        let (m, p) = (self.inputs, self.outputs);
        if reference.is_empty() || reference.len() % p != 0 {
            return Err(LawError::Length {
                what: "a basis reference (N·p values)",
                found: reference.len(),
                expected: p,
            });
        }
        if reference.iter().any(|v| !v.is_finite()) {
            return Err(LawError::InvalidParameter {
                what: "a basis reference sample",
                expected: "finite",
                value: f64::NAN,
            });
        }
        let n = reference.len() / p;
        let mut psi = Mat::<f64>::zeros(n * m, self.n_params());
        let mut col = 0;
        // r at input sample t ∈ 0..N: output step t is lifted row t − 1; step 0 is the start.
        let at = |t: isize, c: usize| -> f64 {
            let row = (t - 1).clamp(0, n as isize - 1) as usize;
            reference[row * p + c]
        };
        for b in &self.bases {
            match b {
                Basis::Derivative(d) => {
                    let (stencil, order) = d.stencil();
                    let scale = self.dt.powi(order);
                    for c in 0..m {
                        for t in 0..n {
                            let v: f64 = (0..5)
                                .map(|i| stencil[i] * at(t as isize + i as isize - 2, c))
                                .sum();
                            psi[(t * m + c, col)] = v / scale;
                        }
                        col += 1;
                    }
                }
                Basis::Coulomb => {
                    for c in 0..m {
                        for t in 0..n {
                            let v = at(t as isize + 1, c) - at(t as isize - 1, c);
                            // The sign of the central difference: exactly 0 at rest.
                            psi[(t * m + c, col)] = if v > 0.0 {
                                1.0
                            } else if v < 0.0 {
                                -1.0
                            } else {
                                0.0
                            };
                        }
                        col += 1;
                    }
                }
                Basis::Column { name, channel } => {
                    let values = columns
                        .iter()
                        .find(|(c, _)| c == name)
                        .map(|(_, v)| v)
                        .ok_or_else(|| {
                            LawError::Unsupported(format!(
                                "basis column `{name}` is not in the reference's data"
                            ))
                        })?;
                    if values.len() != n {
                        return Err(LawError::Length {
                            what: "a basis column (one value per step)",
                            found: values.len(),
                            expected: n,
                        });
                    }
                    for (t, v) in values.iter().enumerate() {
                        psi[(t * m + channel, col)] = *v;
                    }
                    col += 1;
                }
            }
        }
        Ok(psi)
    }

    /// u = Ψ θ.
    ///
    /// # Errors
    /// θ of another length than [`BasisSpec::n_params`].
    pub fn input(&self, psi: &Mat<f64>, theta: &[f64]) -> Result<Vec<f64>, LawError> {
        if theta.len() != psi.ncols() {
            return Err(LawError::Length {
                what: "θ",
                found: theta.len(),
                expected: psi.ncols(),
            });
        }
        Ok((0..psi.nrows())
            .map(|i| (0..psi.ncols()).map(|j| psi[(i, j)] * theta[j]).sum())
            .collect())
    }

    /// Checks that the bases are linearly independent on the given Ψ's (stacked): each θ
    /// entry must be identifiable from the training references.
    ///
    /// # Errors
    /// [`LawError::Unsupported`] naming the dependent bases (a zero column, or the two that
    /// weigh most in the null direction) and the rank.
    pub fn check_rank(&self, psis: &[Mat<f64>]) -> Result<(), LawError> {
        let k = self.n_params();
        let rows: usize = psis.iter().map(|p| p.nrows()).sum();
        let labels = self.labels();
        // Columns scaled to unit norm: the derivatives differ by orders of magnitude.
        let norms: Vec<f64> = (0..k)
            .map(|j| {
                psis.iter()
                    .map(|p| (0..p.nrows()).map(|i| p[(i, j)].powi(2)).sum::<f64>())
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        if let Some(j) = norms.iter().position(|n| !(n.is_finite() && *n > 0.0)) {
            return Err(LawError::Unsupported(format!(
                "the basis {} is zero on every training reference: θ cannot be learned for it (rank {} of {k})",
                labels[j],
                k - 1
            )));
        }
        let mut stacked = Mat::<f64>::zeros(rows, k);
        let mut r0 = 0;
        for p in psis {
            for i in 0..p.nrows() {
                for j in 0..k {
                    stacked[(r0 + i, j)] = p[(i, j)] / norms[j];
                }
            }
            r0 += p.nrows();
        }
        let svd = stacked
            .thin_svd()
            .map_err(|_| LawError::Factorization("SVD of the stacked basis".into()))?;
        let s = svd.S().column_vector();
        let largest = s[0];
        let rank = (0..k).filter(|&i| s[i] > 1e-9 * largest).count();
        if rank == k {
            return Ok(());
        }
        let v = svd.V().col(k - 1);
        let mut weight: Vec<(usize, f64)> = (0..k).map(|j| (j, v[j].abs())).collect();
        weight.sort_by(|a, b| b.1.total_cmp(&a.1));
        Err(LawError::Unsupported(format!(
            "the bases are linearly dependent on the training references (rank {rank} of {k}): {} and {} move together (σ_min/σ_max = {:.1e}); drop one, or train on references that tell them apart",
            labels[weight[0].0],
            labels[weight[1].0],
            s[k - 1] / largest
        )))
    }
}

fn label(b: &Basis, axis: Option<usize>) -> String {
    match (b, axis) {
        (Basis::Derivative(d), Some(c)) => format!("{}[{c}]", d.name()),
        (Basis::Derivative(d), None) => d.name().to_string(),
        (Basis::Coulomb, Some(c)) => format!("coulomb[{c}]"),
        (Basis::Coulomb, None) => "coulomb".to_string(),
        (Basis::Column { name, .. }, _) => name.clone(),
    }
}

/// The learned feedforward: θ with its basis definition, as saved with a result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feedforward {
    /// What Ψ(r) is.
    pub spec: BasisSpec,
    /// θ's entries by name ([`BasisSpec::labels`]).
    pub labels: Vec<String>,
    /// The learned parameters.
    pub theta: Vec<f64>,
}

/// Norm-optimal ILC in θ over a list of tasks (the module's formula).
pub struct BasisLaw {
    spec: BasisSpec,
    psi: Vec<Mat<f64>>,
    /// Φ_j = G_n Ψ_j.
    phi: Vec<Mat<f64>>,
    /// (Φ_jᵀΦ_j + w I).
    gram: Vec<Llt<f64>>,
    theta: Vec<f64>,
    gain: f64,
    n_outputs: usize,
}

impl BasisLaw {
    /// Designs the law: Φ_j = G_n Ψ_j for every task's Ψ_j (`psis`, in the order the trials
    /// visit them), θ_0 = 0.
    ///
    /// # Errors
    /// No task; a Ψ of another size than N·m × n_θ; bases that are linearly dependent on the
    /// tasks ([`BasisSpec::check_rank`]); a gain ≤ 0 or a weight < 0.
    pub fn design(
        nominal: &Nominal,
        spec: BasisSpec,
        psis: Vec<Mat<f64>>,
        gain: f64,
        weight: f64,
    ) -> Result<Self, LawError> {
        crate::law::positive("gain", gain)?;
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(LawError::InvalidParameter {
                what: "weight",
                expected: "finite and ≥ 0",
                value: weight,
            });
        }
        if psis.is_empty() {
            return Err(LawError::Length {
                what: "basis tasks",
                found: 0,
                expected: 1,
            });
        }
        let k = spec.n_params();
        if let Some(bad) = psis
            .iter()
            .find(|p| p.nrows() != nominal.n_inputs() || p.ncols() != k)
        {
            return Err(LawError::Length {
                what: "a task's Ψ rows (N·m)",
                found: bad.nrows(),
                expected: nominal.n_inputs(),
            });
        }
        spec.check_rank(&psis)?;
        let lifted =
            ilc_model::StateSpaceLifted::new(nominal.model(), nominal.n_steps(), nominal.x0())?;
        let (no, ni) = (nominal.n_outputs(), nominal.n_inputs());
        let mut phi = Vec::with_capacity(psis.len());
        let mut gram = Vec::with_capacity(psis.len());
        let mut y = vec![0.0; no];
        for p in &psis {
            let mut f = Mat::<f64>::zeros(no, k);
            for j in 0..k {
                let col: Vec<f64> = (0..ni).map(|i| p[(i, j)]).collect();
                lifted.apply(&col, &mut y)?;
                for (i, v) in y.iter().enumerate() {
                    f[(i, j)] = *v;
                }
            }
            let mut g = f.transpose() * &f;
            for j in 0..k {
                g[(j, j)] += weight;
            }
            // Scaled by the diagonal for the factorization's sake is not needed: the rank
            // check above bounds its conditioning on Ψ; Φ adds G's gain only.
            let llt = g.llt(Side::Lower).map_err(|e| {
                LawError::Factorization(format!(
                    "ΦᵀΦ of a task (the bases' responses on the nominal model are dependent): {e:?}"
                ))
            })?;
            phi.push(f);
            gram.push(llt);
        }
        Ok(Self {
            spec,
            psi: psis,
            phi,
            gram,
            theta: vec![0.0; k],
            gain,
            n_outputs: no,
        })
    }

    /// The current θ.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// The learned feedforward (θ with its basis definition).
    pub fn feedforward(&self) -> Feedforward {
        Feedforward {
            spec: self.spec.clone(),
            labels: self.spec.labels(),
            theta: self.theta.clone(),
        }
    }

    /// The input of task `j` for the current θ: Ψ_j θ.
    pub fn input(&self, task: usize) -> Vec<f64> {
        let p = &self.psi[task % self.psi.len()];
        self.spec.input(p, &self.theta).unwrap_or_default()
    }
}

impl LearningLaw for BasisLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let r = self.psi.len();
        trial.check_lengths(next, self.psi[0].nrows(), self.n_outputs)?;
        let j = trial.iteration % r;
        let e = faer::MatRef::from_column_major_slice(trial.e, trial.e.len(), 1);
        let mut step = self.phi[j].transpose() * e;
        self.gram[j].solve_in_place(&mut step);
        if (0..step.nrows()).any(|i| !step[(i, 0)].is_finite()) {
            return Err(LawError::InvalidParameter {
                what: "the θ update (from a non-finite error)",
                expected: "finite",
                value: f64::NAN,
            });
        }
        for (i, t) in self.theta.iter_mut().enumerate() {
            *t += self.gain * step[(i, 0)];
        }
        let u = self.input(trial.iteration + 1);
        next.copy_from_slice(&u);
        Ok(UpdateInfo::default())
    }

    fn memory(&self) -> serde_json::Value {
        serde_json::json!({ "theta": self.theta })
    }

    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        if memory.is_null() {
            return Ok(());
        }
        let theta: Vec<f64> = memory
            .get("theta")
            .and_then(|t| serde_json::from_value(t.clone()).ok())
            .ok_or_else(|| LawError::Unsupported("a stored basis memory without θ".into()))?;
        if theta.len() != self.theta.len() {
            return Err(LawError::Length {
                what: "stored θ",
                found: theta.len(),
                expected: self.theta.len(),
            });
        }
        self.theta = theta;
        Ok(())
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        map.insert(
            "feedforward".into(),
            serde_json::to_value(self.feedforward()).unwrap_or_default(),
        );
        map
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(bases: &[Derivative]) -> BasisSpec {
        BasisSpec::new(
            bases.iter().map(|d| Basis::Derivative(*d)).collect(),
            0.1,
            1,
            1,
        )
        .unwrap_or_else(|e| panic!("{e}"))
    }

    /// On a cubic the stencils are exact: ṙ = 3t², r̈ = 6t, r⃛ = 6, snap 0 (away from the
    /// held ends).
    #[test]
    fn derivatives_of_a_cubic_are_exact() {
        let dt = 0.1;
        let r: Vec<f64> = (1..=20).map(|k| (k as f64 * dt).powi(3)).collect();
        let s = spec(&Derivative::ALL);
        let psi = s.matrix(&r, &[]).unwrap_or_else(|e| panic!("{e}"));
        for t in 4..16 {
            let x = t as f64 * dt;
            assert!((psi[(t, 0)] - x.powi(3)).abs() < 1e-12);
            assert!((psi[(t, 1)] - (3.0 * x * x + dt * dt)).abs() < 1e-9); // + h²r⃛/6
            assert!((psi[(t, 2)] - 6.0 * x).abs() < 1e-9);
            assert!((psi[(t, 3)] - 6.0).abs() < 1e-7);
            assert!(psi[(t, 4)].abs() < 1e-5);
        }
    }

    /// sign(ṙ): +1 while the reference rises, −1 while it falls, 0 at rest (the held ends).
    #[test]
    fn coulomb_is_the_sign_of_the_velocity() {
        let r: Vec<f64> = (1..=10).map(|k| f64::from(5 - (k - 5_i32).abs())).collect();
        let s = BasisSpec::new(vec![Basis::Coulomb], 0.1, 1, 1).unwrap_or_else(|e| panic!("{e}"));
        let psi = s.matrix(&r, &[]).unwrap_or_else(|e| panic!("{e}"));
        let signs: Vec<f64> = (0..10).map(|t| psi[(t, 0)]).collect();
        // r at input samples t = 0..10: 1 (held), 1, 2, 3, 4, 5, 4, 3, 2, 1, 0.
        assert_eq!(
            signs,
            [0.0, 1.0, 1.0, 1.0, 1.0, 0.0, -1.0, -1.0, -1.0, -1.0]
        );
        assert_eq!(s.labels(), ["coulomb[0]"]);
    }

    #[test]
    fn dependent_bases_are_named() {
        // On a reference that is a straight ramp, acceleration and jerk vanish inside.
        let r: Vec<f64> = (1..=20).map(|k| k as f64).collect();
        let s = spec(&[Derivative::Position, Derivative::Velocity]);
        let psi = s.matrix(&r, &[]).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.check_rank(&[psi]).is_ok());
        let zero = vec![0.0; 20];
        let psi = s.matrix(&zero, &[]).unwrap_or_else(|e| panic!("{e}"));
        let err = s.check_rank(&[psi]).err().map(|e| e.to_string());
        assert!(
            err.as_deref()
                .is_some_and(|m| m.contains("position[0] is zero")),
            "{err:?}"
        );
        let twice = BasisSpec::new(
            vec![
                Basis::Derivative(Derivative::Position),
                Basis::Column {
                    name: "copy".into(),
                    channel: 0,
                },
            ],
            0.1,
            1,
            1,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        // The position basis at input sample t is r(t·dt), held at r(dt) for t = 0.
        let copy: Vec<f64> = (0..20).map(|t| 2.0 * r[t.max(1) - 1]).collect();
        let psi = twice
            .matrix(&r, &[("copy".into(), copy)])
            .unwrap_or_else(|e| panic!("{e}"));
        let err = twice.check_rank(&[psi]).err().map(|e| e.to_string());
        assert!(
            err.as_deref().is_some_and(|m| m.contains("rank 1 of 2")
                && m.contains("position[0]")
                && m.contains("copy")),
            "{err:?}"
        );
    }
}
