//! `kind = "identified"`: a model identified from the machine's own trials by `ilc
//! identify` (its `model.toml` and `markov.npy`).
//!
//! | key | default | range |
//! |---|---|---|
//! | `path` | — | required; the `model.toml` written by `ilc identify`, relative to the config file |
//! | `use` | `markov` | `markov`: the estimated Markov blocks themselves (their exact FIR realization, so the lifted Ĝ is the estimate for N ≤ L), `realization`: the file's ERA realization (`ilc identify --order`) |
//!
//! `[time] dt` must be the trials' sample time (the file's `dt`).
use super::{PlantKind, PlantModel};
use crate::check::{ConfigError, Ctx};
use crate::identify::model_file::{Loaded, Use};
use crate::source::KeyPath;
use ilc_model::{ModelError, StateSpace};
use serde::Deserialize;
use std::path::Path;

/// An identified model, read and realized when the config is read.
#[derive(Debug, Clone)]
pub struct IdentifiedKind {
    model: StateSpace,
    dt: f64,
}

/// The keys of `kind = "identified"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    path: String,
    #[serde(rename = "use")]
    use_: Option<Use>,
}

impl PlantKind for IdentifiedKind {
    const KIND: &'static str = "identified";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let base = ctx.source.path().parent().unwrap_or(Path::new(""));
        let file = base.join(&k.path);
        let loaded =
            Loaded::read(&file).map_err(|e| ctx.err_value(&path.key("path"), format!("{e:#}")))?;
        let model = loaded
            .model(k.use_.unwrap_or_default())
            .map_err(|e| ctx.err_value(&path.key("use"), format!("{}: {e:#}", file.display())))?;
        Ok(Self {
            model,
            dt: loaded.file.dt,
        })
    }
}

impl PlantModel for IdentifiedKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (
            self.model.n_states(),
            self.model.n_inputs(),
            self.model.n_outputs(),
        )
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        if (dt - self.dt).abs() > 1e-12 * self.dt {
            return Err(ModelError::InvalidParameter {
                what: "[time] dt",
                expected: "the identified model's sample time (`dt` of its model.toml): a model identified at one sample time is not a model at another",
                value: dt,
            });
        }
        Ok(self.model.clone())
    }
}
