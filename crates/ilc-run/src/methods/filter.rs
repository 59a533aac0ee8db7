//! `kind = "filter"`: the Q/L-filter law u⁺ = Q(u + L e), with a learning function L(q)
//! (P, PD, D² or arbitrary taps) and an optional zero-phase Butterworth Q-filter.
//!
//! | key | default | range |
//! |---|---|---|
//! | `learning` | `d2` | `d2` (γ(q − 2 + q⁻¹)/dt²), `p`, `pd`, `taps`, `inverse` (γ G_nominal⁻¹) |
//! | `gamma` | 1 | > 0, `d2` and `inverse` |
//! | `kp`, `kd` | — | finite; `p` needs `kp`, `pd` needs both |
//! | `taps`, `start` | —, 0 | `taps`: non-empty finite list, tap j acts on e(t + r + start + j) |
//! | `q_filter` | `none` | `none`, `butterworth`, `first_order` |
//! | `order`, `cutoff_hz` | 2, — | `butterworth`: order 1..=8, cutoff > 0 Hz (required) |
//! | `time_constant` | — | `first_order`: τ > 0 s (required); Q = ZOH{1/(τ s + 1)}, backward pass first |
//!
//! `learning = "inverse"` is refused when the nominal model (the loop, for a feedback plant)
//! has a zero outside the unit circle: its exact inverse grows like |z|^N over the trial. A
//! zero on the circle (a PID loop's integrator zero at z = 1 on the input path) is a warning.
use super::{
    checked, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, ModelRefusal, Runs,
};
use crate::check::{ConfigError, Ctx};
use crate::record::{RunResult, RunStatus};
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::{Design, FilterParams, LawError, LearningFunction, QFilter, Status, StopRules};
use ilc_model::Contraction;
use serde::Deserialize;

/// The Q/L-filter law.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    params: FilterParams,
}

/// The TOML spelling of a learning function (its parameters are separate keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LearningName {
    /// [`LearningFunction::P`].
    P,
    /// [`LearningFunction::Pd`].
    Pd,
    /// [`LearningFunction::D2`].
    D2,
    /// [`LearningFunction::Taps`].
    Taps,
    /// [`LearningFunction::Inverse`].
    Inverse,
}

impl LearningName {
    fn as_str(self) -> &'static str {
        match self {
            LearningName::P => "p",
            LearningName::Pd => "pd",
            LearningName::D2 => "d2",
            LearningName::Taps => "taps",
            LearningName::Inverse => "inverse",
        }
    }
}

/// The TOML spelling of a Q-filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QFilterName {
    /// [`QFilter::Identity`].
    None,
    /// [`QFilter::Butterworth`].
    Butterworth,
    /// [`QFilter::FirstOrder`].
    FirstOrder,
}

/// The keys of `kind = "filter"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    learning: Option<LearningName>,
    gamma: Option<f64>,
    kp: Option<f64>,
    kd: Option<f64>,
    taps: Option<Vec<f64>>,
    start: Option<i64>,
    q_filter: Option<QFilterName>,
    order: Option<usize>,
    cutoff_hz: Option<f64>,
    time_constant: Option<f64>,
}

