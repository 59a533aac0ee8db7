//! The constrained law and the saturating machine on the seed, against the independent
//! figures of `beyond-the-seed.md` §1 (N = 200, m = 0.8, collocation u_0, |u| ≤ 2).
#![cfg(feature = "qp")]
mod common;
use common::*;
use ilc_laws::*;
use ilc_model::DenseLifted;
use ilc_opt::{QpMatrix, QpProblem, QpSettings, QpStatus};

const U_MAX: f64 = 2.0;

fn saturating_actual() -> Saturating<SimulatedPlant> {
    Saturating::new(actual(0.8), &[U_MAX]).unwrap()
}

fn constrained() -> ConstrainedParams {
    ConstrainedParams {
        q: 1.0,
        r: 1e-6,
        alpha: 2.0,
        u_max: vec![U_MAX],
        ..ConstrainedParams::default()
    }
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

/// Runs the law for `updates` iterations and returns the outcome and every iterate u_k.
fn run_constrained(updates: usize) -> (Outcome, Vec<Vec<f64>>, Vec<QpRecord>) {
    let s = seed();
    let mut law = constrained().design_constrained(&s.nominal).unwrap();
    law.check_start(&s.u0).unwrap();
    let mut plant = saturating_actual();
    let rules = StopRules {
        max_iterations: updates,
        stall_window: 0,
        ..StopRules::default()
    };
    // Record every iterate with a wrapper law (the loop keeps only 3 snapshots).
    struct Recording<'a> {
        law: &'a mut ConstrainedLaw,
        inputs: Vec<Vec<f64>>,
    }
    impl LearningLaw for Recording<'_> {
        fn update(
            &mut self,
            trial: &TrialView<'_>,
            plant: &mut dyn Plant,
            next: &mut [f64],
        ) -> Result<UpdateInfo, LawError> {
            self.inputs.push(trial.u.to_vec());
            let info = self.law.update(trial, plant, next)?;
            Ok(info)
        }
    }
    let mut rec = Recording {
        law: &mut law,
        inputs: Vec::new(),
    };
    let outcome = TrialLoop::new(rules)
        .run(&mut rec, &mut plant, &s.reference, &s.u0)
        .unwrap();
    let mut inputs = rec.inputs;
    if let Some(last) = outcome.last() {
        inputs.push(last.u.clone());
    }
    (outcome, inputs, law.qp_log().to_vec())
}

/// min w_e‖r − G_a v‖² + w_u‖v‖² s.t. |v| ≤ u_max, solved in a different formulation from
/// the law's: variables [v; s] with the equality s = r − G_a v, so that the Hessian is
/// diagonal (2w_u I, 2w_e I) and G only appears in the constraints.
fn box_least_squares(w_e: f64, w_u: f64) -> Vec<f64> {
    let s = seed();
    let ga = DenseLifted::new(&zoh(0.8), N, &[0.0; 4]).unwrap();
    let g = ga.matrix();
    let (no, ni) = (g.nrows(), g.ncols());
    let n = ni + no;
    let hess: Vec<_> = (0..n)
        .map(|i| (i, i, if i < ni { 2.0 * w_u } else { 2.0 * w_e }))
        .collect();
    // G_a v + s = r.
    let mut eq = Vec::new();
    for i in 0..no {
        for j in 0..ni {
            eq.push((i, j, g[(i, j)]));
        }
        eq.push((i, ni + i, 1.0));
    }
    let mut lower = vec![f64::NEG_INFINITY; n];
    let mut upper = vec![f64::INFINITY; n];
    for i in 0..ni {
        lower[i] = -U_MAX;
        upper[i] = U_MAX;
    }
    let problem = QpProblem::new(QpMatrix::from_triplets(n, n, &hess).unwrap(), vec![0.0; n])
        .with_equalities(
            QpMatrix::from_triplets(no, n, &eq).unwrap(),
            s.reference.clone(),
        )
        .with_bounds(lower, upper);
    let settings = QpSettings::builder()
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .max_iter(500)
        .build()
        .unwrap();
    let sol = problem.solve(&settings).unwrap();
    assert!(sol.status.has_solution(), "{:?}", sol.status);
    sol.x[..ni].to_vec()
}

fn output_on_actual(u: &[f64]) -> Vec<f64> {
    let mut plant = saturating_actual();
    let mut y = vec![0.0; 2 * N];
    plant.run(u, &mut y).unwrap();
    y
}

