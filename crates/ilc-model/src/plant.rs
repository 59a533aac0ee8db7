//! The plant a trial runs on: a black box from a lifted input to a measured lifted output.
//!
//! The [`Plant`] trait is what a learning law and a trial loop see of the machine; the model
//! it was designed with is never consulted during a trial. [`SimulatedPlant`] stands for the
//! machine in studies of model mismatch, and `NoisyPlant` (cargo feature `noise`, on by
//! default) adds seeded measurement noise to any plant.
//!
//! ```
//! use ilc_model::plant::{Plant, SimulatedPlant};
//! use ilc_model::{Discretization, StateSpace};
//! let actual = StateSpace::double_integrator_2d(0.8)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let mut plant = SimulatedPlant::new(&actual, 100, &[0.0; 4])?;
//! let mut y = vec![0.0; plant.n_outputs()];
//! plant.run(&vec![0.0; plant.n_inputs()], &mut y)?;
//! assert_eq!(plant.trials(), 1);
//! # Ok::<(), ilc_model::plant::PlantError>(())
//! ```
use crate::{LiftedOperator, ModelError, OutputWindow, StateSpace, StateSpaceLifted};
use std::sync::Arc;
use thiserror::Error;

/// Why a plant could not run a trial.
///
/// A trial that runs but goes badly (a large or even non-finite error) is not an error: the
/// trial loop judges the measured output. An error means there is no measurement at all.
#[derive(Debug, Error, Clone)]
#[non_exhaustive]
pub enum PlantError {
    /// The model layer rejected something: a slice of the wrong length
    /// ([`ModelError::Dimension`]), a bad parameter, a model that cannot be lifted.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The trial could not be run: a hardware fault, a timeout, a safety stop, a lost
    /// connection. Build it with [`PlantError::trial`].
    #[error("plant trial failed: {0}")]
    Trial(Arc<dyn std::error::Error + Send + Sync + 'static>),
}

impl PlantError {
    /// A failed trial, from any error or message (`PlantError::trial("limit switch hit")`).
    pub fn trial(reason: impl Into<Box<dyn std::error::Error + Send + Sync + 'static>>) -> Self {
        Self::Trial(Arc::from(reason.into()))
    }
}

/// A machine that repeats a trial: it maps a lifted input u to the measured lifted output y
/// over the trial's output window. Learning laws see only this, never the plant's model.
///
/// # Contract
///
/// - **Lifted, time-major vectors.** `u` holds u_0 … u_{N−1} (N·m entries, input sample t at
///   `u[t·m .. (t+1)·m]`); `y` receives the *output window* y_r … y_{r+N−1} (N·p entries),
///   where r is the relative degree of the plant (the index of its first non-zero Markov
///   parameter; r = 1 for a strictly proper plant sampled with a zero-order hold). Block i
///   of `y` is output sample r + i, so input u_t first shows in block t — the block
///   lower-triangular lifted G the laws are designed for. The reference must be sampled on
///   the same window (`Reference::circle(.., nominal.window())`, [`crate::Reference`]).
/// - **Every trial starts from the nominal initial state x_0.** ILC learns a *repeating*
///   disturbance: the free response d in y = G u + d must be the same in every trial, so
///   the machine has to be reset (homed) between trials. A drifting x_0 shows as a
///   disturbance the laws cannot learn.
/// - **Linearity, for the model-free gradient law.** `GradientLaw` of `ilc-laws` measures
///   the gradient Gᵀe with an extra trial and uses y(u + v) − y(u) = G v: it assumes the plant
///   is linear (affine) in u over the range it is probed. The model-based laws only need the
///   plant to be close enough to their nominal model (a contraction check).
/// - **Lengths.** [`Plant::run`] is called with `u.len() == n_inputs()` and
///   `y.len() == n_outputs()`; reject anything else with [`ModelError::Dimension`] (through
///   [`PlantError::Model`]) rather than panicking. It overwrites all of `y`.
/// - **Count honestly.** [`Plant::trials`] counts every call of `run`, including the extra
///   trials a law spends measuring; it is the cost reported for a law.
///
/// # Why `Send`
///
/// A runner moves a designed law and its plant to a worker thread (the sweeps of `ilc-run`
/// run one scenario per rayon thread), and the trial loop takes `&mut dyn Plant`, which is
/// `Send` only if the plant is. A plant holding an `Rc`, a `RefCell` shared with the caller
/// or a raw hardware handle that is not `Send` does not compile as a `Plant`. Instead, own
/// the connection in the plant (it is moved, not shared), share it as
/// `Arc<Mutex<Connection>>`, or keep the device on one thread and talk to it over a
/// channel (`std::sync::mpsc::Sender` is `Send`).
///
/// ```compile_fail
/// use ilc_model::plant::{Plant, PlantError};
/// use std::rc::Rc;
/// struct Bench { handle: Rc<std::cell::RefCell<Vec<f64>>> } // Rc is not Send
/// impl Plant for Bench { // error[E0277]: `Rc<..>` cannot be sent between threads safely
///     fn n_inputs(&self) -> usize { 1 }
///     fn n_outputs(&self) -> usize { 1 }
///     fn run(&mut self, _: &[f64], _: &mut [f64]) -> Result<(), PlantError> { Ok(()) }
///     fn trials(&self) -> usize { 0 }
/// }
/// ```
///
/// # Example: a user plant
///
/// A one-axis motor with a hand-written simulation stands in for hardware here; a real
/// implementation would send `u` to the drive and read the encoder.
///
/// ```
/// use ilc_model::plant::{Plant, PlantError};
/// use ilc_model::ModelError;
///
/// /// y_{k+1} = a y_k + b u_k, measured from y_1 (relative degree 1), homed to y_0 = 0.
/// struct Motor { a: f64, b: f64, n_steps: usize, trials: usize }
///
/// impl Plant for Motor {
///     fn n_inputs(&self) -> usize { self.n_steps }
///     fn n_outputs(&self) -> usize { self.n_steps }
///     fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
///         if u.len() != self.n_steps || y.len() != self.n_steps {
///             return Err(ModelError::Dimension {
///                 what: "motor input/output",
///                 rows: u.len(),
///                 cols: 1,
///                 expected: format!("length {}", self.n_steps),
///             }
///             .into());
///         }
///         if u.iter().any(|v| v.abs() > 10.0) {
///             return Err(PlantError::trial("drive current limit exceeded"));
///         }
///         let mut x = 0.0; // every trial starts from the homed state
///         for (uk, yk) in u.iter().zip(y.iter_mut()) {
///             x = self.a * x + self.b * uk;
///             *yk = x;
///         }
///         self.trials += 1;
///         Ok(())
///     }
///     fn trials(&self) -> usize { self.trials }
/// }
///
/// let mut motor = Motor { a: 0.9, b: 0.1, n_steps: 50, trials: 0 };
/// let mut y = vec![0.0; 50];
/// motor.run(&[1.0; 50], &mut y)?;
/// assert!((y[0] - 0.1).abs() < 1e-15 && motor.trials() == 1);
/// assert!(matches!(motor.run(&[20.0; 50], &mut y), Err(PlantError::Trial(_))));
/// # Ok::<(), PlantError>(())
/// ```
pub trait Plant: Send {
    /// Length of a lifted input (N·m).
    fn n_inputs(&self) -> usize;
    /// Length of a lifted output (N·p).
    fn n_outputs(&self) -> usize;
    /// Runs one trial from x_0 and writes the measured output window into `y`.
    ///
    /// # Errors
    /// [`PlantError::Model`] (a [`ModelError::Dimension`]) for wrong slice lengths,
    /// [`PlantError::Trial`] if the trial could not be run.
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError>;
    /// How many trials have been run so far (the honest cost of a law).
    fn trials(&self) -> usize;
}

impl<P: Plant + ?Sized> Plant for Box<P> {
    fn n_inputs(&self) -> usize {
        (**self).n_inputs()
    }
    fn n_outputs(&self) -> usize {
        (**self).n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        (**self).run(u, y)
    }
    fn trials(&self) -> usize {
        (**self).trials()
    }
}

/// A simulated plant: y = G u + d computed by forward simulation (O(N·n²) per trial, no N²
/// memory). Stands for the real machine in studies of model mismatch.
#[derive(Debug, Clone)]
pub struct SimulatedPlant {
    lifted: StateSpaceLifted,
    offset: Option<Vec<f64>>,
    trials: usize,
}

impl SimulatedPlant {
    /// The plant `sys` (discrete) over `n_steps` from `x0`.
    ///
    /// # Errors
    /// As [`StateSpaceLifted::new`].
    pub fn new(sys: &StateSpace, n_steps: usize, x0: &[f64]) -> Result<Self, ModelError> {
        Ok(Self {
            lifted: StateSpaceLifted::new(sys, n_steps, x0)?,
            offset: None,
            trials: 0,
        })
    }
    /// Adds a fixed output `d` to every trial, y = G u + (free response) + d: e.g. a feedback
    /// loop's response to its reference when the learned signal is the other input.
    ///
    /// ```
    /// use ilc_model::{Plant, SimulatedPlant, StateSpace, TimeDomain};
    /// let sys = StateSpace::from_rows(&[vec![0.5]], &[vec![1.0]], &[vec![1.0]], None,
    ///                                 TimeDomain::Discrete { dt: 0.1 })?;
    /// let mut plant = SimulatedPlant::new(&sys, 2, &[0.0])?.with_offset(vec![1.0, 2.0])?;
    /// let mut y = [0.0; 2];
    /// plant.run(&[0.0; 2], &mut y).map_err(|_| ilc_model::ModelError::NoConvergence("run"))?;
    /// assert_eq!(y, [1.0, 2.0]);
    /// # Ok::<(), ilc_model::ModelError>(())
    /// ```
    ///
    /// # Errors
    /// [`ModelError::Dimension`] when `d` does not have one entry per lifted output.
    pub fn with_offset(mut self, d: Vec<f64>) -> Result<Self, ModelError> {
        crate::check_len("offset", &d, self.lifted.n_outputs())?;
        crate::check::finite_slice("offset", &d)?;
        self.offset = Some(d);
        Ok(self)
    }
    /// The output window (relative-degree shift) of this plant.
    pub fn window(&self) -> OutputWindow {
        self.lifted.window()
    }
}

impl Plant for SimulatedPlant {
    fn n_inputs(&self) -> usize {
        self.lifted.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.lifted.n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        self.lifted.apply(u, y)?;
        for (yi, di) in y.iter_mut().zip(self.lifted.free_response()) {
            *yi += di;
        }
        if let Some(d) = &self.offset {
            for (yi, di) in y.iter_mut().zip(d) {
                *yi += di;
            }
        }
        self.trials += 1;
        Ok(())
    }
    fn trials(&self) -> usize {
        self.trials
    }
}

/// An actuator's per-channel limits, validated: one bound per input channel (applied to
/// component i as ±`limits[i % len]`), or one for every channel. Shared by [`Saturating`] and
/// by anything else that drives a machine with limits (the MPC trial).
///
/// ```
/// use ilc_model::plant::InputLimit;
/// let l = InputLimit::new(&[2.0, 0.5])?;
/// let mut u = [3.0, -1.0, -5.0, 0.1];
/// l.clamp_in_place(&mut u);
/// assert_eq!(u, [2.0, -0.5, -2.0, 0.1]);
/// assert!(InputLimit::new(&[0.0]).is_err());
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct InputLimit {
    limits: Vec<f64>,
}

impl InputLimit {
    /// Validates `limits`.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a limit that is not finite and > 0,
    /// [`ModelError::Dimension`] for an empty list.
    pub fn new(limits: &[f64]) -> Result<Self, ModelError> {
        if let Some(&bad) = limits.iter().find(|l| !(l.is_finite() && **l > 0.0)) {
            return Err(ModelError::InvalidParameter {
                what: "input limit",
                expected: "finite and > 0",
                value: bad,
            });
        }
        if limits.is_empty() {
            return Err(ModelError::Dimension {
                what: "input limits",
                rows: 0,
                cols: 1,
                expected: "1 or one per input channel".into(),
            });
        }
        Ok(Self {
            limits: limits.to_vec(),
        })
    }
    /// The per-channel limits, as given.
    pub fn limits(&self) -> &[f64] {
        &self.limits
    }
    /// out_i = clamp(u_i, ±limit of its channel); NaN passes through (the plant's output shows
    /// it, the loop judges it).
    pub fn clamp(&self, u: &[f64], out: &mut [f64]) {
        let c = self.limits.len();
        for (i, (v, ui)) in out.iter_mut().zip(u).enumerate() {
            let l = self.limits[i % c];
            *v = if ui.is_nan() { *ui } else { ui.clamp(-l, l) };
        }
    }
    /// [`InputLimit::clamp`] in place.
    pub fn clamp_in_place(&self, u: &mut [f64]) {
        let c = self.limits.len();
        for (i, ui) in u.iter_mut().enumerate() {
            let l = self.limits[i % c];
            if !ui.is_nan() {
                *ui = ui.clamp(-l, l);
            }
        }
    }
}

/// A plant behind a saturating actuator: every input component is clamped to
/// ±`limit` of its channel before it reaches the inner plant — the machine's actuator limit
/// (`input_limit` of `ilc-run`'s plant tables). The laws still see only the measurement.
///
/// `limits` holds one bound per input channel (m entries, applied to sample t's block
/// `u[t·m .. (t+1)·m]`), or one entry for every channel.
///
/// ```
/// use ilc_model::plant::{Plant, Saturating, SimulatedPlant};
/// use ilc_model::{Discretization, StateSpace};
/// let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
/// let inner = SimulatedPlant::new(&sys, 10, &[0.0; 4])?;
/// let mut plant = Saturating::new(inner, &[2.0])?;
/// let (mut y_big, mut y_two) = (vec![0.0; 20], vec![0.0; 20]);
/// plant.run(&[50.0; 20], &mut y_big)?; // the actuator applies 2, not 50
/// plant.run(&[2.0; 20], &mut y_two)?;
/// assert_eq!(y_big, y_two);
/// assert_eq!(plant.trials(), 2);
/// # Ok::<(), ilc_model::plant::PlantError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Saturating<P> {
    inner: P,
    limit: InputLimit,
    clamped: Vec<f64>,
}

