//! Recorded trials (u_k, y_k) of one machine over the same window, time-major.
use crate::IdentError;
use serde::{Deserialize, Serialize};

/// One trial: the lifted input u (N·m values, time-major) and the measured output y (N·p
/// values) on the output window (`y[i]` is the output at step i + first output step).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// u_0 … u_{N−1}, m values per step.
    pub u: Vec<f64>,
    /// The N outputs of the window, p values per step.
    pub y: Vec<f64>,
}

/// Trials of one machine, checked when added: the same N, m, p for all, finite values.
///
/// ```
/// use ilc_ident::Trials;
/// let mut trials = Trials::new(3, 1, 1)?;
/// trials.push(vec![1.0, 0.0, 0.0], vec![0.5, 0.25, 0.125])?;
/// assert_eq!(trials.len(), 1);
/// assert!(trials.push(vec![1.0, 0.0], vec![0.0; 3]).is_err()); // 2 values for N = 3
/// # Ok::<(), ilc_ident::IdentError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trials {
    n_steps: usize,
    inputs: usize,
    outputs: usize,
    first_output_step: usize,
    trials: Vec<Trial>,
}

impl Trials {
    /// No trials yet, for a window of `n_steps` with `inputs` (m) and `outputs` (p) channels
    /// whose first output step is 1 (the relative degree of a ZOH plant without
    /// feedthrough; change it with [`Trials::with_first_output_step`]).
    ///
    /// # Errors
    /// [`IdentError::Setting`] when a size is 0.
    pub fn new(n_steps: usize, inputs: usize, outputs: usize) -> Result<Self, IdentError> {
        for (what, v) in [
            ("n_steps", n_steps),
            ("inputs", inputs),
            ("outputs", outputs),
        ] {
            if v == 0 {
                return Err(IdentError::Setting {
                    what,
                    expected: "at least 1, got 0".into(),
                });
            }
        }
        Ok(Self {
            n_steps,
            inputs,
            outputs,
            first_output_step: 1,
            trials: Vec::new(),
        })
    }

    /// The step of the window's first output (`y[0]` is the output at this step): the Markov
    /// block H_r with r = this step is the first one identified.
    pub fn with_first_output_step(mut self, step: usize) -> Self {
        self.first_output_step = step;
        self
    }

    /// Adds a trial.
    ///
    /// # Errors
    /// [`IdentError::Length`] or [`IdentError::NotFinite`], naming the trial, the signal, the
    /// step and the channel.
    pub fn push(&mut self, u: Vec<f64>, y: Vec<f64>) -> Result<(), IdentError> {
        let trial = self.trials.len();
        for (what, v, width) in [("u", &u, self.inputs), ("y", &y, self.outputs)] {
            let expected = self.n_steps * width;
            if v.len() != expected {
                let channels = if what == "u" { "inputs" } else { "outputs" };
                return Err(IdentError::Length {
                    trial,
                    what,
                    found: v.len(),
                    expected,
                    shape: format!("N = {} steps × {width} {channels}", self.n_steps),
                });
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(IdentError::NotFinite {
                    trial,
                    what,
                    step: i / width,
                    channel: i % width,
                    value: v[i],
                });
            }
        }
        self.trials.push(Trial { u, y });
        Ok(())
    }

    /// The trials, in the order added.
    pub fn trials(&self) -> &[Trial] {
        &self.trials
    }
    /// How many trials.
    pub fn len(&self) -> usize {
        self.trials.len()
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.trials.is_empty()
    }
    /// N.
    pub fn n_steps(&self) -> usize {
        self.n_steps
    }
    /// m.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// p.
    pub fn outputs(&self) -> usize {
        self.outputs
    }
    /// The first output step r of the window.
    pub fn first_output_step(&self) -> usize {
        self.first_output_step
    }

    /// The contrasts that carry G: the trials themselves when the free response d is known
    /// to be zero, else orthonormal (Helmert) combinations orthogonal to the mean, which
    /// remove d exactly and keep white measurement noise white with the same σ.
    pub(crate) fn contrasts(&self, free_response_zero: bool) -> Vec<Trial> {
        if free_response_zero {
            return self.trials.clone();
        }
        let k = self.trials.len();
        (1..k)
            .map(|s| {
                // Column s of the Helmert basis: 1/√(s(s+1)) on trials 0..s, −s/√(s(s+1)) on s.
                let scale = 1.0 / ((s * (s + 1)) as f64).sqrt();
                let combine = |pick: fn(&Trial) -> &Vec<f64>| {
                    let mut out = vec![0.0; pick(&self.trials[0]).len()];
                    for (t, trial) in self.trials.iter().enumerate().take(s + 1) {
                        let w = if t < s { scale } else { -(s as f64) * scale };
                        for (o, x) in out.iter_mut().zip(pick(trial)) {
                            *o += w * x;
                        }
                    }
                    out
                };
                Trial {
                    u: combine(|t| &t.u),
                    y: combine(|t| &t.y),
                }
            })
            .collect()
    }
}
