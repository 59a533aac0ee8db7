//! `kind = "mpc"`: the MPC baseline — no learning; each trial re-plans at every step on the
//! nominal model and applies the first input to the actual plant.
//!
//! | key | default | range |
//! |---|---|---|
//! | `horizon` | 20 | ≥ 1 |
//! | `q`, `r` | 10, 0.1 | > 0, a number or one entry per output (q) / input (r) |
//! | `u_max` | none | > 0: the box |u|∞ ≤ u_max |
//! | `trials` | 2 | ≥ 1 (they are all the same: MPC has no memory of past trials) |
//! | `fast_path` | true | the unconstrained closed form where no bound can be active |
//! | `qp_solver` | "active_set" | "active_set" (KKT-checked, clarabel where it cannot vouch for its answer) or "clarabel" |
//!
//! `summary.json` gives each MPC run `bound_active_steps` and `qp_steps` (per trial:
//! `active_set`, `clarabel`, `fallbacks`, the steps the active-set method handed to clarabel).
use super::{Claim, Dims, Direct, Failure, Finished, Info, Method, MethodKind, Observe, Runs};
use crate::check::{ConfigError, Ctx};
use crate::record::{NoLearning, RunResult, RunStatus, Stage, Trace};
use crate::scenario::{error_norm, Scenario};
use crate::source::KeyPath;
use ilc_laws::{Snapshot, StopRules};
use ilc_model::Contraction;
use ilc_mpc::{Mpc, MpcSettings, MpcStatus, QpSolverChoice, StatusCounts, Weight};
use serde::Deserialize;
use std::time::Instant;

/// MPC, run for a number of identical trials.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcRun {
    settings: MpcSettings,
    trials: usize,
}

/// The keys of `kind = "mpc"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    horizon: Option<usize>,
    q: Option<Weight>,
    r: Option<Weight>,
    u_max: Option<f64>,
    trials: Option<usize>,
    fast_path: Option<bool>,
    qp_solver: Option<QpSolverChoice>,
}

fn weight(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    w: &Weight,
    len: usize,
    what: &str,
) -> Result<(), ConfigError> {
    match w {
        Weight::Scalar(v) => ctx.positive(path, *v).map(|_| ()),
        Weight::Diagonal(d) => {
            if d.is_empty() {
                return Err(ctx.err(path, "must not be an empty list"));
            }
            for (i, v) in d.iter().enumerate() {
                ctx.positive(&path.index(i), *v)?;
            }
            ctx.len(path, d, len, what)
        }
    }
}

impl MethodKind for MpcRun {
    const INFO: Info = Info {
        kind: "mpc",
        label: "MPC",
        legend: "MPC",
        model_required: "nominal model, every step",
        claim: Some(Claim {
            model: "Most accurate",
            convergence: "×",
        }),
        learns: false,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, dims: Dims) -> Result<Self, ConfigError> {
        let d = MpcSettings::default();
        let q = k.q.unwrap_or(d.q.clone());
        let r = k.r.unwrap_or(d.r.clone());
        weight(ctx, &path.key("q"), &q, dims.outputs, "one per output")?;
        weight(ctx, &path.key("r"), &r, dims.inputs, "one per input")?;
        let horizon = k.horizon.unwrap_or(d.horizon);
        if horizon == 0 {
            return Err(ctx.err(&path.key("horizon"), "must be ≥ 1, got 0"));
        }
        let u_max = k
            .u_max
            .map(|u| ctx.positive(&path.key("u_max"), u))
            .transpose()?;
        let trials = k.trials.unwrap_or(2);
        if trials == 0 {
            return Err(ctx.err(&path.key("trials"), "must be ≥ 1, got 0"));
        }
        Ok(Self {
            settings: MpcSettings {
                horizon,
                q,
                r,
                u_max,
                fast_path: k.fast_path.unwrap_or(d.fast_path),
                qp_solver: k.qp_solver.unwrap_or(d.qp_solver),
                ..d
            },
            trials,
        })
    }
}

