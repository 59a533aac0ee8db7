//! `[identification]`: identification trials on the machine before learning (u₀, then u₀
//! plus an excitation within `input_limit`), the model identified from them, and the runs with
//! `design = "identified"` designing their law on that model instead of `[plant.nominal]`
//! (data-driven ILC).
//!
//! | key | default | range |
//! |---|---|---|
//! | `trials` | m (the inputs) | excitation trials after u₀'s, ≥ 1 |
//! | `excitation` | `impulse` | `impulse` (±a at step 0, one channel per trial: exact blocks, least energy), `prbs` (±a on every channel, a level per `hold` steps: for noise) |
//! | `amplitude` | 1 | > 0, one or one per input; reduced to the room u₀ leaves within `[plant.actual] input_limit` |
//! | `hold`, `seed` | 1, 1 | `prbs` only |
//! | `length` | N | Markov blocks estimated, 1 ≤ L ≤ N |
//! | `prior` | `auto` | `auto`, `none`, `kernel` ([`ilc_ident::Prior`]) |
//! | `free_response` | `auto` | `auto` (zero when x₀ = 0 with no loop, disturbance or x₀ noise), `zero`, `estimate` |
//! | `integrators` | chosen | 0, 1, 2: the kernel's ([`ilc_ident::Settings::integrators`]) |
//! | `order` | — | an ERA realization of this order (or `"gap"`) designed on instead of the blocks' FIR realization |
//!
//! The trials run on the scenario's actual plant, with its measurement noise when `[noise]`
//! gives one (one stream, `identification`, shared by every run and Monte Carlo stream). On a
//! machine (`ilc learn`) they come first, `ident_001.csv` … then `u_000.csv`, and with the
//! guard's `max_input_change` the amplitude is capped at half of it: two excitation trials
//! then differ by at most `max_input_change` at any sample, and the last returns to u₀ by half.
use crate::check::{ConfigError, Ctx};
use crate::noise::Stream;
use crate::scenario::{error_norm, Scenario};
use crate::source::KeyPath;
use ilc_ident::era::{fir, realize, Order, Realization};
use ilc_ident::excitation::{trials as excite, Excitation};
use ilc_ident::{identify, FreeResponse, Identified, Prior, Settings, Trials};
use ilc_model::StateSpace;
use serde::Deserialize;
use serde_json::json;

/// `free_response`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum FreeName {
    #[default]
    Auto,
    Zero,
    Estimate,
}

/// `excitation`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ExcitationName {
    #[default]
    Impulse,
    Prbs,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Keys {
    trials: Option<usize>,
    excitation: Option<ExcitationName>,
    amplitude: Option<toml::Value>,
    hold: Option<usize>,
    seed: Option<u64>,
    length: Option<usize>,
    prior: Option<Prior>,
    free_response: Option<FreeName>,
    integrators: Option<usize>,
    order: Option<toml::Value>,
}

/// A validated `[identification]`.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentificationSpec {
    /// Excitation trials after u₀'s.
    pub trials: usize,
    /// The excitation.
    pub excitation: Excitation,
    /// Its amplitude (one, or one per input).
    pub amplitude: Vec<f64>,
    /// The estimator's settings (`free_response` resolved per scenario when `auto`).
    pub settings: Settings,
    free_auto: bool,
    /// An ERA realization to design on (None: the blocks' FIR realization).
    pub order: Option<Order>,
}

