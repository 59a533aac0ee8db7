//! The plant a trial runs on: a black box from a lifted input to a measured lifted output.
//!
//! ```
//! use ilc_laws::{Plant, SimulatedPlant};
//! use ilc_model::{Discretization, StateSpace};
//! let actual = StateSpace::double_integrator_2d(0.8)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let mut plant = SimulatedPlant::new(&actual, 100, &[0.0; 4])?;
//! let mut y = vec![0.0; plant.n_outputs()];
//! plant.run(&vec![0.0; plant.n_inputs()], &mut y)?;
//! assert_eq!(plant.trials(), 1);
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::LawError;
use ilc_model::{LiftedOperator, OutputWindow, StateSpace, StateSpaceLifted};

/// A machine that repeats a trial: it maps a lifted input u to the measured lifted output y
/// over the trial's output window. Learning laws see only this, never the plant's model.
pub trait Plant: Send {
    /// Length of a lifted input (N·m).
    fn n_inputs(&self) -> usize;
    /// Length of a lifted output (N·p).
    fn n_outputs(&self) -> usize;
    /// Runs one trial and writes the measured output into `y`.
    ///
    /// # Errors
    /// [`LawError::Length`] for wrong slice lengths, [`LawError::Plant`] if the trial fails.
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), LawError>;
    /// How many trials have been run so far (the honest cost of a law).
    fn trials(&self) -> usize;
}

/// A simulated plant: y = G u + d computed by forward simulation (O(N·n²) per trial, no N²
/// memory). Stands for the real machine in studies of model mismatch.
#[derive(Debug, Clone)]
pub struct SimulatedPlant {
    lifted: StateSpaceLifted,
    trials: usize,
}

impl SimulatedPlant {
    /// The plant `sys` (discrete) over `n_steps` from `x0`.
    ///
    /// # Errors
    /// As [`StateSpaceLifted::new`].
    pub fn new(sys: &StateSpace, n_steps: usize, x0: &[f64]) -> Result<Self, LawError> {
        Ok(Self {
            lifted: StateSpaceLifted::new(sys, n_steps, x0)?,
            trials: 0,
        })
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
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), LawError> {
        self.lifted.apply(u, y)?;
        for (yi, di) in y.iter_mut().zip(self.lifted.free_response()) {
            *yi += di;
        }
        self.trials += 1;
        Ok(())
    }
    fn trials(&self) -> usize {
        self.trials
    }
}

/// A plant whose measured output carries white Gaussian noise of standard deviation
/// `sigma` (seeded, so a study is repeatable). Learning laws only ever see the noisy
/// measurement; judge them by the noise-free error of their final input.
///
/// ```
/// use ilc_laws::{NoisyPlant, Plant, SimulatedPlant};
/// use ilc_model::{Discretization, StateSpace};
/// let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
/// let mut plant = NoisyPlant::new(SimulatedPlant::new(&sys, 1000, &[0.0; 4])?, 0.01, 7)?;
/// let mut y = vec![0.0; 2000];
/// plant.run(&vec![0.0; 2000], &mut y)?;
/// let rms = (y.iter().map(|v| v * v).sum::<f64>() / 2000.0).sqrt();
/// assert!((rms - 0.01).abs() < 0.001);
/// # Ok::<(), ilc_laws::LawError>(())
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
    /// [`LawError::InvalidParameter`] for a negative or non-finite `sigma`.
    pub fn new(inner: P, sigma: f64, seed: u64) -> Result<Self, LawError> {
        let noise =
            rand_distr::Normal::new(0.0, sigma).map_err(|_| LawError::InvalidParameter {
                what: "noise standard deviation",
                expected: "finite and ≥ 0",
                value: sigma,
            })?;
        if !sigma.is_finite() {
            return Err(LawError::InvalidParameter {
                what: "noise standard deviation",
                expected: "finite and ≥ 0",
                value: sigma,
            });
        }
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
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), LawError> {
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