impl MpcRun {
    fn trials(&self, cap: Option<usize>) -> usize {
        cap.map_or(self.trials, |c| self.trials.min(c.max(1)))
    }
}

impl Method for MpcRun {
    fn needs_dense(&self) -> bool {
        false
    }
    fn cost_hint(&self, _: &StopRules) -> usize {
        300
    }
    fn planned(&self, _: &StopRules, cap: Option<usize>) -> usize {
        self.trials(cap)
    }
    fn certificate(&self, name: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        vec![format!("  {name} (mpc): no learning; no certificate")]
    }
    fn plant_support(&self, nonlinear: bool) -> Result<(), String> {
        if nonlinear {
            return Err("MPC on a nonlinear plant is refused: the controller predicts with one LTI model (ilc-mpc); an LTV MPC linearized along the reference is not built, and an LTI model of the unicycle at one heading would be wrong a quarter-turn later".into());
        }
        Ok(())
    }
    fn input_bound(&self) -> Option<Vec<f64>> {
        self.settings.u_max.map(|u| vec![u])
    }
    fn verdict(&self, r: &RunResult, _: &[RunResult]) -> Option<String> {
        let e = r.error_norms();
        let same = e
            .windows(2)
            .all(|w| (w[0] - w[1]).abs() <= 1e-9 * w[0].abs().max(1.0));
        Some(format!(
            "Agrees: no error convergence — ‖e‖₂ = {:.4} in each of {} trials{}, max |e| = {:.4}; it has no memory of past trials.",
            r.final_error(),
            r.trials(),
            if same { " (identical)" } else { "" },
            r.max_abs_error()
        ))
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Itself(self)
    }
}

impl Direct for MpcRun {
    fn run(
        &self,
        s: &Scenario,
        _: &StopRules,
        cap: Option<usize>,
        observe: Observe<'_>,
    ) -> Result<Finished, Failure> {
        let started = Instant::now();
        if s.loops.is_some() {
            return Err(Failure {
                stage: crate::record::Stage::Design,
                reason: "design: MPC on a feedback plant is not supported (it would ignore the loop's reference)".into(),
                setup: 0.0,
            });
        }
        let mut mpc = Mpc::new(&s.nominal_model, self.settings.clone()).map_err(|e| Failure {
            stage: Stage::Design,
            reason: e.to_string(),
            setup: started.elapsed().as_secs_f64(),
        })?;
        // The machine's actuator (validated when the config was read).
        let limit = s
            .input_limit()
            .map(|l| ilc_model::plant::InputLimit::new(&l))
            .transpose()
            .map_err(|e| Failure {
                stage: Stage::Design,
                reason: e.to_string(),
                setup: started.elapsed().as_secs_f64(),
            })?;
        let setup = started.elapsed().as_secs_f64();
        let y_ref = s.reference.lifted();
        let mut trace = Trace::default();
        let mut status = NoLearning::Completed;
        let mut bound = 0;
        let mut counts = StatusCounts::default();
        let trials = self.trials(cap);
        let mut rng = s.stream.as_ref().map(crate::noise::Stream::rng);
        for k in 0..trials {
            let t0 = Instant::now();
            let result = match (&s.stream, rng.as_mut()) {
                (Some(stream), Some(rng)) => noisy_trial(&mut mpc, s, stream, rng, limit.as_ref()),
                _ => mpc.run_trial_limited(
                    &s.actual_model,
                    &s.actual_x0,
                    &s.reference,
                    limit.as_ref(),
                ),
            };
            let trial = result.map_err(|e| Failure {
                stage: Stage::Trial,
                reason: e.to_string(),
                setup,
            })?;
            let h = &mut trace.history;
            h.seconds.push(t0.elapsed().as_secs_f64());
            match trial.status {
                MpcStatus::Completed => {}
                MpcStatus::QpFailed {
                    first_step,
                    count,
                    status: qs,
                } => {
                    trace.message = Some(format!(
                        "{count} steps had no QP solution (first at step {first_step}: {qs:?}); the clipped unconstrained input was applied"
                    ));
                }
                MpcStatus::NonFiniteState { step } => {
                    trace.message =
                        Some(format!("the actual state became non-finite at step {step}"));
                    status = NoLearning::Diverged;
                }
            }
            let e2 = if trial.outputs.len() == y_ref.len() {
                error_norm(y_ref, &trial.outputs)
            } else {
                trial.error_norm_2
            };
            h.error_2.push(e2);
            h.error_inf.push(trial.error_norm_inf);
            h.trials.push(k + 1);
            h.step.push(None);
            bound = trial.bound_active_steps;
            counts = trial.counts;
            observe(k, e2);
            if k == 0 || k + 1 == trials {
                trace.snapshots.push(Snapshot {
                    iteration: k,
                    u: trial.inputs,
                    y: trial.outputs,
                });
            }
            trace.trials = k + 1;
            if status == NoLearning::Diverged {
                break;
            }
        }
        let mut extras = serde_json::Map::new();
        extras.insert("bound_active_steps".into(), bound.into());
        extras.insert(
            "qp_steps".into(),
            serde_json::json!({
                "active_set": counts.active_set,
                "clarabel": counts.solved + counts.almost_solved + counts.failed,
                "fallbacks": counts.fallbacks,
            }),
        );
        Ok(Finished {
            status: RunStatus::NoLearning(status),
            trace,
            setup,
            extras,
        })
    }
}

