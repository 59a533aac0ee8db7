//! `kind = "constrained"`: constrained ILC (Liao-McPherson et al.), a QP per update with the
//! actuator's limits inside: v = argmin (v − u)ᵀW(v − u) + α vᵀF, W = q GᵀG + r I,
//! F = q Gᵀ(−e) + r u, s.t. |v| ≤ u_max, optionally |v_t − v_{t−1}| ≤ du_max and
//! |G v + d| ≤ y_max; u ← v.
//!
//! | key | default | range |
//! |---|---|---|
//! | `q` | 1 | > 0 |
//! | `r` | 1e-6 | > 0 |
//! | `alpha` | 2 | 0 < α ≤ 2 (2: one-step optimal; 1: the half step of IterativeLearningControl2.jl) |
//! | `u_max` | required | > 0: a number, or one per input channel |
//! | `du_max` | none | > 0, number or per channel; needs `previous_input` |
//! | `previous_input` | — | the input before sample 0 for `du_max`: `"free"` (no limit on sample 0), a number or one per channel (within `u_max`) |
//! | `y_max` | none | > 0, number or one per output channel: bounds the predicted nominal output |
//!
//! `summary.json` gets `qp_solves` (per update: `status`, `iterations`, `seconds`).
//!
//! On a nonlinear plant G is the nominal Jacobian J(u_k), re-linearized every update (a QP per
//! update in the linearized trial's states, [`NonlinearConstrained`]); only `u_max` is
//! supported there.
//!
//! A u_0 outside `u_max` (or `du_max`) is refused at design, naming the samples; a QP that
//! does not solve ends the run (`status` failed, `qp_status`) with the history so far.
use super::{checked, DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs};
use crate::check::{ConfigError, Ctx};
use crate::record::{RunResult, RunStatus};
use crate::scenario::Scenario;
use crate::source::KeyPath;
use ilc_laws::nonlinear::NonlinearConstrained;
use ilc_laws::{ConstrainedParams, LawError, LearningLaw, PreviousInput, Status, StopRules};
use ilc_model::Contraction;
use serde::Deserialize;

/// Constrained ILC.
#[derive(Debug, Clone, PartialEq)]
pub struct Constrained {
    params: ConstrainedParams,
    /// The keys given that a point-to-point task does not use (it bounds |u| only).
    trajectory_keys: Vec<&'static str>,
}

/// A number, or one per channel.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum PerChannel {
    /// The same for every channel.
    Scalar(f64),
    /// One per channel.
    List(Vec<f64>),
}

impl PerChannel {
    fn values(&self) -> Vec<f64> {
        match self {
            PerChannel::Scalar(v) => vec![*v],
            PerChannel::List(v) => v.clone(),
        }
    }
}

/// `previous_input`: `"free"`, a number or one per channel.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum PreviousKey {
    /// `"free"`.
    Name(String),
    /// u_{−1}.
    Value(PerChannel),
}

/// One QP solve as stored in `summary.json` (`qp_solves`).
#[derive(Debug, Deserialize)]
struct Solve {
    iterations: u32,
    seconds: f64,
}

/// The keys of `kind = "constrained"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    q: Option<f64>,
    r: Option<f64>,
    alpha: Option<f64>,
    u_max: PerChannel,
    du_max: Option<PerChannel>,
    previous_input: Option<PreviousKey>,
    y_max: Option<PerChannel>,
}

/// One entry or `channels` of them (`what` names the channels; their range is the law's).
fn per_channel(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    v: &PerChannel,
    channels: usize,
    what: &str,
) -> Result<Vec<f64>, ConfigError> {
    let values = v.values();
    if let PerChannel::List(list) = v {
        if list.len() > channels {
            return Err(ctx.err(
                &path.index(channels),
                format!(
                    "channel {channels} does not exist: the plant has {channels} {what} channel{} (0..{channels})",
                    if channels == 1 { "" } else { "s" }
                ),
            ));
        }
        ctx.len(path, list, channels, &format!("one per {what} channel"))?;
    }
    // A config's bound is a number; "no bound" is the key left out. The other ranges are the
    // law's (`Checked`).
    match v {
        PerChannel::List(list) => {
            for (i, x) in list.iter().enumerate().filter(|(_, x)| x.is_infinite()) {
                ctx.positive(&path.index(i), *x)?;
            }
        }
        PerChannel::Scalar(x) if x.is_infinite() => {
            ctx.positive(path, *x)?;
        }
        PerChannel::Scalar(_) => {}
    }
    Ok(values)
}

