//! The seed's claims for the learning laws, against the spec's independent figures.
mod common;
use common::*;
use ilc_laws::*;

fn run(params: &dyn Design, rules: StopRules, m: f64) -> Outcome {
    let s = seed();
    let mut law = params.design(&s.nominal).unwrap();
    let mut plant = actual(m);
    TrialLoop::new(rules)
        .run(law.as_mut(), &mut plant, &s.reference, &s.u0)
        .unwrap()
}

fn rules(max_iterations: usize) -> StopRules {
    StopRules {
        max_iterations,
        ..StopRules::default()
    }
}

#[test]
fn initial_input_errors_match_the_spec() {
    let qp = run(&InverseParams::default(), rules(0), 0.8);
    assert_rel(
        qp.history.error_2[0],
        4.6250,
        1e-4,
        "‖e(u0)‖ on the actual plant",
    );
    let nominal = run(&InverseParams::default(), rules(0), 1.0);
    assert_rel(
        nominal.history.error_2[0],
        1.9969,
        1e-4,
        "‖e(u0)‖ on the nominal model",
    );
}

#[test]
fn ilc_qp_converges_in_four_iterations_like_the_spec() {
    let o = run(&InverseParams::default(), rules(100), 0.8);
    assert_eq!(o.status, Status::Converged);
    assert_eq!(o.iterations, 4);
    assert_history(
        &o.history.error_2,
        &[4.6250, 0.92499, 0.18500, 0.037000, 0.0074],
        1e-3,
    );
    assert_eq!(o.trials, 5, "one trial per iteration plus the initial one");
}

#[test]
fn ilc_qp_recursion_path_equals_lu_path() {
    let lu = run(&InverseParams::default(), rules(100), 0.8);
    let rec = run(
        &InverseParams {
            solver: InverseSolver::Recursion,
            gain: 1.0,
        },
        rules(100),
        0.8,
    );
    for (a, b) in lu.history.error_2.iter().zip(&rec.history.error_2) {
        assert_rel(*b, *a, 1e-6, "recursion vs LU");
    }
    let (ua, ub) = (&lu.last().unwrap().u, &rec.last().unwrap().u);
    let diff: f64 = ua
        .iter()
        .zip(ub)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = ua.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert!(
        diff / norm < 1e-6,
        "final inputs differ by {:.2e}",
        diff / norm
    );
}

#[test]
fn norm_optimal_with_small_r_recovers_ilc_qp() {
    let qp = run(&InverseParams::default(), rules(100), 0.8);
    let no = run(
        &NormOptimalParams {
            q: 1.0,
            r: 1e-12,
            effort: 0.0,
        },
        rules(100),
        0.8,
    );
    assert_eq!(no.iterations, qp.iterations);
    for (a, b) in qp.history.error_2.iter().zip(&no.history.error_2) {
        assert_rel(*b, *a, 1e-3, "norm-optimal r→0 vs ILC-QP");
    }
}

#[test]
fn norm_optimal_is_monotone_for_any_positive_weights() {
    for (q, r) in [(1.0, 1e-3), (10.0, 0.1), (1.0, 1.0)] {
        let o = run(&NormOptimalParams { q, r, effort: 0.0 }, rules(30), 0.8);
        let h = &o.history.error_2;
        assert!(
            h.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-12)),
            "q = {q}, r = {r}: {h:?}"
        );
    }
}

#[test]
fn pd_d2_law_converges_in_four_monotone_iterations() {
    let o = run(&FilterParams::default(), rules(100), 0.8);
    assert_eq!(o.status, Status::Converged);
    assert_eq!(o.iterations, 4);
    assert_history(
        &o.history.error_2,
        &[4.6250, 0.92787, 0.18639, 0.037870, 0.00901],
        1e-3,
    );
    let long = run(
        &FilterParams::default(),
        StopRules {
            tolerance: 0.0,
            max_iterations: 30,
            ..StopRules::default()
        },
        0.8,
    );
    let h = &long.history.error_2;
    assert!(h.windows(2).all(|w| w[1] <= w[0]), "monotone: {h:?}");
    assert_rel(h[30], 0.0026, 0.05, "‖e‖ after 30 iterations");
}