/// The controller's view of a noisy machine: it measures the state with σ_y noise on every
/// component, and the actuator adds σ_u noise to every input.
struct NoisyEnvironment<'a> {
    rng: &'a mut rand_chacha::ChaCha8Rng,
    measurement: f64,
    input: f64,
}

impl ilc_mpc::Environment for NoisyEnvironment<'_> {
    fn measure(&mut self, _: usize, x: &[f64], measured: &mut [f64]) {
        measured.copy_from_slice(x);
        crate::noise::add_noise(self.rng, self.measurement, measured);
    }
    fn actuate(&mut self, _: usize, u: &mut [f64]) {
        crate::noise::add_noise(self.rng, self.input, u);
    }
}

/// One MPC trial on the noisy machine of `stream`: a perturbed x_0, noisy measurements and
/// inputs, the repeating output disturbance (which MPC, feeding back the state, does not
/// see). The trial's outputs are returned as measured; the true error is logged.
fn noisy_trial(
    mpc: &mut Mpc,
    s: &Scenario,
    stream: &crate::noise::Stream,
    rng: &mut rand_chacha::ChaCha8Rng,
    limit: Option<&ilc_model::plant::InputLimit>,
) -> Result<ilc_mpc::MpcTrial, ilc_mpc::MpcError> {
    let noise = &stream.spec;
    let mut x0 = s.actual_x0.clone();
    crate::noise::add_noise(rng, noise.initial_state, &mut x0);
    let mut env = NoisyEnvironment {
        rng,
        measurement: noise.measurement,
        input: noise.input,
    };
    let mut trial = mpc.run_trial_in(&s.actual_model, &x0, &s.reference, limit, &mut env)?;
    let r = s.reference.lifted();
    if let Some(d) = &noise.disturbance {
        trial
            .outputs
            .iter_mut()
            .zip(&d.lifted)
            .for_each(|(y, d)| *y += d);
    }
    let true_sq = crate::noise::squared_error(r, &trial.outputs);
    crate::noise::add_noise(env.rng, noise.measurement, &mut trial.outputs);
    stream.record(crate::noise::TrialRecord {
        true_sq,
        measured_sq: crate::noise::squared_error(r, &trial.outputs),
    });
    // The trial's own errors were of the undisturbed, noise-free outputs: of the measured now.
    trial.errors = r.iter().zip(&trial.outputs).map(|(r, y)| r - y).collect();
    trial.error_norm_inf = trial.errors.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    trial.error_norm_2 = trial.errors.iter().map(|e| e * e).sum::<f64>().sqrt();
    Ok(trial)
}
