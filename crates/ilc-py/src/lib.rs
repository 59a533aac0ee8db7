//! The `ilc` Python package's native module `ilc._ilc` (PyO3, abi3 for CPython ≥ 3.9): run a
//! config, build and lift state-space models, design learning laws by kind with their TOML
//! keys, update them from measured trials, and run the trial loop on a Python callable as
//! the plant. Arrays cross as numpy arrays; a C-contiguous float64 array is read in place.
//! Every error is a Python `ValueError` carrying the Rust message.
//!
//! The pure-Python layer (`python/ilc/__init__.py`) re-exports these names, parses the
//! summary JSON into a dict and carries the docstrings of the `.pyi` stubs.
// PyO3's `#[pymethods]`/`#[pymodule]` expansions contain `unsafe` blocks (the C-API glue), so
// this crate cannot `forbid(unsafe_code)`; it writes no `unsafe` itself.
#![deny(unsafe_op_in_unsafe_fn)]

use ilc_laws::{
    ConstrainedParams, Design, FilterParams, GradientParams, InverseParams, InverseSolver,
    LearningFunction, LearningLaw, LqrMethod, LqrParams, NominalGradientParams, NormOptimalParams,
    Plant, PlantError, QFilter, StepRule, StopRules, TrialLoop, TrialView,
};
use ilc_model::{Discretization, StateSpace, TimeDomain};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A float64 array view of `obj`: a numpy float64 array as it is (no copy), anything else
/// (lists, integer arrays) through `numpy.asarray(obj, dtype="float64")`.
fn floats<'py>(what: &str, obj: &Bound<'py, PyAny>) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
        return Ok(a);
    }
    let converted = obj
        .py()
        .import("numpy")?
        .call_method1("asarray", (obj, "float64"))
        .map_err(|e| value_error(format!("{what}: not an array of numbers: {e}")))?;
    converted
        .extract::<PyReadonlyArrayDyn<'py, f64>>()
        .map_err(|e| value_error(format!("{what}: {e}")))
}

fn matrix(what: &str, obj: &Bound<'_, PyAny>) -> PyResult<faer::Mat<f64>> {
    let a = floats(what, obj)?;
    let shape = a.shape().to_vec();
    let view = a.as_array();
    let (rows, cols) = match shape.as_slice() {
        [r, c] => (*r, *c),
        [n] => (1, *n),
        _ => {
            return Err(value_error(format!(
                "{what}: shape {}, expected a matrix (2-D)",
                py_shape(&shape)
            )))
        }
    };
    let flat: Vec<f64> = view.iter().copied().collect();
    if let Some(v) = flat.iter().find(|v| !v.is_finite()) {
        return Err(value_error(format!("{what}: not finite: {v}")));
    }
    Ok(faer::Mat::from_fn(rows, cols, |i, j| flat[i * cols + j]))
}

/// The summary of `ilc run CONFIG` as JSON text (no files unless `out`).
#[pyfunction]
#[pyo3(signature = (config, out=None))]
fn run_json(py: Python<'_>, config: PathBuf, out: Option<PathBuf>) -> PyResult<String> {
    let value = py
        .detach(|| ilc_run::batch::summary_value(&config, out.as_deref()))
        .map_err(|e| value_error(format!("{e:#}")))?;
    serde_json::to_string(&value).map_err(value_error)
}

/// A linear time-invariant model x⁺ = A x + B u (or ẋ), y = C x + D u.
#[pyclass(name = "StateSpace", module = "ilc")]
#[derive(Debug, Clone)]
struct PyStateSpace {
    inner: StateSpace,
}

