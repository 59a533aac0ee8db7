//! `[uncertainty]`: what the model may lack, as a set of plants around `[plant.actual]`, for
//! `ilc check`'s robust verdicts ([`crate::robust`]).
//!
//! ```toml
//! [uncertainty]
//! grid = 3                      # points per range, corners included (≥ 2)
//! [uncertainty.ranges]          # [lo, hi] for numeric keys of [plant.actual]
//! actuator_lag = [0.0, 0.03]
//! mass = [1.0, 1.6]
//! damping = [0.0, 0.5]
//! [uncertainty.weight]          # optional: P = (1 + W Δ) P_θ, any stable Δ with ‖Δ‖∞ ≤ 1
//! num = [0.05, 0.0]             # W(s) = 0.05 s / (0.01 s + 1), highest power first
//! den = [0.01, 1.0]
//! [[uncertainty.plant]]         # optional: more plants of the set, any linear kind
//! kind = "state_space"
//! ```
//!
//! | key | default | range |
//! |---|---|---|
//! | `grid` | 3 | integer ≥ 2 (the grid has `grid`^d plants for d ranges; at most 4096) |
//! | `ranges.<key>` | — | `[lo, hi]`, finite, lo ≤ hi, each value one `[plant.actual]` accepts |
//! | `weight.num`, `weight.den` | none | W(s): proper (deg num ≤ deg den), stable (poles in Re s < 0) |
//! | `plant` | none | kinded plant tables with the actual plant's inputs and outputs |
//!
//! The set is every plant of the ranges' box (each of the ranges' values, independently),
//! the listed plants, and — with a weight — every plant (1 + WΔ)·P around each of them.
//! Without ranges and plants the set is the actual plant itself (with its weight).
use crate::check::{ConfigError, Ctx};
use crate::plants::{self, PlantModel};
use crate::source::{KeyPath, Source};
use ilc_model::{Discretization, StateSpace, TimeDomain, TransferFunction};
use serde::Deserialize;
use std::path::Path;
use std::sync::Arc;

/// The most grid plants (`grid`^d).
pub const MAX_GRID_PLANTS: usize = 4096;

/// One `[lo, hi]` of `[uncertainty.ranges]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamRange {
    /// The `[plant.actual]` key it varies.
    pub key: String,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// A plant of the set, with the values that made it.
#[derive(Debug, Clone)]
pub struct SetPlant {
    /// `lag = 0.03, mass = 1` or `uncertainty.plant[0]`.
    pub label: String,
    /// The range values (empty for a listed plant).
    pub values: Vec<f64>,
    /// The plant.
    pub model: Arc<dyn PlantModel>,
}