#[test]
fn pd_d2_centred_one_sample_late_blows_up() {
    let gamma = 1.0 / (DT * DT);
    let late = FilterParams {
        learning: LearningFunction::Taps {
            taps: vec![gamma, -2.0 * gamma, gamma],
            start: -1,
        },
        q_filter: QFilter::Identity,
    };
    let o = run(&late, rules(100), 0.8);
    assert_ne!(o.status, Status::Converged);
    assert!(
        o.final_error() > o.history.error_2[0],
        "{:?}",
        o.history.error_2
    );
}

#[test]
fn pd_certificates_are_reported() {
    let p = FilterParams::default();
    let f = p.frequency_criterion(&zoh(0.8), 2001).unwrap();
    assert_rel(f.at_zero, 0.2, 1e-5, "low-frequency factor");
    assert_rel(f.sup, 1.0, 1e-6, "sup (reached at Nyquist)");
    assert_rel(f.theta_at_sup, std::f64::consts::PI, 1e-9, "θ at sup");
    let g = ilc_model::DenseLifted::new(&zoh(0.8), 50, &[0.0; 4]).unwrap();
    let nominal = ilc_laws::Nominal::new(zoh(1.0), 50, vec![0.0; 4]).unwrap();
    let (q_i_lg, i_gl) = p.lifted_criterion(&nominal, &g).unwrap();
    assert!(i_gl < 1.0 && i_gl > 0.9, "‖I − GL‖ = {i_gl}");
    assert!(q_i_lg < 1.0 + 1e-9, "‖Q(I − LG)‖ = {q_i_lg}");
}

#[test]
fn model_free_bb_is_slow_and_not_monotone_like_the_spec() {
    let params = GradientParams::default();
    let o = run(
        &params,
        StopRules {
            max_iterations: 2000,
            ..StopRules::default()
        },
        0.8,
    );
    assert_eq!(o.status, Status::MaxIterations, "{:?}", o.message);
    assert_eq!(o.iterations, 2000);
    assert_eq!(o.trials, 1 + 2 * 2000, "two trials per iteration, counted");
    let h = &o.history.error_2;
    assert!(h.iter().all(|e| *e > 0.01));
    assert!((0.10..=0.25).contains(&h[200]), "‖e_200‖ = {}", h[200]);
    assert!(h.windows(2).any(|w| w[1] > w[0]), "BB is not monotone");
    assert!(h[2000] < h[200]);
}

#[test]
fn model_free_safeguarded_is_monotone() {
    let params = GradientParams {
        step: StepRule::Safeguarded { fallback: 0.01 },
    };
    let o = run(&params, rules(300), 0.8);
    let h = &o.history.error_2;
    assert!(h.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-12)), "{h:?}");
    assert_eq!(o.trials, 1 + 3 * o.iterations);
}

#[test]
fn model_free_fixed_step_above_the_bound_diverges() {
    let s = seed();
    let g = s.nominal.dense().unwrap().matrix();
    let smax = g.singular_values().unwrap()[0] * 0.8;
    let params = GradientParams {
        step: StepRule::Fixed {
            alpha: 2.5 / (smax * smax),
        },
    };
    let o = run(
        &params,
        StopRules {
            max_iterations: 2000,
            ..StopRules::default()
        },
        0.8,
    );
    assert_eq!(o.status, Status::Diverged, "{:?}", o.history.error_2.last());
}

#[test]
fn ilc_lqr_takes_a_hundred_iterations_with_the_seed_weights() {
    let o = run(
        &LqrParams::default(),
        StopRules {
            max_iterations: 1000,
            ..StopRules::default()
        },
        0.8,
    );
    assert_eq!(o.status, Status::Converged);
    assert!(
        (99..=101).contains(&o.iterations),
        "{} iterations",
        o.iterations
    );
    assert_history(
        &o.history.error_2[..4],
        &[4.6250, 0.99176, 0.26768, 0.13404],
        1e-3,
    );
    assert_rel(o.history.error_2[100], 0.009993, 2e-3, "‖e_100‖");
}

