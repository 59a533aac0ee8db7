//! The `ilc` Python package's native module `ilc._ilc` (PyO3, abi3 for CPython ≥ 3.9): run a
//! config, build and lift state-space models, design learning laws by kind with their TOML
//! keys (through the runner's registry, `ilc_run::methods::law_from_keys`: the law `ilc run`
//! runs, refused in the config's words), update them from measured trials, and run the trial
//! loop on a Python callable as the plant. Arrays cross as numpy arrays; a C-contiguous float64 array is read in place.
//! Every error is a Python `ValueError` carrying the Rust message.
//!
//! The pure-Python layer (`python/ilc/__init__.py`) re-exports these names, parses the
//! summary JSON into a dict and carries the docstrings of the `.pyi` stubs.
// PyO3's `#[pymethods]`/`#[pymodule]` expansions contain `unsafe` blocks (the C-API glue), so
// this crate cannot `forbid(unsafe_code)`; it writes no `unsafe` itself.
#![deny(unsafe_op_in_unsafe_fn)]

use ilc_laws::guard::{Divergence, Guard};
use ilc_laws::{
    Experiment, LearningLaw, Plant, PlantError, Status, StopRules, TrialLoop, TrialView,
};
use ilc_model::{Discretization, StateSpace, TimeDomain};
use ilc_run::methods::{law_from_keys, learning_kinds, DesignModel};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    // The Rust library's hints in Python's spelling.
    let msg = e.to_string().replace(
        "`.discretize(dt, Discretization::ZeroOrderHold)`",
        "`sys.discretize(dt)` (zero-order hold; `method=\"forward_euler\"` for Euler)",
    );
    PyValueError::new_err(msg)
}

fn type_error(e: impl std::fmt::Display) -> PyErr {
    pyo3::exceptions::PyTypeError::new_err(e.to_string())
}

/// A count given from Python: an int ≥ 0 (a negative one is a `ValueError` naming it, not
/// an `OverflowError`).
fn count(what: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| value_error(format!("{what} = {v}: must be an integer ≥ 0")))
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
        .map_err(|e| type_error(format!("{what}: not an array of numbers: {e}")))?;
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

/// What `ilc check CONFIG --json` prints, as JSON text: per run its certificate (the interval
/// for the iteration operator's 2-norm, the upper end proved), the robust verdict over
/// `[uncertainty]`'s set and with `suggest` the fastest robust parameter.
#[pyfunction]
#[pyo3(signature = (config, set=None, exact_certificates=false, suggest=false))]
fn check_json(
    py: Python<'_>,
    config: PathBuf,
    set: Option<Vec<String>>,
    exact_certificates: bool,
    suggest: bool,
) -> PyResult<String> {
    let options = ilc_run::certify::CheckOptions {
        set: set.unwrap_or_default(),
        exact_certificates,
        json: true,
        suggest,
    };
    let value = py
        .detach(|| ilc_run::certify::check_value(&config, &options))
        .map_err(|e| value_error(format!("{e:#}")))?;
    serde_json::to_string(&value).map_err(value_error)
}

/// One `ilc learn` action on a folder, as the folder's summary.json text: `init` (config, run,
/// dir), `step` (dir; `verify` replays every trial), `status` (dir).
#[pyfunction]
#[pyo3(signature = (action, dir, config=None, run=None, verify=false, plots=false))]
fn learn_json(
    py: Python<'_>,
    action: &str,
    dir: PathBuf,
    config: Option<PathBuf>,
    run: Option<String>,
    verify: bool,
    plots: bool,
) -> PyResult<String> {
    use ilc_run::learn;
    let state = py
        .detach(|| -> Result<learn::State, String> {
            let done = match (action, config, run) {
                ("init", Some(config), Some(run)) => learn::init(&config, &run, &dir, plots),
                ("step", None, None) if verify => learn::step_verified(&dir, plots),
                ("step", None, None) => learn::step(&dir, plots),
                ("status", None, None) => learn::status(&dir),
                (other, ..) => {
                    return Err(format!(
                        "learn: action {other:?} with these arguments: init(config, run, dir), step(dir), status(dir)"
                    ))
                }
            };
            done.map_err(|e| format!("{e:#}"))
        })
        .map_err(value_error)?;
    let bytes = state.summary_json().map_err(value_error)?;
    String::from_utf8(bytes).map_err(value_error)
}

/// A linear time-invariant model x⁺ = A x + B u (or ẋ), y = C x + D u.
#[pyclass(name = "StateSpace", module = "ilc")]
#[derive(Debug, Clone)]
struct PyStateSpace {
    inner: StateSpace,
}

