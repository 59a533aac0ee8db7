//! Point-to-point tasks (`[reference] kind = "points"`): the three kinds that learn them —
//! `qp` (the minimum-norm update Δu = γ S⁺ e_P), `norm_optimal` (weighted, with `smoothness`)
//! and `constrained` (|u| ≤ u_max) — design [`ilc_laws::PointToPoint`] here instead of their
//! whole-trajectory law, and `ilc check` certifies the point errors' iteration
//! e_P ← (I − S_a K) e_P (S_a: the actual plant's prescribed rows of G, K: the law's gain).
use super::{DesignModel, Designed, Method, Runs};
use crate::scenario::Scenario;
use faer::Mat;
use ilc_laws::operator::Domain;
use ilc_laws::{LawError, PointToPoint, PointUpdate, SimulatedPlant, TrialView};
use ilc_model::bound::{dense_norm, Certificate};

/// The point-to-point law of `update` when `model` is a points task (None: a trajectory).
pub fn law(model: &DesignModel<'_>, update: PointUpdate) -> Option<Result<Designed, LawError>> {
    let selection = model.points?;
    Some((|| {
        if model.nonlinear.is_some() {
            return Err(LawError::Unsupported(
                "a points reference needs a linear plant (the prescribed rows of a lifted G)"
                    .into(),
            ));
        }
        let law = PointToPoint::design(model.nominal, selection, &update)?;
        let name = match update {
            PointUpdate::MinimumNorm { .. } => "minimum_norm",
            PointUpdate::Weighted { .. } => "weighted",
            PointUpdate::Bounded { .. } => "bounded",
        };
        let mut designed = Designed::law(Box::new(law));
        designed.extras.insert("point_update".into(), name.into());
        designed
            .extras
            .insert("points".into(), selection.rows().len().into());
        Ok(designed)
    })())
}

/// `ilc check` for a points task: ‖I − S_a K‖₂ (proved, a dense SVD of a points × points
/// matrix) and its spectral radius, K probed from the designed law one point error at a
/// time (the law's update must be linear in e_P: the bounded law's QP is not).
pub fn certificate(
    scenario: &Scenario,
    method: &dyn Method,
) -> (Option<Domain>, Certificate, Option<f64>) {
    match point_operator(scenario, method) {
        Ok(m) => {
            let rho = m
                .eigenvalues()
                .map(|z| z.iter().map(|z| z.norm()).fold(0.0, f64::max))
                .ok();
            match dense_norm(m.as_ref()) {
                Ok(mut c) => {
                    c.method = format!(
                        "the point errors' iteration e_P ← (I − S_a K) e_P ({}×{}), {}",
                        m.nrows(),
                        m.ncols(),
                        c.method
                    );
                    (Some(Domain::Error), c, rho)
                }
                Err(e) => (Some(Domain::Error), Certificate::none(e.to_string()), rho),
            }
        }
        Err(why) => (None, Certificate::none(why), None),
    }
}

fn point_operator(scenario: &Scenario, method: &dyn Method) -> Result<Mat<f64>, String> {
    let Some(selection) = scenario.reference.selection() else {
        return Err("not a points task".into());
    };
    if method.input_bound().is_some() {
        return Err(
            "a QP per update (|u| ≤ u_max): no fixed operator; within the bound it is the minimum-norm law's".into(),
        );
    }
    let Runs::Law(learn) = method.runs() else {
        return Err("no learning: nothing iterates".into());
    };
    let mut designed = learn
        .law(&DesignModel::of(scenario))
        .map_err(|e| format!("the law cannot be designed: {e}"))?;
    let rows = selection.rows();
    let (ni, no) = (scenario.nominal.n_inputs(), scenario.nominal.n_outputs());
    // The point laws do not measure: the plant is only the update's argument.
    let mut plant = SimulatedPlant::new(
        scenario.nominal.model(),
        scenario.spec.steps,
        scenario.nominal.x0(),
    )
    .map_err(|e| e.to_string())?;
    let (u, y) = (vec![0.0; ni], vec![0.0; no]);
    let mut k = Mat::<f64>::zeros(ni, rows.len());
    let mut e = vec![0.0; no];
    let mut next = vec![0.0; ni];
    for (j, &row) in rows.iter().enumerate() {
        e[row] = 1.0;
        let view = TrialView {
            iteration: 0,
            u: &u,
            y: &y,
            e: &e,
            error_norm: 1.0,
        };
        designed
            .law
            .update(&view, &mut plant, &mut next)
            .map_err(|e| e.to_string())?;
        e[row] = 0.0;
        for (i, v) in next.iter().enumerate() {
            k[(i, j)] = *v;
        }
    }
    let ga = scenario.actual_dense().map_err(|e| format!("{e:#}"))?;
    let ga = ga.matrix();
    let s_a = Mat::from_fn(rows.len(), ni, |i, j| ga[(rows[i], j)]);
    let mut m = -(&s_a * &k);
    for i in 0..rows.len() {
        m[(i, i)] += 1.0;
    }
    Ok(m)
}