fn error_on_actual(u: &[f64]) -> f64 {
    let s = seed();
    let y = output_on_actual(u);
    s.reference
        .iter()
        .zip(&y)
        .map(|(r, y)| (r - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn constrained_law_matches_the_spec_and_respects_the_limit() {
    let (o, inputs, log) = run_constrained(30);
    assert_history(
        &o.history.error_2[..5],
        &[4.6250, 0.9774, 0.3907, 0.3473, 0.3455],
        1e-3,
    );
    assert_rel(o.final_error(), 0.34537, 1e-3, "‖e‖ after 30 updates");
    assert_eq!(o.status, Status::MaxIterations, "0.345 > tolerance 0.01");
    assert_eq!(inputs.len(), 31);
    for (k, u) in inputs.iter().enumerate() {
        assert!(max_abs(u) <= U_MAX + 1e-6, "iteration {k}: {}", max_abs(u));
    }
    // The limit is active: the feasible input uses it.
    assert!(max_abs(&inputs[30]) > U_MAX - 1e-3);
    // One QP per update, each solved, with its iterations and time.
    assert_eq!(log.len(), 30);
    for r in &log {
        assert_eq!(r.status, QpStatus::Solved);
        assert!(r.iterations > 0 && r.seconds >= 0.0);
    }
}

/// The fixed point is the constrained least-squares optimum. With α = 2 the update is
/// v = argmin_box q‖e + G(u − v)‖² + r‖v‖²; at u = v with e = r − G_a u = r − mGu its
/// optimality condition is (q/m) G_aᵀ(G_a u − r) + r u + λ = 0, i.e. that of
/// min (q/m)‖r − G_a v‖² + r‖v‖² over the box — the best feasible input on the actual plant
/// up to the tiny r (the mismatch G_a = m G is proportional, so Gᵀ and G_aᵀ differ by m only).
#[test]
fn fixed_point_is_the_constrained_least_squares_optimum() {
    let (o, inputs, _) = run_constrained(30);
    let u_law = &inputs[30];
    // The regularized problem the fixed point solves exactly.
    let v_reg = box_least_squares(1.0 / 0.8, 1e-6);
    let diff = u_law
        .iter()
        .zip(&v_reg)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm = v_reg.iter().map(|a| a * a).sum::<f64>().sqrt();
    // The inputs agree to a few percent (the directions of G's smallest singular values are
    // barely observable and converge slowly); what the machine does with them agrees to
    // 1e-4: compare the outputs.
    assert!(
        diff / norm < 5e-2,
        "law's input vs the optimum: {:.2e}",
        diff / norm
    );
    let (y_law, y_opt) = (output_on_actual(u_law), output_on_actual(&v_reg));
    let dy = y_law
        .iter()
        .zip(&y_opt)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let ny = y_opt.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert!(dy / ny < 1e-4, "outputs differ by {:.2e}", dy / ny);
    // The best any |u| ≤ 2 can do (r → 0): 0.34537, which the law reaches.
    let v_best = box_least_squares(1.0, 1e-12);
    let best = error_on_actual(&v_best);
    assert_rel(best, 0.34537, 1e-3, "box-constrained least squares");
    assert_rel(o.final_error(), best, 1e-3, "law vs optimum");
    assert!(max_abs(&v_best) <= U_MAX + 1e-6);
}

/// ILC-QP does not know the actuator: on the saturating plant its error jumps from 4.6250
/// to 11.69 and stalls there while its input grows past 700.
#[test]
fn ilc_qp_on_the_saturating_plant_grows_to_a_plateau_with_a_huge_input() {
    let s = seed();
    let mut law = InverseParams::default().design(&s.nominal).unwrap();
    let mut plant = saturating_actual();
    let rules = StopRules {
        max_iterations: 100,
        ..StopRules::default()
    };
    let o = TrialLoop::new(rules)
        .run(law.as_mut(), &mut plant, &s.reference, &s.u0)
        .unwrap();
    let h = &o.history.error_2;
    assert_rel(h[0], 4.6250, 1e-4, "‖e₀‖");
    assert_rel(h[1], 11.692, 1e-3, "‖e₁‖");
    assert_rel(h[2], 11.672, 1e-3, "‖e₂‖");
    assert_rel(o.final_error(), 11.671, 1e-3, "stalls at");
    // The error grew from ‖e₀‖ = 4.625 to a plateau 2.5× above it: growth, not a stall
    // (issue 32), so the loop hands back the best input, u₀.
    assert!(
        matches!(o.status, Status::Diverging | Status::MaxIterations),
        "{:?}",
        o.status
    );
    if o.status == Status::Diverging {
        assert!(o
            .message
            .as_deref()
            .is_some_and(|m| m.contains("the error grew")));
        assert_eq!(o.best.as_ref().map(|b| b.iteration), Some(0));
        assert_eq!(o.next_input.as_deref(), Some(&s.u0[..]));
    }
    let u = &o.last().unwrap().u;
    assert!(max_abs(u) > 700.0, "max |u| = {}", max_abs(u));
}

/// With the limits inactive, one update of the constrained law (α = 2) is the unconstrained
/// minimizer of q‖e + G(u − v)‖² + r‖v‖², v = (qGᵀG + rI)⁻¹ qGᵀ(e + Gu), by a Cholesky
/// factorization here.
#[test]
fn inactive_bounds_give_the_unconstrained_step() {
    use faer::prelude::*;
    let s = seed();
    let mut law = ConstrainedParams {
        u_max: vec![1e4],
        ..constrained()
    }
    .design_constrained(&s.nominal)
    .unwrap();
    let mut plant = actual(0.8);
    let mut y = vec![0.0; 2 * N];
    plant.run(&s.u0, &mut y).unwrap();
    let e: Vec<f64> = s.reference.iter().zip(&y).map(|(r, y)| r - y).collect();
    let view = TrialView {
        iteration: 0,
        u: &s.u0,
        y: &y,
        e: &e,
        error_norm: 1.0,
    };
    let mut next = vec![0.0; 2 * N];
    law.update(&view, &mut plant, &mut next).unwrap();
    let g = s.nominal.dense().unwrap().matrix().to_owned();
    let mut h = g.transpose() * &g;
    for i in 0..2 * N {
        h[(i, i)] += 1e-6;
    }
    let u = faer::Mat::from_fn(2 * N, 1, |i, _| s.u0[i]);
    let ev = faer::Mat::from_fn(2 * N, 1, |i, _| e[i]);
    let rhs = g.transpose() * (&ev + &g * &u);
    let v = h.llt(faer::Side::Lower).unwrap().solve(&rhs);
    // Compare the predicted outputs G v (the input differs in G's weak directions, where
    // both solutions are determined only to ~cond(W)·eps).
    let gv = &g * &v;
    let gn = &g * faer::Mat::from_fn(2 * N, 1, |i, _| next[i]);
    let rel = (&gv - &gn).norm_l2() / gv.norm_l2();
    assert!(rel < 1e-5, "G v differs by {rel:.2e}");
}

#[test]
fn a_start_outside_the_limit_is_named() {
    let s = seed();
    let law = ConstrainedParams {
        u_max: vec![0.5],
        ..constrained()
    }
    .design_constrained(&s.nominal)
    .unwrap();
    let err = law.check_start(&s.u0).unwrap_err();
    let text = err.to_string();
    assert!(matches!(
        err,
        LawError::OutsideBounds { bound: "u_max", .. }
    ));
    assert!(text.contains("t = ") && text.contains("channel"), "{text}");
}

#[test]
fn an_infeasible_output_bound_is_a_status_naming_the_culprit() {
    let s = seed();
    // |y| ≤ 1e-3 with |u| ≤ 2 cannot follow... any input: the bound itself is feasible at
    // v = 0 (d = 0), so make it infeasible with a rate limit that forbids v = 0 reaching
    // from a previous input of 2 within the first sample.
    let mut law = ConstrainedParams {
        y_max: Some(vec![1e-6]),
        du_max: Some(vec![1e-3]),
        previous_input: PreviousInput::Value(vec![2.0]),
        ..constrained()
    }
    .design_constrained(&s.nominal)
    .unwrap();
    let o = TrialLoop::new(StopRules::default())
        .run(&mut law, &mut actual(0.8), &s.reference, &s.u0)
        .unwrap();
    assert!(
        matches!(o.status, Status::QpFailed { status } if status.is_infeasible()),
        "{:?}",
        o.status
    );
    assert_eq!(
        o.history.error_2.len(),
        1,
        "the history so far: u_0's trial"
    );
    let msg = o.message.unwrap_or_default();
    assert!(msg.contains("culprit"), "{msg}");
}

#[test]
fn bad_parameters_are_named() {
    let s = seed();
    let bad = |p: ConstrainedParams| p.design_constrained(&s.nominal).unwrap_err().to_string();
    let p = constrained();
    assert!(bad(ConstrainedParams {
        u_max: vec![0.0],
        ..p.clone()
    })
    .contains("u_max"));
    assert!(bad(ConstrainedParams {
        y_max: Some(vec![1.0, 1.0, 1.0]),
        ..p.clone()
    })
    .contains("y_max"));
    assert!(bad(ConstrainedParams {
        alpha: 3.0,
        ..p.clone()
    })
    .contains("alpha"));
}
