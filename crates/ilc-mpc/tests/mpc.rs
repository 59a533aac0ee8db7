//! Claims of the MPC baseline, each checked against the spec's independent figures
//! (`shared/spec/seed-scenario.md`, computed with numpy/osqp/clarabel) or against an
//! independent computation in this file (a sparse, non-condensed KKT solve; cost gradients by
//! simulation and finite differences).
#![allow(non_snake_case)]

use faer::linalg::solvers::Solve;
use faer::Mat;
use ilc_model::plant::InputLimit;
use ilc_model::DimensionError;
use ilc_model::{Circle, Discretization, OutputWindow, Reference, StateSpace, TimeDomain};
use ilc_mpc::{
    Mpc, MpcError, MpcSettings, MpcStatus, MpcTrial, QpSolverChoice, QpStatus, StepPath, Weight,
};
use proptest::prelude::*;

const DT: f64 = 0.05;
const N: usize = 200;

fn plant(m: f64) -> StateSpace {
    StateSpace::double_integrator_2d(m)
        .and_then(|s| s.discretize(DT, Discretization::ZeroOrderHold))
        .expect("seed plant")
}

fn seed_reference(n_steps: usize) -> Reference {
    Reference::circle(
        &Circle::seed(),
        DT,
        OutputWindow {
            n_steps,
            relative_degree: 1,
        },
    )
    .expect("seed reference")
}

