//! `[initial_input] kind = "feedforward"`: a basis-function feedforward learned by a
//! `kind = "basis"` run (its `feedforward.json`: θ with the basis definition), applied to this
//! config's reference as u_0 = Ψ(r) θ. The file must be of a plant with this config's input
//! and output channels and sample time: θ's velocity, acceleration and jerk terms are per axis
//! and the derivatives' stencils are in steps of dt.
use crate::check::{ConfigError, Ctx};
use crate::scenario::InitialInputSpec;
use crate::source::KeyPath;
use ilc_laws::{Basis, Feedforward};
use std::path::Path;

/// Reads and checks the learned feedforward at `path` (relative to the config).
///
/// # Errors
/// No `path`, a file that cannot be read or is not a feedforward, or one of another plant's
/// channels or sample time, located at `initial_input.path`.
pub fn parse(
    ctx: &Ctx<'_>,
    key: &KeyPath,
    path: Option<&str>,
    dt: f64,
    (outputs, inputs): (usize, usize),
) -> Result<InitialInputSpec, ConfigError> {
    let path = path.ok_or_else(|| {
        ctx.err(
            key,
            "missing: required for `kind = \"feedforward\"` (the feedforward.json of a `kind = \"basis\"` run)",
        )
    })?;
    let base = ctx.source.path().parent().unwrap_or(Path::new(""));
    let file = base.join(path);
    let text = std::fs::read_to_string(&file)
        .map_err(|e| ctx.err(key, format!("cannot read {}: {e}", file.display())))?;
    let learned: Feedforward = serde_json::from_str(&text).map_err(|e| {
        ctx.err(
            key,
            format!(
                "{}: not a learned feedforward ({e}); expected the feedforward.json a `kind = \"basis\"` run writes",
                file.display()
            ),
        )
    })?;
    let spec = &learned.spec;
    if (spec.inputs, spec.outputs) != (inputs, outputs) {
        return Err(ctx.err(
            key,
            format!(
                "{}: learned for a plant with {} inputs and {} outputs; this plant has {inputs} and {outputs}",
                file.display(),
                spec.inputs,
                spec.outputs
            ),
        ));
    }
    if (spec.dt - dt).abs() > 1e-12 * dt {
        return Err(ctx.err(
            key,
            format!(
                "{}: learned with dt = {}, this config has dt = {dt} (θ's derivative terms are of that sampling)",
                file.display(),
                spec.dt
            ),
        ));
    }
    if learned.theta.len() != spec.n_params() || learned.theta.iter().any(|t| !t.is_finite()) {
        return Err(ctx.err(
            key,
            format!(
                "{}: θ has {} entries (finite expected), its bases {}",
                file.display(),
                learned.theta.len(),
                spec.n_params()
            ),
        ));
    }
    if let Some(Basis::Column { name, .. }) = spec
        .bases
        .iter()
        .find(|b| matches!(b, Basis::Column { .. }))
    {
        return Err(ctx.err(
            key,
            format!(
                "{}: the basis column `{name}` is a user's data of each training reference; a `[reference]` carries no such column, so this feedforward cannot be applied to it (a feedforward of derivative bases only can)",
                file.display()
            ),
        ));
    }
    Ok(InitialInputSpec::Feedforward {
        learned,
        path: file,
    })
}