/// The checked `[uncertainty]` table.
#[derive(Debug, Clone)]
pub struct UncertaintySpec {
    /// The ranges, in file order.
    pub ranges: Vec<ParamRange>,
    /// Points per range.
    pub grid: usize,
    /// The weight W, discretized (ZOH, the scenario's dt), one copy per output channel.
    pub weight: Option<StateSpace>,
    /// W as written (numerator, denominator), for the report.
    pub weight_tf: Option<(Vec<f64>, Vec<f64>)>,
    /// The grid plants (corners included), then the listed ones.
    pub plants: Vec<SetPlant>,
    /// `[plant.actual]`'s table, from which any plant of the box is built.
    base: toml::Table,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Keys {
    grid: Option<i64>,
    ranges: Option<toml::Table>,
    weight: Option<toml::Table>,
    plant: Option<Vec<toml::Table>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightKeys {
    num: Vec<f64>,
    den: Vec<f64>,
}

/// What the set's plants must match: the actual plant's (inputs, outputs).
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// Input channels.
    pub inputs: usize,
    /// Output channels.
    pub outputs: usize,
    /// The sample time.
    pub dt: f64,
}

/// Parses `[uncertainty]` (None when absent). `actual` is `[plant.actual]` as written and
/// `linear` whether the actual plant is a linear one without a loop's reference inputs.
///
/// # Errors
/// Located: an unknown key, an empty, inverted or non-finite range, a range on a key the
/// actual plant does not have or a value it refuses, a weight that is not proper or not
/// stable, a plant of the wrong dimensions, too many grid plants.
pub fn parse(
    ctx: &Ctx<'_>,
    table: Option<&toml::Table>,
    actual: &toml::Table,
    linear: bool,
    shape: Shape,
) -> Result<Option<UncertaintySpec>, ConfigError> {
    let path = KeyPath::root().key("uncertainty");
    let Some(table) = table else {
        return Ok(None);
    };
    if !linear {
        return Err(ctx.err(
            &path,
            "needs a linear actual plant that is not a feedback loop (the robust verdicts bound the lifted iteration operator of a linear law on a linear plant)",
        ));
    }
    let k: Keys = ctx.plain(&path, table.clone())?;
    let grid = match k.grid {
        None => 3,
        Some(g) => usize::try_from(g).ok().filter(|&g| g >= 2).ok_or_else(|| {
            ctx.err_value(
                &path.key("grid"),
                "must be an integer ≥ 2 (the corners of every range)",
            )
        })?,
    };
    let mut ranges = Vec::new();
    for (key, value) in k.ranges.iter().flatten() {
        let at = path.key("ranges").key(key);
        let pair: Vec<f64> = match value {
            toml::Value::Array(a) => a
                .iter()
                .map(|v| match v {
                    toml::Value::Float(f) => Some(*f),
                    toml::Value::Integer(i) => Some(*i as f64),
                    _ => None,
                })
                .collect::<Option<Vec<f64>>>()
                .ok_or_else(|| ctx.err_value(&at, "must be [lo, hi], two numbers"))?,
            _ => return Err(ctx.err_value(&at, "must be [lo, hi], two numbers")),
        };
        let [lo, hi] = pair[..] else {
            return Err(ctx.err_value(
                &at,
                format!(
                    "must be [lo, hi], two numbers; got {} (an empty range has no plant)",
                    pair.len()
                ),
            ));
        };
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(ctx.err_value(&at, "must be finite numbers"));
        }
        if lo > hi {
            return Err(ctx.err_value(&at, format!("is inverted: lo = {lo} > hi = {hi}")));
        }
        if !actual.contains_key(key) && !accepts_key(actual, key) {
            return Err(ctx.err(
                &at,
                format!(
                    "`{key}` is not a key of [plant.actual] (kind = {:?}); ranges vary the actual plant's own numeric keys",
                    actual.get("kind").and_then(|v| v.as_str()).unwrap_or("?")
                ),
            ));
        }
        ranges.push(ParamRange {
            key: key.clone(),
            lo,
            hi,
        });
    }
    let count = (0..ranges.len()).try_fold(1usize, |n, _| n.checked_mul(grid));
    if count.is_none_or(|c| c > MAX_GRID_PLANTS) {
        return Err(ctx.err_value(
            &path.key("grid"),
            format!(
                "{grid} points on each of {} ranges is more than {MAX_GRID_PLANTS} plants",
                ranges.len()
            ),
        ));
    }
    let mut spec = UncertaintySpec {
        ranges,
        grid,
        weight: None,
        weight_tf: None,
        plants: Vec::new(),
        base: actual.clone(),
    };
    // Every grid plant is built here, so that a value the plant refuses is reported now.
    let d = spec.ranges.len();
    if d > 0 {
        for index in 0..grid.pow(d as u32) {
            let mut rest = index;
            let values: Vec<f64> = spec
                .ranges
                .iter()
                .map(|r| {
                    let i = rest % grid;
                    rest /= grid;
                    r.lo + (r.hi - r.lo) * i as f64 / (grid - 1) as f64
                })
                .collect();
            let model = spec.plant_at(&values).map_err(|(i, why)| {
                ctx.err_value(
                    &path.key("ranges").key(&spec.ranges[i].key),
                    format!(
                        "[plant.actual] refuses {} = {}: {why}",
                        spec.ranges[i].key, values[i]
                    ),
                )
            })?;
            spec.plants.push(SetPlant {
                label: spec.label(&values),
                values,
                model,
            });
        }
    }
    for (i, t) in k.plant.into_iter().flatten().enumerate() {
        let at = path.key("plant").index(i);
        let model = plants::parse(ctx, &at, t)?;
        let (_, inputs, outputs) = model.dims();
        if (inputs, outputs) != (shape.inputs, shape.outputs) {
            return Err(ctx.err(
                &at,
                format!(
                    "has {inputs} inputs and {outputs} outputs, the actual plant {} and {}: a plant of the set must have the actual plant's dimensions",
                    shape.inputs, shape.outputs
                ),
            ));
        }
        if model.nonlinear(shape.dt).is_some() || model.reference_inputs() > 0 {
            return Err(ctx.err(&at, "must be a linear plant that is not a feedback loop"));
        }
        if let Err(e) = model.discrete(shape.dt) {
            return Err(ctx.err(&at, format!("cannot be discretized: {e}")));
        }
        spec.plants.push(SetPlant {
            label: format!("uncertainty.plant[{i}]"),
            values: Vec::new(),
            model,
        });
    }
    if let Some(w) = k.weight {
        let at = path.key("weight");
        let w: WeightKeys = ctx.plain(&at, w)?;
        spec.weight = Some(weight(ctx, &at, &w, shape)?);
        spec.weight_tf = Some((w.num, w.den));
    }
    Ok(Some(spec))
}