#[pymethods]
impl PyStateSpace {
    #[new]
    #[pyo3(signature = (a, b, c, d=None, dt=None))]
    fn new(
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        c: &Bound<'_, PyAny>,
        d: Option<&Bound<'_, PyAny>>,
        dt: Option<f64>,
    ) -> PyResult<Self> {
        let domain = dt.map_or(TimeDomain::Continuous, |dt| TimeDomain::Discrete { dt });
        let d = d.map(|d| matrix("D", d)).transpose()?;
        StateSpace::new(matrix("A", a)?, matrix("B", b)?, matrix("C", c)?, d, domain)
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// The seed's planar double integrator (continuous; 4 states, 2 inputs, 2 outputs).
    #[staticmethod]
    #[pyo3(signature = (velocity_gain=1.0))]
    fn double_integrator_2d(velocity_gain: f64) -> PyResult<Self> {
        StateSpace::double_integrator_2d(velocity_gain)
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// The discrete model for sample time `dt` ("zoh" or "euler").
    #[pyo3(signature = (dt, method="zoh"))]
    fn discretize(&self, dt: f64, method: &str) -> PyResult<Self> {
        let method = match method {
            "zoh" => Discretization::ZeroOrderHold,
            "euler" => Discretization::ForwardEuler,
            other => {
                return Err(value_error(format!(
                    "method: {other:?}, expected \"zoh\" or \"euler\""
                )))
            }
        };
        self.inner
            .discretize(dt, method)
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    #[getter]
    fn n_states(&self) -> usize {
        self.inner.n_states()
    }
    #[getter]
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    #[getter]
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    #[getter]
    fn dt(&self) -> Option<f64> {
        self.inner.dt()
    }
    fn __repr__(&self) -> String {
        format!(
            "StateSpace(n_states={}, n_inputs={}, n_outputs={}, dt={:?})",
            self.inner.n_states(),
            self.inner.n_inputs(),
            self.inner.n_outputs(),
            self.inner.dt()
        )
    }
}

fn x0_or_zero(sys: &StateSpace, x0: Option<Vec<f64>>) -> Vec<f64> {
    x0.unwrap_or_else(|| vec![0.0; sys.n_states()])
}

/// (G, d) as numpy arrays.
type Lifted<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

/// (G, d): the dense lifted matrix (N·p × N·m) and the free response of x0.
#[pyfunction]
#[pyo3(signature = (sys, n, x0=None))]
fn lift<'py>(
    py: Python<'py>,
    sys: &PyStateSpace,
    n: usize,
    x0: Option<Vec<f64>>,
) -> PyResult<Lifted<'py>> {
    let x0 = x0_or_zero(&sys.inner, x0);
    let lifted = ilc_model::DenseLifted::new(&sys.inner, n, &x0).map_err(value_error)?;
    let g = lifted.matrix();
    let arr = Array2::from_shape_fn((g.nrows(), g.ncols()), |(i, j)| g[(i, j)]);
    Ok((
        arr.into_pyarray(py),
        PyArray1::from_slice(py, lifted.free_response()),
    ))
}

/// The nominal model a law is designed on: a discrete model, the trial length N and x0.
#[pyclass(name = "Nominal", module = "ilc")]
#[derive(Debug)]
struct PyNominal {
    inner: std::sync::Arc<ilc_laws::Nominal>,
}

#[pymethods]
impl PyNominal {
    #[new]
    #[pyo3(signature = (sys, n, x0=None))]
    fn new(sys: &PyStateSpace, n: usize, x0: Option<Vec<f64>>) -> PyResult<Self> {
        let x0 = x0_or_zero(&sys.inner, x0);
        ilc_laws::Nominal::new(sys.inner.clone(), n, x0)
            .map(|inner| Self {
                inner: std::sync::Arc::new(inner),
            })
            .map_err(value_error)
    }
    /// Trial length N.
    #[getter]
    fn n_steps(&self) -> usize {
        self.inner.n_steps()
    }
    /// Input channels m.
    #[getter]
    fn n_inputs(&self) -> usize {
        self.inner.model().n_inputs()
    }
    /// Output channels p.
    #[getter]
    fn n_outputs(&self) -> usize {
        self.inner.model().n_outputs()
    }
    /// The first output step of the window (the relative degree).
    #[getter]
    fn first_output_step(&self) -> usize {
        self.inner.window().first_step()
    }
    fn __repr__(&self) -> String {
        format!(
            "Nominal(N={}, m={}, p={}, first_output_step={})",
            self.inner.n_steps(),
            self.n_inputs(),
            self.n_outputs(),
            self.first_output_step()
        )
    }
}

/// A TOML-like key set, read strictly: every key must be used.
struct Keys<'a, 'py> {
    kind: &'a str,
    dict: Option<&'a Bound<'py, PyDict>>,
    used: Vec<String>,
}

impl<'py> Keys<'_, 'py> {
    fn get<T: FromPyObjectOwned<'py>>(&mut self, key: &str) -> PyResult<Option<T>> {
        self.used.push(key.to_string());
        let Some(d) = self.dict else { return Ok(None) };
        match d.get_item(key)? {
            None => Ok(None),
            Some(v) => v.extract::<T>().map(Some).map_err(|_| {
                value_error(format!(
                    "law {:?}: `{key}` = {}: wrong type",
                    self.kind,
                    v.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            }),
        }
    }
    fn positive(&mut self, key: &str, default: Option<f64>) -> PyResult<f64> {
        let v = self
            .get::<f64>(key)?
            .or(default)
            .ok_or_else(|| value_error(format!("law {:?}: `{key}` is required", self.kind)))?;
        if !(v.is_finite() && v > 0.0) {
            return Err(value_error(format!(
                "law {:?}: `{key}` = {v}: must be a finite number > 0",
                self.kind
            )));
        }
        Ok(v)
    }
    fn finish(self, known: &str) -> PyResult<()> {
        if let Some(d) = self.dict {
            for k in d.keys() {
                let k: String = k.extract()?;
                if !self.used.contains(&k) {
                    return Err(value_error(format!(
                        "law {:?}: unknown key `{k}` (its keys: {known})",
                        self.kind
                    )));
                }
            }
        }
        Ok(())
    }
}

/// The kinds `ilc.law` designs, with their keys (those of `[[run]]` in a config).
const KINDS: &str = "qp (gain, solver), norm_optimal (q, r), lqr (q, r, method), gradient (step, alpha, fallback_step, model), filter (learning, gamma, kp, kd, q_filter, order, cutoff_hz, time_constant), constrained (q, r, alpha, u_max, du_max, y_max)";

fn design(
    kind: &str,
    nominal: &ilc_laws::Nominal,
    dict: Option<&Bound<'_, PyDict>>,
) -> PyResult<Box<dyn LearningLaw>> {
    let mut k = Keys {
        kind,
        dict,
        used: Vec::new(),
    };
    let law: Result<Box<dyn LearningLaw>, ilc_laws::LawError> = match kind {
        "qp" => {
            let gain = k.positive("gain", Some(1.0))?;
            let solver = match k.get::<String>("solver")?.as_deref() {
                None | Some("recursion") => InverseSolver::Recursion,
                Some("lu") => InverseSolver::Lu,
                Some("qp") => InverseSolver::Qp,
                Some(o) => {
                    return Err(value_error(format!(
                        "law \"qp\": `solver` = {o:?}, expected \"lu\", \"recursion\" or \"qp\""
                    )))
                }
            };
            k.finish("gain, solver")?;
            InverseParams { solver, gain }
                .design(nominal)
                .map(|l| Box::new(l) as Box<dyn LearningLaw>)
        }
        "norm_optimal" => {
            let q = k.positive("q", Some(1.0))?;
            let r = k.positive("r", Some(1e-6))?;
            k.finish("q, r")?;
            NormOptimalParams {
                q,
                r,
                ..NormOptimalParams::default()
            }
            .design(nominal)
            .map(|l| Box::new(l) as Box<dyn LearningLaw>)
        }
        "lqr" => {
            let q = k.positive("q", Some(10.0))?;
            let r = k.positive("r", Some(0.1))?;
            let method = match k.get::<String>("method")?.as_deref() {
                None | Some("structured") => LqrMethod::Structured,
                Some("dare") => LqrMethod::Dare,
                Some(o) => {
                    return Err(value_error(format!(
                        "law \"lqr\": `method` = {o:?}, expected \"structured\" or \"dare\""
                    )))
                }
            };
            k.finish("q, r, method")?;
            LqrParams { q, r, method }
                .design_lqr(nominal)
                .map(|l| Box::new(l) as Box<dyn LearningLaw>)
        }
        "gradient" => {
            let model = k.get::<String>("model")?;
            let step = k.get::<String>("step")?;
            let alpha = k.get::<f64>("alpha")?;
            let fallback = k.get::<f64>("fallback_step")?;
            k.finish("step, alpha, fallback_step, model")?;
            let positive = |key: &str, v: f64| {
                if v.is_finite() && v > 0.0 {
                    Ok(v)
                } else {
                    Err(value_error(format!(
                        "law \"gradient\": `{key}` = {v}: must be a finite number > 0"
                    )))
                }
            };
            let rule = match step.as_deref().unwrap_or("barzilai_borwein") {
                "fixed" => StepRule::Fixed {
                    alpha: positive(
                        "alpha",
                        alpha.ok_or_else(|| {
                            value_error("law \"gradient\": `alpha` is required for step = \"fixed\"")
                        })?,
                    )?,
                },
                "barzilai_borwein" => StepRule::BarzilaiBorwein {
                    fallback: positive("fallback_step", fallback.unwrap_or(0.01))?,
                },
                "safeguarded" => StepRule::Safeguarded {
                    fallback: positive("fallback_step", fallback.unwrap_or(0.01))?,
                },
                o => {
                    return Err(value_error(format!(
                        "law \"gradient\": `step` = {o:?}, expected \"barzilai_borwein\", \"safeguarded\" or \"fixed\""
                    )))
                }
            };
            match (model.as_deref().unwrap_or("none"), rule) {
                ("none", _) => GradientParams { step: rule }
                    .design(nominal)
                    .map(|l| Box::new(l) as Box<dyn LearningLaw>),
                ("nominal", StepRule::Fixed { alpha }) => NominalGradientParams { alpha }
                    .design(nominal)
                    .map(|l| Box::new(l) as Box<dyn LearningLaw>),
                ("nominal", _) => {
                    return Err(value_error(
                        "law \"gradient\": `model = \"nominal\"` needs `step = \"fixed\"` (with `alpha`)",
                    ))
                }
                (o, _) => {
                    return Err(value_error(format!(
                        "law \"gradient\": `model` = {o:?}, expected \"none\" or \"nominal\""
                    )))
                }
            }
        }
        "constrained" => {
            let q = k.positive("q", Some(1.0))?;
            let r = k.positive("r", Some(1e-6))?;
            let alpha = k.positive("alpha", Some(2.0))?;
            let mut bounds = |key: &str, required: bool| -> PyResult<Option<Vec<f64>>> {
                let v = match k.get::<f64>(key) {
                    Ok(Some(x)) => Some(vec![x]),
                    Ok(None) => None,
                    Err(_) => k.get::<Vec<f64>>(key)?,
                };
                match v {
                    None if required => Err(value_error(format!(
                        "law \"constrained\": `{key}` is required (a bound > 0, or one per channel)"
                    ))),
                    Some(v) if v.is_empty() || v.iter().any(|x| !(x.is_finite() && *x > 0.0)) => {
                        Err(value_error(format!(
                            "law \"constrained\": `{key}` = {v:?}: every bound must be a finite number > 0"
                        )))
                    }
                    v => Ok(v),
                }
            };
            let u_max = bounds("u_max", true)?.unwrap_or_default();
            let du_max = bounds("du_max", false)?;
            let y_max = bounds("y_max", false)?;
            k.finish("q, r, alpha, u_max, du_max, y_max")?;
            // The runner's QP settings, so that a law from Python is the one `ilc run` runs.
            ConstrainedParams {
                q,
                r,
                alpha,
                u_max,
                du_max,
                y_max,
                ..ConstrainedParams::default()
            }
            .design_with_offset(nominal, None, &ConstrainedParams::qp_settings())
            .map(|l| Box::new(l) as Box<dyn LearningLaw>)
        }
        "filter" => {
            let learning = k.get::<String>("learning")?;
            let q_filter = k.get::<String>("q_filter")?;
            let learning = match learning.as_deref().unwrap_or("d2") {
                "d2" => LearningFunction::D2 {
                    gamma: k.positive("gamma", Some(1.0))?,
                },
                "p" => LearningFunction::P {
                    kp: k.positive("kp", None)?,
                },
                "pd" => LearningFunction::Pd {
                    kp: k.positive("kp", None)?,
                    kd: k.positive("kd", None)?,
                },
                "inverse" => LearningFunction::Inverse {
                    gamma: k.positive("gamma", Some(1.0))?,
                },
                o => {
                    return Err(value_error(format!(
                        "law \"filter\": `learning` = {o:?}, expected \"d2\", \"p\", \"pd\" or \"inverse\""
                    )))
                }
            };
            let q_filter = match q_filter.as_deref().unwrap_or("none") {
                "none" => QFilter::Identity,
                "butterworth" => QFilter::Butterworth {
                    order: k.get::<usize>("order")?.unwrap_or(2),
                    cutoff_hz: k.positive("cutoff_hz", None)?,
                },
                "first_order" => QFilter::FirstOrder {
                    time_constant: k.positive("time_constant", None)?,
                },
                o => {
                    return Err(value_error(format!(
                        "law \"filter\": `q_filter` = {o:?}, expected \"none\", \"butterworth\" or \"first_order\""
                    )))
                }
            };
            k.finish("learning, gamma, kp, kd, q_filter, order, cutoff_hz, time_constant")?;
            FilterParams { learning, q_filter }
                .design(nominal)
                .map(|l| Box::new(l) as Box<dyn LearningLaw>)
        }
        other => {
            return Err(value_error(format!(
                "unknown law kind {other:?}; the kinds: {KINDS}"
            )))
        }
    };
    law.map_err(|e| value_error(format!("law {kind:?}: design: {e}")))
}

/// A Python callable as the plant: called with u as an (N, m) array, it returns y as an
/// (N, p) or flat array. A Python exception inside it is kept and re-raised.
struct PyPlant {
    callable: Py<PyAny>,
    n_steps: usize,
    m: usize,
    n_outputs: usize,
    trials: usize,
    error: Option<PyErr>,
}

impl Plant for PyPlant {
    fn n_inputs(&self) -> usize {
        self.n_steps * self.m
    }
    fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        let result = Python::attach(|py| -> PyResult<()> {
            let arr = Array2::from_shape_vec((self.n_steps, self.m), u.to_vec())
                .map_err(value_error)?
                .into_pyarray(py);
            let out = self.callable.bind(py).call1((arr,))?;
            let out = floats("plant output", &out)?;
            copy_flat("plant output", &out, y)
        });
        self.trials += 1;
        result.map_err(|e| {
            let msg = e.to_string();
            self.error = Some(e);
            PlantError::trial(msg)
        })
    }
    fn trials(&self) -> usize {
        self.trials
    }
}

