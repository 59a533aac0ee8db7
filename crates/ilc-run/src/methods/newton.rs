//! `kind = "newton"`: Newton-type ILC on a nonlinear plant, u⁺ = u + γ J(u)⁻¹ e, with J the
//! Jacobian of the *nominal* model's lifted map at the current input (re-linearized every
//! iteration) and J⁻¹e by the LTV plant-inversion recursion, O(N·n²), no dense J
//! ([`ilc_laws::nonlinear`]). Nonlinear plants only: on a linear one J = G and this is `qp`.
//!
//! | key | default | range |
//! |---|---|---|
//! | `gain` | 1 | γ > 0 (1: the full Newton step) |
//! | `damping` | 0 | μ ≥ 0: the Levenberg–Marquardt step γ(JᵀJ + μI)⁻¹Jᵀe by the LQ sweep (0: the exact inverse); under measurement noise it keeps J⁻¹ from amplifying the noise |
//! | `backtrack` | false | after a trial whose error is above the best so far, step again from the best input with 4μ (μ halves back towards `damping` after each better trial); needs `damping` > 0. Writes `damping_last`, `rejected_trials` |
use super::{checked, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs};
use crate::check::{ConfigError, Ctx};
use crate::record::RunResult;
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::nonlinear::NewtonParams;
use ilc_laws::{LawError, StopRules};
use ilc_model::Contraction;
use serde::Deserialize;

/// Newton ILC.
#[derive(Debug, Clone, PartialEq)]
pub struct Newton {
    params: NewtonParams,
}

/// The keys of `kind = "newton"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    gain: Option<f64>,
    damping: Option<f64>,
    backtrack: Option<bool>,
}

impl MethodKind for Newton {
    const INFO: Info = Info {
        kind: "newton",
        label: "ILC Newton",
        legend: "ILC-Newton",
        model_required: "nominal nonlinear model (Jacobian per trial)",
        claim: None,
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let d = NewtonParams::default();
        let params = NewtonParams {
            gain: k.gain.unwrap_or(d.gain),
            damping: k.damping.unwrap_or(d.damping),
            backtrack: k.backtrack.unwrap_or(d.backtrack),
        };
        Ok(Self {
            params: checked(ctx, path, params)?,
        })
    }
}

impl Method for Newton {
    fn needs_dense(&self) -> bool {
        false
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations
    }
    fn plant_support(&self, nonlinear: bool) -> Result<(), String> {
        if nonlinear {
            Ok(())
        } else {
            Err("`newton` is for nonlinear plants: on a linear plant J = G, and Newton ILC is `qp` (u⁺ = u + γ G⁻¹ e)".into())
        }
    }
    fn certificate(&self, name: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        vec![format!(
            "  {name} (newton): γ = {}; no global certificate on a nonlinear plant (Newton's convergence is local: near the solution the error contracts by ‖I − γ J_actual J_nominal⁻¹‖ along the trajectory)",
            self.params.gain
        )]
    }
    fn verdict(&self, _: &RunResult, _: &[RunResult]) -> Option<String> {
        None
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Newton {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        let Some((nonlinear, x0, steps)) = model.nonlinear else {
            return Err(LawError::Unsupported(
                "`newton` needs a nonlinear plant".into(),
            ));
        };
        self.params
            .design(nonlinear.clone(), x0, steps)
            .map(|law| Designed::law(Box::new(law)))
    }
}
