//! `kind = "circle"`: a circle traversed once in N·dt (the seed's reference).
//!
//! | key | default | range |
//! |---|---|---|
//! | `center` | [−1, 0] | two finite numbers |
//! | `radius` | 1 | > 0 |
//! | `profile` | `uniform` | `uniform`, `smooth` (zero angular velocity at both ends) |
use super::{ReferenceKind, ReferenceModel, Shape};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{AngleProfile, Circle, ModelError, OutputWindow, Reference};
use serde::Deserialize;

/// A circle reference (needs a plant with 2 outputs).
#[derive(Debug, Clone, PartialEq)]
pub struct CircleKind(Circle);

/// The keys of `kind = "circle"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    center: Option<Vec<f64>>,
    radius: Option<f64>,
    profile: Option<AngleProfile>,
}

impl ReferenceKind for CircleKind {
    const KIND: &'static str = "circle";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, shape: Shape) -> Result<Self, ConfigError> {
        if shape.outputs != 2 {
            return Err(ctx.err(
                &path.key("kind"),
                format!(
                    "a circle needs a plant with 2 outputs, this one has {}",
                    shape.outputs
                ),
            ));
        }
        let center = k.center.unwrap_or_else(|| vec![-1.0, 0.0]);
        ctx.len(&path.key("center"), &center, 2, "x, y")?;
        ctx.finite(&path.key("center"), &center)?;
        let radius = ctx.positive(&path.key("radius"), k.radius.unwrap_or(1.0))?;
        Ok(Self(Circle {
            center: [center[0], center[1]],
            radius,
            profile: k.profile.unwrap_or_default(),
        }))
    }
}

impl ReferenceModel for CircleKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn build(&self, dt: f64, window: OutputWindow, _: usize) -> Result<Reference, ModelError> {
        Reference::circle(&self.0, dt, window)
    }
    fn as_circle(&self) -> Option<&Circle> {
        Some(&self.0)
    }
}
