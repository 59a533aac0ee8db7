//! `kind = "basis"`: basis-function feedforward u = Ψ(r) θ, learned by norm-optimal ILC in θ
//! over a list of references that the trials visit in turn (trial k tracks reference
//! k mod R, as a robot drives another path every time; [`ilc_laws::basis`]). θ and the basis
//! definition are saved as the run's `feedforward.json`; a config applies them to a reference
//! never seen with `[initial_input] kind = "feedforward"`.
//!
//! | key | default | range |
//! |---|---|---|
//! | `bases` | required | derivatives of the reference per axis — `"position"`, `"velocity"`, `"acceleration"`, `"jerk"`, `"snap"` —, `"coulomb"` (sign(ṙ) per axis: dry friction), and a user's columns `{ column = "name", channel = 0 }` (the column of that name in each reference file, on one input channel) |
//! | `references` | required | CSV files (relative to the config) with a header and N rows (output steps 1..N): one column per output, plus the user columns; the references should start and end at rest (the derivatives hold the first and last sample beyond the trial) |
//! | `gain` | 1 | γ > 0 |
//! | `weight` | 0 | w ≥ 0: θ's change weighted (θ_{k+1} − θ_k)ᵀ w (θ_{k+1} − θ_k) |
//!
//! Trial 0 runs u = 0 (θ_0 = 0). Bases that are linearly dependent on the training references
//! (e.g. an axis that never moves) are refused when the config is read, by name.
use super::{DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs, Tasks};
use crate::check::{ConfigError, Ctx};
use crate::record::RunResult;
use crate::scenario::Scenario;
use crate::source::KeyPath;
use faer::Mat;
use ilc_laws::operator::Domain;
use ilc_laws::{Basis, BasisLaw, BasisSpec, Derivative, LawError, StopRules};
use ilc_model::bound::{dense_norm, Certificate};
use ilc_model::{Contraction, LiftedOperator};
use serde::Deserialize;
use std::path::Path;

/// Basis-function feedforward.
#[derive(Debug, Clone)]
pub struct BasisRun {
    spec: BasisSpec,
    tasks: Tasks,
    /// Ψ of every task, in visiting order.
    psis: Vec<Mat<f64>>,
    gain: f64,
    weight: f64,
}

/// One entry of `bases`.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum BasisKey {
    /// A derivative by name.
    Name(String),
    /// A user's column.
    Column {
        /// Its name in the reference files.
        column: String,
        /// The input channel it drives.
        channel: usize,
    },
}

/// The keys of `kind = "basis"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    bases: Vec<BasisKey>,
    references: Vec<String>,
    gain: Option<f64>,
    weight: Option<f64>,
}

