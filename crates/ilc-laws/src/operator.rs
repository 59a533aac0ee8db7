//! The lifted matrices of a law's own update, found by asking the law: a law whose update is
//! a fixed linear map u_{k+1} = A u_k + B e_k (ILC-QP, norm-optimal, LQR, the L/Q filter, the
//! gradient on a nominal model) is probed with unit vectors, so that its iteration operator
//! on any plant G is formed from the code that runs, not from a formula beside it:
//!
//! - with A = I (no Q-filter) the error obeys e_{k+1} = (I − G B) e_k (d and the reference
//!   cancel), the [`Domain::Error`] operator;
//! - otherwise the input obeys u_{k+1} − u_∞ = (A − B G)(u_k − u_∞), the
//!   [`Domain::Input`] operator: a contraction makes u_k converge, to a fixed point whose
//!   error the operator does not bound (a Q-filter's bias).
//!
//! Laws that remember (Barzilai–Borwein), measure the plant (model-free) or are not linear
//! (active bounds, a QP solver's tolerance) are refused with the reason.
//!
//! ```
//! use ilc_laws::operator::{Domain, LinearUpdate};
//! use ilc_laws::{Design, Nominal, NormOptimalParams};
//! use ilc_model::{DenseLifted, Discretization, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let nominal = Nominal::new(zoh(1.0)?, 20, vec![0.0; 4])?;
//! let mut law = NormOptimalParams { q: 1.0, r: 1e-3, effort: 0.0 }.design(&nominal)?;
//! let update = LinearUpdate::probe(law.as_mut(), 40, 40)?;
//! let actual = DenseLifted::new(&zoh(0.8)?, 20, &[0.0; 4])?;
//! let (domain, m) = update.iteration(actual.matrix());
//! assert_eq!(domain, Domain::Error);
//! let norm = m.singular_values().unwrap()[0];
//! assert!(norm < 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::{LawError, LearningLaw, TrialView};
use faer::{Mat, MatRef};
use ilc_model::{Plant, PlantError};
use serde::Serialize;

/// Which quantity the iteration operator propagates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    /// e_{k+1} = M e_k: ‖M‖ ≤ 1 means the error never grows.
    Error,
    /// u_{k+1} − u_∞ = M (u_k − u_∞): ‖M‖ < 1 means the input converges (to a fixed point
    /// whose error may be larger than the first trial's).
    Input,
}

/// u_{k+1} = A u_k + B e_k, as probed.
#[derive(Debug, Clone)]
pub struct LinearUpdate {
    /// A (N·m × N·m); None when it is the identity (to 1e-12).
    pub input: Option<Mat<f64>>,
    /// B (N·m × N·p).
    pub error: Mat<f64>,
}

/// A plant that refuses every trial: a law that asks for one is model-free, and its update
/// is not a map of (u_k, e_k) alone.
struct NoTrials {
    n_inputs: usize,
    n_outputs: usize,
}

impl Plant for NoTrials {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    fn run(&mut self, _: &[f64], _: &mut [f64]) -> Result<(), PlantError> {
        Err(PlantError::trial(
            "the law measures the plant: its update is not a fixed map of (u_k, e_k)",
        ))
    }
    fn trials(&self) -> usize {
        0
    }
}

/// Relative tolerance of the linearity check (a QP solver's answer fails it).
const LINEAR_TOLERANCE: f64 = 1e-8;

impl LinearUpdate {
    /// Probes `law` with the unit vectors of u (n_inputs) and e (n_outputs), around u = 0,
    /// e = 0 (y = −e: the law sees a zero reference), then checks the map on a third,
    /// dense vector pair. Costs n_inputs + n_outputs + 2 updates.
    ///
    /// # Errors
    /// [`LawError::Unsupported`] when the law keeps memory between updates, measures the
    /// plant, or is not linear to 1e-8; the law's own error if an update fails.
    pub fn probe(
        law: &mut dyn LearningLaw,
        n_inputs: usize,
        n_outputs: usize,
    ) -> Result<Self, LawError> {
        let mut plant = NoTrials {
            n_inputs,
            n_outputs,
        };
        Self::probe_on(law, &mut plant)
    }