/// Copies an array of `out.len()` numbers (any shape, C order) into `out`.
fn copy_flat(what: &str, a: &PyReadonlyArrayDyn<'_, f64>, out: &mut [f64]) -> PyResult<()> {
    let len = a.as_array().len();
    if len != out.len() {
        return Err(value_error(format!(
            "{what}: shape {} ({len} numbers), expected {} numbers",
            py_shape(a.shape()),
            out.len()
        )));
    }
    match a.as_slice().ok().filter(|_| a.is_c_contiguous()) {
        Some(s) => out.copy_from_slice(s),
        None => {
            for (o, v) in out.iter_mut().zip(a.as_array().iter()) {
                *o = *v;
            }
        }
    }
    Ok(())
}

/// A shape as Python writes it: `(200, 2)`, `(400,)`.
fn py_shape(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Reads a signal of `rows` × `cols` numbers: shape (rows, cols), or flat (rows·cols,).
/// A C-contiguous float64 array is read in place.
fn signal<'a>(
    what: &str,
    a: &'a PyReadonlyArrayDyn<'_, f64>,
    rows: usize,
    cols: usize,
    buf: &'a mut Vec<f64>,
) -> PyResult<&'a [f64]> {
    let shape = a.shape();
    let ok = shape == [rows, cols] || shape == [rows * cols] || (cols == 1 && shape == [rows]);
    if !ok {
        return Err(value_error(format!(
            "{what}: shape {}, expected ({rows}, {cols}) or ({},)",
            py_shape(shape),
            rows * cols
        )));
    }
    // In place only for C order: a Fortran-ordered array is contiguous too, in the other order.
    if a.is_c_contiguous() {
        if let Ok(s) = a.as_slice() {
            return Ok(s);
        }
    }
    buf.clear();
    buf.extend(a.as_array().iter().copied());
    Ok(buf.as_slice())
}