impl MethodKind for BasisRun {
    const INFO: Info = Info {
        kind: "basis",
        label: "Basis-function feedforward",
        legend: "ILC-BF",
        model_required: "nominal model (G Ψ per reference)",
        claim: None,
        learns: true,
    };
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, dims: Dims) -> Result<Self, ConfigError> {
        let bases_key = path.key("bases");
        let mut bases = Vec::new();
        for (i, b) in k.bases.iter().enumerate() {
            bases.push(match b {
                BasisKey::Name(name) if name == "coulomb" => Basis::Coulomb,
                BasisKey::Name(name) => Basis::Derivative(
                    Derivative::ALL
                        .into_iter()
                        .find(|d| d.name() == name)
                        .ok_or_else(|| {
                            ctx.err(
                                &bases_key.index(i),
                                format!(
                                    "unknown basis `{name}`: expected one of {}, `coulomb`, or {{ column = \"name\", channel = 0 }}",
                                    Derivative::ALL.map(|d| format!("`{}`", d.name())).join(", ")
                                ),
                            )
                        })?,
                ),
                BasisKey::Column { column, channel } => Basis::Column {
                    name: column.clone(),
                    channel: *channel,
                },
            });
        }
        let spec = BasisSpec::new(bases, dims.dt, dims.inputs, dims.outputs)
            .map_err(|e| ctx.err(&bases_key, e.to_string()))?;
        let refs_key = path.key("references");
        if k.references.is_empty() {
            return Err(ctx.err(&refs_key, "no references: at least one CSV file"));
        }
        let base = ctx.source.path().parent().unwrap_or(Path::new(""));
        let wanted = spec.columns();
        let (mut names, mut references, mut psis) = (Vec::new(), Vec::new(), Vec::new());
        for (i, file) in k.references.iter().enumerate() {
            let at = refs_key.index(i);
            let full = base.join(file);
            let (headers, rows) =
                crate::references::csv::read_csv(&full, None).map_err(|m| ctx.err(&at, m))?;
            let outputs: Vec<usize> = (0..headers.len())
                .filter(|&c| !wanted.contains(&headers[c].as_str()))
                .collect();
            if outputs.len() != dims.outputs {
                return Err(ctx.err(
                    &at,
                    format!(
                        "{}: {} output columns ({}) besides the basis columns, but the plant has {} outputs",
                        full.display(),
                        outputs.len(),
                        outputs.iter().map(|&c| headers[c].as_str()).collect::<Vec<_>>().join(", "),
                        dims.outputs
                    ),
                ));
            }
            if rows.len() != dims.steps {
                return Err(ctx.err(
                    &at,
                    format!(
                        "{}: {} rows, expected one per output step (time.steps = {})",
                        full.display(),
                        rows.len(),
                        dims.steps
                    ),
                ));
            }
            let lifted: Vec<f64> = rows
                .iter()
                .flat_map(|row| outputs.iter().map(|&c| row[c]))
                .collect();
            let columns: Vec<(String, Vec<f64>)> = wanted
                .iter()
                .filter_map(|w| {
                    let c = headers.iter().position(|h| h == w)?;
                    Some((w.to_string(), rows.iter().map(|r| r[c]).collect()))
                })
                .collect();
            let psi = spec
                .matrix(&lifted, &columns)
                .map_err(|e| ctx.err(&at, format!("{}: {e}", full.display())))?;
            names.push(
                full.file_stem()
                    .map_or_else(|| file.clone(), |s| s.to_string_lossy().into_owned()),
            );
            references.push(lifted);
            psis.push(psi);
        }
        spec.check_rank(&psis)
            .map_err(|e| ctx.err(&bases_key, e.to_string()))?;
        let gain = ctx.positive(&path.key("gain"), k.gain.unwrap_or(1.0))?;
        let weight = k.weight.unwrap_or(0.0);
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(ctx.err(
                &path.key("weight"),
                format!("must be finite and ≥ 0, got {weight}"),
            ));
        }
        Ok(Self {
            spec,
            tasks: Tasks { names, references },
            psis,
            gain,
            weight,
        })
    }
}

impl BasisRun {
    /// θ's iteration over one cycle of the R references on the actual plant:
    /// θ ← Π_j (I − γ (Φ_jᵀΦ_j + wI)⁻¹ Φ_jᵀ Φ_a,j) θ + …, Φ = G Ψ_j.
    fn cycle(&self, s: &Scenario) -> Result<Mat<f64>, String> {
        let lift = |model: &ilc_model::StateSpace, x0: &[f64]| {
            ilc_model::StateSpaceLifted::new(model, s.spec.steps, x0).map_err(|e| e.to_string())
        };
        let nominal = lift(&s.nominal_model, &s.x0)?;
        let actual = lift(&s.actual_model, &s.actual_x0)?;
        let k = self.spec.n_params();
        let response =
            |g: &ilc_model::StateSpaceLifted, psi: &Mat<f64>| -> Result<Mat<f64>, String> {
                let mut f = Mat::<f64>::zeros(g.n_outputs(), k);
                let mut y = vec![0.0; g.n_outputs()];
                for j in 0..k {
                    let col: Vec<f64> = (0..psi.nrows()).map(|i| psi[(i, j)]).collect();
                    g.apply(&col, &mut y).map_err(|e| e.to_string())?;
                    for (i, v) in y.iter().enumerate() {
                        f[(i, j)] = *v;
                    }
                }
                Ok(f)
            };
        let mut product = Mat::<f64>::identity(k, k);
        for psi in &self.psis {
            let (phi, phi_a) = (response(&nominal, psi)?, response(&actual, psi)?);
            let mut gram = phi.transpose() * &phi;
            for j in 0..k {
                gram[(j, j)] += self.weight;
            }
            let step = faer::linalg::solvers::Solve::solve(
                &gram.partial_piv_lu(),
                phi.transpose() * &phi_a,
            );
            let m = Mat::<f64>::identity(k, k) - (faer::Scale(self.gain) * step);
            product = &m * &product;
        }
        Ok(product)
    }
}

