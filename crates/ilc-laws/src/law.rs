//! The learning-law interface: design once from the nominal model, then update per trial.
use crate::LawError;
use ilc_model::plant::Plant;
use ilc_model::{DenseLifted, ModelError, OutputWindow, StateSpace};
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

/// Laws that pair each input channel with one output channel (a square G, the time-reversal
/// adjoint, a per-channel L(q)) need m = p; `why` says what needs it.
pub(crate) fn require_square(why: &str, inputs: usize, outputs: usize) -> Result<(), LawError> {
    if inputs == outputs {
        Ok(())
    } else {
        Err(LawError::Unsupported(format!(
            "{why} needs as many inputs as outputs (got {inputs} inputs, {outputs} outputs)"
        )))
    }
}

/// `value` if it is finite and > 0, else [`LawError::InvalidParameter`] naming `what`: the
/// check of every weight, gain and step of the laws.
pub(crate) fn positive(what: &'static str, value: f64) -> Result<f64, LawError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(LawError::InvalidParameter {
            what,
            expected: if value.is_finite() {
                "> 0"
            } else {
                "a finite number > 0"
            },
            value,
        })
    }
}

/// `value` if finite (any sign).
pub(crate) fn finite(what: &'static str, value: f64) -> Result<f64, LawError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(LawError::InvalidParameter {
            what,
            expected: "finite",
            value,
        })
    }
}

/// `value` if finite and ≥ 0.
pub(crate) fn non_negative(what: &'static str, value: f64) -> Result<f64, LawError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(LawError::InvalidParameter {
            what,
            expected: "a finite number ≥ 0",
            value,
        })
    }
}

/// Every entry of a per-channel parameter > 0 (`finite`: and finite).
pub(crate) fn positive_entries(
    what: &'static str,
    values: &[f64],
    finite: bool,
) -> Result<(), LawError> {
    match values
        .iter()
        .position(|&x| x.is_nan() || x <= 0.0 || (finite && x.is_infinite()))
    {
        None => Ok(()),
        Some(index) => Err(LawError::InvalidEntry {
            what,
            index,
            expected: if values[index].is_infinite() {
                "a finite number > 0"
            } else {
                "> 0"
            },
            value: values[index],
        }),
    }
}

/// linfa's `ParamGuard`: a law's parameters are range-checked here, once, for every caller —
/// the law's own design, the TOML runner (which names the key and the line) and the Python
/// package. Defaults come from each parameter type's `Default`.
///
/// ```
/// use ilc_laws::{Checked, InverseParams, LawError};
/// let bad = InverseParams { gain: -1.0, ..InverseParams::default() };
/// assert!(matches!(bad.check(), Err(LawError::InvalidParameter { what: "gain", .. })));
/// assert_eq!(bad.check().unwrap_err().to_string(), "gain must be > 0, got -1");
/// assert!(InverseParams::default().check().is_ok());
/// ```
pub trait Checked {
    /// Checks every parameter that does not depend on the model (the model-dependent
    /// checks, e.g. one bound per input channel, are the design's).
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] or [`LawError::InvalidEntry`], named by the parameter's
    /// TOML key.
    fn check(&self) -> Result<(), LawError>;
}

/// The last trial, as a law sees it.
#[derive(Debug, Clone, Copy)]
pub struct TrialView<'a> {
    /// Iteration index k (0 for the initial input).
    pub iteration: usize,
    /// The input u_k that was applied.
    pub u: &'a [f64],
    /// The measured output y_k.
    pub y: &'a [f64],
    /// The error e_k = y_ref − y_k.
    pub e: &'a [f64],
    /// ‖e_k‖₂.
    pub error_norm: f64,
}

impl TrialView<'_> {
    /// Checks the lengths of the trial's vectors (`u` against `n_inputs`, `y` and `e`
    /// against `n_outputs`) and of the output buffer `next` (`n_inputs`): the prologue of every
    /// [`LearningLaw::update`], for laws written outside this crate too.
    ///
    /// # Errors
    /// [`LawError::Length`] naming the first vector that does not fit.
    pub fn check_lengths(
        &self,
        next: &[f64],
        n_inputs: usize,
        n_outputs: usize,
    ) -> Result<(), LawError> {
        for (what, found, expected) in [
            ("trial input u_k", self.u.len(), n_inputs),
            ("trial output y_k", self.y.len(), n_outputs),
            ("trial error e_k", self.e.len(), n_outputs),
            ("next input", next.len(), n_inputs),
        ] {
            if found != expected {
                return Err(LawError::Length {
                    what,
                    found,
                    expected,
                });
            }
        }
        Ok(())
    }
}

/// next = u + Δu (or u − Δu with `subtract`), the last step of the additive laws.
pub(crate) fn apply_step(next: &mut [f64], u: &[f64], delta: &[f64], subtract: bool) {
    let pairs = next.iter_mut().zip(u).zip(delta);
    if subtract {
        pairs.for_each(|((n, u), d)| *n = u - d);
    } else {
        pairs.for_each(|((n, u), d)| *n = u + d);
    }
}

