//! `kind = "unicycle"`: the seed's robot as a differential-drive base, state
//! `[p_x, p_y, θ]`, input `[v, ω]`, output `[p_x, p_y]`, discretized exactly for inputs held
//! over dt ([`ilc_model::nonlinear::Unicycle`]). Nonlinear: the laws that accept it
//! linearize it along each trial's trajectory (`newton`, `norm_optimal`); the others are
//! refused when the config is read.
//!
//! | key | default | range |
//! |---|---|---|
//! | `speed_gain` | 1 | finite, > 0: scales v (a wheel-radius error) |
//! | `turn_gain` | 1 | finite, > 0: scales ω (a track-width error) |
use super::{PlantKind, PlantModel};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::nonlinear::{NonlinearModel, Unicycle};
use ilc_model::{ModelError, StateSpace};
use serde::Deserialize;
use std::sync::Arc;

/// The unicycle with its gains.
#[derive(Debug, Clone, PartialEq)]
pub struct UnicycleKind {
    speed_gain: f64,
    turn_gain: f64,
}

/// The keys of `kind = "unicycle"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    speed_gain: Option<f64>,
    turn_gain: Option<f64>,
}

impl PlantKind for UnicycleKind {
    const KIND: &'static str = "unicycle";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        Ok(Self {
            speed_gain: ctx.positive(&path.key("speed_gain"), k.speed_gain.unwrap_or(1.0))?,
            turn_gain: ctx.positive(&path.key("turn_gain"), k.turn_gain.unwrap_or(1.0))?,
        })
    }
}

impl PlantModel for UnicycleKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (3, 2, 2)
    }
    fn discrete(&self, _dt: f64) -> Result<StateSpace, ModelError> {
        Err(ModelError::Nonlinear {
            operation: "a discrete LTI model",
        })
    }
    fn nonlinear(&self, dt: f64) -> Option<Result<Arc<dyn NonlinearModel>, ModelError>> {
        Some(
            Unicycle::new(dt, self.speed_gain, self.turn_gain)
                .map(|u| Arc::new(u) as Arc<dyn NonlinearModel>),
        )
    }
}