impl MethodKind for Constrained {
    const INFO: Info = Info {
        kind: "constrained",
        label: "Constrained ILC",
        legend: "ILC-CON",
        model_required: "nominal lifted G (on a nonlinear plant: J(u) per update) + limits",
        claim: None,
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, dims: Dims) -> Result<Self, ConfigError> {
        let d = ConstrainedParams::default();
        let u_max = per_channel(ctx, &path.key("u_max"), &k.u_max, dims.inputs, "input")?;
        let du_max = k
            .du_max
            .as_ref()
            .map(|v| per_channel(ctx, &path.key("du_max"), v, dims.inputs, "input"))
            .transpose()?;
        let prev_path = path.key("previous_input");
        let previous_input = match (&du_max, &k.previous_input) {
            (Some(_), None) => {
                return Err(ctx.err(
                    &path.key("du_max"),
                    "needs `previous_input`, the input before sample 0 that the first rate bound refers to: \"free\" (no bound on sample 0) or a value such as 0 (starting from rest)",
                ))
            }
            (None, Some(_)) => {
                return Err(ctx.err(&prev_path, "only with `du_max`"));
            }
            (_, None) => PreviousInput::Free,
            (_, Some(PreviousKey::Name(n))) if n == "free" => PreviousInput::Free,
            (_, Some(PreviousKey::Name(n))) => {
                return Err(ctx.err_value(
                    &prev_path,
                    format!("must be \"free\", a number or one per input channel, got \"{n}\""),
                ))
            }
            (_, Some(PreviousKey::Value(v))) => {
                let values = v.values();
                if values.len() != 1 {
                    ctx.len(&prev_path, &values, dims.inputs, "one per input channel")?;
                }
                ctx.finite(&prev_path, &values)?;
                for (i, x) in values.iter().enumerate() {
                    let bound = u_max[i % u_max.len()];
                    if x.abs() > bound {
                        return Err(ctx.err(
                            &prev_path,
                            format!("channel {i}: {x} is outside ±u_max = ±{bound}"),
                        ));
                    }
                }
                PreviousInput::Value(values)
            }
        };
        let y_max = k
            .y_max
            .as_ref()
            .map(|v| per_channel(ctx, &path.key("y_max"), v, dims.outputs, "output"))
            .transpose()?;
        let params = ConstrainedParams {
            q: k.q.unwrap_or(d.q),
            r: k.r.unwrap_or(d.r),
            alpha: k.alpha.unwrap_or(d.alpha),
            u_max,
            du_max,
            previous_input,
            y_max,
        };
        let given = [
            ("q", k.q.is_some()),
            ("r", k.r.is_some()),
            ("alpha", k.alpha.is_some()),
            ("du_max", k.du_max.is_some()),
            ("y_max", k.y_max.is_some()),
        ];
        Ok(Self {
            params: checked(ctx, path, params)?,
            trajectory_keys: given.iter().filter(|g| g.1).map(|g| g.0).collect(),
        })
    }
}