fn seed_trial(settings: MpcSettings, actual_m: f64) -> (Mpc, MpcTrial) {
    let mut mpc = Mpc::new(&plant(1.0), settings).expect("design");
    let trial = mpc
        .run_trial(&plant(actual_m), &[0.0; 4], &seed_reference(N))
        .expect("trial");
    (mpc, trial)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

// ---------------------------------------------------------------------------------------------
// Independent computations
// ---------------------------------------------------------------------------------------------

/// The unconstrained MPC sequence from the *sparse* formulation: variables
/// [u_0..u_{Np−1}, x_1..x_Np], dynamics as equality constraints, KKT system solved by LU.
/// Shares nothing with the condensed Φ/Γ construction.
fn sparse_kkt_sequence(
    sys: &StateSpace,
    q: &[f64],
    r: &[f64],
    np: usize,
    x0: &[f64],
    preview: &[f64],
) -> Vec<f64> {
    let (n, m, p) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let (A, B, C) = (sys.a(), sys.b(), sys.c());
    let nw = np * (m + n);
    let ne = np * n;
    let ui = |j: usize| j * m; // offset of u_j
    let xi = |j: usize| np * m + (j - 1) * n; // offset of x_j, j = 1..np
    let mut K = Mat::<f64>::zeros(nw + ne, nw + ne);
    let mut rhs = vec![0.0; nw + ne];
    // Cost ½wᵀ(2W)w + cᵀw: 2R on u blocks, 2CᵀQC on x blocks, c = −2CᵀQ r_j.
    for j in 0..np {
        for a in 0..m {
            K[(ui(j) + a, ui(j) + a)] = 2.0 * r[a];
        }
    }
    for j in 1..=np {
        for a in 0..n {
            for b in 0..n {
                K[(xi(j) + a, xi(j) + b)] =
                    2.0 * (0..p).map(|o| C[(o, a)] * q[o] * C[(o, b)]).sum::<f64>();
            }
            rhs[xi(j) + a] = 2.0
                * (0..p)
                    .map(|o| C[(o, a)] * q[o] * preview[(j - 1) * p + o])
                    .sum::<f64>();
        }
    }
    // Constraints x_{j+1} − A x_j − B u_j = 0 (x_0 given), rows nw + j·n.
    for j in 0..np {
        let row = nw + j * n;
        for a in 0..n {
            let mut put = |col: usize, v: f64| {
                K[(row + a, col)] += v;
                K[(col, row + a)] += v;
            };
            put(xi(j + 1) + a, 1.0);
            for b in 0..m {
                put(ui(j) + b, -B[(a, b)]);
            }
            if j > 0 {
                for b in 0..n {
                    put(xi(j) + b, -A[(a, b)]);
                }
            } else {
                rhs[row + a] = (0..n).map(|b| A[(a, b)] * x0[b]).sum();
            }
        }
    }
    let rhs = Mat::from_fn(nw + ne, 1, |i, _| rhs[i]);
    let sol = K.partial_piv_lu().solve(rhs.as_ref());
    (0..np * m).map(|i| sol[(i, 0)]).collect()
}

/// The MPC cost of an input sequence, by simulating the nominal model.
fn cost_by_simulation(
    sys: &StateSpace,
    q: &[f64],
    r: &[f64],
    x0: &[f64],
    u_seq: &[f64],
    preview: &[f64],
) -> f64 {
    let (m, p) = (sys.n_inputs(), sys.n_outputs());
    let sim = sys.simulate(x0, u_seq).expect("simulate");
    let mut j = 0.0;
    for s in 1..=u_seq.len() / m {
        let y = sim.output(s);
        for o in 0..p {
            let e = preview[(s - 1) * p + o] - y[o];
            j += q[o] * e * e;
        }
    }
    for (k, u) in u_seq.iter().enumerate() {
        j += r[k % m] * u * u;
    }
    j
}

/// ∇J by central differences (exact for a quadratic up to rounding).
fn gradient_by_simulation(
    sys: &StateSpace,
    q: &[f64],
    r: &[f64],
    x0: &[f64],
    u_seq: &[f64],
    preview: &[f64],
) -> Vec<f64> {
    let h = 1e-3;
    (0..u_seq.len())
        .map(|i| {
            let mut up = u_seq.to_vec();
            let mut dn = u_seq.to_vec();
            up[i] += h;
            dn[i] -= h;
            (cost_by_simulation(sys, q, r, x0, &up, preview)
                - cost_by_simulation(sys, q, r, x0, &dn, preview))
                / (2.0 * h)
        })
        .collect()
}

/// A 3-state, 2-input, 2-output stable discrete system with coupled channels.
fn coupled_system() -> StateSpace {
    StateSpace::from_rows(
        &[
            vec![0.9, 0.2, 0.0],
            vec![-0.1, 0.8, 0.3],
            vec![0.05, 0.0, 0.95],
        ],
        &[vec![1.0, 0.0], vec![0.5, 1.0], vec![0.0, 0.3]],
        &[vec![1.0, 0.0, 0.5], vec![0.0, 1.0, -0.2]],
        None,
        TimeDomain::Discrete { dt: 0.1 },
    )
    .expect("coupled system")
}

// ---------------------------------------------------------------------------------------------
// The spec's figures
// ---------------------------------------------------------------------------------------------

#[test]
fn seed_trial_matches_spec_figures() {
    let (_, trial) = seed_trial(MpcSettings::default(), 0.8);
    assert_eq!(trial.status, MpcStatus::Completed);
    // seed-scenario.md: "MPC: ‖e‖₂ of a trial / max abs error | 1.2426 / 0.1394".
    assert!(
        (trial.error_norm_2 - 1.2426).abs() < 1e-3,
        "{}",
        trial.error_norm_2
    );
    assert!(
        (trial.error_norm_inf - 0.1394).abs() < 1e-3,
        "{}",
        trial.error_norm_inf
    );
    // The Python peer (osqp) saturates the first input on 3 steps (target/peer-canonical.json,
    // "steps_with_saturated_first_input": 3).
    assert_eq!(trial.saturated_steps, 3);
    assert_eq!(trial.counts.failed, 0);
    // Every constrained step by the active-set method, none handed to clarabel.
    assert_eq!(trial.counts.fallbacks, 0);
    assert_eq!(trial.counts.solved + trial.counts.almost_solved, 0);
    assert_eq!(trial.counts.unconstrained + trial.counts.active_set, N);
    assert_eq!(trial.counts.active_set, trial.bound_active_steps);
    assert!(trial.inputs.iter().all(|u| u.abs() <= 2.0));
    assert_eq!(trial.inputs.len(), 2 * N);
    assert_eq!(trial.outputs.len(), 2 * N);
    assert_eq!(trial.states.len(), 4 * (N + 1));
    assert_eq!(trial.step_seconds.len(), N);
}

#[test]
fn second_trial_gives_the_same_error() {
    let (mut mpc, first) = seed_trial(MpcSettings::default(), 0.8);
    let second = mpc
        .run_trial(&plant(0.8), &[0.0; 4], &seed_reference(N))
        .expect("second trial");
    assert_eq!(first.errors, second.errors);
    assert_eq!(first.inputs, second.inputs);
}

#[test]
fn perfect_model_error_is_much_smaller_and_grows_with_mismatch() {
    let errors: Vec<f64> = [1.0, 0.9, 0.8, 0.6]
        .iter()
        .map(|&m| seed_trial(MpcSettings::default(), m).1.error_norm_2)
        .collect();
    for pair in errors.windows(2) {
        assert!(pair[0] < pair[1], "{errors:?}");
    }
    assert!(errors[0] < 0.5 * errors[2], "{errors:?}");
}

// ---------------------------------------------------------------------------------------------
// Fast path = QP; condensed = sparse; QP optimality
// ---------------------------------------------------------------------------------------------

#[test]
fn fast_path_equals_clarabel_qp_where_bounds_are_inactive() {
    // Raw clarabel (no polish), so the comparison is fast path vs interior point.
    let (mut mpc, trial) = seed_trial(
        MpcSettings::default()
            .with_polish(false)
            .with_qp_solver(QpSolverChoice::Clarabel),
        0.8,
    );
    let reference = seed_reference(N);
    let mut preview = vec![0.0; 2 * mpc.horizon()];
    let (mut u_fast, mut u_qp) = ([0.0; 2], [0.0; 2]);
    let mut compared = 0;
    for k in 0..N {
        let x = &trial.states[4 * k..4 * k + 4];
        mpc.fill_preview(&reference, k, &mut preview)
            .expect("preview");
        let fast = mpc.step(x, &preview, &mut u_fast).expect("step");
        if fast.path != StepPath::Unconstrained {
            assert!(fast.bound_active);
            continue;
        }
        let fast_seq = mpc.planned_sequence().to_vec();
        let qp = mpc.step_qp(x, &preview, &mut u_qp).expect("qp step");
        assert!(matches!(
            qp.path,
            StepPath::Qp {
                status: QpStatus::Solved,
                ..
            }
        ));
        assert!(!qp.bound_active);
        assert!(max_abs_diff(&u_fast, &u_qp) < 1e-6, "step {k}");
        assert!(max_abs_diff(&fast_seq, mpc.planned_sequence()) < 1e-6);
        compared += 1;
    }
    assert_eq!(compared, trial.counts.unconstrained);
    assert!(compared > N / 2);
}

#[test]
fn active_set_equals_clarabel_on_every_step_of_the_seed_trial() {
    // The same state and preview through both solvers, at every step of the seed's trial.
    let (mut fast, trial) = seed_trial(MpcSettings::default(), 0.8);
    let (mut ipm, ipm_trial) = seed_trial(
        MpcSettings::default().with_qp_solver(QpSolverChoice::Clarabel),
        0.8,
    );
    let reference = seed_reference(N);
    let mut preview = vec![0.0; 2 * fast.horizon()];
    let (mut u_a, mut u_c) = ([0.0; 2], [0.0; 2]);
    let (mut worst_u, mut worst_seq, mut constrained, mut guesses) = (0.0_f64, 0.0_f64, 0, 0);
    for k in 0..N {
        let x = &trial.states[4 * k..4 * k + 4];
        fast.fill_preview(&reference, k, &mut preview)
            .expect("preview");
        let a = fast.step(x, &preview, &mut u_a).expect("step");
        let c = ipm.step(x, &preview, &mut u_c).expect("step");
        assert_eq!(a.bound_active, c.bound_active, "step {k}");
        if let StepPath::ActiveSet { iterations, .. } = a.path {
            constrained += 1;
            guesses += iterations;
            assert!(matches!(
                c.path,
                StepPath::Qp {
                    status: QpStatus::Solved,
                    polished: true,
                    ..
                }
            ));
        } else {
            assert_eq!(a.path, StepPath::Unconstrained, "step {k}: {a:?}");
        }
        worst_u = worst_u.max(max_abs_diff(&u_a, &u_c));
        worst_seq = worst_seq.max(max_abs_diff(
            fast.planned_sequence(),
            ipm.planned_sequence(),
        ));
    }
    println!("{constrained} constrained steps, {guesses} active-set solves; max |Δu_k| = {worst_u:e}, over the horizon {worst_seq:e}");
    assert_eq!(constrained, trial.bound_active_steps);
    assert!(constrained > 0);
    assert!(worst_u < 1e-6 && worst_seq < 1e-6);
    // The closed loop: the same inputs and the seed's error either way.
    assert!(max_abs_diff(&trial.inputs, &ipm_trial.inputs) < 1e-6);
    assert!((trial.error_norm_2 - ipm_trial.error_norm_2).abs() < 1e-9);
    assert!((trial.error_norm_2 - 1.2426).abs() < 1e-3);
}

#[test]
fn forced_qp_trial_equals_fast_path_trial() {
    let (_, fast) = seed_trial(MpcSettings::default(), 0.8);
    let (_, forced) = seed_trial(MpcSettings::default().with_fast_path(false), 0.8);
    assert_eq!(forced.counts.unconstrained, 0);
    assert_eq!(forced.counts.active_set, N);
    assert_eq!(forced.bound_active_steps, fast.bound_active_steps);
    assert!(max_abs_diff(&fast.inputs, &forced.inputs) < 1e-6);
    assert!((fast.error_norm_2 - forced.error_norm_2).abs() < 1e-6);
}

#[test]
fn refreshed_qp_equals_freshly_built_qp() {
    // After a whole trial of update_q calls, the solver answers as a new one would.
    let (mut used, trial) = seed_trial(MpcSettings::default(), 0.8);
    let reference = seed_reference(N);
    let mut preview = vec![0.0; 40];
    let (mut u_used, mut u_fresh) = ([0.0; 2], [0.0; 2]);
    for k in [0, 1, 2, 100, 199] {
        let x = &trial.states[4 * k..4 * k + 4];
        used.fill_preview(&reference, k, &mut preview)
            .expect("preview");
        let mut fresh = Mpc::new(&plant(1.0), MpcSettings::default()).expect("design");
        used.step_qp(x, &preview, &mut u_used).expect("used");
        fresh.step_qp(x, &preview, &mut u_fresh).expect("fresh");
        assert!(max_abs_diff(used.planned_sequence(), fresh.planned_sequence()) < 1e-9);
    }
}

#[test]
fn unconstrained_sequence_equals_sparse_kkt_solution() {
    let cases: Vec<(StateSpace, Weight, Weight, usize)> = vec![
        (plant(1.0), Weight::Scalar(10.0), Weight::Scalar(0.1), 20),
        (
            plant(1.0),
            Weight::Diagonal(vec![3.0, 7.0]),
            Weight::Diagonal(vec![0.2, 0.05]),
            7,
        ),
        (
            coupled_system(),
            Weight::Diagonal(vec![1.0, 4.0]),
            Weight::Scalar(0.3),
            12,
        ),
        (
            coupled_system(),
            Weight::Scalar(2.0),
            Weight::Scalar(1.0),
            1,
        ),
    ];
    for (sys, q, r, np) in cases {
        let settings = MpcSettings::default()
            .with_horizon(np)
            .with_q(q.clone())
            .with_r(r.clone())
            .with_u_max(None);
        let mut mpc = Mpc::new(&sys, settings).expect("design");
        let (n, p) = (sys.n_states(), sys.n_outputs());
        let qd = q.diagonal("q", p).expect("q");
        let rd = r.diagonal("r", sys.n_inputs()).expect("r");
        let x: Vec<f64> = (0..n).map(|i| 0.3 * i as f64 - 0.4).collect();
        let preview: Vec<f64> = (0..np * p).map(|i| (0.37 * i as f64).sin()).collect();
        let mut u = vec![0.0; sys.n_inputs()];
        let info = mpc.step(&x, &preview, &mut u).expect("step");
        assert_eq!(info.path, StepPath::Unconstrained);
        let reference = sparse_kkt_sequence(&sys, &qd, &rd, np, &x, &preview);
        let scale = reference.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
        assert!(
            max_abs_diff(mpc.planned_sequence(), &reference) < 1e-9 * scale,
            "np = {np}"
        );
        // And the gradient of the simulated cost vanishes there.
        let g = gradient_by_simulation(&sys, &qd, &rd, &x, mpc.planned_sequence(), &preview);
        assert!(g.iter().all(|gi| gi.abs() < 1e-7), "{g:?}");
    }
}

#[test]
fn constrained_step_satisfies_kkt_conditions() {
    // Step 0 of the seed preview and a tight bound: some bounds active. KKT of
    // min J(U) s.t. |U_i| ≤ b: ∂J/∂U_i = 0 inside, ≤ 0 at +b, ≥ 0 at −b, with ∂J from
    // simulating the nominal model. Polished: bounds met exactly; raw clarabel: to its gap.
    let sys = plant(1.0);
    let reference = seed_reference(N);
    // (solver, polish): clarabel polished, clarabel raw, the active-set method (exact on its
    // active set, like the polish).
    for (solver, polish) in [
        (QpSolverChoice::Clarabel, true),
        (QpSolverChoice::Clarabel, false),
        (QpSolverChoice::ActiveSet, true),
    ] {
        for (u_max, k) in [(2.0, 0), (0.5, 0), (0.5, 60)] {
            let settings = MpcSettings::default()
                .with_u_max(Some(u_max))
                .with_polish(polish)
                .with_qp_solver(solver);
            let mut mpc = Mpc::new(&sys, settings).expect("design");
            let mut preview = vec![0.0; 40];
            mpc.fill_preview(&reference, k, &mut preview)
                .expect("preview");
            let x = [0.3, -0.5, 0.1, 0.9];
            let mut u = [0.0; 2];
            let info = mpc.step(&x, &preview, &mut u).expect("step");
            assert!(info.bound_active);
            assert!(info.is_ok());
            match solver {
                QpSolverChoice::Clarabel => assert!(
                    matches!(info.path, StepPath::Qp { polished, fallback: None, .. } if polished == polish)
                ),
                QpSolverChoice::ActiveSet => {
                    assert!(matches!(info.path, StepPath::ActiveSet { .. }), "{info:?}")
                }
            }
            let seq = mpc.planned_sequence().to_vec();
            let g = gradient_by_simulation(&sys, &[10.0; 2], &[0.1; 2], &x, &seq, &preview);
            let gscale = g.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
            let (at, gtol) = if polish { (1e-14, 1e-8) } else { (1e-5, 1e-4) };
            let mut at_bound = 0;
            for (ui, gi) in seq.iter().zip(&g) {
                assert!(ui.abs() <= u_max);
                if *ui >= u_max - at {
                    assert!(*gi <= gtol * gscale, "u = {ui}, g = {gi}");
                    at_bound += 1;
                } else if *ui <= -u_max + at {
                    assert!(*gi >= -gtol * gscale, "u = {ui}, g = {gi}");
                    at_bound += 1;
                } else {
                    assert!(gi.abs() < gtol * gscale, "interior u = {ui}, g = {gi}");
                }
            }
            assert!(at_bound > 0);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    #[test]
    fn fast_path_and_qp_agree_on_random_data(
        x in prop::collection::vec(-1.0..1.0_f64, 4),
        preview in prop::collection::vec(-2.0..2.0_f64, 20),
        u_max in 0.2..5.0_f64,
    ) {
        let settings = MpcSettings::default().with_horizon(10).with_u_max(Some(u_max));
        let mut mpc = Mpc::new(&plant(1.0), settings).expect("design");
        let (mut u_auto, mut u_qp) = ([0.0; 2], [0.0; 2]);
        let auto = mpc.step(&x, &preview, &mut u_auto).expect("step");
        let auto_seq = mpc.planned_sequence().to_vec();
        let qp = mpc.step_qp(&x, &preview, &mut u_qp).expect("qp");
        prop_assert!(auto.is_ok() && qp.is_ok());
        prop_assert_eq!(auto.bound_active, qp.bound_active);
        prop_assert!(max_abs_diff(&auto_seq, mpc.planned_sequence()) < 1e-6 * u_max.max(1.0));
        prop_assert!(u_auto.iter().chain(&u_qp).all(|u| u.abs() <= u_max));
    }
}

// ---------------------------------------------------------------------------------------------
// Bounds, preview, statuses
// ---------------------------------------------------------------------------------------------

#[test]
fn tight_bound_is_respected_and_counted() {
    let (_, trial) = seed_trial(MpcSettings::default().with_u_max(Some(0.5)), 0.8);
    assert_eq!(trial.status, MpcStatus::Completed);
    assert!(trial.inputs.iter().all(|u| u.abs() <= 0.5));
    let (_, loose) = seed_trial(MpcSettings::default(), 0.8);
    assert!(trial.bound_active_steps > loose.bound_active_steps);
    assert!(trial.saturated_steps > loose.saturated_steps);
}

#[test]
fn unbounded_mpc_never_calls_the_qp() {
    let (_, trial) = seed_trial(MpcSettings::default().with_u_max(None), 0.8);
    assert_eq!(trial.counts.unconstrained, N);
    assert_eq!((trial.bound_active_steps, trial.saturated_steps), (0, 0));
    // Forced through clarabel without constraints, it is the same trial.
    let (_, forced) = seed_trial(
        MpcSettings::default()
            .with_u_max(None)
            .with_fast_path(false),
        0.8,
    );
    assert_eq!(forced.counts.solved, N);
    assert!(max_abs_diff(&trial.inputs, &forced.inputs) < 1e-6);
}

#[test]
fn preview_holds_the_last_sample_past_the_end() {
    let mpc = Mpc::new(&plant(1.0), MpcSettings::default()).expect("design");
    let reference = seed_reference(N);
    let mut preview = vec![0.0; 40];
    let k = N - 5;
    mpc.fill_preview(&reference, k, &mut preview)
        .expect("preview");
    for j in 1..=20 {
        let s = (k + j).min(N);
        let expected = reference.at_step(s).expect("in window");
        assert_eq!(&preview[2 * (j - 1)..2 * j], expected, "j = {j}");
    }
    // The seed's circle ends at (0, 0).
    assert!(preview[38].abs() < 1e-12 && preview[39].abs() < 1e-12);
}

#[test]
fn failed_qp_is_a_status_not_a_panic() {
    let (_, trial) = seed_trial(
        MpcSettings::default()
            .with_qp_max_iter(1)
            .with_qp_solver(QpSolverChoice::Clarabel),
        0.8,
    );
    match trial.status {
        MpcStatus::QpFailed {
            first_step,
            status,
            count,
        } => {
            assert_eq!(first_step, 0); // the seed's first step saturates
            assert_eq!(status, QpStatus::MaxIterations);
            assert_eq!(count, trial.counts.failed);
            assert_eq!(count, trial.bound_active_steps);
        }
        other => panic!("expected QpFailed, got {other:?}"),
    }
    assert_eq!(trial.errors.len(), 2 * N);
    assert!(trial.inputs.iter().all(|u| u.is_finite() && u.abs() <= 2.0));
}

#[test]
fn non_finite_state_is_a_status_not_a_panic() {
    let exploding = StateSpace::from_rows(
        &[
            vec![1e200, 0.0, 0.0, 0.0],
            vec![0.0, 1e200, 0.0, 0.0],
            vec![0.0, 0.0, 1e200, 0.0],
            vec![0.0, 0.0, 0.0, 1e200],
        ],
        &[
            vec![0.0, 0.0],
            vec![1.0, 0.0],
            vec![0.0, 0.0],
            vec![0.0, 1.0],
        ],
        &[vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.0, 1.0, 0.0]],
        None,
        TimeDomain::Discrete { dt: DT },
    )
    .expect("plant");
    let mut mpc = Mpc::new(&plant(1.0), MpcSettings::default()).expect("design");
    let trial = mpc
        .run_trial(&exploding, &[1.0, 0.0, 1.0, 0.0], &seed_reference(N))
        .expect("trial");
    assert_eq!(trial.status, MpcStatus::NonFiniteState { step: 2 });
    assert!(trial.error_norm_2.is_infinite());
    assert_eq!(trial.inputs.len(), 2 * 2);
}

// ---------------------------------------------------------------------------------------------
// Errors for meaningless input
// ---------------------------------------------------------------------------------------------

#[test]
fn bad_settings_are_errors() {
    let sys = plant(1.0);
    let bad = [
        MpcSettings::default().with_horizon(0),
        MpcSettings::default().with_q(0.0),
        MpcSettings::default().with_q(-1.0),
        MpcSettings::default().with_r(f64::NAN),
        MpcSettings::default().with_r(vec![0.1, 0.0]),
        MpcSettings::default().with_u_max(Some(0.0)),
        MpcSettings::default().with_u_max(Some(-2.0)),
        MpcSettings::default().with_u_max(Some(f64::INFINITY)),
        MpcSettings::default().with_qp_max_iter(0),
    ];
    for settings in bad {
        assert!(
            matches!(
                Mpc::new(&sys, settings.clone()),
                Err(MpcError::InvalidSetting { .. })
            ),
            "{settings:?}"
        );
    }
    assert!(matches!(
        Mpc::new(&sys, MpcSettings::default().with_q(vec![1.0, 2.0, 3.0])),
        Err(MpcError::Dimension(DimensionError { what: "q", .. }))
    ));
    let continuous = StateSpace::double_integrator_2d(1.0).expect("plant");
    assert!(matches!(
        Mpc::new(&continuous, MpcSettings::default()),
        Err(MpcError::ContinuousModel)
    ));
    let with_d = StateSpace::from_rows(
        &[vec![0.5]],
        &[vec![1.0]],
        &[vec![1.0]],
        Some(&[vec![0.1]]),
        TimeDomain::Discrete { dt: 0.1 },
    )
    .expect("plant");
    assert!(matches!(
        Mpc::new(&with_d, MpcSettings::default()),
        Err(MpcError::Feedthrough { which: "nominal" })
    ));
}

#[test]
fn mismatched_trial_inputs_are_errors() {
    let mut mpc = Mpc::new(&plant(1.0), MpcSettings::default()).expect("design");
    let reference = seed_reference(N);
    let actual = plant(0.8);
    assert!(matches!(
        mpc.run_trial(&actual, &[0.0; 3], &reference),
        Err(MpcError::Dimension(DimensionError { what: "x0", .. }))
    ));
    assert!(matches!(
        mpc.run_trial(&actual, &[0.0, f64::NAN, 0.0, 0.0], &reference),
        Err(MpcError::NonFinite { what: "x0", .. })
    ));
    assert!(matches!(
        mpc.run_trial(&coupled_system(), &[0.0; 3], &reference),
        Err(MpcError::SampleTime { .. })
    ));
    let coarse = StateSpace::double_integrator_2d(0.8)
        .and_then(|s| s.discretize(0.1, Discretization::ZeroOrderHold))
        .expect("plant");
    assert!(matches!(
        mpc.run_trial(&coarse, &[0.0; 4], &reference),
        Err(MpcError::SampleTime { .. })
    ));
    let continuous = StateSpace::double_integrator_2d(0.8).expect("plant");
    assert!(matches!(
        mpc.run_trial(&continuous, &[0.0; 4], &reference),
        Err(MpcError::SampleTime { .. })
    ));
    let three_states = StateSpace::from_rows(
        &[
            vec![1.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.0],
            vec![0.0, 0.0, 1.0],
        ],
        &[vec![1.0, 0.0], vec![0.0, 1.0], vec![0.0, 0.0]],
        &[vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0]],
        None,
        TimeDomain::Discrete { dt: DT },
    )
    .expect("plant");
    assert!(matches!(
        mpc.run_trial(&three_states, &[0.0; 4], &reference),
        Err(MpcError::Dimension(DimensionError {
            what: "actual plant states",
            ..
        }))
    ));
    let shifted = Reference::circle(
        &Circle::seed(),
        DT,
        OutputWindow {
            n_steps: N,
            relative_degree: 2,
        },
    )
    .expect("reference");
    assert!(matches!(
        mpc.run_trial(&actual, &[0.0; 4], &shifted),
        Err(MpcError::ReferenceWindow { first_step: 2 })
    ));
    let one_output = Reference::from_samples(
        1,
        OutputWindow {
            n_steps: 3,
            relative_degree: 1,
        },
        vec![0.0; 3],
    )
    .expect("reference");
    assert!(matches!(
        mpc.run_trial(&actual, &[0.0; 4], &one_output),
        Err(MpcError::Dimension { .. })
    ));
}

#[test]
fn mismatched_step_slices_are_errors() {
    let mut mpc = Mpc::new(&plant(1.0), MpcSettings::default()).expect("design");
    let preview = vec![0.0; 40];
    let mut u = [0.0; 2];
    assert!(matches!(
        mpc.step(&[0.0; 3], &preview, &mut u),
        Err(MpcError::Dimension(DimensionError { what: "state", .. }))
    ));
    assert!(matches!(
        mpc.step(&[0.0; 4], &preview[..38], &mut u),
        Err(MpcError::Dimension(DimensionError {
            what: "preview",
            ..
        }))
    ));
    assert!(matches!(
        mpc.step(&[0.0; 4], &preview, &mut [0.0; 3]),
        Err(MpcError::Dimension(DimensionError { what: "input", .. }))
    ));
    assert!(matches!(
        mpc.step_qp(&[0.0, 0.0, f64::INFINITY, 0.0], &preview, &mut u),
        Err(MpcError::NonFinite { what: "state", .. })
    ));
    assert!(matches!(
        mpc.fill_preview(&seed_reference(N), 0, &mut [0.0; 10]),
        Err(MpcError::Dimension(DimensionError {
            what: "preview",
            ..
        }))
    ));
}

#[test]
fn settings_deserialize_strictly() {
    let s: MpcSettings =
        serde_json::from_str(r#"{"horizon": 10, "q": [1.0, 2.0], "u_max": null}"#).expect("json");
    assert_eq!(s.horizon, 10);
    assert_eq!(s.q, Weight::Diagonal(vec![1.0, 2.0]));
    assert_eq!(s.r, Weight::Scalar(0.1));
    assert_eq!(s.u_max, None);
    assert!(serde_json::from_str::<MpcSettings>(r#"{"horizn": 10}"#).is_err());
}

#[test]
fn public_types_are_send_and_sync() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<Mpc>();
    send_sync::<MpcSettings>();
    send_sync::<MpcTrial>();
    send_sync::<MpcError>();
}

/// A machine that clamps at 0.5 under an MPC that plans with |u| ≤ 2: every applied input is
/// within 0.5, the recorded trial is the actual plant simulated independently with those
/// inputs, the tracking is worse than without the clamp, and a limit above every input
/// changes nothing.
#[test]
fn an_actuator_limit_clamps_the_applied_input() {
    let limit = |l: f64| InputLimit::new(&[l]).expect("limit");
    let reference = seed_reference(N);
    let settings = MpcSettings::default().with_u_max(Some(2.0));
    let actual = plant(0.8);
    let free = Mpc::new(&plant(1.0), settings.clone())
        .expect("design")
        .run_trial(&actual, &[0.0; 4], &reference)
        .expect("trial");
    let clamped = Mpc::new(&plant(1.0), settings.clone())
        .expect("design")
        .run_trial_limited(&actual, &[0.0; 4], &reference, Some(&limit(0.5)))
        .expect("trial");
    assert!(clamped.inputs.iter().all(|u| u.abs() <= 0.5));
    assert!(free.inputs.iter().any(|u| u.abs() > 0.5));
    let sim = actual
        .simulate(&[0.0; 4], &clamped.inputs)
        .expect("simulate");
    // simulate() also returns y_0; the trial records y_1..y_N.
    assert!(max_abs_diff(&sim.outputs()[2..], &clamped.outputs) < 1e-12);
    assert!(clamped.error_norm_2 > free.error_norm_2);
    let loose = Mpc::new(&plant(1.0), settings)
        .expect("design")
        .run_trial_limited(&actual, &[0.0; 4], &reference, Some(&limit(2.5)))
        .expect("trial");
    assert_eq!(loose.outputs, free.outputs);
    assert!(matches!(
        InputLimit::new(&[0.0]),
        Err(ilc_model::ModelError::InvalidParameter { value, .. }) if value == 0.0
    ));
}
