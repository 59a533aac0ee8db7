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