fn learning(k: &Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<LearningFunction, ConfigError> {
    let name = k.learning.unwrap_or(LearningName::D2);
    let need = |key: &str, v: Option<f64>| -> Result<f64, ConfigError> {
        let v = v.ok_or_else(|| {
            ctx.err(
                &path.key(key),
                format!("missing: required for `learning = \"{}\"`", name.as_str()),
            )
        })?;
        Ok(v)
    };
    let unused = format!("not used by `learning = \"{}\"`", name.as_str());
    let (gamma, kp, kd) = (k.gamma.is_some(), k.kp.is_some(), k.kd.is_some());
    let (taps, start) = (k.taps.is_some(), k.start.is_some());
    Ok(match name {
        LearningName::D2 => {
            let others = [("kp", kp), ("kd", kd), ("taps", taps), ("start", start)];
            ctx.reject(path, &others, &unused)?;
            LearningFunction::D2 {
                gamma: k.gamma.unwrap_or(LearningFunction::DEFAULT_GAMMA),
            }
        }
        LearningName::P => {
            let others = [
                ("gamma", gamma),
                ("kd", kd),
                ("taps", taps),
                ("start", start),
            ];
            ctx.reject(path, &others, &unused)?;
            LearningFunction::P {
                kp: need("kp", k.kp)?,
            }
        }
        LearningName::Pd => {
            ctx.reject(
                path,
                &[("gamma", gamma), ("taps", taps), ("start", start)],
                &unused,
            )?;
            LearningFunction::Pd {
                kp: need("kp", k.kp)?,
                kd: need("kd", k.kd)?,
            }
        }
        LearningName::Inverse => {
            let others = [("kp", kp), ("kd", kd), ("taps", taps), ("start", start)];
            ctx.reject(path, &others, &unused)?;
            LearningFunction::Inverse {
                gamma: k.gamma.unwrap_or(LearningFunction::DEFAULT_GAMMA),
            }
        }
        LearningName::Taps => {
            ctx.reject(path, &[("gamma", gamma), ("kp", kp), ("kd", kd)], &unused)?;
            let key = path.key("taps");
            let taps = k
                .taps
                .clone()
                .ok_or_else(|| ctx.err(&key, "missing: required for `learning = \"taps\"`"))?;
            if taps.is_empty() {
                return Err(ctx.err(&key, "must not be empty"));
            }
            LearningFunction::Taps {
                taps,
                start: k.start.unwrap_or(0),
            }
        }
    })
}

fn q_filter(k: &Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<QFilter, ConfigError> {
    Ok(match k.q_filter.unwrap_or(QFilterName::None) {
        QFilterName::None => {
            let keys = [
                ("order", k.order.is_some()),
                ("cutoff_hz", k.cutoff_hz.is_some()),
            ];
            ctx.reject(path, &keys, "only for `q_filter = \"butterworth\"`")?;
            let keys = [("time_constant", k.time_constant.is_some())];
            ctx.reject(path, &keys, "only for `q_filter = \"first_order\"`")?;
            QFilter::Identity
        }
        QFilterName::FirstOrder => {
            let keys = [
                ("order", k.order.is_some()),
                ("cutoff_hz", k.cutoff_hz.is_some()),
            ];
            ctx.reject(path, &keys, "only for `q_filter = \"butterworth\"`")?;
            let key = path.key("time_constant");
            let tau = k.time_constant.ok_or_else(|| {
                ctx.err(&key, "missing: required for `q_filter = \"first_order\"`")
            })?;
            QFilter::FirstOrder { time_constant: tau }
        }
        QFilterName::Butterworth => {
            let keys = [("time_constant", k.time_constant.is_some())];
            ctx.reject(path, &keys, "only for `q_filter = \"first_order\"`")?;
            let order = k.order.unwrap_or(QFilter::DEFAULT_ORDER);
            let key = path.key("cutoff_hz");
            let cutoff = k.cutoff_hz.ok_or_else(|| {
                ctx.err(&key, "missing: required for `q_filter = \"butterworth\"`")
            })?;
            QFilter::Butterworth {
                order,
                cutoff_hz: cutoff,
            }
        }
    })
}

impl MethodKind for Filter {
    const INFO: Info = Info {
        kind: "filter",
        label: "ILC with L(q), Q(q)",
        legend: "ILC-L(q)",
        model_required: "none (the plant's relative degree)",
        claim: None,
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
        let params = FilterParams {
            learning: learning(&k, ctx, path)?,
            q_filter: q_filter(&k, ctx, path)?,
        };
        Ok(Self {
            params: checked(ctx, path, params)?,
        })
    }
}

/// Distance from the unit circle within which a zero counts as on it: the integrator zero of
/// a PID loop's input path comes out of the ZOH at |z| = 1 to round-off.
const ON_CIRCLE: f64 = 1e-6;

fn show(z: &faer::c64) -> String {
    if z.im.abs() < 1e-12 {
        format!("z = {:.6}", z.re)
    } else {
        format!(
            "z = {:.6} {} {:.6}i",
            z.re,
            if z.im < 0.0 { "−" } else { "+" },
            z.im.abs()
        )
    }
}

/// The first zero of G (a pole of its inverse) outside the unit circle, shown with |z|.
pub(super) fn outside(poles: &[faer::c64]) -> Option<String> {
    poles
        .iter()
        .find(|z| z.norm() > 1.0 + ON_CIRCLE)
        .map(|z| format!("{} (|z| = {:.6})", show(z), z.norm()))
}

impl Method for Filter {
    fn needs_dense(&self) -> bool {
        false
    }
    fn check_model(&self, model: &ilc_model::StateSpace) -> Result<Vec<String>, ModelRefusal> {
        if !matches!(self.params.learning, LearningFunction::Inverse { .. }) {
            return Ok(Vec::new());
        }
        let refuse = |message: String| ModelRefusal {
            key: "learning",
            message,
        };
        let poles = ilc_laws::inverse::inversion_poles(model)
            .map_err(|e| refuse(format!("`inverse` needs an invertible G_nominal: {e}")))?;
        if let Some(zero) = outside(&poles) {
            return Err(refuse(format!(
                "`inverse`: G_nominal has a zero outside the unit circle at {zero}: it is non-minimum-phase, so its exact inverse grows like |z|^N over the trial; use a tap learning function (`p`, `pd`, `taps`) or `kind = \"norm_optimal\"`"
            )));
        }
        Ok(poles
            .iter()
            .filter(|z| (z.norm() - 1.0).abs() <= ON_CIRCLE)
            .map(|z| {
                format!(
                    "`inverse`: G_nominal has a zero on the unit circle at {} (|z| − 1 = {:.1e}): its inverse does not decay there, only the Q-filter keeps that mode from building up",
                    show(z),
                    z.norm() - 1.0
                )
            })
            .collect())
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations.min(50)
    }
    fn certificate(&self, name: &str, s: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        let p = &self.params;
        let mut lines = vec![match p.frequency_criterion_on(&s.nominal_model, &s.actual_model, 2001) {
            Ok(f) => format!(
                "  {name} (filter): frequency criterion max over 2001 θ of |Q(z)Q(z⁻¹)|·|1 − {}| = {:.6} at θ = {:.4} (at θ = 0: {:.6}; a grid maximum: an estimate of the H∞ norm from below){}",
                if matches!(p.learning, LearningFunction::Inverse { .. }) { "γ P_actual/P_nominal" } else { "L P_actual" },
                f.sup,
                f.theta_at_sup,
                f.at_zero,
                if f.sup < 1.0 { "" } else { " — not < 1" }
            ),
            Err(e) => format!("  {name} (filter): frequency criterion: {e}"),
        }];
        if let Some(Ok(ga)) = s.certify_densely().then(|| s.actual_dense()) {
            lines.push(match p.lifted_criterion(&s.nominal, &ga) {
                Ok((a, b)) => format!(
                    "  {name} (filter): lifted criterion ‖Q(I − L G)‖₂ = {a:.6}, ‖I − G L‖₂ = {b:.6}"
                ),
                Err(e) => format!("  {name} (filter): lifted criterion: {e}"),
            });
        }
        lines
    }
    fn verdict(&self, r: &RunResult, all: &[RunResult]) -> Option<String> {
        let converged = RunStatus::Law(Status::Converged);
        if r.status != converged {
            return None;
        }
        let qp = all
            .iter()
            .find(|o| o.kind == <super::qp::Qp as MethodKind>::INFO.kind && o.status == converged);
        Some(format!(
            "Not in Table 1 (the presentation's future work): {} iterations, {}model-free apart from the plant's relative degree (and, for D², its double-integrator structure), at O(N) per update.",
            r.iterations(),
            qp.map(|q| format!("like ILC-QP's {} but ", q.iterations()))
                .unwrap_or_default()
        ))
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Filter {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        self.params.design(model.nominal).map(Designed::law)
    }
}
