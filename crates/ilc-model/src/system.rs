//! Linear time-invariant state-space models and their time-domain simulation.
//!
//! ```
//! use ilc_model::{StateSpace, Discretization};
//! // The seed's planar double integrator, nominal velocity gain 1, sampled with ZOH.
//! let plant = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! assert_eq!((plant.n_states(), plant.n_inputs(), plant.n_outputs()), (4, 2, 2));
//! let sim = plant.simulate(&[0.0; 4], &[1.0, 0.0])?; // one step of a_x = 1
//! assert!((sim.state(1)[0] - 0.05_f64.powi(2) / 2.0).abs() < 1e-15);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::ModelError;
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// Whether a model is a differential or a difference equation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TimeDomain {
    /// ẋ = A x + B u.
    Continuous,
    /// x_{k+1} = A x_k + B u_k with sample time `dt` seconds.
    Discrete {
        /// Sample time in seconds.
        dt: f64,
    },
}

/// A validated LTI model (A, B, C, D): finite entries and consistent dimensions.
#[derive(Debug, Clone)]
pub struct StateSpace {
    a: Mat<f64>,
    b: Mat<f64>,
    c: Mat<f64>,
    d: Mat<f64>,
    domain: TimeDomain,
}

/// States and outputs of a simulated trial, time-major.
#[derive(Debug, Clone)]
pub struct Simulation {
    n_steps: usize,
    n_states: usize,
    n_outputs: usize,
    states: Vec<f64>,
    outputs: Vec<f64>,
}

impl Simulation {
    /// Number of simulated steps N (states x_0..x_N are stored).
    pub fn n_steps(&self) -> usize {
        // Stored, not derived from `states.len()`, which is 0 for a static gain (n = 0).
        self.n_steps
    }
    /// x_k, for k in 0..=N.
    pub fn state(&self, k: usize) -> &[f64] {
        &self.states[k * self.n_states..(k + 1) * self.n_states]
    }
    /// y_k = C x_k + D u_k, for k in 0..=N (u_N is taken as zero).
    pub fn output(&self, k: usize) -> &[f64] {
        &self.outputs[k * self.n_outputs..(k + 1) * self.n_outputs]
    }
    /// All states, time-major: [x_0; x_1; …; x_N].
    pub fn states(&self) -> &[f64] {
        &self.states
    }
    /// All outputs, time-major: [y_0; y_1; …; y_N].
    pub fn outputs(&self) -> &[f64] {
        &self.outputs
    }
}