impl Method for BasisRun {
    fn needs_dense(&self) -> bool {
        false
    }
    fn cost_hint(&self, stop: &StopRules) -> usize {
        stop.max_iterations
    }
    fn certificate(&self, name: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
        vec![format!(
            "  {name} (basis): {} parameters ({}) over {} references visited in turn ({}); the bound above is of θ's iteration over one cycle of {} trials",
            self.spec.n_params(),
            self.spec.labels().join(", "),
            self.tasks.names.len(),
            self.tasks.names.join(", "),
            self.tasks.names.len()
        )]
    }
    fn own_certificate(&self, s: &Scenario) -> Option<(Option<Domain>, Certificate, Option<f64>)> {
        Some(match self.cycle(s) {
            Ok(m) => {
                let rho = m
                    .eigenvalues()
                    .ok()
                    .map(|z| z.iter().map(|z| z.norm()).fold(0.0, f64::max));
                let cert = dense_norm(m.as_ref()).map_or_else(
                    |e| Certificate::none(e.to_string()),
                    |mut c| {
                        c.method = format!(
                            "θ's iteration over one cycle of the {} references on the actual plant, Π_j (I − γ(Φ_jᵀΦ_j + wI)⁻¹Φ_jᵀΦ_a,j) ({}×{}), {}; of θ over a cycle, not of the error",
                            self.psis.len(),
                            m.nrows(),
                            m.ncols(),
                            c.method
                        );
                        c
                    },
                );
                (Some(Domain::Input), cert, rho)
            }
            Err(e) => (None, Certificate::none(e), None),
        })
    }
    fn verdict(&self, r: &RunResult, _: &[RunResult]) -> Option<String> {
        let ff: ilc_laws::Feedforward = r.extra("feedforward")?;
        let theta = ff
            .labels
            .iter()
            .zip(&ff.theta)
            .map(|(l, t)| format!("{l} = {t:.6}"))
            .collect::<Vec<_>>()
            .join(", ");
        let errors = r.error_norms();
        let r_count = self.tasks.names.len();
        let last: Vec<String> = self
            .tasks
            .names
            .iter()
            .enumerate()
            .filter_map(|(j, name)| {
                let k = (0..errors.len()).rev().find(|k| k % r_count == j)?;
                Some(format!("{name} {:.3e} (trial {k})", errors[k]))
            })
            .collect();
        Some(format!(
            "Not in Table 1: u = Ψ(r) θ learned over {} references in turn; θ: {theta}. Last ‖e‖₂ per reference: {}. Saved as feedforward.json: `[initial_input] kind = \"feedforward\"` applies it to a new reference.",
            r_count,
            last.join(", ")
        ))
    }
    fn runs(&self) -> Runs<'_> {
        Runs::Law(self)
    }
}

impl Learn for BasisRun {
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError> {
        if model.nonlinear.is_some() {
            return Err(LawError::Unsupported(
                "basis-function feedforward needs a linear plant".into(),
            ));
        }
        let law = BasisLaw::design(
            model.nominal,
            self.spec.clone(),
            self.psis.clone(),
            self.gain,
            self.weight,
        )?;
        let mut designed = Designed::law(Box::new(law));
        designed.extras.insert(
            "references".into(),
            serde_json::to_value(&self.tasks.names).unwrap_or_default(),
        );
        Ok(designed)
    }
    fn tasks(&self) -> Option<&Tasks> {
        Some(&self.tasks)
    }
}