#[pymethods]
impl PyStateSpace {
    /// `StateSpace(A, B, C, D=None, dt=None)`, or `StateSpace(sys)` from any object with
    /// attributes `A`, `B`, `C`, `D` and `dt` (python-control's `StateSpace`, scipy.signal's
    /// `StateSpace`/`dlti`): dt = None or 0 is continuous, a number > 0 discrete; or from a
    /// single-input single-output transfer function object with `num` and `den` (python-control
    /// `TransferFunction`, scipy.signal `TransferFunction`).
    #[new]
    #[pyo3(signature = (a, b=None, c=None, d=None, dt=None))]
    fn new(
        a: &Bound<'_, PyAny>,
        b: Option<&Bound<'_, PyAny>>,
        c: Option<&Bound<'_, PyAny>>,
        d: Option<&Bound<'_, PyAny>>,
        dt: Option<f64>,
    ) -> PyResult<Self> {
        let (b, c) =
            match (b, c) {
                (Some(b), Some(c)) => (b, c),
                (None, None) => return Self::from_object(a, dt),
                _ => return Err(type_error(
                    "StateSpace(A, B, C, D=None, dt=None) needs A, B and C (or one system object)",
                )),
            };
        let domain = dt.map_or(TimeDomain::Continuous, |dt| TimeDomain::Discrete { dt });
        let d = d.map(|d| matrix("D", d)).transpose()?;
        StateSpace::new(matrix("A", a)?, matrix("B", b)?, matrix("C", c)?, d, domain)
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// A.
    #[getter(A)]
    fn a_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.inner.a())
    }
    /// B.
    #[getter(B)]
    fn b_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.inner.b())
    }
    /// C.
    #[getter(C)]
    fn c_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.inner.c())
    }
    /// D.
    #[getter(D)]
    fn d_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.inner.d())
    }

    /// Pickling: rebuilt from (A, B, C, D, dt).
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, pyo3::types::PyTuple>)> {
        let py = slf.py();
        let this = slf.borrow();
        let args = (
            this.a_matrix(py),
            this.b_matrix(py),
            this.c_matrix(py),
            this.d_matrix(py),
            this.inner.dt(),
        );
        Ok((
            slf.get_type().into_any(),
            pyo3::types::PyTuple::new(
                py,
                [
                    args.0.into_any(),
                    args.1.into_any(),
                    args.2.into_any(),
                    args.3.into_any(),
                    args.4.into_pyobject(py)?.into_any(),
                ],
            )?,
        ))
    }

    /// The seed's planar double integrator (continuous; 4 states, 2 inputs, 2 outputs).
    #[staticmethod]
    #[pyo3(signature = (velocity_gain=1.0))]
    fn double_integrator_2d(velocity_gain: f64) -> PyResult<Self> {
        StateSpace::double_integrator_2d(velocity_gain)
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// The discrete model for sample time `dt`: "zoh" or "forward_euler" (the TOML's
    /// `discretization` values; "euler" is kept as an alias of "forward_euler").
    #[pyo3(signature = (dt, method="zoh"))]
    fn discretize(&self, dt: f64, method: &str) -> PyResult<Self> {
        let method = match method {
            "zoh" => Discretization::ZeroOrderHold,
            "forward_euler" | "euler" => Discretization::ForwardEuler,
            other => {
                return Err(value_error(format!(
                    "method: {other:?}, expected \"zoh\" or \"forward_euler\""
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

fn to_numpy<'py>(py: Python<'py>, m: faer::MatRef<'_, f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

impl PyStateSpace {
    /// A system object: state-space attributes, or a SISO transfer function's num/den.
    fn from_object(sys: &Bound<'_, PyAny>, dt: Option<f64>) -> PyResult<Self> {
        let attr = |name: &str| sys.getattr(name).ok().filter(|v| !v.is_none());
        let dt = match dt {
            Some(dt) => Some(dt),
            None => match attr("dt") {
                None => None,
                Some(v) => {
                    if v.is_instance_of::<pyo3::types::PyBool>() {
                        return Err(value_error(
                            "sys.dt = True: a discrete system without a sample time; pass StateSpace(sys, dt=...)",
                        ));
                    }
                    let dt: f64 = v.extract().map_err(|_| {
                        type_error(format!("sys.dt = {v}: expected a number or None"))
                    })?;
                    (dt != 0.0).then_some(dt)
                }
            },
        };
        let domain = dt.map_or(TimeDomain::Continuous, |dt| TimeDomain::Discrete { dt });
        if let (Some(a), Some(b), Some(c)) = (attr("A"), attr("B"), attr("C")) {
            let d = attr("D").map(|d| matrix("D", &d)).transpose()?;
            return StateSpace::new(
                matrix("A", &a)?,
                matrix("B", &b)?,
                matrix("C", &c)?,
                d,
                domain,
            )
            .map(|inner| Self { inner })
            .map_err(value_error);
        }
        if let (Some(num), Some(den)) = (attr("num"), attr("den")) {
            let coefficients = |what: &str, v: &Bound<'_, PyAny>| -> PyResult<Vec<f64>> {
                // python-control nests MIMO transfer functions as [output][input][coefficient].
                let a = sys.py().import("numpy")?.call_method1("asarray", (v, "float64"))
                    .map_err(|_| type_error(format!("{what}: not numbers (a MIMO transfer function? convert it with control.ss first)")))?;
                let a = a.call_method0("squeeze")?;
                let a: PyReadonlyArrayDyn<'_, f64> = a.extract()?;
                match a.shape().len() {
                    0 | 1 => Ok(a.as_array().iter().copied().collect()),
                    _ => Err(value_error(format!("{what}: shape {}, expected one polynomial (a single-input single-output transfer function; convert MIMO ones with control.ss first)", py_shape(a.shape())))),
                }
            };
            let (num, den) = (coefficients("num", &num)?, coefficients("den", &den)?);
            return ilc_model::TransferFunction::new(&num, &den, domain)
                .and_then(|tf| tf.to_state_space())
                .map(|inner| Self { inner })
                .map_err(value_error);
        }
        Err(type_error(format!(
            "StateSpace(sys): {} has neither A, B, C attributes nor num, den; pass the matrices: StateSpace(A, B, C, D=None, dt=None)",
            sys.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        )))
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
    n: i64,
    x0: Option<Vec<f64>>,
) -> PyResult<Lifted<'py>> {
    let n = count("n", n)?;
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
    /// The config's scenario, for a nominal model read from a config (a nonlinear plant's
    /// model, a feedback loop's offset, u_0 and the actual plant come with it).
    scenario: Option<std::sync::Arc<ilc_run::scenario::Scenario>>,
}

impl PyNominal {
    /// What `ilc.law` designs on.
    fn design_model(&self) -> DesignModel<'_> {
        match &self.scenario {
            Some(s) => DesignModel::of(s),
            None => DesignModel::nominal(&self.inner),
        }
    }
    fn scenario(&self, what: &str) -> PyResult<&ilc_run::scenario::Scenario> {
        self.scenario.as_deref().ok_or_else(|| {
            value_error(format!(
                "{what}: only a nominal model read by ilc.Nominal.from_config has one"
            ))
        })
    }
}

#[pymethods]
impl PyNominal {
    #[new]
    #[pyo3(signature = (sys, n, x0=None))]
    fn new(sys: &PyStateSpace, n: i64, x0: Option<Vec<f64>>) -> PyResult<Self> {
        let n = count("n", n)?;
        let x0 = x0_or_zero(&sys.inner, x0);
        ilc_laws::Nominal::new(sys.inner.clone(), n, x0)
            .map(|inner| Self {
                inner: std::sync::Arc::new(inner),
                scenario: None,
            })
            .map_err(value_error)
    }

    /// The nominal model of a config, as `ilc run` designs on it: linear, a feedback loop, or
    /// a nonlinear plant (e.g. `kind = "unicycle"`, which `newton` needs); with the config's
    /// `reference`, `u0` and its actual plant (`plant()`).
    #[staticmethod]
    fn from_config(py: Python<'_>, config: PathBuf) -> PyResult<Self> {
        let scenario = py
            .detach(|| -> Result<ilc_run::scenario::Scenario, String> {
                let loaded = ilc_run::schema::load(&config).map_err(|e| e.to_string())?;
                ilc_run::batch::build_scenario(&loaded).map_err(|e| e.to_string())
            })
            .map_err(value_error)?;
        let inner = ilc_laws::Nominal::new(
            scenario.nominal_model.clone(),
            scenario.spec.steps,
            scenario.x0.clone(),
        )
        .map_err(value_error)?;
        Ok(Self {
            inner: std::sync::Arc::new(inner),
            scenario: Some(std::sync::Arc::new(scenario)),
        })
    }

    /// The config's sampled reference, (output steps, p) (a config's nominal model only).
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let s = self.scenario("reference")?;
        let p = s.nominal_model.n_outputs().max(1);
        let r = s.reference.lifted().to_vec();
        Array2::from_shape_vec((r.len() / p, p), r)
            .map(|a| a.into_pyarray(py))
            .map_err(value_error)
    }

    /// The config's initial input u_0, (N, m) (a config's nominal model only).
    #[getter]
    fn u0<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let s = self.scenario("u0")?;
        let m = s.nominal_model.n_inputs().max(1);
        let u = s.initial.u0.clone();
        Array2::from_shape_vec((u.len() / m, m), u)
            .map(|a| a.into_pyarray(py))
            .map_err(value_error)
    }

    /// The config's actual plant as a callable u → y (a config's nominal model only): the
    /// machine `ilc run` simulates, linear or not.
    fn plant(&self) -> PyResult<PySimulated> {
        let s = self.scenario("plant")?;
        let plant = s.actual_plant().map_err(value_error)?;
        Ok(PySimulated {
            y: vec![0.0; plant.n_outputs()],
            m: s.nominal_model.n_inputs().max(1),
            p: s.nominal_model.n_outputs(),
            plant: std::sync::Mutex::new(plant),
        })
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
    /// The config's `[plant.actual] input_limit` per input channel, the machine's actuator
    /// limit (None: the config declares none, or the model is not a config's).
    #[getter]
    fn input_limit(&self) -> Option<Vec<f64>> {
        self.scenario.as_ref()?.input_limit()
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

/// A keyword argument of `ilc.law` as the TOML value of its `[[run]]` key: bool → Boolean,
/// int → Integer, float → Float, str → String, list/tuple → Array, dict → Table. `key` is
/// its path (`u_max[1]`, `table.key`) for the message when a value has no TOML form.
fn toml_value(key: &str, v: &Bound<'_, PyAny>) -> Result<toml::Value, String> {
    use pyo3::types::{PyBool, PyFloat, PyInt, PyList, PyString, PyTuple};
    let repr = || v.repr().map(|r| r.to_string()).unwrap_or_default();
    if let Ok(b) = v.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().map(toml::Value::Integer).map_err(|_| {
            format!(
                "{key}: {}: an int outside the 64-bit range of TOML integers",
                repr()
            )
        });
    }
    if let Ok(f) = v.cast::<PyFloat>() {
        return Ok(toml::Value::Float(f.value()));
    }
    if v.is_instance_of::<PyString>() {
        return v
            .extract::<String>()
            .map(toml::Value::String)
            .map_err(|e| format!("{key}: {e}"));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v.try_iter().map_err(|e| format!("{key}: {e}"))?;
        return items
            .enumerate()
            .map(|(i, item)| {
                let at = format!("{key}[{i}]");
                item.map_err(|e| format!("{at}: {e}"))
                    .and_then(|item| toml_value(&at, &item))
            })
            .collect::<Result<Vec<_>, _>>()
            .map(toml::Value::Array);
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return toml_table(Some(key), d).map(toml::Value::Table);
    }
    let type_name = v
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    Err(format!(
        "{key}: {}: a Python {type_name}, which has no TOML value (a bool, int, float, str, list, tuple or dict)",
        repr()
    ))
}

/// The keyword arguments of `ilc.law` (or a dict among them, at `path`) as a TOML table.
fn toml_table(path: Option<&str>, d: &Bound<'_, PyDict>) -> Result<toml::Table, String> {
    let mut table = toml::Table::new();
    for (k, v) in d.iter() {
        let Ok(k) = k.extract::<String>() else {
            return Err(format!(
                "{}: {}: a key that is not a str",
                path.unwrap_or("keys"),
                k.repr().map(|r| r.to_string()).unwrap_or_default()
            ));
        };
        let key = path.map_or_else(|| k.clone(), |p| format!("{p}.{k}"));
        let value = toml_value(&key, &v)?;
        table.insert(k, value);
    }
    Ok(table)
}

/// A Python callable as the plant: called with u as an (N, m) array, it returns y as an
/// (N, p) or flat array. A Python exception inside it is kept and re-raised.
struct PyPlant {
    callable: Py<PyAny>,
    n_steps: usize,
    m: usize,
    n_outputs: usize,
    /// Output channels.
    p: usize,
    trials: usize,
    error: Option<PyErr>,
    /// What `TrialLoop.run`'s callback and `keep_every` see (None in `Law.update`).
    watch: Option<std::sync::Arc<std::sync::Mutex<Watch>>>,
}

/// The last trial the plant ran, what was kept of the loop's trials, and a stop the
/// callback asked for (the next trial is then refused, without calling the machine).
#[derive(Default)]
struct Watch {
    last_u: Vec<f64>,
    last_y: Vec<f64>,
    inputs: Vec<f64>,
    outputs: Vec<f64>,
    kept: usize,
    stop_after: Option<usize>,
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
        if let Some(k) = self.watch.as_ref().and_then(|w| w.lock().ok()?.stop_after) {
            return Err(PlantError::trial(format!(
                "stopped by the callback after iteration {k}"
            )));
        }
        let result = Python::attach(|py| -> PyResult<()> {
            let arr = Array2::from_shape_vec((self.n_steps, self.m), u.to_vec())
                .map_err(value_error)?
                .into_pyarray(py);
            let out = self.callable.bind(py).call1((arr,))?;
            let out = floats("plant output", &out)?;
            let p = self.p.max(1);
            let mut buf = Vec::new();
            let values = signal_any("plant output", &out, self.n_outputs / p, p, &mut buf)
                .map_err(|e| {
                    value_error(format!(
                        "{} (y[k] is the output at step k + first_output_step, see Nominal.first_output_step)",
                        e.value(py)
                    ))
                })?;
            y.copy_from_slice(values);
            // Ctrl-C between trials, also when the plant is native code.
            py.check_signals()
        });
        self.trials += 1;
        if let (Ok(()), Some(w)) = (&result, self.watch.as_ref()) {
            if let Ok(mut w) = w.lock() {
                w.last_u.clear();
                w.last_u.extend_from_slice(u);
                w.last_y.clear();
                w.last_y.extend_from_slice(y);
            }
        }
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

/// Reads a signal of `rows` × `cols` numbers, time-major: shape (rows, cols) — row k is time
/// step k — or flat (rows·cols,), every entry finite. A channel-major (cols, rows) array (as
/// python-control's `forced_response(...).outputs`) is refused with the fix (`.T`); a
/// square one (rows = cols) cannot be told apart and is read time-major.
/// A C-contiguous float64 array is read in place.
fn signal<'a>(
    what: &str,
    a: &'a PyReadonlyArrayDyn<'_, f64>,
    rows: usize,
    cols: usize,
    buf: &'a mut Vec<f64>,
) -> PyResult<&'a [f64]> {
    let values = signal_any(what, a, rows, cols, buf)?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!(
            "{what}: entry [{}, {}] (time step {}, channel {}) is {}; every value must be finite, and nothing was sent to the plant",
            i / cols.max(1),
            i % cols.max(1),
            i / cols.max(1),
            i % cols.max(1),
            values[i]
        )));
    }
    Ok(values)
}

/// As [`signal`], non-finite values allowed: a plant's measurement, where NaN is the
/// machine's numerical trouble that the loop reports as a status (`diverged`) with the
/// history kept, not a caller's mistake.
fn signal_any<'a>(
    what: &str,
    a: &'a PyReadonlyArrayDyn<'_, f64>,
    rows: usize,
    cols: usize,
    buf: &'a mut Vec<f64>,
) -> PyResult<&'a [f64]> {
    let shape = a.shape();
    let ok = shape == [rows, cols] || shape == [rows * cols] || (cols == 1 && shape == [rows]);
    if !ok {
        if rows != cols && shape == [cols, rows] {
            return Err(value_error(format!(
                "{what}: shape ({cols}, {rows}) is channel-major (one row per channel, as python-control's forced_response(...).outputs); ilc's signals are time-major, shape ({rows}, {cols}) with row k the time step k: pass {what}.T (numpy: np.asarray(x).T)"
            )));
        }
        return Err(value_error(format!(
            "{what}: shape {}, expected ({rows}, {cols}) — time-major, one row per step — or ({},)",
            py_shape(shape),
            rows * cols
        )));
    }
    // In place only for C order: a Fortran-ordered array is contiguous too, in the other order.
    let values: &'a [f64] = match a.as_slice().ok().filter(|_| a.is_c_contiguous()) {
        Some(s) => s,
        None => {
            buf.clear();
            buf.extend(a.as_array().iter().copied());
            buf.as_slice()
        }
    };
    Ok(values)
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
    /// The prescribed rows of a points task (the nominal model's config has one).
    points: Option<Vec<usize>>,
    /// The references of a law over a task list (`basis`), by name: trial k tracks
    /// `tasks[k mod R]`.
    tasks: Vec<String>,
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
                p: self.p,
                trials: 0,
                error: None,
                watch: None,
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
    /// The kind, as passed to `ilc.law` (one of `ilc.kinds()`).
    #[getter]
    fn kind(&self) -> &str {
        &self.kind
    }
    /// Updates so far.
    #[getter]
    fn iteration(&self) -> usize {
        self.iteration
    }
    /// What the law recorded for a run's summary (e.g. the basis law's `feedforward`: θ with
    /// its labels and basis definition, the constrained law's `qp_solves`), as JSON text.
    fn report_json(&self) -> String {
        serde_json::Value::Object(self.law.report()).to_string()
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

/// A learning law by kind, with the keys of its `[[run]]` table as keyword arguments: parsed,
/// checked and designed by the runner's registry (`ilc_run::methods::law_from_keys`), so it is
/// the law `ilc run` runs and a refused key has the words of the config's error.
#[pyfunction]
#[pyo3(signature = (kind, nominal, **keys))]
fn law(kind: &str, nominal: &PyNominal, keys: Option<&Bound<'_, PyDict>>) -> PyResult<PyLaw> {
    let n = &nominal.inner;
    let refused = |e: &dyn std::fmt::Display| value_error(format!("law {kind:?}: {e}"));
    let table = match keys {
        Some(d) => toml_table(None, d).map_err(|e| refused(&e))?,
        None => toml::Table::new(),
    };
    let model = nominal.design_model();
    let designed = law_from_keys(kind, table, &model).map_err(|e| refused(&e))?;
    let p = n.model().n_outputs();
    let tasks = designed
        .extras
        .get("references")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default();
    Ok(PyLaw {
        points: model.points.map(|s| s.rows().to_vec()),
        tasks,
        kind: kind.to_string(),
        law: designed.law,
        n_steps: n.n_steps(),
        m: n.model().n_inputs(),
        p_rows: n.n_outputs() / p.max(1),
        p,
        iteration: 0,
        e: vec![0.0; n.n_outputs()],
        next: vec![0.0; n.n_inputs()],
    })
}

/// The kinds `ilc.law` designs, each with its keys (those of its `[[run]]` table besides the
/// common ones), in the registry's order.
#[pyfunction]
fn kinds(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for (kind, keys) in learning_kinds() {
        d.set_item(kind, keys.to_vec())?;
    }
    Ok(d)
}

/// The trial loop: run, measure, update, until a stopping rule.
#[pyclass(name = "TrialLoop", module = "ilc")]
#[derive(Debug, Clone)]
struct PyTrialLoop {
    rules: StopRules,
    guard: Guard,
}

/// A limit given as a number or one per channel.
fn limits(what: &str, v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<f64>>> {
    let Some(v) = v.filter(|v| !v.is_none()) else {
        return Ok(None);
    };
    let v: Vec<f64> = match v.extract::<f64>() {
        Ok(x) => vec![x],
        Err(_) => v.extract::<Vec<f64>>().map_err(|_| {
            value_error(format!(
                "{what}: must be a number > 0 or one per input channel"
            ))
        })?,
    };
    Ok(Some(v))
}

#[pymethods]
impl PyTrialLoop {
    #[new]
    #[pyo3(signature = (tolerance=0.01, max_iterations=100, divergence_factor=None, stall_window=None, *, guard=true, input_limit=None, max_input_change=None, growth=None, patience=None, window=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        tolerance: f64,
        max_iterations: i64,
        divergence_factor: Option<f64>,
        stall_window: Option<i64>,
        guard: bool,
        input_limit: Option<&Bound<'_, PyAny>>,
        max_input_change: Option<&Bound<'_, PyAny>>,
        growth: Option<f64>,
        patience: Option<usize>,
        window: Option<usize>,
    ) -> PyResult<Self> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(value_error(format!(
                "tolerance = {tolerance}: must be a finite number ≥ 0"
            )));
        }
        let mut rules = StopRules {
            tolerance,
            max_iterations: count("max_iterations", max_iterations)?,
            ..StopRules::default()
        };
        if let Some(f) = divergence_factor {
            rules.divergence_factor = f;
        }
        if let Some(w) = stall_window {
            rules.stall_window = count("stall_window", w)?;
        }
        rules.validate().map_err(value_error)?;
        let input_limit = limits("input_limit", input_limit)?;
        let max_input_change = limits("max_input_change", max_input_change)?;
        let guard = if guard {
            let mut divergence = Divergence::default();
            if let Some(g) = growth {
                divergence.growth = g;
            }
            if let Some(p) = patience {
                divergence.patience = p;
            }
            if let Some(w) = window {
                divergence.window = w;
            }
            Guard {
                input_limit,
                max_input_change,
                divergence: Some(divergence),
            }
        } else {
            if input_limit.is_some()
                || max_input_change.is_some()
                || growth.is_some()
                || patience.is_some()
            {
                return Err(value_error(
                    "guard=False: input_limit, max_input_change, growth, patience and window are the guard's settings",
                ));
            }
            Guard::default()
        };
        guard.validate(1).or_else(|e| match e {
            // Per-channel lengths are checked against the law's channels in run().
            ilc_laws::LawError::Length { .. } => Ok(()),
            e => Err(value_error(e)),
        })?;
        Ok(Self { rules, guard })
    }

    /// Runs `law` on `plant` (a callable u → y) from `u0`; returns a dict with `status`,
    /// `iterations`, `trials`, `error_norms`, `message`, the last `u` and `y`, the best input
    /// `best_u`, and with `keep_every=True` every iteration's `inputs` and `outputs`.
    /// `callback(k, u, y, e)` is called after the trial of iteration k; a true return value
    /// stops the loop (status `stopped`), an exception stops it and is re-raised.
    #[pyo3(signature = (law, plant, reference, u0, *, keep_every=false, callback=None))]
    #[allow(clippy::too_many_arguments)]
    fn run<'py>(
        &self,
        py: Python<'py>,
        law: &mut PyLaw,
        plant: Py<PyAny>,
        reference: &Bound<'py, PyAny>,
        u0: &Bound<'py, PyAny>,
        keep_every: bool,
        callback: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        if let Some(c) = &callback {
            if !c.bind(py).is_callable() {
                return Err(type_error(
                    "callback: must be callable as callback(k, u, y, e)",
                ));
            }
        }
        let (reference, u0) = (floats("reference", reference)?, floats("u0", u0)?);
        let (mut br, mut bu) = (Vec::new(), Vec::new());
        let r = signal("reference", &reference, law.p_rows, law.p, &mut br)?.to_vec();
        let u0 = signal("u0", &u0, law.n_steps, law.m, &mut bu)?.to_vec();
        let mut machine = PyPlant {
            callable: plant,
            n_steps: law.n_steps,
            m: law.m,
            n_outputs: r.len(),
            p: law.p,
            trials: 0,
            error: None,
            watch: (keep_every || callback.is_some())
                .then(|| std::sync::Arc::new(std::sync::Mutex::new(Watch::default()))),
        };
        let watch = machine.watch.clone();
        self.guard.validate(law.m).map_err(value_error)?;
        if law.tasks.len() > 1 {
            return Err(value_error(format!(
                "law {:?} learns over {} references in turn ({}): drive trial k along references[k % {}] and call law.update(u, y, that reference); TrialLoop.run tracks one reference",
                law.kind,
                law.tasks.len(),
                law.tasks.join(", "),
                law.tasks.len()
            )));
        }
        let (n_steps, m, p_rows, p) = (law.n_steps, law.m, law.p_rows, law.p);
        let mut observe = |k: usize, _: f64| {
            let Some(w) = watch.as_ref() else { return };
            let Ok(mut w) = w.lock() else { return };
            if keep_every {
                let Watch {
                    last_u,
                    last_y,
                    inputs,
                    outputs,
                    ..
                } = &mut *w;
                inputs.extend_from_slice(last_u);
                outputs.extend_from_slice(last_y);
                w.kept += 1;
            }
            let Some(callback) = callback.as_ref() else {
                return;
            };
            let asked = Python::attach(|py| -> PyResult<bool> {
                let e: Vec<f64> = r.iter().zip(&w.last_y).map(|(a, b)| a - b).collect();
                let u =
                    Array2::from_shape_vec((n_steps, m), w.last_u.clone()).map_err(value_error)?;
                let y =
                    Array2::from_shape_vec((p_rows, p), w.last_y.clone()).map_err(value_error)?;
                let e = Array2::from_shape_vec((p_rows, p), e).map_err(value_error)?;
                callback
                    .bind(py)
                    .call1((
                        k,
                        u.into_pyarray(py),
                        y.into_pyarray(py),
                        e.into_pyarray(py),
                    ))?
                    .is_truthy()
            });
            match asked {
                Ok(false) => {}
                Ok(true) => w.stop_after = Some(k),
                Err(e) => {
                    w.stop_after = Some(k);
                    w.error = Some(e);
                }
            }
        };
        let outcome = TrialLoop::new(self.rules)
            .guard(self.guard.clone())
            .points(law.points.clone())
            .run_observed(law.law.as_mut(), &mut machine, &r, &u0, &mut observe)
            // The plant's own exception, when it is what stopped the loop.
            .map_err(|e| machine.error.take().unwrap_or_else(|| value_error(e)))?;
        law.iteration += outcome.iterations;
        let d = PyDict::new(py);
        d.set_item("status", outcome.status.as_str())?;
        d.set_item("iterations", outcome.iterations)?;
        d.set_item("trials", outcome.trials)?;
        d.set_item("error_norms", outcome.history.error_2.clone())?;
        d.set_item("message", outcome.message.clone())?;
        d.set_item("best_iteration", outcome.best.as_ref().map(|b| b.iteration))?;
        d.set_item("best_error", outcome.best.as_ref().map(|b| b.error))?;
        let stopped = !matches!(outcome.status, Status::Converged | Status::MaxIterations);
        d.set_item("stop_reason", outcome.message.clone().filter(|_| stopped))?;
        let next = match &outcome.next_input {
            Some(u) => Some(
                Array2::from_shape_vec((law.n_steps, law.m), u.clone())
                    .map_err(value_error)?
                    .into_pyarray(py),
            ),
            None => None,
        };
        d.set_item("next_input", next)?;
        let clipped = pyo3::types::PyList::empty(py);
        for c in &outcome.clipped {
            let e = PyDict::new(py);
            match c.experiment {
                Experiment::Trial(k) => e.set_item("trial", k)?,
                Experiment::Probe { iteration, index } => {
                    e.set_item("probe", (iteration, index))?
                }
            }
            e.set_item("beyond_limit", c.beyond_limit)?;
            e.set_item("beyond_change", c.beyond_change)?;
            e.set_item("max_requested", c.max_requested)?;
            clipped.append(e)?;
        }
        d.set_item("clipped", clipped)?;
        let best_u = match &outcome.best {
            Some(b) => Some(
                Array2::from_shape_vec((law.n_steps, law.m), b.u.clone())
                    .map_err(value_error)?
                    .into_pyarray(py),
            ),
            None => None,
        };
        d.set_item("best_u", best_u)?;
        if let Some(w) = machine.watch.take() {
            let mut w = w
                .lock()
                .map_err(|_| value_error("the trial record was poisoned"))?;
            if keep_every {
                let k = w.kept;
                let inputs = numpy::ndarray::Array3::from_shape_vec(
                    (k, law.n_steps, law.m),
                    std::mem::take(&mut w.inputs),
                )
                .map_err(value_error)?;
                let outputs = numpy::ndarray::Array3::from_shape_vec(
                    (k, law.p_rows, law.p),
                    std::mem::take(&mut w.outputs),
                )
                .map_err(value_error)?;
                d.set_item("inputs", inputs.into_pyarray(py))?;
                d.set_item("outputs", outputs.into_pyarray(py))?;
            }
            if let Some(k) = w.stop_after {
                d.set_item("status", "stopped")?;
                d.set_item(
                    "stop_reason",
                    format!("the callback asked to stop after iteration {k}"),
                )?;
                if let Some(e) = w.error.take() {
                    e.value(py).setattr("ilc_outcome", &d).ok();
                    return Err(e);
                }
                // The refused trial is the loop's "plant error", not the machine's.
                machine.error = None;
            }
        }
        if let Some(last) = outcome.snapshots.last() {
            let u = Array2::from_shape_vec((law.n_steps, law.m), last.u.clone())
                .map_err(value_error)?;
            let y =
                Array2::from_shape_vec((law.p_rows, law.p), last.y.clone()).map_err(value_error)?;
            d.set_item("u", u.into_pyarray(py))?;
            d.set_item("y", y.into_pyarray(py))?;
        }
        if let Some(e) = machine.error.take() {
            // The machine's own exception, with the loop's record so far attached: nothing
            // measured is lost.
            e.value(py).setattr("ilc_outcome", &d).ok();
            return Err(e);
        }
        Ok(d)
    }
}

