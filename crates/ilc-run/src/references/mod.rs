//! Reference kinds (`[reference]`): one module per kind; [`REGISTRY`] is the only other
//! place a kind is named.
use crate::check::{lookup, ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{ModelError, OutputWindow, Reference};
use serde::de::DeserializeOwned;
use std::fmt;
use std::sync::Arc;

pub mod circle;
pub mod csv;
pub mod points;

/// Every reference kind.
pub const REGISTRY: &[Entry] = &[
    entry::<circle::CircleKind>(),
    entry::<csv::CsvKind>(),
    entry::<points::PointsKind>(),
];

/// What the reference must fit: the trial length and the plant's outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Trial length N.
    pub steps: usize,
    /// Outputs p.
    pub outputs: usize,
    /// Whether the plant is a feedback loop (a CSV may then give r(0) as an extra first row).
    pub feedback: bool,
}

/// A validated reference description.
pub trait ReferenceModel: fmt::Debug + Send + Sync {
    /// The TOML `kind`.
    fn kind(&self) -> &'static str;
    /// The sampled reference over the lifted output window.
    ///
    /// # Errors
    /// A reference that does not fit the window.
    fn build(&self, dt: f64, window: OutputWindow, outputs: usize)
        -> Result<Reference, ModelError>;
    /// r(0), the reference fed to a feedback loop at sample 0 (before the first target
    /// sample), when the kind gives it; None: the loop's output at x_0.
    fn initial_sample(&self) -> Option<&[f64]> {
        None
    }
    /// Whether it is a point-to-point task (outputs at a few steps only).
    fn is_points(&self) -> bool {
        false
    }
    /// The circle, for the figure of its angle and rate (None for other kinds).
    fn as_circle(&self) -> Option<&ilc_model::Circle> {
        None
    }
}

/// How a reference kind is read from TOML.
pub trait ReferenceKind: ReferenceModel + Sized + 'static {
    /// The TOML `kind`.
    const KIND: &'static str;
    /// The kind's keys (`deny_unknown_fields`).
    type Keys: DeserializeOwned;
    /// Validates the keys (and reads any data file).
    ///
    /// # Errors
    /// An invalid value, at its key under `path`.
    fn validate(
        keys: Self::Keys,
        ctx: &Ctx<'_>,
        path: &KeyPath,
        shape: Shape,
    ) -> Result<Self, ConfigError>;
}

/// Reads the keys of one kind.
pub type Parser =
    fn(&Ctx<'_>, &KeyPath, toml::Table, Shape) -> Result<Arc<dyn ReferenceModel>, ConfigError>;

/// A registry entry.
pub type Entry = crate::check::Entry<Parser>;

/// The entry of kind `K`.
pub const fn entry<K: ReferenceKind>() -> Entry {
    Entry {
        kind: K::KIND,
        parse: parse_as::<K>,
    }
}

fn parse_as<K: ReferenceKind>(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    table: toml::Table,
    shape: Shape,
) -> Result<Arc<dyn ReferenceModel>, ConfigError> {
    let keys: K::Keys = ctx.kinded(path, table, K::KIND, &["kind"])?;
    Ok(Arc::new(K::validate(keys, ctx, path, shape)?))
}

/// Parses the `[reference]` table.
///
/// # Errors
/// An unknown kind or an invalid key, located in the file.
pub fn parse(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    mut table: toml::Table,
    shape: Shape,
) -> Result<Arc<dyn ReferenceModel>, ConfigError> {
    let parse = lookup(ctx, path, &mut table, REGISTRY)?;
    parse(ctx, path, table, shape)
}