/// Parses `[identification]` (None when the table is absent).
///
/// # Errors
/// A value out of range, at its key.
pub fn parse(
    ctx: &Ctx<'_>,
    table: Option<&toml::Table>,
    inputs: usize,
    steps: usize,
    linear: bool,
) -> Result<Option<IdentificationSpec>, ConfigError> {
    let path = KeyPath::root().key("identification");
    let Some(table) = table else {
        return Ok(None);
    };
    if !linear {
        return Err(ctx.err(
            &path,
            "identifies an LTI model (y = G u + d): it needs a linear plant; a nonlinear plant's laws (`newton`, `norm_optimal`) linearize the model along every trial instead",
        ));
    }
    let k: Keys = ctx.plain(&path, table.clone())?;
    let trials = match k.trials {
        Some(0) => return Err(ctx.err_value(&path.key("trials"), "must be ≥ 1")),
        Some(t) => t,
        None => inputs,
    };
    let hold = k.hold.unwrap_or(1);
    if hold == 0 {
        return Err(ctx.err_value(&path.key("hold"), "must be ≥ 1 step"));
    }
    let excitation = match k.excitation.unwrap_or_default() {
        ExcitationName::Impulse => {
            for key in ["hold", "seed"] {
                if table.contains_key(key) {
                    return Err(ctx.err(&path.key(key), "only for `excitation = \"prbs\"`"));
                }
            }
            Excitation::Impulse
        }
        ExcitationName::Prbs => Excitation::Prbs {
            hold,
            seed: k.seed.unwrap_or(1),
        },
    };
    let amplitude = match k.amplitude {
        None => vec![1.0],
        Some(v) => crate::plants::input_limit(ctx, &path.key("amplitude"), v, inputs)?,
    };
    let mut settings = Settings::default().prior(k.prior.unwrap_or_default());
    if let Some(l) = k.length {
        if l == 0 || l > steps {
            return Err(ctx.err_value(
                &path.key("length"),
                format!("must be between 1 and [time] steps = {steps}, got {l}"),
            ));
        }
        settings = settings.length(l);
    }
    if let Some(d) = k.integrators {
        if d > 2 {
            return Err(ctx.err_value(
                &path.key("integrators"),
                format!("must be 0, 1 or 2, got {d}"),
            ));
        }
        settings = settings.integrators(d);
    }
    let free = k.free_response.unwrap_or_default();
    settings = settings.free_response(match free {
        FreeName::Zero => FreeResponse::Zero,
        _ => FreeResponse::Estimate,
    });
    let order =
        match k.order {
            None => None,
            Some(toml::Value::String(s)) if s == "gap" => Some(Order::Gap),
            Some(toml::Value::Integer(n)) if n >= 1 => Some(Order::Fixed(n as usize)),
            Some(_) => return Err(ctx.err_value(
                &path.key("order"),
                "must be an integer ≥ 1 or \"gap\" (the largest gap of the Hankel singular values)",
            )),
        };
    Ok(Some(IdentificationSpec {
        trials,
        excitation,
        amplitude,
        settings,
        free_auto: free == FreeName::Auto,
        order,
    }))
}

/// What the identification trials found, and the model designed on.
#[derive(Debug, Clone)]
pub struct IdentifiedDesign {
    /// The discrete model the runs with `design = "identified"` design on.
    pub model: StateSpace,
    /// The estimate.
    pub identified: Identified,
    /// Its ERA realization, if `order` asked for one.
    pub realization: Option<Realization>,
    /// ‖r − y‖₂ of every identification trial (u₀'s first).
    pub errors: Vec<f64>,
    /// max |u| over the identification trials.
    pub max_abs_input: f64,
    /// The excitation, in words.
    pub excitation: String,
}

impl IdentifiedDesign {
    /// Its part of `summary.json` (`runs[].identification`).
    pub fn summary(&self) -> serde_json::Value {
        let id = &self.identified;
        json!({
            "trials": self.errors.len(),
            "excitation": self.excitation,
            "error_norms": self.errors,
            "max_abs_input": self.max_abs_input,
            "method": id.method,
            "method_text": super::model_file::describe(&id.method),
            "length": id.length,
            "free_response": if id.free_response.is_some() { "estimated" } else { "zero" },
            "noise_sigma": id.noise_sigma,
            "residual_rms": id.residual_rms,
            "model": match &self.realization {
                Some(r) => format!("ERA realization of order {} (gap {:.3e})", r.order, r.gap),
                None => format!("the {} identified Markov blocks (FIR realization)", id.length),
            },
            "notes": id.notes,
        })
    }
}

/// The excitation trials' inputs (u₀ plus an excitation each; u₀'s own trial comes first and
/// is not among them), within the actual plant's `input_limit`.
///
/// # Errors
/// No room for the excitation within the limit.
pub fn inputs(scenario: &Scenario, spec: &IdentificationSpec) -> Result<Vec<Vec<f64>>, String> {
    let m = scenario.nominal_model.n_inputs();
    let limit = scenario.input_limit();
    let per = |v: &[f64], j: usize| v[j % v.len()];
    let guard = scenario.guard();
    let amplitude: Vec<f64> = (0..m)
        .map(|j| {
            let a = per(&spec.amplitude, j);
            match guard
                .max_input_change
                .as_deref()
                .filter(|_| guard.is_active())
            {
                Some(c) => a.min(0.5 * per(c, j)),
                None => a,
            }
        })
        .collect();
    excite(
        &scenario.initial.u0,
        m,
        spec.excitation,
        spec.trials,
        &amplitude,
        limit.as_deref(),
    )
    .map_err(|e| format!("[identification]: {e}"))
}