#[test]
fn ilc_lqr_dare_and_structured_gains_agree() {
    let s = seed();
    let a = LqrParams::default().design_lqr(&s.nominal).unwrap();
    let b = LqrParams {
        method: LqrMethod::Dare,
        ..LqrParams::default()
    }
    .design_lqr(&s.nominal)
    .unwrap();
    let diff = (a.gain() - b.gain()).norm_l2() / a.gain().norm_l2();
    assert!(diff < 1e-7, "relative difference {diff:.2e}");
}

/// The law finds G = G_s ⊗ I₂ from the Markov parameters without forming G; its K equals the
/// closed form on the dense G (which detects the same structure on the matrix).
#[test]
fn ilc_lqr_gain_from_the_markov_parameters_equals_the_dense_closed_form() {
    let s = seed();
    let law = LqrParams::default().design_lqr(&s.nominal).unwrap();
    let dense =
        ilc_laws::riccati::ilc_lqr_gain(s.nominal.dense().unwrap().matrix(), 10.0, 0.1).unwrap();
    let k = law.gain();
    let diff = (&k - dense.k()).norm_l2() / k.norm_l2();
    assert!(diff < 1e-12, "relative difference {diff:.2e}");
    assert_eq!(law.modes().map(|(_, p)| p), Some(2));
}

#[cfg(feature = "qp")]
#[test]
fn ilc_qp_through_clarabel_matches_the_exact_path() {
    let exact = run(&InverseParams::default(), rules(100), 0.8);
    let qp = run(
        &InverseParams {
            solver: InverseSolver::Qp,
            gain: 1.0,
        },
        rules(100),
        0.8,
    );
    assert_eq!(qp.status, Status::Converged, "{:?}", qp.message);
    assert_eq!(qp.iterations, exact.iterations);
    for (a, b) in exact.history.error_2.iter().zip(&qp.history.error_2) {
        assert!((a - b).abs() <= 1e-3 * a, "QP {b} vs exact {a}");
    }
    // The first step Δu = u_1 − u_0 against the exact G⁻¹e: clarabel's default tolerances
    // on a G with condition number ≈ 1e7 land a few 1e-4 away.
    let du = |o: &Outcome| -> Vec<f64> {
        o.snapshots[1]
            .u
            .iter()
            .zip(&o.snapshots[0].u)
            .map(|(a, b)| a - b)
            .collect()
    };
    let (de, dq) = (du(&exact), du(&qp));
    let diff: f64 = de
        .iter()
        .zip(&dq)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = de.iter().map(|a| a * a).sum::<f64>().sqrt();
    eprintln!("relative difference of the QP step: {:.2e}", diff / norm);
    assert!(
        diff / norm < 2e-3,
        "relative difference {:.2e}",
        diff / norm
    );
}

fn lagged_actual(m: f64, tau: f64) -> ilc_model::StateSpace {
    let mut a = faer::Mat::zeros(6, 6);
    let mut b = faer::Mat::zeros(6, 2);
    let mut c = faer::Mat::zeros(2, 6);
    for axis in 0..2 {
        let o = 3 * axis;
        a[(o, o + 1)] = m;
        a[(o + 1, o + 2)] = 1.0;
        a[(o + 2, o + 2)] = -1.0 / tau;
        b[(o + 2, axis)] = 1.0 / tau;
        c[(axis, o)] = 1.0;
    }
    ilc_model::StateSpace::new(a, b, c, None, ilc_model::TimeDomain::Continuous)
        .unwrap()
        .discretize(DT, ilc_model::Discretization::ZeroOrderHold)
        .unwrap()
}

fn pd_outcome(
    q_filter: QFilter,
    actual: &ilc_model::StateSpace,
    profile: ilc_model::AngleProfile,
) -> Outcome {
    let s = seed();
    let reference = ilc_model::Reference::circle(
        &ilc_model::Circle {
            profile,
            ..ilc_model::Circle::seed()
        },
        DT,
        s.nominal.window(),
    )
    .unwrap();
    let params = FilterParams {
        learning: LearningFunction::D2 { gamma: 1.0 },
        q_filter,
    };
    let mut law = params.design(&s.nominal).unwrap();
    let mut plant = SimulatedPlant::new(actual, N, &vec![0.0; actual.n_states()]).unwrap();
    let rules = StopRules {
        tolerance: 0.0,
        max_iterations: 600,
        stall_window: 0,
        ..StopRules::default()
    };
    TrialLoop::new(rules)
        .run(
            law.as_mut(),
            &mut plant,
            reference.lifted(),
            &vec![0.0; 2 * N],
        )
        .unwrap()
}

