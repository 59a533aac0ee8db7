//! `kind = "gradient"`: model-free gradient ILC (ILC-MF). The gradient Gᵀe is measured by
//! an extra trial with the time-reversed error, so no model is needed.
//!
//! | key | default | range |
//! |---|---|---|
//! | `step` | `barzilai_borwein` | `barzilai_borwein` (the seed's), `safeguarded` (monotone BB), `fixed` |
//! | `fallback_step` | 0.01 | > 0, BB rules only: the first step and the step after a failed BB quotient |
//! | `alpha` | — | > 0, required for `fixed` |
//! | `model` | `none` | `none` (measured gradient, one extra trial), `nominal` (u⁺ = u + α G_nominalᵀ e from the model; `step = "fixed"` only) |
//!
//! On a nonlinear plant only `model = "nominal"` runs, with G the nominal Jacobian J(u_k)
//! (u⁺ = u + α J(u_k)ᵀ e); the measured gradient is refused: its time-reversed trial gives
//! Gᵀe only because a linear G's adjoint is its time reversal.
use super::{checked, Claim, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs};
use crate::check::{ConfigError, Ctx};
use crate::record::{RunResult, RunStatus};
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::nonlinear::NonlinearGradient;
use ilc_laws::{
    Design, GradientParams, LawError, LearningLaw, NominalGradientParams, Status, StepRule,
    StopRules,
};
use ilc_model::Contraction;
use serde::Deserialize;

/// ILC-MF.
#[derive(Debug, Clone, PartialEq)]
pub struct Gradient {
    params: GradientParams,
    /// `model = "nominal"`: the model's gradient instead of the measured one.
    nominal: bool,
}

/// `model = "none" | "nominal"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelName {
    /// The measured gradient.
    None,
    /// G_nominalᵀ e.
    Nominal,
}

/// The TOML spelling of a step rule (its parameters are separate keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepName {
    /// [`StepRule::BarzilaiBorwein`].
    BarzilaiBorwein,
    /// [`StepRule::Fixed`].
    Fixed,
    /// [`StepRule::Safeguarded`].
    Safeguarded,
}

/// `model = "nominal"`: the gradient from the model, not measured — another method than the
/// presentation's ILC-MF, so neither its name nor its Table 1 claim.
const NOMINAL_INFO: Info = Info {
    kind: "gradient",
    label: "ILC gradient (nominal model)",
    legend: "ILC-grad",
    model_required: "nominal model (its gradient Gᵀe)",
    claim: None,
    learns: true,
};

/// The keys of `kind = "gradient"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    step: Option<StepName>,
    fallback_step: Option<f64>,
    alpha: Option<f64>,
    model: Option<ModelName>,
}

impl MethodKind for Gradient {
    const INFO: Info = Info {
        kind: "gradient",
        label: "ILC-MF",
        legend: "ILC-MF",
        model_required: "none (one extra trial)",
        claim: Some(Claim {
            model: "×",
            convergence: "> 200",
        }),
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let step = match k.step.unwrap_or(StepName::BarzilaiBorwein) {
            StepName::Fixed => {
                if k.fallback_step.is_some() {
                    return Err(ctx.err(
                        &path.key("fallback_step"),
                        "only for `step = \"barzilai_borwein\"` or `\"safeguarded\"`",
                    ));
                }
                let alpha = k.alpha.ok_or_else(|| {
                    ctx.err(
                        &path.key("alpha"),
                        "missing: required for `step = \"fixed\"`",
                    )
                })?;
                StepRule::Fixed { alpha }
            }
            name => {
                if k.alpha.is_some() {
                    return Err(ctx.err(&path.key("alpha"), "only for `step = \"fixed\"`"));
                }
                let fallback = k.fallback_step.unwrap_or(StepRule::DEFAULT_FALLBACK);
                if name == StepName::Safeguarded {
                    StepRule::Safeguarded { fallback }
                } else {
                    StepRule::BarzilaiBorwein { fallback }
                }
            }
        };
        let nominal = k.model == Some(ModelName::Nominal);
        if nominal && !matches!(step, StepRule::Fixed { .. }) {
            return Err(ctx.err(
                &path.key("model"),
                "`model = \"nominal\"` needs `step = \"fixed\"` (with `alpha`)",
            ));
        }
        Ok(Self {
            params: checked(ctx, path, GradientParams { step })?,
            nominal,
        })
    }
}