/// Runs u₀ and the excitation trials on `scenario`'s actual plant (with its measurement noise
/// when `[noise]` gives one) and identifies the model.
///
/// # Errors
/// No room for the excitation within the input limit, a trial that fails, data that do not
/// determine the model: in words.
pub fn identify_on(
    scenario: &Scenario,
    spec: &IdentificationSpec,
) -> Result<IdentifiedDesign, String> {
    let s = scenario;
    let mut all = vec![s.initial.u0.clone()];
    all.extend(inputs(s, spec)?);
    let noisy = s.spec.noise.as_ref().filter(|nz| nz.is_random());
    let plant_scenario;
    let mut plant = match noisy {
        Some(nz) => {
            plant_scenario = s
                .with_stream(Stream::new(nz.clone(), "identification", 0))
                .map_err(|e| e.to_string())?;
            plant_scenario.actual_plant()
        }
        None => s.actual_plant(),
    }
    .map_err(|e| format!("the actual plant: {e}"))?;
    let mut pairs = Vec::with_capacity(all.len());
    for (k, u) in all.into_iter().enumerate() {
        let mut y = vec![0.0; s.reference.lifted().len()];
        plant
            .run(&u, &mut y)
            .map_err(|e| format!("identification trial {k}: {e}"))?;
        pairs.push((u, y));
    }
    design_from(s, spec, &pairs)
}

/// Identifies the model from measured (u, y) pairs (u₀'s first) of `scenario`'s window.
///
/// # Errors
/// Data that do not determine the model, in words.
pub fn design_from(
    scenario: &Scenario,
    spec: &IdentificationSpec,
    pairs: &[(Vec<f64>, Vec<f64>)],
) -> Result<IdentifiedDesign, String> {
    let s = scenario;
    let m = s.nominal_model.n_inputs();
    let p = s.nominal_model.n_outputs();
    let n = s.spec.steps;
    let reference = s.reference.lifted();
    let mut trials = Trials::new(n, m, p)
        .map_err(|e| e.to_string())?
        .with_first_output_step(s.reference.window().step(0));
    let mut errors = Vec::new();
    for (u, y) in pairs {
        errors.push(error_norm(reference, y));
        trials
            .push(u.clone(), y.clone())
            .map_err(|e| e.to_string())?;
    }
    let mut settings = spec.settings;
    if spec.free_auto {
        let zero = s.x0.iter().all(|x| *x == 0.0)
            && s.actual_x0.iter().all(|x| *x == 0.0)
            && s.offsets.is_none()
            && s.spec
                .noise
                .as_ref()
                .is_none_or(|nz| nz.disturbance.is_none() && nz.initial_state == 0.0);
        settings = settings.free_response(if zero {
            FreeResponse::Zero
        } else {
            FreeResponse::Estimate
        });
    }
    let identified = identify(&trials, &settings).map_err(|e| format!("[identification]: {e}"))?;
    let dt = s.spec.dt;
    let (model, realization) = match spec.order {
        Some(order) => {
            let r = realize(&identified.markov_from_zero(), dt, order)
                .map_err(|e| format!("[identification] order: {e}"))?;
            (r.system.clone(), Some(r))
        }
        None => (
            fir(&identified.markov_from_zero(), dt).map_err(|e| e.to_string())?,
            None,
        ),
    };
    let excitation = match spec.excitation {
        Excitation::Impulse => "an impulse at step 0".to_string(),
        Excitation::Prbs { hold, seed } => format!("a PRBS (hold {hold}, seed {seed})"),
    };
    Ok(IdentifiedDesign {
        model,
        identified,
        realization,
        max_abs_input: pairs
            .iter()
            .flat_map(|(u, _)| u)
            .fold(0.0, |a: f64, x| a.max(x.abs())),
        errors,
        excitation,
    })
}