#[test]
fn q_filter_leaves_a_floor_on_the_uniform_circle() {
    // The uniform-ω reference demands v_y(0) = ω: its exact input has an impulse at t = 0,
    // which a low-pass Q removes.
    let o = pd_outcome(
        QFilter::Butterworth {
            order: 2,
            cutoff_hz: 4.0,
        },
        &zoh(0.8),
        ilc_model::AngleProfile::Uniform,
    );
    assert!(o.final_error() > 10.0, "floor {}", o.final_error());
    let free = pd_outcome(
        QFilter::Identity,
        &zoh(0.8),
        ilc_model::AngleProfile::Uniform,
    );
    assert!(free.final_error() < 1e-3);
}

#[test]
fn q_filter_makes_the_d2_law_robust_to_an_unmodeled_actuator_lag() {
    let actual = lagged_actual(0.8, 0.05);
    let q = QFilter::Butterworth {
        order: 2,
        cutoff_hz: 4.0,
    };
    let bare = FilterParams::default();
    let filtered = FilterParams {
        q_filter: q,
        ..FilterParams::default()
    };
    // The frequency criterion predicts both outcomes.
    assert!(bare.frequency_criterion(&actual, 2001).unwrap().sup > 1.05);
    assert!(filtered.frequency_criterion(&actual, 2001).unwrap().sup < 0.85);
    let o_bare = pd_outcome(QFilter::Identity, &actual, ilc_model::AngleProfile::Smooth);
    assert_eq!(o_bare.status, Status::Diverged);
    // … after a deceptively good start.
    assert!(o_bare.history.error_2[50] < 1e-2);
    let o_q = pd_outcome(q, &actual, ilc_model::AngleProfile::Smooth);
    assert_eq!(o_q.status, Status::MaxIterations);
    assert!(o_q.final_error() < 0.02, "floor {}", o_q.final_error());
}

/// ILC-QP with a learning gain γ: G_actual = m·G_nominal on the seed, so the error obeys
/// e_{k+1} = (1 − γ m) e_k exactly. It converges iff 0 < γ < 2/m = 2.5, at rate |1 − γ m|,
/// and the iterations to the tolerance follow in closed form from ‖e_0‖.
#[test]
fn ilc_qp_with_gain_contracts_by_one_minus_gamma_m() {
    let m: f64 = 0.8;
    for (gamma, converges) in [
        (0.25, true),
        (0.5, true),
        (1.0, true),
        (2.4, true),
        (2.6, false),
    ] {
        let rate: f64 = (1.0 - gamma * m).abs();
        let o = run(
            &InverseParams {
                solver: InverseSolver::Recursion,
                gain: gamma,
            },
            StopRules {
                max_iterations: 400,
                divergence_factor: 1e3,
                ..StopRules::default()
            },
            m,
        );
        let e = &o.history.error_2;
        for w in e.windows(2).take(20) {
            assert_rel(w[1] / w[0], rate, 1e-6, &format!("γ = {gamma}: ratio"));
        }
        if converges {
            // ‖e_k‖ = ρ^k ‖e_0‖ ≤ 0.01 first at k = ⌈ln(0.01/‖e_0‖) / ln ρ⌉ (none of these
            // γ puts ρ^k ‖e_0‖ within round-off of the tolerance).
            let k = ((0.01 / e[0]).ln() / rate.ln()).ceil() as usize;
            assert_eq!(o.status, Status::Converged, "γ = {gamma}");
            assert_eq!(o.iterations, k, "γ = {gamma}: iterations");
        } else {
            assert_eq!(o.status, Status::Diverged, "γ = {gamma}");
        }
    }
}

#[test]
fn ilc_qp_rejects_a_gain_that_is_not_positive() {
    let s = seed();
    for gain in [0.0, -1.0, f64::NAN] {
        let p = InverseParams {
            solver: InverseSolver::Lu,
            gain,
        };
        assert!(matches!(
            p.design(&s.nominal),
            Err(LawError::InvalidParameter { what: "gain", .. })
        ));
    }
}