impl<P: Plant> Saturating<P> {
    /// Wraps `inner` with the per-channel limits `limits` (each finite and > 0; one entry,
    /// or as many as the plant has input channels, which must divide `inner.n_inputs()`).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a limit that is not finite and > 0,
    /// [`ModelError::Dimension`] for an empty list or one whose length does not divide the
    /// lifted input length.
    pub fn new(inner: P, limits: &[f64]) -> Result<Self, ModelError> {
        let limit = InputLimit::new(limits)?;
        let n = inner.n_inputs();
        if n % limits.len() != 0 {
            return Err(ModelError::Dimension {
                what: "input limits",
                rows: limits.len(),
                cols: 1,
                expected: format!("1 or one per input channel (dividing {n})"),
            });
        }
        Ok(Self {
            inner,
            limit,
            clamped: vec![0.0; n],
        })
    }
    /// The per-channel limits.
    pub fn limits(&self) -> &[f64] {
        self.limit.limits()
    }
    /// The plant behind the actuator.
    pub fn inner_mut(&mut self) -> &mut P {
        &mut self.inner
    }
}

impl<P: Plant> Plant for Saturating<P> {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        crate::check_len("plant input", u, self.clamped.len()).map_err(|e| {
            ModelError::Dimension {
                what: e.what,
                rows: e.found,
                cols: 1,
                expected: format!("length {}", e.expected),
            }
        })?;
        self.limit.clamp(u, &mut self.clamped);
        self.inner.run(&self.clamped, y)
    }
    fn trials(&self) -> usize {
        self.inner.trials()
    }
}