/// Keys a kind accepts without a default written in the file (the double integrator's).
fn accepts_key(actual: &toml::Table, key: &str) -> bool {
    let kind = actual.get("kind").and_then(|v| v.as_str());
    kind == Some("double_integrator")
        && matches!(key, "velocity_gain" | "mass" | "damping" | "actuator_lag")
}

fn weight(
    ctx: &Ctx<'_>,
    at: &KeyPath,
    w: &WeightKeys,
    shape: Shape,
) -> Result<StateSpace, ConfigError> {
    let strip = |v: &[f64]| -> Vec<f64> { v.iter().copied().skip_while(|c| *c == 0.0).collect() };
    let (num, den) = (strip(&w.num), strip(&w.den));
    if den.is_empty() {
        return Err(ctx.err_value(&at.key("den"), "must have a non-zero coefficient"));
    }
    if w.num.iter().chain(&w.den).any(|c| !c.is_finite()) {
        return Err(ctx.err_value(&at.key("num"), "coefficients must be finite"));
    }
    if num.len() > den.len() {
        return Err(ctx.err_value(
            &at.key("num"),
            format!(
                "W(s) is not proper: numerator degree {} > denominator degree {} (a weight must be bounded at high frequency)",
                num.len() - 1,
                den.len() - 1
            ),
        ));
    }
    let tf = TransferFunction::new(&w.num, &w.den, TimeDomain::Continuous)
        .map_err(|e| ctx.err_value(&at.key("den"), e.to_string()))?;
    let sys = tf
        .to_state_space()
        .map_err(|e| ctx.err_value(&at.key("den"), e.to_string()))?;
    if sys.n_states() > 0 {
        let poles = sys
            .a()
            .eigenvalues()
            .map_err(|_| ctx.err_value(&at.key("den"), "its poles could not be computed"))?;
        if let Some(p) = poles.iter().find(|p| p.re >= 0.0) {
            return Err(ctx.err_value(
                &at.key("den"),
                format!(
                    "W(s) is not stable: a pole at {:.4}{:+.4}i (every pole must have Re s < 0)",
                    p.re, p.im
                ),
            ));
        }
    }
    let sys = per_channel(&sys, shape.outputs).map_err(|e| ctx.err_value(at, e.to_string()))?;
    sys.discretize(shape.dt, Discretization::ZeroOrderHold)
        .map_err(|e| ctx.err_value(at, e.to_string()))
}

