//! `kind = "qp"`: ILC-QP, Δu = γ G_nominal⁻¹ e_k (seed Algorithm 2, with a learning gain).
//!
//! | key | default | range |
//! |---|---|---|
//! | `solver` | `lu` | `lu` (dense LU), `recursion` (O(N·n²), matrix-free), `qp` (clarabel) |
//! | `gain` | 1 | γ > 0; converges on the seed for 0 < γ < 2/m, γ < 1 trades speed for noise |
use super::{learn, Claim, Dims, Failure, Finished, Info, Method, MethodKind, Observe};
use crate::check::{ConfigError, Ctx};
use crate::record::{RunResult, RunStatus};
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::{Design, InverseParams, InverseSolver, Status, StopRules};
use ilc_model::Contraction;
use serde::Deserialize;

/// ILC-QP.
#[derive(Debug, Clone, PartialEq)]
pub struct Qp {
    params: InverseParams,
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
        let gain = match k.gain {
            Some(g) => ctx.positive(&path.key("gain"), g)?,
            None => 1.0,
        };
        Ok(Self {
            params: InverseParams {
                solver: k.solver.unwrap_or_default(),
                gain,
            },
        })
    }
}

impl Method for Qp {
    fn needs_dense(&self) -> bool {
        self.params.solver != InverseSolver::Recursion
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations.min(50)
    }
    fn certificate(&self, name: &str, _: &Scenario, c: Option<&Contraction>) -> Vec<String> {
        let gain = self.params.gain;
        c.map(|k| {
            let mut line = format!(
                "  {name} (qp): contraction norm {:.6}, spectral radius {:.6}",
                k.norm, k.spectral_radius
            );
            if !self.unit_gain() {
                line.push_str(&format!(
                    " (for gain 1; with γ = {gain} the iteration matrix is I − γ G_a G_n⁻¹)"
                ));
            }
            line
        })
        .into_iter()
        .collect()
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
    fn run(
        &self,
        s: &Scenario,
        stop: &StopRules,
        _: Option<usize>,
        observe: Observe<'_>,
    ) -> Result<Finished, Failure> {
        learn(s, stop, |n| self.params.design(n), observe)
    }
}
