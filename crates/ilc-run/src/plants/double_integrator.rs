//! `kind = "double_integrator"`: the seed's planar double integrator, state
//! `[p_x, v_x, p_y, v_y]`, `A[0,1] = A[2,3] = velocity_gain`.
//!
//! | key | default | range |
//! |---|---|---|
//! | `velocity_gain` | 1 | finite (the seed's actual robot: 0.8) |
//! | `discretization` | `zoh` | `zoh`, `forward_euler` |
use super::{DiscretizationName, PlantKind, PlantModel};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{Discretization, ModelError, StateSpace};
use serde::Deserialize;

/// The planar double integrator.
#[derive(Debug, Clone, PartialEq)]
pub struct DoubleIntegrator {
    velocity_gain: f64,
    discretization: Discretization,
}

/// The keys of `kind = "double_integrator"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    velocity_gain: Option<f64>,
    discretization: Option<DiscretizationName>,
}

impl PlantKind for DoubleIntegrator {
    const KIND: &'static str = "double_integrator";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let velocity_gain =
            ctx.finite_scalar(&path.key("velocity_gain"), k.velocity_gain.unwrap_or(1.0))?;
        Ok(Self {
            velocity_gain,
            discretization: k.discretization.unwrap_or_default().into(),
        })
    }
}

impl PlantModel for DoubleIntegrator {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (4, 2, 2)
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        StateSpace::double_integrator_2d(self.velocity_gain)?.discretize(dt, self.discretization)
    }
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        Some(StateSpace::double_integrator_2d(self.velocity_gain))
    }
}