/// A learning law designed on a nominal model.
#[pyclass(name = "Law", module = "ilc", unsendable)]
struct PyLaw {
    kind: String,
    law: Box<dyn LearningLaw>,
    n_steps: usize,
    m: usize,
    p_rows: usize,
    p: usize,
    iteration: usize,
    e: Vec<f64>,
    next: Vec<f64>,
}

#[pymethods]
impl PyLaw {
    /// u_{k+1} from the trial (u_k, y_k) and the reference.
    #[pyo3(signature = (u, y, reference, plant=None))]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        y: &Bound<'py, PyAny>,
        reference: &Bound<'py, PyAny>,
        plant: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (u, y, reference) = (
            floats("u", u)?,
            floats("y", y)?,
            floats("reference", reference)?,
        );
        let (mut bu, mut by, mut br) = (Vec::new(), Vec::new(), Vec::new());
        let u = signal("u", &u, self.n_steps, self.m, &mut bu)?;
        let y = signal("y", &y, self.p_rows, self.p, &mut by)?;
        let r = signal("reference", &reference, self.p_rows, self.p, &mut br)?;
        let mut sq = 0.0;
        for ((e, ri), yi) in self.e.iter_mut().zip(r).zip(y) {
            *e = ri - yi;
            sq += *e * *e;
        }
        let view = TrialView {
            iteration: self.iteration,
            u,
            y,
            e: &self.e,
            error_norm: sq.sqrt(),
        };
        let mut machine: Box<dyn Plant> = match plant {
            Some(callable) => Box::new(PyPlant {
                callable,
                n_steps: self.n_steps,
                m: self.m,
                n_outputs: self.e.len(),
                trials: 0,
                error: None,
            }),
            None => Box::new(NoPlant {
                n_inputs: u.len(),
                n_outputs: self.e.len(),
                kind: self.kind.clone(),
            }),
        };
        let done = self.law.update(&view, machine.as_mut(), &mut self.next);
        drop(machine);
        done.map_err(|e| value_error(format!("law {:?}: update: {e}", self.kind)))?;
        self.iteration += 1;
        Array2::from_shape_vec((self.n_steps, self.m), self.next.clone())
            .map(|a| a.into_pyarray(py))
            .map_err(value_error)
    }
    /// The kind, e.g. "qp".
    #[getter]
    fn kind(&self) -> &str {
        &self.kind
    }
    /// Updates so far.
    #[getter]
    fn iteration(&self) -> usize {
        self.iteration
    }
    fn __repr__(&self) -> String {
        format!("Law({:?}, iteration={})", self.kind, self.iteration)
    }
}

