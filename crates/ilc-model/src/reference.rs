//! Reference trajectories sampled to the lifted vector y_ref.
//!
//! ```
//! use ilc_model::{Circle, OutputWindow, Reference};
//! let window = OutputWindow { n_steps: 200, relative_degree: 1 };
//! let r = Reference::circle(&Circle::seed(), 0.05, window)?;
//! // Quarter of the way round, the seed's circle passes (−1, 1).
//! let y50 = r.at_step(50).unwrap();
//! assert!((y50[0] + 1.0).abs() < 1e-12 && (y50[1] - 1.0).abs() < 1e-12);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::{ModelError, OutputWindow};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// How the angle θ(t) runs round the circle over the trial of length T = N·dt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AngleProfile {
    /// θ = 2π t / T: constant ω = 2π / T, so the reference asks for a velocity jump at t = 0.
    #[default]
    Uniform,
    /// ω(t) = (2π / T)(1 − cos(2π t / T)): starts and ends at rest, θ(T) = 2π.
    Smooth,
}

/// A circle traversed once in T = N·dt seconds, in the plane of outputs 0 and 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Circle {
    /// Centre (x, y).
    pub center: [f64; 2],
    /// Radius.
    pub radius: f64,
    /// Angle profile θ(t).
    pub profile: AngleProfile,
}

impl Circle {
    /// The seed's circle: radius 1 about (−1, 0), uniform speed, starting at the origin.
    pub fn seed() -> Self {
        Self {
            center: [-1.0, 0.0],
            radius: 1.0,
            profile: AngleProfile::Uniform,
        }
    }
    /// θ(t) for a trial of length `period`.
    pub fn angle(&self, t: f64, period: f64) -> f64 {
        let s = t / period;
        match self.profile {
            AngleProfile::Uniform => 2.0 * PI * s,
            AngleProfile::Smooth => 2.0 * PI * s - (2.0 * PI * s).sin(),
        }
    }
    /// ω(t) = dθ/dt for a trial of length `period`.
    pub fn angular_rate(&self, t: f64, period: f64) -> f64 {
        let w = 2.0 * PI / period;
        match self.profile {
            AngleProfile::Uniform => w,
            AngleProfile::Smooth => w * (1.0 - (w * t).cos()),
        }
    }
    /// The point at time t: (c_x + R cos θ, c_y + R sin θ).
    pub fn position(&self, t: f64, period: f64) -> [f64; 2] {
        let th = self.angle(t, period);
        [
            self.center[0] + self.radius * th.cos(),
            self.center[1] + self.radius * th.sin(),
        ]
    }
}

/// A position the trajectory must pass at a given output step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    /// Output sample index (1..=N for the usual window).
    pub step: usize,
    /// The output value required there.
    pub position: Vec<f64>,
}

/// A sampled reference over an output window: `lifted()` is y_ref, time-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    n_outputs: usize,
    window: OutputWindow,
    samples: Vec<f64>,
    /// A point-to-point task: the lifted rows that are prescribed, with their weights (None:
    /// every row, a whole trajectory).
    points: Option<Selection>,
}

/// The prescribed rows of a point-to-point reference: lifted output indices (step-major,
/// ascending) and one weight per row.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    rows: Vec<usize>,
    weights: Vec<f64>,
}

impl Selection {
    /// The prescribed lifted rows, ascending.
    pub fn rows(&self) -> &[usize] {
        &self.rows
    }
    /// One weight per row (1 unless the task gave another).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// The selected entries of a lifted output vector.
    pub fn pick(&self, lifted: &[f64]) -> Vec<f64> {
        self.rows
            .iter()
            .map(|&i| lifted.get(i).copied().unwrap_or(f64::NAN))
            .collect()
    }
}

