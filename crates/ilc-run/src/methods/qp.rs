//! `kind = "qp"`: ILC-QP, Δu = γ G_nominal⁻¹ e_k (seed Algorithm 2, with a learning gain).
//!
//! | key | default | range |
//! |---|---|---|
//! | `solver` | the recursion where it applies, else `lu` | `lu` (dense LU of G, O(N²) per update), `recursion` (O(N·n²), matrix-free), `qp` (clarabel) |
//! | `gain` | 1 | γ > 0; converges on the seed for 0 < γ < 2/m, γ < 1 trades speed for noise |
//!
//! Without `solver`, the plant-inversion recursion runs whenever the nominal model allows it
//! (square, strictly proper, an invertible first Markov parameter) — it is exact for the same
//! plants, O(N·n²) instead of an O(N³) factorization and O(N²) solves — and the dense LU
//! otherwise. `summary.json` names the path that ran (`runs[].solver`).
use super::{
    checked, Claim, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, ModelRefusal,
    Runs,
};
use crate::check::{ConfigError, Ctx};
use crate::record::{RunResult, RunStatus};
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::{Design, InverseParams, InverseSolver, LawError, Status, StopRules};
use ilc_model::Contraction;
use serde::Deserialize;

/// ILC-QP.
#[derive(Debug, Clone, PartialEq)]
pub struct Qp {
    params: InverseParams,
    /// `solver` as written (None: the recursion where it applies).
    solver: Option<InverseSolver>,
}

/// The keys of `kind = "qp"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    solver: Option<InverseSolver>,
    gain: Option<f64>,
}

impl Qp {
    /// Whether the gain is the seed's (exactly 1).
    #[allow(clippy::float_cmp)]
    fn unit_gain(&self) -> bool {
        self.params.gain == 1.0
    }
}

impl MethodKind for Qp {
    const INFO: Info = Info {
        kind: "qp",
        label: "ILC-QP",
        legend: "ILC-QP",
        model_required: "nominal lifted G",
        claim: Some(Claim {
            model: "Less accurate",
            convergence: "< 10",
        }),
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let d = InverseParams::default();
        let params = InverseParams {
            solver: k.solver.unwrap_or(InverseSolver::Recursion),
            gain: k.gain.unwrap_or(d.gain),
        };
        Ok(Self {
            params: checked(ctx, path, params)?,
            solver: k.solver,
        })
    }
}

impl Method for Qp {
    /// ILC-QP inverts G_nominal: a zero outside the unit circle makes that inverse grow like
    /// |z|^N, so the update is round-off times 10^(N·log|z|) and the machine would be handed
    /// it. Refused, as the filter law's `inverse` is.
    fn check_model(&self, model: &ilc_model::StateSpace) -> Result<Vec<String>, ModelRefusal> {
        let Ok(poles) = ilc_laws::inverse::inversion_poles(model) else {
            // Not square or no invertible leading block: the LU path reports it at design.
            return Ok(Vec::new());
        };
        match super::filter::outside(&poles) {
            None => Ok(Vec::new()),
            Some(zero) => Err(ModelRefusal {
                key: "kind",
                message: format!(
                    "ILC-QP inverts G_nominal, which has a zero outside the unit circle at {zero}: it is non-minimum-phase, so its exact inverse grows like |z|^N over the trial (a sampled plant of relative degree ≥ 3 has such a sampling zero, e.g. a force actuator with a lag); use `kind = \"norm_optimal\"` with a small `r`, which inverts only what a bounded input can reach"
                ),
            }),
        }
    }
    /// On a points task: Δu = γ S⁺ e_P ([`ilc_laws::PointUpdate::MinimumNorm`]).
    fn points_support(&self) -> Result<(), String> {
        match self.solver {
            None => Ok(()),
            Some(_) => Err("`solver` chooses how ILC-QP inverts the whole G; a points reference has its own update (the minimum-norm Δu = γ S⁺ e_P): remove `solver`".into()),
        }
    }
    fn needs_dense(&self) -> bool {
        !matches!(self.solver, None | Some(InverseSolver::Recursion))
    }
    /// `solver = "qp"` solves min ‖Δu‖ s.t. G Δu = γ e with clarabel, to its tolerance: the
    /// map it approximates is the LU path's γ G⁻¹, probed from that law (a probe of the QP
    /// path would cost N·m interior-point solves and fail the probe's linearity check on the
    /// solver's tolerance).
    fn linear_part(
        &self,
        s: &Scenario,
    ) -> Option<anyhow::Result<ilc_laws::operator::LinearUpdate>> {
        if self.solver != Some(InverseSolver::Qp) {
            return None;
        }
        let lu = InverseParams {
            solver: InverseSolver::Lu,
            ..self.params
        };
        Some((|| {
            let mut law = lu.design(&s.nominal)?;
            Ok(ilc_laws::operator::LinearUpdate::probe(
                law.as_mut(),
                s.nominal.n_inputs(),
                s.nominal.n_outputs(),
            )?)
        })())
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations.min(50)
    }
    fn model_inverse_gain(&self) -> Option<f64> {
        Some(self.params.gain)
    }
    fn certificate(&self, name: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        let mut lines = Vec::new();
        if !self.unit_gain() {
            lines.push(format!(
                "  {name} (qp): γ = {}: the operator is I − γ G_a G_n⁻¹ (the line above is of this run's own γ)",
                self.params.gain
            ));
        }
        if self.solver == Some(InverseSolver::Qp) {
            lines.push(format!(
                "  {name} (qp): solver = \"qp\": the bound above is of the exact update γ G_n⁻¹ e that clarabel solves for; its interior-point tolerance (≈ 4e-4 relative on the seed) perturbs every update by that much, which the bound does not cover"
            ));
        }
        lines
    }
    fn verdict(&self, r: &RunResult, _: &[RunResult]) -> Option<String> {
        let it = r.iterations();
        (r.status == RunStatus::Law(Status::Converged) && it < 10).then(|| {
            if self.unit_gain() {
                format!("Agrees: {it} iterations; the error shrinks by ‖I − G_a G_n⁻¹‖ = |1 − m| each iteration.")
            } else {
                format!("Agrees: {it} iterations with learning gain γ = {}; the error shrinks by ‖I − γ G_a G_n⁻¹‖ (= |1 − γ m| for G_a = m G_n) each iteration.", self.params.gain)
            }
        })
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Qp {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        let gain = self.params.gain;
        if let Some(designed) =
            super::points::law(model, ilc_laws::PointUpdate::MinimumNorm { gain })
        {
            return designed;
        }
        let (law, used) = match (self.solver, self.params.design(model.nominal)) {
            // The recursion does not apply (e.g. D ≠ 0): the dense LU, where G fits.
            (None, Err(_)) => {
                model.dense_allowed()?;
                let lu = InverseParams {
                    solver: InverseSolver::Lu,
                    ..self.params
                };
                (lu.design(model.nominal)?, InverseSolver::Lu)
            }
            (_, law) => (law?, self.params.solver),
        };
        let name = match used {
            InverseSolver::Lu => "lu",
            InverseSolver::Recursion => "recursion",
            InverseSolver::Qp => "qp",
        };
        let mut designed = Designed::law(law);
        designed.extras.insert("solver".into(), name.into());
        Ok(designed)
    }
}
