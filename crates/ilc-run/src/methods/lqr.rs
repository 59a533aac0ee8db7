//! `kind = "lqr"`: ILC-LQR, Δu = K e_k with the gain of the LQR problem over the trial
//! index (Q = q·I, R = r·I), and its modal analysis through the SVD of G_nominal.
//!
//! | key | default | range |
//! |---|---|---|
//! | `q` | 10 | > 0 |
//! | `r` | 0.1 | > 0 |
//! | `method` | `structured` | `structured` (closed form via the SVD of G), `dare` |
use super::{
    checked, scalar_weight, Claim, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind,
    Runs,
};
use crate::check::{ConfigError, Ctx};
use crate::record::{RunResult, RunStatus};
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::riccati::ilc_lqr_gain;
use ilc_laws::{LawError, LqrMethod, LqrParams, Status, StopRules};
use ilc_model::Contraction;
use ilc_mpc::Weight;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// ILC-LQR.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    params: LqrParams,
}

/// The keys of `kind = "lqr"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    q: Option<Weight>,
    r: Option<Weight>,
    method: Option<LqrMethod>,
}

/// The modal picture of ILC-LQR (from the SVD of G_nominal), `lqr_modes` in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LqrModes {
    /// Smallest singular value of the (scalar factor of) G_nominal.
    pub sigma_min: f64,
    /// Largest singular value.
    pub sigma_max: f64,
    /// The largest nominal per-iteration factor r / (r + s²p) (the slowest mode).
    pub slowest_factor: f64,
    /// The slowest mode's factor on the actual plant, 1 − g (1 − f) with g = ‖G_a G_n⁻¹‖
    /// along that mode (exact for G_actual = g·G_nominal).
    pub slowest_factor_actual: Option<f64>,
    /// Modes whose nominal factor exceeds 0.5.
    pub modes_above_half: usize,
    /// Number of modes.
    pub modes: usize,
}

impl Lqr {
    /// The modal analysis for the scenario's nominal G (None when G is too large to build
    /// or the gain cannot be computed).
    pub fn modes(&self, scenario: &Scenario) -> Option<LqrModes> {
        scenario.dense_allowed().ok()?;
        let g = scenario.nominal.dense().ok()?;
        let lqr = ilc_lqr_gain(g.matrix(), self.params.q, self.params.r).ok()?;
        Some(Self::summarize(lqr.modes(), scenario))
    }

    /// The modal picture from the modes a design computed (no second SVD).
    fn summarize(modes: &[ilc_laws::riccati::LqrMode], scenario: &Scenario) -> LqrModes {
        let sv: Vec<f64> = modes.iter().map(|m| m.singular_value).collect();
        let factors: Vec<f64> = modes.iter().map(|m| m.contraction).collect();
        let slowest = factors.iter().copied().fold(0.0, f64::max);
        LqrModes {
            sigma_min: sv.iter().copied().fold(f64::INFINITY, f64::min),
            sigma_max: sv.iter().copied().fold(0.0, f64::max),
            slowest_factor: slowest,
            slowest_factor_actual: scenario
                .proportional_gain()
                .map(|g| 1.0 - g * (1.0 - slowest)),
            modes_above_half: factors.iter().filter(|&&f| f > 0.5).count(),
            modes: factors.len(),
        }
    }
}

fn on_actual(m: &LqrModes) -> String {
    m.slowest_factor_actual
        .map(|f| format!(" ({f:.6} on the actual plant)"))
        .unwrap_or_default()
}

impl MethodKind for Lqr {
    const INFO: Info = Info {
        kind: "lqr",
        label: "ILC-LQR",
        legend: "ILC-LQR",
        model_required: "nominal lifted G",
        claim: Some(Claim {
            model: "Less accurate",
            convergence: "< 10",
        }),
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let d = LqrParams::default();
        let params = LqrParams {
            q: scalar_weight(ctx, &path.key("q"), k.q.as_ref(), d.q)?,
            r: scalar_weight(ctx, &path.key("r"), k.r.as_ref(), d.r)?,
            method: k.method.unwrap_or(d.method),
        };
        Ok(Self {
            params: checked(ctx, path, params)?,
        })
    }
}

impl Method for Lqr {
    fn needs_dense(&self) -> bool {
        true
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations + 200
    }
    fn certificate(&self, name: &str, s: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        if !s.certify_densely() {
            return Vec::new();
        }
        self.modes(s)
            .map(|m| {
                format!(
                    "  {name} (lqr): slowest nominal mode factor r/(r + s²p) = {:.6}{}; {} of {} modes above 0.5",
                    m.slowest_factor,
                    on_actual(&m),
                    m.modes_above_half,
                    m.modes
                )
            })
            .into_iter()
            .collect()
    }
    fn verdict(&self, r: &RunResult, _: &[RunResult]) -> Option<String> {
        let converged = r.status == RunStatus::Law(Status::Converged);
        if converged && r.iterations() < 10 {
            return Some(format!("Agrees: {} iterations.", r.iterations()));
        }
        let mut s = format!(
            "Differs: {} iterations, not < 10. ",
            if converged {
                r.iterations().to_string()
            } else {
                format!("no convergence within {}", r.iterations())
            }
        );
        if let Some(m) = r.extra::<LqrModes>("lqr_modes") {
            let _ = write!(
                s,
                "Per iteration the LQR law multiplies the error along the i-th singular direction of G by r/(r + s_i²p_i) (nominal); for the small singular values (σ_min = {:.2e}, σ_max = {:.2e}) that factor is ≈ 1 − s_i·√(q/r): the slowest of the {} modes contracts by {:.6} per iteration{}, and {} modes by more than 0.5. Those directions carry enough of the DC input's error to hold ‖e‖₂ above the tolerance for many iterations. ",
                m.sigma_min,
                m.sigma_max,
                m.modes,
                m.slowest_factor,
                on_actual(&m),
                m.modes_above_half
            );
        }
        s.push_str("Weights with r ≪ q (configs/lqr-fast.toml) make every mode fast and reproduce the presentation's < 10.");
        Some(s)
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Lqr {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        let law = self.params.design_lqr(model.nominal)?;
        let mut extras = serde_json::Map::new();
        if let Some(s) = model.scenario {
            // The structured design's SVD already has the modes; the DARE design needs one.
            let modes = match law.modes() {
                Some((modes, _)) => Some(Self::summarize(modes, s)),
                None => self.modes(s),
            };
            if let Some(m) = modes.and_then(|m| serde_json::to_value(m).ok()) {
                extras.insert("lqr_modes".into(), m);
            }
        }
        Ok(Designed {
            law: Box::new(law),
            extras,
        })
    }
}