/// `copies` independent copies of the SISO `sys` (one per output channel).
fn per_channel(sys: &StateSpace, copies: usize) -> Result<StateSpace, ilc_model::ModelError> {
    let n = sys.n_states();
    let (a, b, c, d) = (sys.a(), sys.b(), sys.c(), sys.d());
    let block =
        |i: usize, j: usize| (i / n.max(1) == j / n.max(1)).then_some((i % n.max(1), j % n.max(1)));
    let big_a = faer::Mat::from_fn(n * copies, n * copies, |i, j| {
        block(i, j).map_or(0.0, |(i, j)| a[(i, j)])
    });
    let big_b = faer::Mat::from_fn(n * copies, copies, |i, j| {
        if i / n.max(1) == j {
            b[(i % n.max(1), 0)]
        } else {
            0.0
        }
    });
    let big_c = faer::Mat::from_fn(copies, n * copies, |i, j| {
        if j / n.max(1) == i {
            c[(0, j % n.max(1))]
        } else {
            0.0
        }
    });
    let big_d = faer::Mat::from_fn(copies, copies, |i, j| if i == j { d[(0, 0)] } else { 0.0 });
    StateSpace::new(big_a, big_b, big_c, Some(big_d), TimeDomain::Continuous)
}

impl UncertaintySpec {
    /// The plant of the box at `values` (one per range), built by `[plant.actual]`'s kind.
    ///
    /// # Errors
    /// (index of the range at fault — the first when unknown, the reason).
    pub fn plant_at(&self, values: &[f64]) -> Result<Arc<dyn PlantModel>, (usize, String)> {
        let mut table = self.base.clone();
        for (r, v) in self.ranges.iter().zip(values) {
            if r.key == "mass" {
                table.remove("velocity_gain");
            } else if r.key == "velocity_gain" {
                table.remove("mass");
            }
            table.insert(r.key.clone(), toml::Value::Float(*v));
        }
        let text = toml::to_string(&table).unwrap_or_default();
        let source = Source::new(Path::new("uncertainty"), text);
        let ctx = Ctx::new(&source);
        plants::parse(&ctx, &KeyPath::root(), table).map_err(|e| {
            let at = self
                .ranges
                .iter()
                .position(|r| {
                    e.key.ends_with(&r.key) || (r.key == "mass" && e.key.ends_with("velocity_gain"))
                })
                .unwrap_or(0);
            (at, e.message)
        })
    }

    /// `actuator_lag = 0.03, mass = 1` for range values.
    pub fn label(&self, values: &[f64]) -> String {
        self.ranges
            .iter()
            .zip(values)
            .map(|(r, v)| format!("{} = {}", r.key, trim(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The box's plant at `unit` ∈ [0, 1]^d (a sample, for tests and simulation checks).
    ///
    /// # Errors
    /// As [`UncertaintySpec::plant_at`].
    pub fn sample(&self, unit: &[f64]) -> Result<SetPlant, (usize, String)> {
        let values: Vec<f64> = self
            .ranges
            .iter()
            .zip(unit)
            .map(|(r, t)| r.lo + (r.hi - r.lo) * t.clamp(0.0, 1.0))
            .collect();
        Ok(SetPlant {
            label: self.label(&values),
            model: self.plant_at(&values)?,
            values,
        })
    }

    /// The set in words, e.g. `27 plants: a 3-point grid on actuator_lag ∈ [0, 0.03], …`.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if !self.ranges.is_empty() {
            parts.push(format!(
                "the box {} ({}-point grid, corners included)",
                self.ranges
                    .iter()
                    .map(|r| format!("{} ∈ [{}, {}]", r.key, trim(r.lo), trim(r.hi)))
                    .collect::<Vec<_>>()
                    .join(", "),
                self.grid
            ));
        }
        let listed = self.plants.iter().filter(|p| p.values.is_empty()).count();
        if listed > 0 {
            parts.push(format!("{listed} listed plant(s)"));
        }
        if parts.is_empty() {
            parts.push("the actual plant".into());
        }
        let mut s = parts.join(" and ");
        if let Some((num, den)) = &self.weight_tf {
            s.push_str(&format!(
                ", each with a multiplicative uncertainty W(s) = {num:?}/{den:?} (P = (1 + WΔ)P, ‖Δ‖∞ ≤ 1)"
            ));
        }
        s
    }
}

fn trim(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}