/// The plant of `Law.update` without `plant=`: a law that asks for an extra trial is told
/// how to give it one.
struct NoPlant {
    n_inputs: usize,
    n_outputs: usize,
    kind: String,
}

impl Plant for NoPlant {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    fn run(&mut self, _: &[f64], _: &mut [f64]) -> Result<(), PlantError> {
        Err(PlantError::trial(format!(
            "the {:?} law runs an extra experiment in its update: pass plant=callable to update()",
            self.kind
        )))
    }
    fn trials(&self) -> usize {
        0
    }
}

/// A learning law by kind, with the keys of its `[[run]]` table as keyword arguments.
#[pyfunction]
#[pyo3(signature = (kind, nominal, **keys))]
fn law(kind: &str, nominal: &PyNominal, keys: Option<&Bound<'_, PyDict>>) -> PyResult<PyLaw> {
    let n = &nominal.inner;
    let boxed = design(kind, n, keys)?;
    let p = n.model().n_outputs();
    Ok(PyLaw {
        kind: kind.to_string(),
        law: boxed,
        n_steps: n.n_steps(),
        m: n.model().n_inputs(),
        p_rows: n.n_outputs() / p.max(1),
        p,
        iteration: 0,
        e: vec![0.0; n.n_outputs()],
        next: vec![0.0; n.n_inputs()],
    })
}

