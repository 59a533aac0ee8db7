//! `[guard]`: the machine's guards ([`ilc_laws::guard`]) as a config gives them, and what a
//! guarded run writes to `summary.json`.
//!
//! | key | default | range |
//! |---|---|---|
//! | `enabled` | `false` in `ilc run`, `true` in `ilc learn` | a boolean |
//! | `max_input_change` | none | > 0, a number or one per input channel: \|u_{k+1} − u_k\| per sample |
//! | `divergence` | `true` | a boolean: the rule for sustained growth (status `diverging`) |
//! | `growth` | 2 | > 1: a strike is ‖e‖₂ above the previous trial's and above `growth` × the best so far (or above 1.1 ‖e₀‖) |
//! | `patience` | 3 | ≥ 1: strikes in a row that stop the run (two once ‖e‖₂ > 1.1 ‖e₀‖) |
//! | `window` | 20 | ≥ 1: trials in a row above `growth` × the best that stop the run, growing or not |
//!
//! The input limit is the machine's own: `input_limit` on `[plant.actual]`, which in `ilc
//! learn` describes the machine. With the guard on, no input handed to the plant exceeds it
//! (a law's component beyond it is clipped, and the run's `guard.clipped` says where), a u_0
//! beyond it is refused (exit 2), and a run that stops for sustained growth hands back its
//! best input. In `ilc run` the guard is off unless `enabled = true` (the seed's results are
//! the laws' own); MPC bounds its inputs itself and is not guarded.
use crate::check::{ConfigError, Ctx};
use crate::record::RunResult;
use crate::source::KeyPath;
use ilc_laws::guard::{Divergence, Guard};
use serde::Deserialize;
use serde_json::{json, Value};

/// The `[guard]` table, checked.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GuardSpec {
    /// `enabled` (None: the command's default).
    pub enabled: Option<bool>,
    /// `max_input_change`, one or one per channel.
    pub max_input_change: Option<Vec<f64>>,
    /// The divergence rule (None: `divergence = false`).
    pub divergence: Option<Divergence>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Keys {
    enabled: Option<bool>,
    max_input_change: Option<toml::Value>,
    divergence: Option<bool>,
    growth: Option<f64>,
    patience: Option<i64>,
    window: Option<i64>,
}

/// Parses `[guard]` (absent: the defaults); `inputs` is the number of input channels.
///
/// # Errors
/// An unknown key or a value out of range, located in the file.
pub fn parse(
    ctx: &Ctx<'_>,
    table: Option<&toml::Table>,
    inputs: usize,
) -> Result<GuardSpec, ConfigError> {
    let path = KeyPath::root().key("guard");
    let Some(table) = table else {
        return Ok(GuardSpec {
            divergence: Some(Divergence::default()),
            ..GuardSpec::default()
        });
    };
    if table.contains_key("input_limit") {
        return Err(ctx.err(
            &path.key("input_limit"),
            "the input limit is the machine's own: set `input_limit` on [plant.actual] (the guard enforces it)",
        ));
    }
    let k: Keys = ctx.plain(&path, table.clone())?;
    let max_input_change = match k.max_input_change {
        None => None,
        Some(v) => Some(crate::plants::input_limit(
            ctx,
            &path.key("max_input_change"),
            v,
            inputs,
        )?),
    };
    let mut divergence = Divergence::default();
    if let Some(g) = k.growth {
        if !(g.is_finite() && g > 1.0) {
            return Err(ctx.err_value(&path.key("growth"), "must be a finite number > 1"));
        }
        divergence.growth = g;
    }
    if let Some(p) = k.patience {
        divergence.patience = usize::try_from(p)
            .ok()
            .filter(|&p| p >= 1)
            .ok_or_else(|| ctx.err_value(&path.key("patience"), "must be an integer ≥ 1"))?;
    }
    if let Some(w) = k.window {
        divergence.window = usize::try_from(w)
            .ok()
            .filter(|&w| w >= 1)
            .ok_or_else(|| ctx.err_value(&path.key("window"), "must be an integer ≥ 1"))?;
    }
    if k.divergence == Some(false)
        && (k.growth.is_some() || k.patience.is_some() || k.window.is_some())
    {
        return Err(ctx.err(
            &path.key("divergence"),
            "is false: `growth`, `patience` and `window` set the divergence rule, which is off",
        ));
    }
    Ok(GuardSpec {
        enabled: k.enabled,
        max_input_change,
        divergence: (k.divergence != Some(false)).then_some(divergence),
    })
}

impl GuardSpec {
    /// Whether the guard is on, given the command's default.
    pub fn is_on(&self, by_default: bool) -> bool {
        self.enabled.unwrap_or(by_default)
    }

    /// The guard of a loop (`Guard::default()` when it is off), with the machine's
    /// `input_limit` per channel.
    pub fn resolve(&self, by_default: bool, input_limit: Option<Vec<f64>>) -> Guard {
        if !self.is_on(by_default) {
            return Guard::default();
        }
        Guard {
            input_limit,
            max_input_change: self.max_input_change.clone(),
            divergence: self.divergence,
        }
    }
}

/// `summary.json`'s `guard` of a guarded run: the settings, what the guard changed, and the
/// input it hands back when it stopped the run.
pub fn summary(guard: &Guard, result: &RunResult) -> Value {
    let clipped = &result.trace.clipped;
    let beyond_limit: usize = clipped.iter().map(|c| c.beyond_limit).sum();
    let beyond_change: usize = clipped.iter().map(|c| c.beyond_change).sum();
    let max_requested = clipped
        .iter()
        .map(|c| c.max_requested)
        .fold(0.0_f64, f64::max);
    let experiments: Vec<Value> = clipped
        .iter()
        .map(|c| {
            json!({
                "experiment": c.experiment,
                "beyond_limit": c.beyond_limit,
                "beyond_change": c.beyond_change,
                "max_requested": finite_or_null(c.max_requested),
            })
        })
        .collect();
    let handed_back = match (&result.status, &result.trace.best) {
        (crate::record::RunStatus::Law(ilc_laws::Status::Diverging), Some(b)) => {
            json!({"iteration": b.iteration, "error": b.error})
        }
        _ => Value::Null,
    };
    json!({
        "next_input": handed_back,
        "input_limit": guard.input_limit,
        "max_input_change": guard.max_input_change,
        "divergence": guard.divergence.map(|d| json!({"growth": d.growth, "patience": d.patience, "window": d.window})),
        "clipped_inputs": clipped.len(),
        "clipped_samples": beyond_limit,
        "change_limited_samples": beyond_change,
        "max_requested_input": if clipped.is_empty() { Value::Null } else { finite_or_null(max_requested) },
        "clipped": experiments,
    })
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}
