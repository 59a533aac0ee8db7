//! `kind = "feedback"`: a process under a controller with negative unity feedback, the plant
//! ILC acts on. Inputs of the discrete model: `[r; a]` (the loop's reference, then a signal
//! added at the process input); output: the process output.
//!
//! | table / key | range |
//! |---|---|
//! | `[plant.X.process]` | any plant kind (`state_space`, `transfer_function`, `double_integrator`); SISO |
//! | `[plant.X.controller]` | `kind = "transfer_function"` (`num`, `den`, `time`) or `kind = "pid"` (`kp`, `ki`, `kd`, `tf`: Kp + Ki/s + Kd s/(Tf s + 1), each default 0, `tf` ≥ 0) |
//!
//! When both parts are continuous the loop is closed in continuous time and discretized as a
//! whole with ZOH (the parts' own `discretization` keys are not used); when both are discrete
//! it is closed in discrete time; otherwise each part is discretized on its own first. A loop
//! that is unstable in closed loop is refused with its largest pole.
use super::transfer_function::{checked, TransferFunctionKind};
use super::{PlantKind, PlantModel};
use crate::check::{lookup, ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::interconnect::closed_loop;
use ilc_model::{Discretization, ModelError, StateSpace, TimeDomain, TransferFunction};
use serde::Deserialize;
use std::sync::Arc;

/// The controller kinds.
const CONTROLLERS: &[super::Entry] = &[
    super::entry::<TransferFunctionKind>(),
    super::entry::<Pid>(),
];

/// A validated loop.
#[derive(Debug, Clone)]
pub struct Feedback {
    process: Arc<dyn PlantModel>,
    controller: Arc<dyn PlantModel>,
}

/// The keys of `kind = "feedback"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    process: toml::Table,
    controller: toml::Table,
}

/// Whether a pole is unstable in its domain.
fn unstable(z: faer::c64, domain: TimeDomain) -> bool {
    match domain {
        TimeDomain::Continuous => z.re >= 0.0,
        TimeDomain::Discrete { .. } => z.norm() >= 1.0,
    }
}

fn describe(z: faer::c64, domain: TimeDomain) -> String {
    let (var, what) = match domain {
        TimeDomain::Continuous => ("s", format!("Re = {:.6} ≥ 0", z.re)),
        TimeDomain::Discrete { .. } => ("z", format!("|z| = {:.6} ≥ 1", z.norm())),
    };
    format!(
        "the closed loop is unstable: its largest pole is {var} = {:.6} {} {:.6}i ({what})",
        z.re,
        if z.im < 0.0 { "−" } else { "+" },
        z.im.abs()
    )
}

impl Feedback {
    /// The closed loop in its native domain (None for mixed parts, which need `dt`).
    fn native(&self) -> Option<Result<StateSpace, ModelError>> {
        let p = self.process.continuous();
        let c = self.controller.continuous();
        match (p, c) {
            (Some(p), Some(c)) => Some(p.and_then(|p| c.and_then(|c| closed_loop(&p, &c)))),
            (None, None) => Some(
                self.process
                    .discrete(1.0)
                    .and_then(|p| closed_loop(&p, &self.controller.discrete(1.0)?)),
            ),
            _ => None,
        }
    }
}

impl PlantKind for Feedback {
    const KIND: &'static str = "feedback";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let process = super::parse(ctx, &path.key("process"), k.process)?;
        let cpath = path.key("controller");
        let mut table = k.controller;
        let parse = lookup(ctx, &cpath, &mut table, CONTROLLERS)?;
        let controller = parse(ctx, &cpath, table)?;
        let (_, m, p) = process.dims();
        if (m, p) != (1, 1) {
            return Err(ctx.err(
                &path.key("process"),
                format!("a feedback loop needs a SISO process, got {m} inputs and {p} outputs"),
            ));
        }
        if process.reference_inputs() > 0 {
            return Err(ctx.err(&path.key("process"), "a process cannot itself be a loop"));
        }
        let fb = Self {
            process,
            controller,
        };
        if let Some(native) = fb.native() {
            let cl = native.map_err(|e| ctx.err(path, e.to_string()))?;
            if let Some(z) = cl
                .dominant_pole()
                .map_err(|e| ctx.err(path, e.to_string()))?
            {
                if unstable(z, cl.domain()) {
                    return Err(ctx.err(path, describe(z, cl.domain())));
                }
            }
        }
        Ok(fb)
    }
}

impl PlantModel for Feedback {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        let (np, m, p) = self.process.dims();
        (np + self.controller.dims().0, m, p)
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        let cl = match (self.process.continuous(), self.controller.continuous()) {
            (Some(p), Some(c)) => {
                closed_loop(&p?, &c?)?.discretize(dt, Discretization::ZeroOrderHold)?
            }
            _ => closed_loop(&self.process.discrete(dt)?, &self.controller.discrete(dt)?)?,
        };
        if let Some(z) = cl.dominant_pole()? {
            if unstable(z, cl.domain()) {
                return Err(ModelError::InvalidParameter {
                    what: "the largest closed-loop pole modulus |z|",
                    expected: "< 1 (a stable loop)",
                    value: z.norm(),
                });
            }
        }
        Ok(cl)
    }
    fn reference_inputs(&self) -> usize {
        self.process.dims().2
    }
}

/// `kind = "pid"` (controllers only): Kp + Ki/s + Kd·s/(Tf·s + 1), continuous.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    tf: TransferFunction,
}

/// The keys of `kind = "pid"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidKeys {
    kp: Option<f64>,
    ki: Option<f64>,
    kd: Option<f64>,
    tf: Option<f64>,
}

impl PlantKind for Pid {
    const KIND: &'static str = "pid";
    type Keys = PidKeys;
    fn validate(k: PidKeys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let kp = ctx.finite_scalar(&path.key("kp"), k.kp.unwrap_or(0.0))?;
        let ki = ctx.finite_scalar(&path.key("ki"), k.ki.unwrap_or(0.0))?;
        let kd = ctx.finite_scalar(&path.key("kd"), k.kd.unwrap_or(0.0))?;
        let tf = ctx.finite_scalar(&path.key("tf"), k.tf.unwrap_or(0.0))?;
        if tf < 0.0 {
            return Err(ctx.err(&path.key("tf"), format!("must be ≥ 0, got {tf}")));
        }
        let g = ilc_model::pid(kp, ki, kd, tf).map_err(|e| {
            let key = if tf > 0.0 { "kd" } else { "tf" };
            ctx.err(&path.key(key), format!("{e} (kd ≠ 0 needs tf > 0)"))
        })?;
        // Re-validated through the common helper so a zero controller is named too.
        let tf = checked(ctx, path, g.num(), g.den(), TimeDomain::Continuous)?;
        Ok(Self { tf })
    }
}

impl PlantModel for Pid {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (self.tf.den().len() - 1, 1, 1)
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        self.tf
            .to_state_space()?
            .discretize(dt, Discretization::ZeroOrderHold)
    }
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        Some(self.tf.to_state_space())
    }
}