#[cfg(feature = "noise")]
pub use noisy::NoisyPlant;

#[cfg(feature = "noise")]
mod noisy {
    use super::{Plant, PlantError};
    use crate::ModelError;

    /// A plant whose measured output carries white Gaussian noise of standard deviation
    /// `sigma` (seeded, so a study is repeatable). Learning laws only ever see the noisy
    /// measurement; judge them by the noise-free error of their final input.
    ///
    /// Needs the cargo feature `noise` (on by default), which pulls in `rand`,
    /// `rand_chacha` and `rand_distr`.
    ///
    /// ```
    /// use ilc_model::plant::{NoisyPlant, Plant, SimulatedPlant};
    /// use ilc_model::{Discretization, StateSpace};
    /// let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
    /// let mut plant = NoisyPlant::new(SimulatedPlant::new(&sys, 1000, &[0.0; 4])?, 0.01, 7)?;
    /// let mut y = vec![0.0; 2000];
    /// plant.run(&vec![0.0; 2000], &mut y)?;
    /// let rms = (y.iter().map(|v| v * v).sum::<f64>() / 2000.0).sqrt();
    /// assert!((rms - 0.01).abs() < 0.001);
    /// # Ok::<(), ilc_model::plant::PlantError>(())
    /// ```
    #[derive(Debug, Clone)]
    pub struct NoisyPlant<P> {
        inner: P,
        noise: rand_distr::Normal<f64>,
        rng: rand_chacha::ChaCha8Rng,
    }

