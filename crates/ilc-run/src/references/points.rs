//! `kind = "points"`: a point-to-point task, the outputs prescribed at a few steps only (the
//! seed's waypoints, without the circle between them). The laws that learn it (`qp`,
//! `norm_optimal`, `constrained`) see the errors at those steps alone; ‖e‖ in every table is
//! the points' error.
//!
//! | key | default | range |
//! |---|---|---|
//! | `points` | — | required: `[{ step = 50, position = [-1.0, 1.0], weight = 1.0 }, …]`; `step` an output step of the trial (1..=N for a strictly proper plant), one point per step; `position` one value per output; `weight` > 0 (default 1: used by `norm_optimal`) |
use super::{ReferenceKind, ReferenceModel, Shape};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{ModelError, OutputWindow, Reference, Waypoint};
use serde::Deserialize;

/// The prescribed points, checked against the trial and the outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct PointsKind {
    points: Vec<Waypoint>,
    weights: Vec<f64>,
}

/// One point as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPoint {
    step: usize,
    position: Vec<f64>,
    weight: Option<f64>,
}

/// The keys of `kind = "points"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    points: Vec<RawPoint>,
}

impl ReferenceKind for PointsKind {
    const KIND: &'static str = "points";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, shape: Shape) -> Result<Self, ConfigError> {
        let key = path.key("points");
        if k.points.is_empty() {
            return Err(ctx.err(
                &key,
                "no points: at least one `{ step, position }` is needed",
            ));
        }
        if shape.feedback {
            return Err(ctx.err(
                &path.key("kind"),
                "a points reference is not supported on a feedback plant (the loop needs its reference at every sample)",
            ));
        }
        let (mut points, mut weights) = (Vec::new(), Vec::new());
        for (i, p) in k.points.iter().enumerate() {
            let at = key.index(i);
            if !(1..=shape.steps).contains(&p.step) {
                return Err(ctx.err(
                    &at.key("step"),
                    format!(
                        "must be an output step of the trial, 1..={} (time.steps), got {}",
                        shape.steps, p.step
                    ),
                ));
            }
            if let Some(j) = points.iter().position(|o: &Waypoint| o.step == p.step) {
                return Err(ctx.err(
                    &at.key("step"),
                    format!(
                        "step {} has two points (points[{j}] and points[{i}]): one point per step",
                        p.step
                    ),
                ));
            }
            ctx.len(
                &at.key("position"),
                &p.position,
                shape.outputs,
                "one per output",
            )?;
            ctx.finite(&at.key("position"), &p.position)?;
            let weight = match p.weight {
                Some(w) => ctx.positive(&at.key("weight"), w)?,
                None => 1.0,
            };
            points.push(Waypoint {
                step: p.step,
                position: p.position.clone(),
            });
            weights.push(weight);
        }
        Ok(Self { points, weights })
    }
}

impl ReferenceModel for PointsKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn build(
        &self,
        _dt: f64,
        window: OutputWindow,
        outputs: usize,
    ) -> Result<Reference, ModelError> {
        Reference::points(window, outputs, &self.points, Some(&self.weights))
    }
    fn is_points(&self) -> bool {
        true
    }
}