impl Reference {
    /// The circle sampled at the window's output steps, t = step·dt, T = N·dt.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a non-positive `dt` or radius, or non-finite data.
    pub fn circle(circle: &Circle, dt: f64, window: OutputWindow) -> Result<Self, ModelError> {
        for (what, v) in [
            ("dt", dt),
            ("radius", circle.radius),
            ("center x", circle.center[0].abs() + 1.0),
            ("center y", circle.center[1].abs() + 1.0),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::InvalidParameter {
                    what,
                    expected: "finite and > 0",
                    value: v,
                });
            }
        }
        let period = window.n_steps as f64 * dt;
        let samples = (0..window.n_steps)
            .flat_map(|i| circle.position(window.step(i) as f64 * dt, period))
            .collect();
        Ok(Self {
            n_outputs: 2,
            window,
            samples,
            points: None,
        })
    }

    /// A user-given sampled reference, time-major, one row per output step of the window.
    ///
    /// # Errors
    /// [`ModelError::Dimension`] when the length is not N·p, [`ModelError::NonFinite`] for
    /// non-finite samples.
    pub fn from_samples(
        n_outputs: usize,
        window: OutputWindow,
        samples: Vec<f64>,
    ) -> Result<Self, ModelError> {
        check::len("reference samples", &samples, window.n_steps * n_outputs)?;
        check::finite_slice("reference samples", &samples)?;
        Ok(Self {
            n_outputs,
            window,
            samples,
            points: None,
        })
    }

    /// A point-to-point task: the outputs `points[i].position` at output steps
    /// `points[i].step` only, each with weight `weights[i]` (all 1 when `None`). The lifted
    /// vector holds the positions at their rows and 0 elsewhere; [`Reference::selection`]
    /// says which rows count.
    ///
    /// ```
    /// use ilc_model::{OutputWindow, Reference, Waypoint};
    /// let window = OutputWindow { n_steps: 200, relative_degree: 1 };
    /// let at = |step, x: f64, y: f64| Waypoint { step, position: vec![x, y] };
    /// let task = Reference::points(window, 2, &[at(50, -1.0, 1.0), at(200, 0.0, 0.0)], None)?;
    /// // Output step 50 is the 50th sample of the window (steps 1..=200): rows 98 and 99.
    /// assert_eq!(task.selection().unwrap().rows(), &[98, 99, 398, 399]);
    /// let y = vec![0.5; 400];
    /// assert!((task.error_norm(&y) - (1.5f64.powi(2) + 0.25 + 2.0 * 0.25).sqrt()).abs() < 1e-12);
    /// # Ok::<(), ilc_model::ModelError>(())
    /// ```
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a step outside the window, two points at one
    /// step, a weight that is not finite and > 0; [`ModelError::Dimension`] for a position
    /// with another number of outputs or a weight list of another length;
    /// [`ModelError::NonFinite`] for a non-finite position.
    pub fn points(
        window: OutputWindow,
        n_outputs: usize,
        points: &[Waypoint],
        weights: Option<&[f64]>,
    ) -> Result<Self, ModelError> {
        if points.is_empty() {
            return Err(ModelError::Dimension {
                what: "points",
                rows: 0,
                cols: 1,
                expected: "at least one point".into(),
            });
        }
        if let Some(w) = weights {
            check::len("point weights", w, points.len())?;
            if let Some(&bad) = w.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
                return Err(ModelError::InvalidParameter {
                    what: "point weight",
                    expected: "finite and > 0",
                    value: bad,
                });
            }
        }
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by_key(|&i| points[i].step);
        let mut samples = vec![0.0; window.n_steps * n_outputs];
        let (mut rows, mut row_weights) = (Vec::new(), Vec::new());
        for (k, &i) in order.iter().enumerate() {
            let point = &points[i];
            let index = point
                .step
                .checked_sub(window.first_step())
                .filter(|&j| j < window.n_steps)
                .ok_or(ModelError::InvalidParameter {
                    what: "point step",
                    expected: "an output step of the trial (first_step ..= first_step + N − 1)",
                    value: point.step as f64,
                })?;
            if k > 0 && points[order[k - 1]].step == point.step {
                return Err(ModelError::InvalidParameter {
                    what: "point step (two points at one step)",
                    expected: "one point per output step",
                    value: point.step as f64,
                });
            }
            check::len("point position", &point.position, n_outputs)?;
            check::finite_slice("point position", &point.position)?;
            let w = weights.map_or(1.0, |w| w[i]);
            for (c, &v) in point.position.iter().enumerate() {
                let row = index * n_outputs + c;
                samples[row] = v;
                rows.push(row);
                row_weights.push(w);
            }
        }
        Ok(Self {
            n_outputs,
            window,
            samples,
            points: Some(Selection {
                rows,
                weights: row_weights,
            }),
        })
    }

    /// The prescribed rows of a point-to-point task (None: a whole trajectory, every row).
    pub fn selection(&self) -> Option<&Selection> {
        self.points.as_ref()
    }

    /// ‖r − y‖₂ over the rows that count: every row of a trajectory, the prescribed rows of
    /// a point-to-point task (unweighted).
    pub fn error_norm(&self, y: &[f64]) -> f64 {
        match &self.points {
            None => self
                .samples
                .iter()
                .zip(y)
                .map(|(r, y)| (r - y) * (r - y))
                .sum::<f64>()
                .sqrt(),
            Some(sel) => sel
                .rows
                .iter()
                .map(|&i| {
                    let d = self.samples[i] - y.get(i).copied().unwrap_or(f64::NAN);
                    d * d
                })
                .sum::<f64>()
                .sqrt(),
        }
    }

    /// A reference from a function of the output sample index: `f(step)` gives the p
    /// outputs required at output sample `step`, for each step of the window
    /// (`window.step(0)` = r … `window.step(N − 1)` = r + N − 1; multiply by dt for the time).
    /// `f` may return an array `[f64; P]`, a `Vec<f64>` or a slice.
    ///
    /// ```
    /// use ilc_model::{OutputWindow, Reference};
    /// let window = OutputWindow { n_steps: 100, relative_degree: 1 };
    /// let dt = 0.01;
    /// // A planar figure eight, sampled at t = step·dt for steps 1..=100.
    /// let r = Reference::from_fn(window, 2, |step| {
    ///     let t = step as f64 * dt;
    ///     [(2.0 * std::f64::consts::PI * t).sin(), (4.0 * std::f64::consts::PI * t).sin()]
    /// })?;
    /// assert_eq!(r.lifted().len(), 200);
    /// // t = 0.25 s: a quarter period of the first output, half of the second.
    /// let y = r.at_step(25).unwrap();
    /// assert!((y[0] - 1.0).abs() < 1e-12 && y[1].abs() < 1e-12);
    /// # Ok::<(), ilc_model::ModelError>(())
    /// ```
    ///
    /// # Errors
    /// [`ModelError::Dimension`] when `f` returns a sample whose length is not `n_outputs`,
    /// [`ModelError::NonFinite`] for a non-finite sample.
    pub fn from_fn<S, F>(
        window: OutputWindow,
        n_outputs: usize,
        mut f: F,
    ) -> Result<Self, ModelError>
    where
        S: AsRef<[f64]>,
        F: FnMut(usize) -> S,
    {
        let mut samples = Vec::with_capacity(window.n_steps * n_outputs);
        for i in 0..window.n_steps {
            let step = window.step(i);
            let sample = f(step);
            let sample = sample.as_ref();
            if sample.len() != n_outputs {
                return Err(ModelError::Dimension {
                    what: "reference sample",
                    rows: sample.len(),
                    cols: 1,
                    expected: format!("{n_outputs} outputs at output step {step}"),
                });
            }
            samples.extend_from_slice(sample);
        }
        Self::from_samples(n_outputs, window, samples)
    }

    /// y_ref, time-major over the window.
    pub fn lifted(&self) -> &[f64] {
        &self.samples
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    /// The output window sampled.
    pub fn window(&self) -> OutputWindow {
        self.window
    }
    /// The reference at an output step, if the step lies in the window.
    pub fn at_step(&self, step: usize) -> Option<&[f64]> {
        let i = step.checked_sub(self.window.first_step())?;
        (i < self.window.n_steps)
            .then(|| &self.samples[i * self.n_outputs..(i + 1) * self.n_outputs])
    }
    /// Waypoints taken from the reference at the given steps (e.g. N/4, N/2, 3N/4).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a step outside the window.
    pub fn waypoints(&self, steps: &[usize]) -> Result<Vec<Waypoint>, ModelError> {
        steps
            .iter()
            .map(|&step| {
                self.at_step(step)
                    .map(|p| Waypoint {
                        step,
                        position: p.to_vec(),
                    })
                    .ok_or(ModelError::InvalidParameter {
                        what: "waypoint step",
                        expected: "inside the reference's output window",
                        value: step as f64,
                    })
            })
            .collect()
    }
}