impl Method for Constrained {
    /// On a points task: u_{k+1} = argmin ‖v‖² s.t. the points are met on the nominal model,
    /// |v| ≤ u_max ([`ilc_laws::PointUpdate::Bounded`]); the trajectory law's weights and the
    /// rate and output bounds do not apply there.
    fn points_support(&self) -> Result<(), String> {
        match self.trajectory_keys.as_slice() {
            [] => Ok(()),
            keys => Err(format!(
                "on a points reference `constrained` is the minimum-norm input within |u| ≤ u_max that meets the points; {} {} not apply there (remove {})",
                keys.iter().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", "),
                if keys.len() == 1 { "does" } else { "do" },
                if keys.len() == 1 { "it" } else { "them" },
            )),
        }
    }
    fn needs_dense(&self) -> bool {
        // The QP is sparse (the model's states are variables) and G u is a simulation.
        false
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        // A QP per update: the most expensive law per iteration.
        stop.max_iterations.min(50) * 10
    }
    fn certificate(&self, name: &str, s: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        let p = &self.params;
        let mut line = format!(
            "  {name} (constrained): QP per update with |u| ≤ {:?}{}{}; α = {}",
            p.u_max,
            p.du_max
                .as_ref()
                .map(|d| format!(", |Δu| ≤ {d:?}"))
                .unwrap_or_default(),
            p.y_max
                .as_ref()
                .map(|y| format!(", |ŷ| ≤ {y:?}"))
                .unwrap_or_default(),
            p.alpha
        );
        if let Some(g) = s.proportional_gain() {
            line.push_str(&format!(
                "; G_a = {g:.6}·G_n: the fixed point solves min ({:.4}/{g:.4})‖r − G_a v‖² + {}‖v‖² over the limits (the best feasible input, up to r)",
                p.q, p.r
            ));
        }
        vec![line]
    }
    fn input_bound(&self) -> Option<Vec<f64>> {
        Some(self.params.u_max.clone())
    }
    fn linear_part(
        &self,
        s: &Scenario,
    ) -> Option<anyhow::Result<ilc_laws::operator::LinearUpdate>> {
        Some(linear_part(&self.params, s))
    }
    fn plant_support(&self, nonlinear: bool) -> Result<(), String> {
        if nonlinear && (self.params.du_max.is_some() || self.params.y_max.is_some()) {
            return Err("on a nonlinear plant the constrained law bounds the input only (`u_max`): `du_max` and `y_max` are not built for the re-linearized QP".into());
        }
        Ok(())
    }
    fn verdict(&self, r: &RunResult, _: &[RunResult]) -> Option<String> {
        let qp: Vec<Solve> = r.extra("qp_solves").unwrap_or_default();
        let iters: u32 = qp.iter().map(|q| q.iterations).sum();
        let seconds: f64 = qp.iter().map(|q| q.seconds).sum();
        let what = match &r.status {
            RunStatus::Law(Status::QpFailed { status }) => format!(
                "a QP did not solve ({status:?}) after {} updates",
                r.iterations()
            ),
            RunStatus::Law(s) => format!(
                "{} after {} updates at ‖e‖₂ = {:.5}",
                s.as_str().replace('_', " "),
                r.iterations(),
                r.final_error()
            ),
            _ => return None,
        };
        Some(format!(
            "Not in Table 1 (the presentation's first open point): {what}, every iterate within u_max = {:?}; {} QPs, {iters} interior-point iterations, {seconds:.3} s in clarabel.",
            self.params.u_max,
            qp.len()
        ))
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for Constrained {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        let p = &self.params;
        let bounded = ilc_laws::PointUpdate::Bounded {
            u_max: p.u_max.clone(),
        };
        if let Some(designed) = super::points::law(model, bounded) {
            return designed;
        }
        let law: Box<dyn LearningLaw> = if let Some((nonlinear, x0, steps)) = model.nonlinear {
            let law = NonlinearConstrained::new(
                nonlinear.clone(),
                x0,
                steps,
                (p.q, p.r, p.alpha),
                &p.u_max,
            )?;
            if let Some(u0) = model.u0 {
                law.check_start(u0)?;
            }
            Box::new(law)
        } else {
            // A loop's response to its reference is part of the predicted output.
            let settings = ConstrainedParams::qp_settings();
            let law = p.design_with_offset(model.nominal, model.offset, &settings)?;
            if let Some(u0) = model.u0 {
                law.check_start(u0)?;
            }
            Box::new(law)
        };
        Ok(Designed::law(law))
    }
}

/// With the bounds inactive the QP's minimizer is v = u − (α/2) W⁻¹ F, W = q GᵀG + r I,
/// F = −q Gᵀ e + r u: u_{k+1} = (I − (α/2) r W⁻¹) u_k + (α/2) q W⁻¹ Gᵀ e_k.
fn linear_part(
    p: &ilc_laws::ConstrainedParams,
    s: &Scenario,
) -> anyhow::Result<ilc_laws::operator::LinearUpdate> {
    use faer::prelude::*;
    s.dense_allowed()?;
    let g = s.nominal.dense()?.matrix();
    let n = g.ncols();
    let mut w = Scale(p.q) * (g.transpose() * g);
    for i in 0..n {
        w[(i, i)] += p.r;
    }
    let llt = w
        .llt(faer::Side::Lower)
        .map_err(|_| anyhow::anyhow!("q GᵀG + r I is not positive definite"))?;
    let half = p.alpha / 2.0;
    let winv = llt.solve(faer::Mat::<f64>::identity(n, n));
    let mut a = Scale(-half * p.r) * &winv;
    for i in 0..n {
        a[(i, i)] += 1.0;
    }
    let b = Scale(half * p.q) * (&winv * g.transpose());
    Ok(ilc_laws::operator::LinearUpdate {
        input: Some(a),
        error: b,
    })
}