/// The trial loop: run, measure, update, until a stopping rule.
#[pyclass(name = "TrialLoop", module = "ilc")]
#[derive(Debug, Clone)]
struct PyTrialLoop {
    rules: StopRules,
}

#[pymethods]
impl PyTrialLoop {
    #[new]
    #[pyo3(signature = (tolerance=0.01, max_iterations=100, divergence_factor=None, stall_window=None))]
    fn new(
        tolerance: f64,
        max_iterations: usize,
        divergence_factor: Option<f64>,
        stall_window: Option<usize>,
    ) -> PyResult<Self> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(value_error(format!(
                "tolerance = {tolerance}: must be a finite number ≥ 0"
            )));
        }
        let mut rules = StopRules {
            tolerance,
            max_iterations,
            ..StopRules::default()
        };
        if let Some(f) = divergence_factor {
            rules.divergence_factor = f;
        }
        if let Some(w) = stall_window {
            rules.stall_window = w;
        }
        Ok(Self { rules })
    }

    /// Runs `law` on `plant` (a callable u → y) from `u0`; returns a dict with `status`,
    /// `iterations`, `trials`, `error_norms`, `message` and the last `u` and `y`.
    #[pyo3(signature = (law, plant, reference, u0))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        law: &mut PyLaw,
        plant: Py<PyAny>,
        reference: &Bound<'py, PyAny>,
        u0: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (reference, u0) = (floats("reference", reference)?, floats("u0", u0)?);
        let (mut br, mut bu) = (Vec::new(), Vec::new());
        let r = signal("reference", &reference, law.p_rows, law.p, &mut br)?.to_vec();
        let u0 = signal("u0", &u0, law.n_steps, law.m, &mut bu)?.to_vec();
        let mut machine = PyPlant {
            callable: plant,
            n_steps: law.n_steps,
            m: law.m,
            n_outputs: r.len(),
            trials: 0,
            error: None,
        };
        let outcome = TrialLoop::new(self.rules)
            .run(law.law.as_mut(), &mut machine, &r, &u0)
            .map_err(value_error)?;
        if let Some(e) = machine.error.take() {
            return Err(e);
        }
        law.iteration += outcome.iterations;
        let d = PyDict::new(py);
        d.set_item("status", outcome.status.as_str())?;
        d.set_item("iterations", outcome.iterations)?;
        d.set_item("trials", outcome.trials)?;
        d.set_item("error_norms", outcome.history.error_2.clone())?;
        d.set_item("message", outcome.message.clone())?;
        if let Some(last) = outcome.snapshots.last() {
            let u = Array2::from_shape_vec((law.n_steps, law.m), last.u.clone())
                .map_err(value_error)?;
            let y =
                Array2::from_shape_vec((law.p_rows, law.p), last.y.clone()).map_err(value_error)?;
            d.set_item("u", u.into_pyarray(py))?;
            d.set_item("y", y.into_pyarray(py))?;
        }
        Ok(d)
    }
}

