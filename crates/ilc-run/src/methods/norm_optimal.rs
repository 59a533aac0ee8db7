//! `kind = "norm_optimal"`: Δu = (q GᵀG + r I)⁻¹ q Gᵀ e_k.
//!
//! | key | default | range |
//! |---|---|---|
//! | `q` | 1 | > 0 (a number: Q = q·I) |
//! | `r` | 1e-6 | > 0 (R = r·I) |
//! | `effort` | 0 | ρ ≥ 0: J adds ρ‖u_{k+1}‖² (Norrlöf's optimization ILC) |
//! | `smoothness` | 0 | λ ≥ 0, points references only: R = r(I + λ DᵀD), the input change's first differences weighted too |
//!
//! On a points reference (`[reference] kind = "points"`) the law is
//! Δu = argmin q‖e_P − S Δu‖²_W + r‖Δu‖²_R + ρ‖u + Δu‖² over the prescribed rows S of G and
//! the points' weights W ([`ilc_laws::PointUpdate::Weighted`]).
//!
//! On a nonlinear plant G is the nominal Jacobian J(u_k), re-linearized every iteration and
//! solved as the LQ tracking problem of the linearized trial (a Riccati sweep, O(N·(n + m)³),
//! [`ilc_laws::nonlinear::lq_tracking_step`]); `effort` must be 0 there.
use super::{
    checked, scalar_weight, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs,
};
use crate::check::{ConfigError, Ctx};
use crate::record::RunResult;
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::nonlinear::NonlinearNormOptimal;
use ilc_laws::{Design, LawError, NormOptimalParams, StopRules};
use ilc_model::Contraction;
use ilc_mpc::Weight;
use serde::Deserialize;

/// Norm-optimal ILC.
#[derive(Debug, Clone, PartialEq)]
pub struct NormOptimal {
    params: NormOptimalParams,
    smoothness: f64,
}

/// The keys of `kind = "norm_optimal"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    q: Option<Weight>,
    r: Option<Weight>,
    effort: Option<f64>,
    smoothness: Option<f64>,
}

impl MethodKind for NormOptimal {
    const INFO: Info = Info {
        kind: "norm_optimal",
        label: "ILC norm-optimal",
        legend: "ILC-NO",
        model_required: "nominal lifted G",
        claim: None,
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let d = NormOptimalParams::default();
        let params = NormOptimalParams {
            q: scalar_weight(ctx, &path.key("q"), k.q.as_ref(), d.q)?,
            r: scalar_weight(ctx, &path.key("r"), k.r.as_ref(), d.r)?,
            effort: k.effort.unwrap_or(d.effort),
        };
        let smoothness = k.smoothness.unwrap_or(0.0);
        if !(smoothness.is_finite() && smoothness >= 0.0) {
            return Err(ctx.err(
                &path.key("smoothness"),
                format!("must be finite and ≥ 0, got {smoothness}"),
            ));
        }
        Ok(Self {
            params: checked(ctx, path, params)?,
            smoothness,
        })
    }
}

impl Method for NormOptimal {
    fn needs_dense(&self) -> bool {
        true
    }
    fn needs_dense_for(&self, s: &Scenario) -> bool {
        // Points tasks use rows of G; nonlinear plants their LTV sweep; LTI plants the
        // two-pass form where it applies (no G at any N).
        let model = DesignModel::of(s);
        model.points.is_some()
            || (model.nonlinear.is_none() && self.params.needs_dense(model.nominal))
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations + 200
    }
    fn plant_support(&self, _nonlinear: bool) -> Result<(), String> {
        Ok(())
    }
    fn points_support(&self) -> Result<(), String> {
        Ok(())
    }
    fn needs_points(&self) -> Option<&'static str> {
        (self.smoothness > 0.0).then_some("smoothness")
    }
    fn certificate(&self, name: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        vec![format!(
            "  {name} (norm_optimal): r = {} slows learning; it does not make the law robust by itself: e_{{k+1}} = (I − G_a (q G_nᵀG_n + r I)⁻¹ q G_nᵀ) e_k never grows only where the model error keeps G_a G_nᵀ + G_n G_aᵀ positive enough, and a phase error beyond 90° at a frequency the law updates makes it grow for every r",
            self.params.r
        )]
    }
    fn verdict(&self, _: &RunResult, _: &[RunResult]) -> Option<String> {
        None
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for NormOptimal {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        let p = self.params;
        let weighted = ilc_laws::PointUpdate::Weighted {
            q: p.q,
            r: p.r,
            effort: p.effort,
            smoothness: self.smoothness,
        };
        if let Some(designed) = super::points::law(model, weighted) {
            return designed;
        }
        let Some((nonlinear, x0, steps)) = model.nonlinear else {
            return self.params.design(model.nominal).map(Designed::law);
        };
        if self.params.effort != 0.0 {
            return Err(LawError::Unsupported(
                "`effort` is not supported on a nonlinear plant (set it to 0)".into(),
            ));
        }
        let (q, r) = (self.params.q, self.params.r);
        NonlinearNormOptimal::new(nonlinear.clone(), x0, steps, q, r)
            .map(|law| Designed::law(Box::new(law)))
    }
}
