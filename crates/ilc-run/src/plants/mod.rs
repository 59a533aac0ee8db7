//! Plant kinds (`[plant.nominal]`, `[plant.actual]`): one module per kind, each with its
//! TOML keys and how it becomes a discrete model; [`REGISTRY`] is the only other place a
//! kind is named.
use crate::check::{take_kind, unknown_kind, ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{ModelError, StateSpace};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::fmt;
use std::sync::Arc;

pub mod double_integrator;
pub mod state_space;

/// Every plant kind.
pub const REGISTRY: &[Entry] = &[
    Entry::of::<double_integrator::DoubleIntegrator>(),
    Entry::of::<state_space::StateSpaceKind>(),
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

/// A registry entry.
#[derive(Clone, Copy)]
pub struct Entry {
    /// The TOML `kind`.
    pub kind: &'static str,
    parse: fn(&Ctx<'_>, &KeyPath, toml::Table) -> Result<Arc<dyn PlantModel>, ConfigError>,
}

impl fmt::Debug for Entry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.kind)
    }
}

impl Entry {
    /// The entry of kind `K`.
    pub const fn of<K: PlantKind>() -> Self {
        Self {
            kind: K::KIND,
            parse: parse_as::<K>,
        }
    }
}

fn parse_as<K: PlantKind>(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    table: toml::Table,
) -> Result<Arc<dyn PlantModel>, ConfigError> {
    let keys: K::Keys = ctx.kinded(path, table, K::KIND, &["kind"])?;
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
    let kind = take_kind(ctx, path, &mut table)?;
    match REGISTRY.iter().find(|e| e.kind == kind) {
        Some(e) => (e.parse)(ctx, path, table),
        None => {
            let kinds: Vec<&str> = REGISTRY.iter().map(|e| e.kind).collect();
            Err(unknown_kind(ctx, path, &kind, &kinds))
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