/// What an update did, beyond the new input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateInfo {
    /// Plant trials the update itself ran (e.g. the model-free law's adjoint trial).
    pub extra_trials: usize,
    /// The step size used, for step-size laws.
    pub step: Option<f64>,
    /// Interior-point iterations, for QP-based updates.
    pub qp_iterations: Option<u32>,
}

/// A designed learning law (argmin's `next_iter` in the trial domain): it holds its
/// parameters and caches; the loop, the stopping rules and the history are the caller's.
pub trait LearningLaw: Send {
    /// Writes u_{k+1} into `next` from the last trial. `plant` is there for laws that
    /// measure what they need (model-free); they report the trials spent in [`UpdateInfo`].
    ///
    /// # Errors
    /// [`LawError`] when the update cannot be computed (the loop reports it as failed).
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError>;

    /// What the law remembers between updates (e.g. the Barzilai–Borwein step's previous
    /// gradient and input), so that a loop stopped in one process resumes in another with a
    /// freshly designed law ([`crate::Session`], `ilc learn`). `Null` for a law whose update
    /// depends on the last trial alone (the default).
    fn memory(&self) -> serde_json::Value {
        serde_json::Value::Null
    }

    /// Takes back what [`LearningLaw::memory`] returned; `Null` leaves a law as designed.
    ///
    /// # Errors
    /// [`LawError::Unsupported`] for a memory this law cannot have written.
    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        if memory.is_null() {
            Ok(())
        } else {
            Err(LawError::Unsupported(
                "this law keeps no memory between updates, but a stored one was given".into(),
            ))
        }
    }

    /// What the law recorded for the run's summary, by name (e.g. the constrained law's
    /// `qp_solves`); nothing by default.
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }

    /// A copy of the law in its present state, so that runs on many plants at once share
    /// one design (the Monte Carlo noise streams: one Cholesky factor instead of one per
    /// stream); None (the default): design it again for each.
    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        None
    }
}

/// A boxed law is a law, so `TrialLoop::run(&mut law, ..)` works with the
/// `Box<dyn LearningLaw>` that [`Design::design`] returns (as does `law.as_mut()`).
impl<L: LearningLaw + ?Sized> LearningLaw for Box<L> {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        (**self).update(trial, plant, next)
    }
    fn memory(&self) -> serde_json::Value {
        (**self).memory()
    }
    fn restore(&mut self, memory: &serde_json::Value) -> Result<(), LawError> {
        (**self).restore(memory)
    }
    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        (**self).report()
    }
    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        (**self).clone_law()
    }
}

/// linfa's params → model step: a law's parameters plus the nominal model give a ready law,
/// with its factorizations built once.
pub trait Design {
    /// Builds the law for the nominal model.
    ///
    /// # Errors
    /// [`LawError`] for invalid parameters or a nominal model the law cannot use.
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError>;
}

/// The nominal (design) model of a trial: the discrete state space, the trial length and
/// x_0; the dense lifted G is built on first use only, so matrix-free laws never pay O(N²).
#[derive(Debug)]
pub struct Nominal {
    model: StateSpace,
    n_steps: usize,
    x0: Vec<f64>,
    window: OutputWindow,
    dense: OnceLock<Result<DenseLifted, ModelError>>,
}

impl Nominal {
    /// The nominal model `model` (discrete) lifted over `n_steps` from `x0`.
    ///
    /// # Errors
    /// [`ModelError`] for a continuous model, a wrong `x0` or no input-to-output path.
    pub fn new(model: StateSpace, n_steps: usize, x0: Vec<f64>) -> Result<Self, LawError> {
        let window = ilc_model::StateSpaceLifted::new(&model, n_steps, &x0)?.window();
        Ok(Self {
            model,
            n_steps,
            x0,
            window,
            dense: OnceLock::new(),
        })
    }
    /// The discrete nominal model.
    pub fn model(&self) -> &StateSpace {
        &self.model
    }
    /// Trial length N.
    pub fn n_steps(&self) -> usize {
        self.n_steps
    }
    /// The initial state x_0.
    pub fn x0(&self) -> &[f64] {
        &self.x0
    }
    /// The output window (relative-degree shift).
    pub fn window(&self) -> OutputWindow {
        self.window
    }
    /// Lifted input length N·m.
    pub fn n_inputs(&self) -> usize {
        self.n_steps * self.model.n_inputs()
    }
    /// Lifted output length N·p.
    pub fn n_outputs(&self) -> usize {
        self.n_steps * self.model.n_outputs()
    }
    /// The dense lifted G of the nominal model, built once on first call.
    ///
    /// # Errors
    /// [`ModelError`] if the lifting fails.
    pub fn dense(&self) -> Result<&DenseLifted, LawError> {
        self.dense
            .get_or_init(|| DenseLifted::new(&self.model, self.n_steps, &self.x0))
            .as_ref()
            .map_err(|e| LawError::Model(e.clone()))
    }
}
