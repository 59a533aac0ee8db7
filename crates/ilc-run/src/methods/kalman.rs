//! `kind = "kalman"`: Kalman-filter-based ILC ([`ilc_laws::kalman`]): the learning gain from
//! the propagated covariance of u* − u_k and the measurement noise σ², per singular direction
//! of the nominal G (one SVD at design, O(N²) per update).
//!
//! | key | default | range |
//! |---|---|---|
//! | `sigma` | estimated | σ > 0, the measurement noise per output sample |
//! | `repeats` | 5 | R ≥ 2 when `sigma` is not given: the first update runs u_0 R − 1 more times and estimates σ from the spread of the R trials (`runs[].noise_estimate`) |
//! | `p0` | from trial 0 | > 0, the prior variance per input sample of u* − u_0 (default: the larger of u_0's mean square and the p0 with E‖e_0‖² = p0 Σ s_i² + Nσ²; `runs[].p0`) |
//! | `process` | 0 | q ≥ 0, the drift variance of u* per input sample and trial |
//! | `gate` | 4.0 | κ > 0: a direction whose error exceeds κ predicted standard deviations gets its variance from the measurement (covariance matching; the model's error is what the filter did not predict); `inf` turns it off |
//!
//! With q = 0 the gain decreases like 1/(k + 1): the harmonic schedule's, weighed per
//! direction by how much the model says that direction can be learned above the noise.
use super::{checked, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs};
use crate::check::{ConfigError, Ctx};
use crate::record::RunResult;
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::kalman::{KalmanParams, Sigma};
use ilc_laws::{Design, LawError, StopRules};
use ilc_model::Contraction;
use serde::Deserialize;

/// Kalman-filter ILC.
#[derive(Debug, Clone, PartialEq)]
pub struct Kalman {
    params: KalmanParams,
}

/// The keys of `kind = "kalman"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    sigma: Option<f64>,
    repeats: Option<usize>,
    p0: Option<f64>,
    process: Option<f64>,
    gate: Option<f64>,
}

impl MethodKind for Kalman {
    const INFO: Info = Info {
        kind: "kalman",
        label: "ILC Kalman",
        legend: "ILC-KF",
        model_required: "nominal lifted G, σ (or repeated trials)",
        claim: None,
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let d = KalmanParams::default();
        let sigma = match (k.sigma, k.repeats) {
            (Some(_), Some(_)) => {
                return Err(ctx.err(
                    &path.key("repeats"),
                    "estimates σ, but `sigma` is given: set one of them".to_string(),
                ))
            }
            (Some(s), None) => Sigma::Given(s),
            (None, Some(r)) => Sigma::Repeats(r),
            (None, None) => d.sigma,
        };
        let params = KalmanParams {
            sigma,
            p0: k.p0,
            process: k.process.unwrap_or(d.process),
            gate: k.gate.unwrap_or(d.gate),
        };
        Ok(Self {
            params: checked(ctx, path, params)?,
        })
    }
}

impl Method for Kalman {
    fn needs_dense(&self) -> bool {
        true
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations + 400
    }
    fn certificate(&self, name: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        vec![format!(
            "  {name} (kalman): no certificate: the gain per singular direction, g_i ∈ [0, 1], changes every trial with the covariance; each update is ILC-QP's along u_i scaled by g_i, so the error contracts where ‖I − γ G_a G_n⁻¹‖ < 1 for every γ ∈ (0, 1] (not computed)"
        )]
    }
    fn verdict(&self, _: &RunResult, _: &[RunResult]) -> Option<String> {
        None
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Kalman {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        self.params.design(model.nominal).map(Designed::law)
    }
}