    impl<P: Plant> NoisyPlant<P> {
        /// Wraps `inner`, adding N(0, sigma²) to every measured sample; `seed` fixes the noise.
        ///
        /// # Errors
        /// [`ModelError::InvalidParameter`] for a negative or non-finite `sigma`.
        pub fn new(inner: P, sigma: f64, seed: u64) -> Result<Self, ModelError> {
            let invalid = ModelError::InvalidParameter {
                what: "noise standard deviation",
                expected: "finite and ≥ 0",
                value: sigma,
            };
            if !sigma.is_finite() {
                return Err(invalid);
            }
            let noise = rand_distr::Normal::new(0.0, sigma).map_err(|_| invalid)?;
            Ok(Self {
                inner,
                noise,
                rng: rand::SeedableRng::seed_from_u64(seed),
            })
        }
        /// The noise-free plant inside.
        pub fn inner_mut(&mut self) -> &mut P {
            &mut self.inner
        }
    }

    impl<P: Plant> Plant for NoisyPlant<P> {
        fn n_inputs(&self) -> usize {
            self.inner.n_inputs()
        }
        fn n_outputs(&self) -> usize {
            self.inner.n_outputs()
        }
        fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
            use rand::Rng;
            self.inner.run(u, y)?;
            for v in y.iter_mut() {
                *v += self.rng.sample(self.noise);
            }
            Ok(())
        }
        fn trials(&self) -> usize {
            self.inner.trials()
        }
    }
}