/// The simulated plant of a discrete model, as a callable u → y (for tests and examples).
#[pyfunction]
#[pyo3(signature = (sys, n, x0=None))]
fn simulate_plant(sys: &PyStateSpace, n: i64, x0: Option<Vec<f64>>) -> PyResult<PySimulated> {
    let n = count("n", n)?;
    let x0 = x0_or_zero(&sys.inner, x0);
    let plant: Box<dyn Plant> =
        Box::new(ilc_laws::SimulatedPlant::new(&sys.inner, n, &x0).map_err(value_error)?);
    Ok(PySimulated {
        y: vec![0.0; plant.n_outputs()],
        m: sys.inner.n_inputs().max(1),
        p: sys.inner.n_outputs(),
        plant: std::sync::Mutex::new(plant),
    })
}

/// A simulated plant, called with u ((N, m) or flat) and returning y ((N, p)).
#[pyclass(name = "SimulatedPlant", module = "ilc")]
struct PySimulated {
    plant: std::sync::Mutex<Box<dyn Plant>>,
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
        let mut plant = self
            .plant
            .lock()
            .map_err(|_| value_error("the plant failed in an earlier call"))?;
        let n_in = plant.n_inputs();
        let mut buf = Vec::new();
        let u = signal("u", &u, n_in / self.m, self.m, &mut buf)?;
        plant.run(u, &mut self.y).map_err(value_error)?;
        Array2::from_shape_vec((self.y.len() / self.p.max(1), self.p), self.y.clone())
            .map(|a| a.into_pyarray(py))
            .map_err(value_error)
    }
    /// Trials run so far.
    #[getter]
    fn trials(&self) -> usize {
        self.plant.lock().map_or(0, |p| p.trials())
    }
}

/// The native module.
#[pymodule]
fn _ilc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // faer is built without its thread pool (the workspace's choice): nothing to set here.
    // `ilc.run` runs its runs in parallel by rayon as the CLI does.
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(run_json, m)?)?;
    m.add_function(wrap_pyfunction!(check_json, m)?)?;
    m.add_function(wrap_pyfunction!(learn_json, m)?)?;
    m.add_function(wrap_pyfunction!(lift, m)?)?;
    m.add_function(wrap_pyfunction!(law, m)?)?;
    m.add_function(wrap_pyfunction!(kinds, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_plant, m)?)?;
    m.add_class::<PyStateSpace>()?;
    m.add_class::<PyNominal>()?;
    m.add_class::<PyLaw>()?;
    m.add_class::<PyTrialLoop>()?;
    m.add_class::<PySimulated>()?;
    Ok(())
}