    /// As [`LinearUpdate::probe`], with the trials a model-free law asks for run on `plant`
    /// (a linear plant from rest): the update is then the law's on that plant, e.g. the
    /// measured gradient u + α G_plantᵀ e of a fixed-step model-free law.
    ///
    /// # Errors
    /// As [`LinearUpdate::probe`]; a failed trial of `plant`.
    pub fn probe_on(law: &mut dyn LearningLaw, plant: &mut dyn Plant) -> Result<Self, LawError> {
        let (n_inputs, n_outputs) = (plant.n_inputs(), plant.n_outputs());
        if !law.memory().is_null() {
            return Err(LawError::Unsupported(
                "the law keeps memory between updates (e.g. a Barzilai–Borwein step): its update is not a fixed linear map".into(),
            ));
        }
        let mut call = |u: &[f64], e: &[f64], out: &mut [f64]| -> Result<(), LawError> {
            let y: Vec<f64> = e.iter().map(|v| -v).collect();
            let view = TrialView {
                iteration: 1,
                u,
                y: &y,
                e,
                error_norm: e.iter().map(|v| v * v).sum::<f64>().sqrt(),
            };
            law.update(&view, plant, out)
                .map(|_| ())
                .map_err(|err| match err {
                    LawError::Plant(p) => LawError::Unsupported(p.to_string()),
                    other => other,
                })
        };
        let (zu, ze) = (vec![0.0; n_inputs], vec![0.0; n_outputs]);
        let mut base = vec![0.0; n_inputs];
        call(&zu, &ze, &mut base)?;
        let mut out = vec![0.0; n_inputs];
        let mut unit = vec![0.0; n_inputs.max(n_outputs)];
        let mut a = Mat::<f64>::zeros(n_inputs, n_inputs);
        for j in 0..n_inputs {
            unit[j] = 1.0;
            call(&unit[..n_inputs], &ze, &mut out)?;
            unit[j] = 0.0;
            for (i, (o, b)) in out.iter().zip(&base).enumerate() {
                a[(i, j)] = o - b;
            }
        }
        let mut b = Mat::<f64>::zeros(n_inputs, n_outputs);
        for j in 0..n_outputs {
            unit[j] = 1.0;
            call(&zu, &unit[..n_outputs], &mut out)?;
            unit[j] = 0.0;
            for (i, (o, c)) in out.iter().zip(&base).enumerate() {
                b[(i, j)] = o - c;
            }
        }
        // A third pair, dense and of mixed signs: a linear map must reproduce it.
        let wave = |n: usize, f: f64| -> Vec<f64> {
            (0..n).map(|i| ((i as f64 + 1.0) * f).sin()).collect()
        };
        let (u, e) = (wave(n_inputs, 0.37), wave(n_outputs, 0.61));
        call(&u, &e, &mut out)?;
        let predicted = &a * MatRef::from_column_major_slice(&u, n_inputs, 1)
            + &b * MatRef::from_column_major_slice(&e, n_outputs, 1);
        let scale = out.iter().map(|v| v.abs()).fold(1e-300, f64::max);
        let worst = (0..n_inputs)
            .map(|i| (out[i] - base[i] - predicted[(i, 0)]).abs())
            .fold(0.0, f64::max);
        if worst.is_nan() || worst > LINEAR_TOLERANCE * scale || !law.memory().is_null() {
            return Err(LawError::Unsupported(format!(
                "the law's update is not a fixed linear map of (u_k, e_k): off by {:.1e} relative on a test pair (active bounds, a solver's tolerance, or memory)",
                worst / scale
            )));
        }
        let identity = (0..n_inputs).all(|j| {
            (0..n_inputs).all(|i| (a[(i, j)] - f64::from(u8::from(i == j))).abs() <= 1e-12)
        });
        Ok(Self {
            input: (!identity).then_some(a),
            error: b,
        })
    }

    /// The iteration operator on the plant with lifted matrix `g` (N·p × N·m): I − G B in
    /// the error domain when A = I, else A − B G in the input domain.
    pub fn iteration(&self, g: MatRef<'_, f64>) -> (Domain, Mat<f64>) {
        match &self.input {
            None => (
                Domain::Error,
                Mat::<f64>::identity(g.nrows(), g.nrows()) - g * &self.error,
            ),
            Some(a) => (Domain::Input, a - &self.error * g),
        }
    }
}