impl Method for Gradient {
    fn needs_dense(&self) -> bool {
        false
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        2 * stop.max_iterations
    }
    fn shown(&self) -> &'static Info {
        if self.nominal {
            &NOMINAL_INFO
        } else {
            &Self::INFO
        }
    }
    fn plant_support(&self, nonlinear: bool) -> Result<(), String> {
        if nonlinear && !self.nominal {
            return Err("the model-free gradient needs a linear plant: its time-reversed extra trial measures Gᵀe only because a linear G's adjoint is its time reversal; on a nonlinear plant use `model = \"nominal\"` (u⁺ = u + α J(u)ᵀ e), `newton` or `norm_optimal`".into());
        }
        Ok(())
    }
    fn certificate(&self, name: &str, s: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        if s.nonlinear.is_some() {
            return vec![format!(
                "  {name} (gradient): nominal Jacobian J(u_k)ᵀ e; no certificate on a nonlinear plant (J changes with every trial)"
            )];
        }
        if let (StepRule::Fixed { alpha }, true) = (self.params.step, s.certify_densely()) {
            if let Some(line) = fixed_step_certificate(name, s, alpha, self.nominal) {
                return vec![line];
            }
        }
        let why = match self.params.step {
            StepRule::Safeguarded { .. } => "monotone by its safeguard, but no rate",
            StepRule::Fixed { .. } => "monotone when α < 2/σ_max(G)², which needs a model",
            StepRule::BarzilaiBorwein { .. } => "BB steps are not monotone",
        };
        vec![format!(
            "  {name} (gradient): model-free; no certificate ({why})"
        )]
    }
    fn verdict(&self, r: &RunResult, _: &[RunResult]) -> Option<String> {
        if self.nominal {
            // Not the presentation's model-free law: the report's generic sentence.
            return None;
        }
        let e = r.error_norms();
        let after200 = e.get(200).copied();
        let reached = e.iter().any(|&x| x <= r.tolerance);
        let monotone = e.windows(2).all(|w| w[1] <= w[0]);
        let fast = r.status == RunStatus::Law(Status::Converged) && r.iterations() <= 200;
        Some(format!(
            "{}: {}{}; the error is {}monotone. The BB step uses only measured gradients (one extra trial per iteration), and the slow directions of Gᵀ G (condition number ≈ (σ_max/σ_min)²) dominate.",
            if fast { "Differs" } else { "Agrees (> 200)" },
            if reached {
                format!("reaches {} after {} iterations", r.tolerance, r.iterations())
            } else {
                format!(
                    "never reaches {} within {} iterations (final ‖e‖₂ = {:.4})",
                    r.tolerance,
                    r.iterations(),
                    r.final_error()
                )
            },
            after200
                .map(|x| format!(", ‖e‖₂ = {x:.4} after 200"))
                .unwrap_or_default(),
            if monotone { "" } else { "not " }
        ))
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Gradient {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        let law: Box<dyn LearningLaw> = match (self.nominal, self.params.step, model.nonlinear) {
            (true, StepRule::Fixed { alpha }, Some((nonlinear, x0, steps))) => {
                Box::new(NonlinearGradient::new(nonlinear.clone(), x0, steps, alpha)?)
            }
            (true, StepRule::Fixed { alpha }, None) => {
                NominalGradientParams { alpha }.design(model.nominal)?
            }
            _ => self.params.design(model.nominal)?,
        };
        Ok(Designed::law(law))
    }
}

/// A fixed step's error iteration e⁺ = (I − α G_actual Mᵀ) e, M the gradient's matrix
/// (G_nominal for `model = "nominal"`, the measured G_actual otherwise): its 2-norm, dense,
/// where the dense G is allowed; None otherwise.
fn fixed_step_certificate(name: &str, s: &Scenario, alpha: f64, nominal: bool) -> Option<String> {
    use faer::prelude::*;
    let ga = s.actual_dense().ok()?;
    let ga = ga.matrix();
    let (m, whose) = if nominal {
        (s.nominal.dense().ok()?.matrix().to_owned(), "G_nominal")
    } else {
        (ga.to_owned(), "G_actual, measured")
    };
    let mut step = Scale(-alpha) * (ga * m.transpose());
    for i in 0..step.nrows().min(step.ncols()) {
        step[(i, i)] += 1.0;
    }
    let norm = step.singular_values().ok()?.first().copied()?;
    let sigma = m.singular_values().ok()?.first().copied()?;
    Some(format!(
        "  {name} (gradient): fixed step α = {alpha}: ‖I − α G_actual Mᵀ‖₂ = {norm:.6} with M = {whose}{}; α σ_max(M)² = {:.4} (< 2 needed on M itself)",
        if norm < 1.0 - 1e-6 {
            " (monotone error decrease certified)".to_string()
        } else if norm < 1.0 {
            format!(" (< 1 by only {:.1e}: monotone, but the slowest directions of G barely decay)", 1.0 - norm)
        } else {
            " — not < 1: no certificate".to_string()
        },
        alpha * sigma * sigma
    ))
}
