//! `kind = "transfer_function"`: a SISO transfer function num/den in descending powers of s
//! (continuous, realized in controllable canonical form and discretized) or z (discrete).
//!
//! | key | default | range |
//! |---|---|---|
//! | `num` | — | required; finite, non-empty; exactly-zero leading entries are dropped |
//! | `den` | — | required; finite, leading entry ≠ 0, degree ≥ degree of `num` (proper) |
//! | `time` | `continuous` | `continuous`, `discrete` (sample time `time.dt`) |
//! | `discretization` | `zoh` | continuous only: `zoh`, `forward_euler` |
use super::state_space::TimeName;
use super::{DiscretizationName, PlantKind, PlantModel};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{Discretization, ModelError, StateSpace, TimeDomain, TransferFunction};
use serde::Deserialize;

/// A validated SISO transfer function.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunctionKind {
    /// num/den (its domain is a placeholder for discrete functions: `time.dt` is applied
    /// when the model is built).
    tf: TransferFunction,
    /// None for a discrete function.
    discretization: Option<Discretization>,
}

/// The keys of `kind = "transfer_function"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    num: Vec<f64>,
    den: Vec<f64>,
    time: Option<TimeName>,
    discretization: Option<DiscretizationName>,
}

/// Validates num/den, naming the key at fault.
pub(crate) fn checked(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    num: &[f64],
    den: &[f64],
    domain: TimeDomain,
) -> Result<TransferFunction, ConfigError> {
    ctx.finite(&path.key("num"), num)?;
    ctx.finite(&path.key("den"), den)?;
    TransferFunction::new(num, den, domain).map_err(|e| {
        let key = match e {
            ModelError::Improper { .. } => "num",
            ModelError::ZeroPolynomial { what: "numerator" } => "num",
            _ => "den",
        };
        ctx.err(&path.key(key), e.to_string())
    })
}

impl PlantKind for TransferFunctionKind {
    const KIND: &'static str = "transfer_function";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let (domain, discretization) = match k.time.unwrap_or_default() {
            TimeName::Continuous => (
                TimeDomain::Continuous,
                Some(k.discretization.unwrap_or_default().into()),
            ),
            TimeName::Discrete => {
                if k.discretization.is_some() {
                    return Err(ctx.err(
                        &path.key("discretization"),
                        "only for `time = \"continuous\"` models",
                    ));
                }
                (TimeDomain::Discrete { dt: 1.0 }, None)
            }
        };
        Ok(Self {
            tf: checked(ctx, path, &k.num, &k.den, domain)?,
            discretization,
        })
    }
}

impl TransferFunctionKind {
    /// The realization in `domain`.
    fn realize(&self, domain: TimeDomain) -> Result<StateSpace, ModelError> {
        TransferFunction::new(self.tf.num(), self.tf.den(), domain)?.to_state_space()
    }
}

impl PlantModel for TransferFunctionKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (self.tf.den().len() - 1, 1, 1)
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        match self.discretization {
            Some(method) => self.realize(TimeDomain::Continuous)?.discretize(dt, method),
            None => self.realize(TimeDomain::Discrete { dt }),
        }
    }
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        self.discretization
            .map(|_| self.realize(TimeDomain::Continuous))
    }
}
