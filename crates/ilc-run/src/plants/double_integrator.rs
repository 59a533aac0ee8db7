//! `kind = "double_integrator"`: the seed's planar double integrator, state
//! `[p_x, v_x, p_y, v_y]`, `A[0,1] = A[2,3] = velocity_gain`; with `damping` and
//! `actuator_lag` the robot of `real-machines.md` §1 ("robot-lag"): per axis a mass
//! M = 1/`velocity_gain` with viscous damping c driven by a force actuator with a first-order
//! lag τ,
//!
//! ```text
//! ṗ = g v,   v̇ = f − c g v,   τ ḟ = u − f        (g = velocity_gain = 1/M: M p̈ = f − c ṗ)
//! ```
//!
//! state `[p_x, v_x, f_x, p_y, v_y, f_y]` (without a lag f = u and the state is
//! `[p_x, v_x, p_y, v_y]`; `initial_state` has that length). The velocity state is scaled so
//! that `velocity_gain` keeps its seed meaning: ṗ = g v is the physical velocity.
//!
//! | key | default | range |
//! |---|---|---|
//! | `velocity_gain` | 1 | finite (the seed's actual robot: 0.8; 1/mass) |
//! | `mass` | — | > 0, kg: velocity_gain = 1/mass (give one of the two) |
//! | `damping` | 0 | ≥ 0, N·s/m: viscous damping c (robot-lag: 0.2) |
//! | `actuator_lag` | 0 | ≥ 0, s: the force actuator's time constant τ (robot-lag: 0.02) |
//! | `discretization` | `zoh` | `zoh`, `forward_euler` |
use super::{DiscretizationName, PlantKind, PlantModel};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use faer::Mat;
use ilc_model::{Discretization, ModelError, StateSpace, TimeDomain};
use serde::Deserialize;

/// The planar double integrator.
#[derive(Debug, Clone, PartialEq)]
pub struct DoubleIntegrator {
    velocity_gain: f64,
    damping: f64,
    actuator_lag: f64,
    discretization: Discretization,
}

/// The keys of `kind = "double_integrator"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    velocity_gain: Option<f64>,
    mass: Option<f64>,
    damping: Option<f64>,
    actuator_lag: Option<f64>,
    discretization: Option<DiscretizationName>,
}

impl PlantKind for DoubleIntegrator {
    const KIND: &'static str = "double_integrator";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let velocity_gain = match (k.velocity_gain, k.mass) {
            (Some(_), Some(_)) => {
                return Err(ctx.err(
                    &path.key("mass"),
                    "give `mass` or `velocity_gain` (= 1/mass), not both",
                ))
            }
            (None, Some(m)) => 1.0 / ctx.positive(&path.key("mass"), m)?,
            (g, None) => ctx.finite_scalar(&path.key("velocity_gain"), g.unwrap_or(1.0))?,
        };
        let nonnegative = |key: &str, v: Option<f64>| {
            let v = v.unwrap_or(0.0);
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(ctx.err_value(&path.key(key), "must be a finite number ≥ 0"))
            }
        };
        Ok(Self {
            velocity_gain,
            damping: nonnegative("damping", k.damping)?,
            actuator_lag: nonnegative("actuator_lag", k.actuator_lag)?,
            discretization: k.discretization.unwrap_or_default().into(),
        })
    }
}

impl PlantModel for DoubleIntegrator {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (2 * self.axis_states(), 2, 2)
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        self.model()?.discretize(dt, self.discretization)
    }
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        Some(self.model())
    }
}

impl DoubleIntegrator {
    fn axis_states(&self) -> usize {
        if self.actuator_lag > 0.0 {
            3
        } else {
            2
        }
    }

    /// The continuous model: the seed's double integrator itself when there is neither
    /// damping nor lag (so that the seed's numbers come from the very same matrices).
    fn model(&self) -> Result<StateSpace, ModelError> {
        let g = self.velocity_gain;
        if self.damping == 0.0 && self.actuator_lag == 0.0 {
            return StateSpace::double_integrator_2d(g);
        }
        let s = self.axis_states();
        let (mut a, mut b, mut c) = (
            Mat::zeros(2 * s, 2 * s),
            Mat::zeros(2 * s, 2),
            Mat::zeros(2, 2 * s),
        );
        for axis in 0..2 {
            let (p, v) = (axis * s, axis * s + 1);
            a[(p, v)] = g;
            a[(v, v)] = -self.damping * g;
            c[(axis, p)] = 1.0;
            if s == 3 {
                let f = axis * s + 2;
                a[(v, f)] = 1.0;
                a[(f, f)] = -1.0 / self.actuator_lag;
                b[(f, axis)] = 1.0 / self.actuator_lag;
            } else {
                b[(v, axis)] = 1.0;
            }
        }
        StateSpace::new(a, b, c, None, TimeDomain::Continuous)
    }
}
