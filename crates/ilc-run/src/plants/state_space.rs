//! `kind = "state_space"`: general (A, B, C, D), continuous (discretized) or discrete.
//!
//! | key | default | range |
//! |---|---|---|
//! | `a`, `b`, `c` | — | required; rows of finite numbers, A square (n×n), B n×m, C p×n |
//! | `d` | 0 | p×m |
//! | `time` | `continuous` | `continuous`, `discrete` (sample time `time.dt`) |
//! | `discretization` | `zoh` | continuous models only: `zoh`, `forward_euler` |
use super::{DiscretizationName, PlantKind, PlantModel};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{Discretization, ModelError, StateSpace, TimeDomain};
use serde::Deserialize;

/// General matrices.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpaceKind {
    a: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    c: Vec<Vec<f64>>,
    d: Option<Vec<Vec<f64>>>,
    /// None for discrete matrices.
    discretization: Option<Discretization>,
}

/// `time = "continuous" | "discrete"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TimeName {
    /// ẋ = Ax + Bu, discretized with `discretization`.
    #[default]
    Continuous,
    /// x⁺ = Ax + Bu with sample time `time.dt`.
    Discrete,
}

/// The keys of `kind = "state_space"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    a: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    c: Vec<Vec<f64>>,
    d: Option<Vec<Vec<f64>>>,
    time: Option<TimeName>,
    discretization: Option<DiscretizationName>,
}

/// Checks a matrix given as rows: `nrows` rows (if given) of `ncols` entries (if given, else
/// the first row's width, at least 1), all finite; returns the width.
fn matrix(
    ctx: &Ctx<'_>,
    p: &KeyPath,
    rows: &[Vec<f64>],
    nrows: Option<usize>,
    ncols: Option<usize>,
) -> Result<usize, ConfigError> {
    if let Some(nr) = nrows {
        if rows.len() != nr {
            return Err(ctx.err(p, format!("must have {nr} rows, got {}", rows.len())));
        }
    }
    let width = ncols.unwrap_or_else(|| rows.first().map_or(0, Vec::len));
    if width == 0 {
        return Err(ctx.err(p, "must have at least one column"));
    }
    for (i, row) in rows.iter().enumerate() {
        if row.len() != width {
            return Err(ctx.err(
                &p.index(i),
                format!("row must have {width} entries, got {}", row.len()),
            ));
        }
        ctx.finite(&p.index(i), row)?;
    }
    Ok(width)
}

impl PlantKind for StateSpaceKind {
    const KIND: &'static str = "state_space";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath) -> Result<Self, ConfigError> {
        let n = k.a.len();
        if n == 0 {
            return Err(ctx.err(&path.key("a"), "must have at least one row"));
        }
        if let Some((i, row)) = k.a.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(ctx.err(
                &path.key("a").index(i),
                format!(
                    "A must be square: {n} rows, so {n} entries per row, got {}",
                    row.len()
                ),
            ));
        }
        matrix(ctx, &path.key("a"), &k.a, Some(n), Some(n))?;
        let m = matrix(ctx, &path.key("b"), &k.b, Some(n), None)?;
        let p = k.c.len();
        if p == 0 {
            return Err(ctx.err(&path.key("c"), "must have at least one row"));
        }
        matrix(ctx, &path.key("c"), &k.c, None, Some(n))?;
        if let Some(d) = &k.d {
            matrix(ctx, &path.key("d"), d, Some(p), Some(m))?;
        }
        let discretization = match k.time.unwrap_or_default() {
            TimeName::Continuous => Some(k.discretization.unwrap_or_default().into()),
            TimeName::Discrete => {
                if k.discretization.is_some() {
                    return Err(ctx.err(
                        &path.key("discretization"),
                        "only for `time = \"continuous\"` models",
                    ));
                }
                None
            }
        };
        Ok(Self {
            a: k.a,
            b: k.b,
            c: k.c,
            d: k.d,
            discretization,
        })
    }
}

impl PlantModel for StateSpaceKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn dims(&self) -> (usize, usize, usize) {
        (
            self.a.len(),
            self.b.first().map_or(0, Vec::len),
            self.c.len(),
        )
    }
    fn discrete(&self, dt: f64) -> Result<StateSpace, ModelError> {
        let d = self.d.as_deref();
        match self.discretization {
            Some(method) => {
                StateSpace::from_rows(&self.a, &self.b, &self.c, d, TimeDomain::Continuous)?
                    .discretize(dt, method)
            }
            None => {
                StateSpace::from_rows(&self.a, &self.b, &self.c, d, TimeDomain::Discrete { dt })
            }
        }
    }
    fn continuous(&self) -> Option<Result<StateSpace, ModelError>> {
        self.discretization.map(|_| {
            StateSpace::from_rows(
                &self.a,
                &self.b,
                &self.c,
                self.d.as_deref(),
                TimeDomain::Continuous,
            )
        })
    }
}
