//! Plant kinds (`[plant.nominal]`, `[plant.actual]`): one module per kind, each with its
//! TOML keys and how it becomes a discrete model; [`REGISTRY`] is the only other place a
//! kind is named.
//!
//! One key is common to every kind and handled here, in [`parse`]: `input_limit` (a number
//! greater than 0, or one per input channel), the actuator's saturation. The plant's inputs are clamped
//! to ±`input_limit` before its dynamics ([`ilc_model::plant::Saturating`]) wherever the
//! plant is simulated (the laws' trials, the errors of u_0); the laws still design with the
//! linear model.
use crate::check::{lookup, ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::nonlinear::NonlinearModel;
use ilc_model::{ModelError, StateSpace};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::fmt;
use std::sync::Arc;

pub mod double_integrator;
pub mod feedback;
pub mod identified;
pub mod state_space;
pub mod transfer_function;
pub mod unicycle;

/// Every plant kind.
pub const REGISTRY: &[Entry] = &[
    entry::<double_integrator::DoubleIntegrator>(),
    entry::<state_space::StateSpaceKind>(),
    entry::<transfer_function::TransferFunctionKind>(),
    entry::<feedback::Feedback>(),
    entry::<unicycle::UnicycleKind>(),
    entry::<identified::IdentifiedKind>(),
];

/// A validated plant description.
pub trait PlantModel: fmt::Debug + Send + Sync {
    /// The TOML `kind`.
    fn kind(&self) -> &'static str;
    /// (states, inputs, outputs).
    fn dims(&self) -> (usize, usize, usize);
    /// The discrete model for sample time `dt`.
    ///
    /// # Errors
    /// Inconsistent matrices or a failed discretization.
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError>;
    /// The continuous model, for kinds given in continuous time (a feedback loop closes in
    /// continuous time when both its parts have one); None for discrete kinds.
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        None
    }
    /// How many leading inputs of [`PlantModel::discrete`] are a feedback loop's reference
    /// (0: not a loop). The inputs after them are the learned signal at the process input,
    /// `dims().1` of them.
    fn reference_inputs(&self) -> usize {
        0
    }
    /// The actuator's limit per input channel (`input_limit`), if the plant saturates.
    fn input_limit(&self) -> Option<&[f64]> {
        None
    }
    /// The discrete nonlinear model x⁺ = f(x, u), y = h(x) for sample time `dt`, for
    /// nonlinear kinds (None: the kind is linear and [`PlantModel::discrete`] is the model).
    /// A nonlinear kind's `discrete` is [`ModelError::Nonlinear`].
    fn nonlinear(&self, dt: f64) -> Option<Result<Arc<dyn NonlinearModel>, ModelError>> {
        let _ = dt;
        None
    }
}

/// A plant kind with the common `input_limit` key.
#[derive(Debug)]
struct Limited {
    inner: Arc<dyn PlantModel>,
    limit: Vec<f64>,
}

impl PlantModel for Limited {
    fn kind(&self) -> &'static str {
        self.inner.kind()
    }
    fn dims(&self) -> (usize, usize, usize) {
        self.inner.dims()
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        self.inner.discrete(dt)
    }
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        self.inner.continuous()
    }
    fn reference_inputs(&self) -> usize {
        self.inner.reference_inputs()
    }
    fn input_limit(&self) -> Option<&[f64]> {
        Some(&self.limit)
    }
    fn nonlinear(&self, dt: f64) -> Option<Result<Arc<dyn NonlinearModel>, ModelError>> {
        self.inner.nonlinear(dt)
    }
}

/// The keys every plant kind has besides its own.
pub const COMMON_KEYS: &[&str] = &["kind", "input_limit"];

/// `input_limit` (and any per-channel bound, e.g. `[guard] max_input_change`): a number > 0
/// or one per input channel (`inputs` of them).
///
/// # Errors
/// A value that is not a number > 0, or a list of the wrong length, at its key.
pub fn input_limit(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    value: toml::Value,
    inputs: usize,
) -> Result<Vec<f64>, ConfigError> {
    let number = |v: &toml::Value, at: &KeyPath| match v {
        toml::Value::Float(x) => ctx.positive(at, *x),
        toml::Value::Integer(i) => ctx.positive(at, *i as f64),
        _ => Err(ctx.err_value(at, "must be a number > 0")),
    };
    match &value {
        toml::Value::Array(items) => {
            let v = items
                .iter()
                .enumerate()
                .map(|(i, x)| number(x, &path.index(i)))
                .collect::<Result<Vec<_>, _>>()?;
            ctx.len(path, &v, inputs, "one per input channel")?;
            Ok(v)
        }
        toml::Value::Float(_) | toml::Value::Integer(_) => Ok(vec![number(&value, path)?]),
        _ => Err(ctx.err_value(
            path,
            "must be a number > 0 or a list of one per input channel",
        )),
    }
}

/// How a plant kind is read from TOML.
pub trait PlantKind: PlantModel + Sized + 'static {
    /// The TOML `kind`.
    const KIND: &'static str;
    /// The kind's keys (`deny_unknown_fields`).
    type Keys: DeserializeOwned;
    /// Validates the keys.
    ///
    /// # Errors
    /// An invalid value, at its key under `path`.
    fn validate(keys: Self::Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError>;
}

/// Reads the keys of one kind.
pub type Parser = fn(&Ctx<'_>, &KeyPath, toml::Table) -> Result<Arc<dyn PlantModel>, ConfigError>;

/// A registry entry.
pub type Entry = crate::check::Entry<Parser>;

/// The entry of kind `K`.
pub const fn entry<K: PlantKind>() -> Entry {
    Entry {
        kind: K::KIND,
        parse: parse_as::<K>,
    }
}

fn parse_as<K: PlantKind>(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    table: toml::Table,
) -> Result<Arc<dyn PlantModel>, ConfigError> {
    let keys: K::Keys = ctx.kinded(path, table, K::KIND, COMMON_KEYS)?;
    Ok(Arc::new(K::validate(keys, ctx, path)?))
}

/// Parses a plant table.
///
/// # Errors
/// An unknown kind or an invalid key, located in the file.
pub fn parse(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    mut table: toml::Table,
) -> Result<Arc<dyn PlantModel>, ConfigError> {
    let parse = lookup(ctx, path, &mut table, REGISTRY)?;
    let limit = table.remove("input_limit");
    let plant = parse(ctx, path, table)?;
    match limit {
        None => Ok(plant),
        Some(value) => {
            let limit = input_limit(ctx, &path.key("input_limit"), value, plant.dims().1)?;
            Ok(Arc::new(Limited {
                inner: plant,
                limit,
            }))
        }
    }
}

/// `discretization = "zoh" | "forward_euler"` of continuous models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DiscretizationName {
    /// Zero-order hold (exact for piecewise-constant inputs).
    #[default]
    Zoh,
    /// x⁺ = (I + A dt) x + B dt u.
    ForwardEuler,
}

impl From<DiscretizationName> for ilc_model::Discretization {
    fn from(d: DiscretizationName) -> Self {
        match d {
            DiscretizationName::Zoh => ilc_model::Discretization::ZeroOrderHold,
            DiscretizationName::ForwardEuler => ilc_model::Discretization::ForwardEuler,
        }
    }
}