impl StateSpace {
    /// Builds and validates a model. `d` may be `None` for a strictly proper model (D = 0).
    ///
    /// # Errors
    /// [`ModelError::Dimension`] if A is not square or B, C, D disagree with it,
    /// [`ModelError::NonFinite`] for a NaN or infinite entry, and
    /// [`ModelError::InvalidParameter`] for a sample time that is not finite and positive.
    pub fn new(
        a: Mat<f64>,
        b: Mat<f64>,
        c: Mat<f64>,
        d: Option<Mat<f64>>,
        domain: TimeDomain,
    ) -> Result<Self, ModelError> {
        let n = a.nrows();
        check::shape("A", a.as_ref(), n, n)?;
        let m = b.ncols();
        check::shape("B", b.as_ref(), n, m)?;
        let p = c.nrows();
        check::shape("C", c.as_ref(), p, n)?;
        let d = d.unwrap_or_else(|| Mat::zeros(p, m));
        check::shape("D", d.as_ref(), p, m)?;
        for (what, mat) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
            check::finite_mat(what, mat.as_ref())?;
        }
        if let TimeDomain::Discrete { dt } = domain {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(ModelError::InvalidParameter {
                    what: "dt",
                    expected: "finite and > 0",
                    value: dt,
                });
            }
        }
        Ok(Self { a, b, c, d, domain })
    }

    /// Builds a model from row-major nested slices (convenient for configs and tests).
    ///
    /// ```
    /// use ilc_model::{StateSpace, TimeDomain};
    /// let sys = StateSpace::from_rows(&[vec![0.9]], &[vec![1.0]], &[vec![1.0]], None,
    ///                                 TimeDomain::Discrete { dt: 0.1 })?;
    /// assert_eq!(sys.n_states(), 1);
    /// # Ok::<(), ilc_model::ModelError>(())
    /// ```
    ///
    /// # Errors
    /// As [`StateSpace::new`], plus [`ModelError::Dimension`] for ragged rows.
    pub fn from_rows(
        a: &[Vec<f64>],
        b: &[Vec<f64>],
        c: &[Vec<f64>],
        d: Option<&[Vec<f64>]>,
        domain: TimeDomain,
    ) -> Result<Self, ModelError> {
        Self::new(
            mat_from_rows("A", a)?,
            mat_from_rows("B", b)?,
            mat_from_rows("C", c)?,
            d.map(|d| mat_from_rows("D", d)).transpose()?,
            domain,
        )
    }

    /// The seed plant: a planar double integrator with state (p_x, v_x, p_y, v_y), input
    /// (a_x, a_y) and output (p_x, p_y); the velocity gain `m` sits at `A[(0, 1)]` and
    /// `A[(2, 3)]` (nominal model m = 1, the seed's actual plant m = 0.8). Continuous time.
    ///
    /// # Errors
    /// [`ModelError::NonFinite`] if `velocity_gain` is not finite.
    pub fn double_integrator_2d(velocity_gain: f64) -> Result<Self, ModelError> {
        let mut a = Mat::zeros(4, 4);
        a[(0, 1)] = velocity_gain;
        a[(2, 3)] = velocity_gain;
        let mut b = Mat::zeros(4, 2);
        b[(1, 0)] = 1.0;
        b[(3, 1)] = 1.0;
        let mut c = Mat::zeros(2, 4);
        c[(0, 0)] = 1.0;
        c[(1, 2)] = 1.0;
        Self::new(a, b, c, None, TimeDomain::Continuous)
    }

    /// The state matrix A.
    pub fn a(&self) -> MatRef<'_, f64> {
        self.a.as_ref()
    }
    /// The input matrix B.
    pub fn b(&self) -> MatRef<'_, f64> {
        self.b.as_ref()
    }
    /// The output matrix C.
    pub fn c(&self) -> MatRef<'_, f64> {
        self.c.as_ref()
    }
    /// The feedthrough matrix D.
    pub fn d(&self) -> MatRef<'_, f64> {
        self.d.as_ref()
    }
    /// Continuous or discrete (with its sample time).
    pub fn domain(&self) -> TimeDomain {
        self.domain
    }
    /// The sample time, for a discrete model.
    pub fn dt(&self) -> Option<f64> {
        match self.domain {
            TimeDomain::Discrete { dt } => Some(dt),
            TimeDomain::Continuous => None,
        }
    }
    /// Number of states n.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs m.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The model restricted to the inputs `cols` (the columns of B and D): one channel of a
    /// multi-input model, with the same states and outputs.
    ///
    /// ```
    /// use ilc_model::{StateSpace, TimeDomain};
    /// let two = StateSpace::from_rows(&[vec![0.5]], &[vec![1.0, 2.0]], &[vec![1.0]], None,
    ///                                 TimeDomain::Discrete { dt: 0.1 })?;
    /// assert_eq!(two.input_columns(1..2)?.b()[(0, 0)], 2.0);
    /// # Ok::<(), ilc_model::ModelError>(())
    /// ```
    ///
    /// # Errors
    /// [`ModelError::Dimension`] for a range beyond the inputs.
    pub fn input_columns(&self, cols: std::ops::Range<usize>) -> Result<Self, ModelError> {
        if cols.end > self.n_inputs() || cols.start > cols.end {
            return Err(ModelError::Dimension {
                what: "input columns",
                rows: cols.end,
                cols: 1,
                expected: format!("a range within 0..{}", self.n_inputs()),
            });
        }
        let w = cols.end - cols.start;
        let b = Mat::from_fn(self.n_states(), w, |i, j| self.b[(i, cols.start + j)]);
        let d = Mat::from_fn(self.n_outputs(), w, |i, j| self.d[(i, cols.start + j)]);
        Self::new(self.a.clone(), b, self.c.clone(), Some(d), self.domain)
    }

    /// The eigenvalue of A of largest modulus (discrete) or largest real part
    /// (continuous) — the pole that decides stability — or None without states.
    ///
    /// # Errors
    /// [`ModelError::NoConvergence`] when the eigenvalue solver fails.
    pub fn dominant_pole(&self) -> Result<Option<faer::c64>, ModelError> {
        if self.n_states() == 0 {
            return Ok(None);
        }
        let ev = self
            .a
            .eigenvalues()
            .map_err(|_| ModelError::NoConvergence("eigenvalues of A"))?;
        let key = |z: &faer::c64| match self.domain {
            TimeDomain::Continuous => z.re,
            TimeDomain::Discrete { .. } => z.norm(),
        };
        Ok(ev.into_iter().max_by(|a, b| key(a).total_cmp(&key(b))))
    }

    pub(crate) fn require_discrete(&self, operation: &'static str) -> Result<f64, ModelError> {
        self.dt().ok_or(ModelError::WrongTimeDomain {
            operation,
            expected: "discrete",
        })
    }

    /// A^{r−1}B (B itself for r ≤ 1): the input matrix through which input t first reaches
    /// the output, at sample t + r — what every relative-degree-r lifting and inversion
    /// recursion steps with.
    pub fn lead_input(&self, r: usize) -> Mat<f64> {
        let mut b = self.b.to_owned();
        for _ in 1..r {
            b = &self.a * &b;
        }
        b
    }

    /// The Markov parameters h_0 = D, h_k = C A^{k−1} B for k = 1..count−1 of a discrete model.
    ///
    /// # Errors
    /// [`ModelError::WrongTimeDomain`] for a continuous model.
    pub fn markov_parameters(&self, count: usize) -> Result<Vec<Mat<f64>>, ModelError> {
        self.require_discrete("markov_parameters")?;
        let mut out = Vec::with_capacity(count);
        if count == 0 {
            return Ok(out);
        }
        out.push(self.d.clone());
        let mut ab = self.b.clone();
        for _ in 1..count {
            out.push(&self.c * &ab);
            ab = &self.a * &ab;
        }
        Ok(out)
    }

    /// The relative degree r: the index of the first non-zero Markov parameter
    /// (0 if D ≠ 0, 1 if C·B ≠ 0, …). Lifting pairs u_k with y_{k+r}.
    ///
    /// A parameter counts as zero when it is below 1e-13 of the scale ‖C‖·‖A‖^{k−1}·‖B‖
    /// (max norms), so that round-off in a discretization does not fake a direct path.
    ///
    /// # Errors
    /// [`ModelError::WrongTimeDomain`] for a continuous model and
    /// [`ModelError::NoInputToOutput`] when all of D, CB, …, CA^{n−1}B vanish.
    pub fn relative_degree(&self) -> Result<usize, ModelError> {
        let n = self.n_states();
        let markov = self.markov_parameters(n + 1)?;
        let (na, nb, nc) = (
            self.a.norm_max().max(1.0),
            self.b.norm_max(),
            self.c.norm_max(),
        );
        for (k, h) in markov.iter().enumerate() {
            let scale = if k == 0 {
                self.d.norm_max()
            } else {
                nc * nb * na.powi(k as i32 - 1)
            };
            let size = h.norm_max();
            if size > 0.0 && size > 1e-13 * scale {
                return Ok(k);
            }
        }
        Err(ModelError::NoInputToOutput {
            checked: n.saturating_sub(1),
        })
    }

    /// One step of a discrete model, x⁺ = A x + B u, written into `x_next` — the one state
    /// update that simulation, the simulated plants and MPC's closed loop share.
    ///
    /// The lengths are the caller's contract (n, m, n); entries beyond them are ignored.
    pub fn step_into(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        for (i, xi) in x_next.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (j, xj) in x.iter().enumerate() {
                acc += self.a[(i, j)] * xj;
            }
            for (j, uj) in u.iter().enumerate() {
                acc += self.b[(i, j)] * uj;
            }
            *xi = acc;
        }
    }

    /// The output y = C x + D u written into `y`; with `u = None` the feedthrough is left out
    /// (the output measured before the next input is chosen).
    pub fn output_into(&self, x: &[f64], u: Option<&[f64]>, y: &mut [f64]) {
        for (i, yi) in y.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (j, xj) in x.iter().enumerate() {
                acc += self.c[(i, j)] * xj;
            }
            if let Some(u) = u {
                for (j, uj) in u.iter().enumerate() {
                    acc += self.d[(i, j)] * uj;
                }
            }
            *yi = acc;
        }
    }

    /// Simulates a discrete model from `x0` with the time-major input sequence
    /// `u = [u_0; …; u_{N−1}]` (N = `u.len() / n_inputs`).
    ///
    /// # Errors
    /// [`ModelError::WrongTimeDomain`] for a continuous model, [`ModelError::Dimension`] when
    /// `x0` or `u` has the wrong length, [`ModelError::NonFinite`] for non-finite data.
    pub fn simulate(&self, x0: &[f64], u: &[f64]) -> Result<Simulation, ModelError> {
        self.require_discrete("simulate")?;
        let (n, m, p) = (self.n_states(), self.n_inputs(), self.n_outputs());
        check::len("x0", x0, n)?;
        if m == 0 || u.len() % m != 0 {
            return Err(ModelError::Dimension {
                what: "u",
                rows: u.len(),
                cols: 1,
                expected: format!("a multiple of the {m} inputs"),
            });
        }
        check::finite_slice("x0", x0)?;
        check::finite_slice("u", u)?;
        let steps = u.len() / m;
        let mut states = vec![0.0; (steps + 1) * n];
        let mut outputs = vec![0.0; (steps + 1) * p];
        states[..n].copy_from_slice(x0);
        for k in 0..=steps {
            let (done, rest) = states.split_at_mut((k + 1) * n);
            let x = &done[k * n..];
            let uk = (k < steps).then(|| &u[k * m..(k + 1) * m]);
            let y = &mut outputs[k * p..(k + 1) * p];
            self.output_into(x, uk, y);
            if let Some(uk) = uk {
                self.step_into(x, uk, &mut rest[..n]);
            }
        }
        Ok(Simulation {
            n_steps: steps,
            n_states: n,
            n_outputs: p,
            states,
            outputs,
        })
    }
}

/// A dense matrix from row-major nested slices, rejecting ragged rows.
///
/// # Errors
/// [`ModelError::Dimension`] when the rows differ in length.
pub fn mat_from_rows(what: &'static str, rows: &[Vec<f64>]) -> Result<Mat<f64>, ModelError> {
    let ncols = rows.first().map_or(0, Vec::len);
    if let Some(bad) = rows.iter().find(|r| r.len() != ncols) {
        return Err(ModelError::Dimension {
            what,
            rows: rows.len(),
            cols: bad.len(),
            expected: format!("every row of {what} to have {ncols} entries (not rectangular)"),
        });
    }
    Ok(Mat::from_fn(rows.len(), ncols, |i, j| rows[i][j]))
}