/// The simulated plant of a discrete model, as a callable u → y (for tests and examples).
#[pyfunction]
#[pyo3(signature = (sys, n, x0=None))]
fn simulate_plant(sys: &PyStateSpace, n: usize, x0: Option<Vec<f64>>) -> PyResult<PySimulated> {
    let x0 = x0_or_zero(&sys.inner, x0);
    let plant = ilc_laws::SimulatedPlant::new(&sys.inner, n, &x0).map_err(value_error)?;
    Ok(PySimulated {
        y: vec![0.0; plant.n_outputs()],
        m: sys.inner.n_inputs().max(1),
        p: sys.inner.n_outputs(),
        plant,
    })
}

/// A simulated plant, called with u ((N, m) or flat) and returning y ((N, p)).
#[pyclass(name = "SimulatedPlant", module = "ilc")]
struct PySimulated {
    plant: ilc_laws::SimulatedPlant,
    y: Vec<f64>,
    m: usize,
    p: usize,
}

#[pymethods]
impl PySimulated {
    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let u = floats("u", u)?;
        let n_in = self.plant.n_inputs();
        let mut buf = Vec::new();
        let u = signal("u", &u, n_in / self.m, self.m, &mut buf)?;
        self.plant.run(u, &mut self.y).map_err(value_error)?;
        Array2::from_shape_vec((self.y.len() / self.p.max(1), self.p), self.y.clone())
            .map(|a| a.into_pyarray(py))
            .map_err(value_error)
    }
    /// Trials run so far.
    #[getter]
    fn trials(&self) -> usize {
        self.plant.trials()
    }
}

/// The native module.
#[pymodule]
fn _ilc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // One update at N = 200 is tens of microseconds: faer's thread pool would cost more
    // than it saves (and Python users parallelize across processes). `ilc.run` runs its
    // runs in parallel by rayon as the CLI does.
    faer::set_global_parallelism(faer::Par::Seq);
    m.add_function(wrap_pyfunction!(run_json, m)?)?;
    m.add_function(wrap_pyfunction!(lift, m)?)?;
    m.add_function(wrap_pyfunction!(law, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_plant, m)?)?;
    m.add_class::<PyStateSpace>()?;
    m.add_class::<PyNominal>()?;
    m.add_class::<PyLaw>()?;
    m.add_class::<PyTrialLoop>()?;
    m.add_class::<PySimulated>()?;
    Ok(())
}
