//! Direct collocation against the seed's independent figures and against closed forms.
use faer::linalg::solvers::DenseSolveCore;
use faer::prelude::Solve;
use faer::{Mat, Side};
use ilc_model::{
    Circle, Discretization, ModelError, OutputWindow, Reference, StateSpace, TimeDomain, Waypoint,
};
use ilc_opt::{Collocation, Infeasibility, OptError, QpStatus};

const DT: f64 = 0.05;
const N: usize = 200;

fn plant(m: f64) -> StateSpace {
    StateSpace::double_integrator_2d(m)
        .unwrap()
        .discretize(DT, Discretization::ZeroOrderHold)
        .unwrap()
}

fn seed_waypoints() -> Vec<Waypoint> {
    [(50, [-1.0, 1.0]), (100, [-2.0, 0.0]), (150, [-1.0, -1.0])]
        .into_iter()
        .map(|(step, p)| Waypoint {
            step,
            position: p.to_vec(),
        })
        .collect()
}

fn seed_problem() -> Collocation {
    Collocation::new(&plant(1.0), N)
        .initial_state(vec![0.0; 4])
        .waypoints(seed_waypoints())
        .terminal_state(vec![0.0; 4])
        .input_bound(2.0)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn seed_collocation_matches_the_reference_figures() {
    let sol = seed_problem().solve().unwrap();
    assert_eq!(sol.status, QpStatus::Solved);
    assert_eq!(sol.inputs.len(), 2 * N);
    // Spec: Σ uᵀu = 50.479, max |u|∞ = 0.808 (scipy/clarabel reference).
    assert!((sol.objective - 50.479).abs() < 1e-3, "{}", sol.objective);
    assert!(
        (sol.max_abs_input - 0.808).abs() < 1e-3,
        "{}",
        sol.max_abs_input
    );
    // Recompute the figures from the returned inputs and an independent re-simulation.
    let sumsq: f64 = sol.inputs.iter().map(|u| u * u).sum();
    assert!((sumsq - sol.objective).abs() < 1e-9);
    let sim = plant(1.0).simulate(&[0.0; 4], &sol.inputs).unwrap();
    for wp in seed_waypoints() {
        for (y, r) in sim.output(wp.step).iter().zip(&wp.position) {
            assert!((y - r).abs() < 1e-8, "step {}: {y} vs {r}", wp.step);
        }
    }
    assert!(sim.state(N).iter().all(|x| x.abs() < 1e-8));
    assert!(sol.max_waypoint_error < 1e-8 && sol.terminal_error.unwrap() < 1e-8);
    assert_eq!(sim.states(), sol.trajectory.states());
}

#[test]
fn seed_u0_tracking_errors_on_nominal_model_and_actual_plant() {
    let u0 = seed_problem().solve().unwrap().inputs;
    let window = OutputWindow {
        n_steps: N,
        relative_degree: 1,
    };
    let reference = Reference::circle(&Circle::seed(), DT, window).unwrap();
    let error_norm = |m: f64| {
        let sim = plant(m).simulate(&[0.0; 4], &u0).unwrap();
        (1..=N)
            .flat_map(|k| {
                let r = reference.at_step(k).unwrap().to_vec();
                let y = sim.output(k).to_vec();
                r.into_iter().zip(y).map(|(r, y)| (r - y).powi(2))
            })
            .sum::<f64>()
            .sqrt()
    };
    // Spec: ‖e‖₂ = 1.9969 (nominal, m = 1) and 4.6250 (actual, m = 0.8).
    assert!(rel(error_norm(1.0), 1.9969) < 1e-3, "{}", error_norm(1.0));
    assert!(rel(error_norm(0.8), 4.6250) < 1e-3, "{}", error_norm(0.8));
}

/// Independent closed form of the bound-free problem: the constrained quantities
/// c(u) = c_0 + M u (waypoint outputs, then x_N) are affine in u; M is built column by column
/// from simulations of unit inputs. Then u = W⁻¹Mᵀ(M W⁻¹ Mᵀ)⁻¹(r − c_0).
fn closed_form(
    model: &StateSpace,
    n_steps: usize,
    x0: &[f64],
    waypoints: &[Waypoint],
    xf: &[f64],
    w: &Mat<f64>,
) -> Vec<f64> {
    let m = model.n_inputs();
    let nu = m * n_steps;
    let constrained = |u: &[f64]| -> Vec<f64> {
        let sim = model.simulate(x0, u).unwrap();
        let mut c: Vec<f64> = waypoints
            .iter()
            .flat_map(|wp| sim.output(wp.step).to_vec())
            .collect();
        if !xf.is_empty() {
            c.extend_from_slice(sim.state(n_steps));
        }
        c
    };
    let zero = vec![0.0; nu];
    let c0 = constrained(&zero);
    let target: Vec<f64> = waypoints
        .iter()
        .flat_map(|wp| wp.position.clone())
        .chain(xf.iter().copied())
        .collect();
    let rows = c0.len();
    let mut big_m = Mat::<f64>::zeros(rows, nu);
    for j in 0..nu {
        let mut e = zero.clone();
        e[j] = 1.0;
        let c = constrained(&e);
        for i in 0..rows {
            big_m[(i, j)] = c[i] - c0[i];
        }
    }
    // W⁻¹ as a block-diagonal operator.
    let w_inv = w.llt(Side::Lower).unwrap().inverse();
    let mut winv_mt = Mat::<f64>::zeros(nu, rows);
    for k in 0..n_steps {
        let blk = &w_inv * big_m.subcols(k * m, m).transpose();
        winv_mt.subrows_mut(k * m, m).copy_from(&blk);
    }
    let gram = &big_m * &winv_mt;
    let rhs = Mat::from_fn(rows, 1, |i, _| target[i] - c0[i]);
    let y = gram.llt(Side::Lower).unwrap().solve(&rhs);
    let u = &winv_mt * &y;
    (0..nu).map(|i| u[(i, 0)]).collect()
}

#[test]
fn unbounded_collocation_matches_the_weighted_least_norm_closed_form() {
    let model = plant(1.0);
    let (n_steps, x0, xf) = (40, vec![0.3, -0.1, 0.0, 0.2], vec![0.5, 0.0, -0.5, 0.1]);
    let waypoints = vec![
        Waypoint {
            step: 10,
            position: vec![1.0, -1.0],
        },
        Waypoint {
            step: 25,
            position: vec![0.0, 0.5],
        },
    ];
    let w = Mat::from_fn(2, 2, |i, j| [[2.0, 0.5], [0.5, 1.0]][i][j]);
    let u_ref = closed_form(&model, n_steps, &x0, &waypoints, &xf, &w);
    let sol = Collocation::new(&model, n_steps)
        .initial_state(x0)
        .waypoints(waypoints)
        .terminal_state(xf)
        .input_weight(w.clone())
        .solve()
        .unwrap();
    let diff = sol
        .inputs
        .iter()
        .zip(&u_ref)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(diff < 1e-6, "max |u − u_ref| = {diff}");
    let cost_ref: f64 = u_ref
        .chunks(2)
        .map(|u| w[(0, 0)] * u[0] * u[0] + 2.0 * w[(0, 1)] * u[0] * u[1] + w[(1, 1)] * u[1] * u[1])
        .sum();
    assert!(rel(sol.objective, cost_ref) < 1e-6);
}

#[test]
fn feedthrough_and_final_step_waypoints_follow_the_simulation_convention() {
    // Scalar model with D ≠ 0: y_s = C x_s + D u_s for s < N, and u_N = 0 at s = N.
    let model = StateSpace::from_rows(
        &[vec![1.0, 0.1], vec![0.0, 0.9]],
        &[vec![0.0], vec![0.1]],
        &[vec![1.0, 0.0]],
        Some(&[vec![0.5]]),
        TimeDomain::Discrete { dt: 0.1 },
    )
    .unwrap();
    let waypoints = vec![
        Waypoint {
            step: 3,
            position: vec![0.7],
        },
        Waypoint {
            step: 12,
            position: vec![-0.2],
        },
    ];
    let sol = Collocation::new(&model, 12)
        .waypoints(waypoints.clone())
        .solve()
        .unwrap();
    assert!(sol.max_waypoint_error < 1e-8, "{}", sol.max_waypoint_error);
    assert!(sol.terminal_error.is_none());
    // The closed form with no terminal rows (x_f empty).
    let u_ref = closed_form(
        &model,
        12,
        &[0.0, 0.0],
        &waypoints,
        &[],
        &Mat::identity(1, 1),
    );
    let diff = sol
        .inputs
        .iter()
        .zip(&u_ref)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(diff < 1e-6, "{diff}");
}

#[test]
fn an_active_input_bound_is_respected_and_costs_more() {
    let free = Collocation::new(&plant(1.0), N)
        .waypoints(seed_waypoints())
        .terminal_state(vec![0.0; 4])
        .solve()
        .unwrap();
    let bounded = seed_problem().input_bound(0.7).solve().unwrap();
    assert!((free.max_abs_input - 0.808).abs() < 1e-3);
    assert!(bounded.max_abs_input <= 0.7 + 1e-7);
    assert!(
        bounded.max_abs_input > 0.7 - 1e-4,
        "the bound should be active"
    );
    assert!(bounded.objective > free.objective);
    assert!(bounded.max_waypoint_error < 1e-8 && bounded.terminal_error.unwrap() < 1e-8);
}

#[test]
fn a_too_tight_input_bound_is_named_as_the_culprit() {
    let err = seed_problem().input_bound(0.05).solve().unwrap_err();
    match &err {
        OptError::Infeasible {
            culprit:
                Infeasibility::InputBound {
                    u_max,
                    max_abs_input_without_bound,
                },
        } => {
            assert!((u_max - 0.05).abs() < 1e-15);
            assert!((max_abs_input_without_bound - 0.808).abs() < 1e-3);
        }
        other => panic!("expected an input-bound infeasibility, got {other:?}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("|u| ≤ 0.05") && msg.contains("0.808"), "{msg}");
}

/// A 2-state model whose second state is a constant nobody drives: x_1 never changes.
fn half_controllable() -> StateSpace {
    StateSpace::from_rows(
        &[vec![1.0, 0.0], vec![0.0, 1.0]],
        &[vec![0.1], vec![0.0]],
        &[vec![1.0, 0.0], vec![0.0, 1.0]],
        None,
        TimeDomain::Discrete { dt: 0.1 },
    )
    .unwrap()
}

#[test]
fn an_unreachable_terminal_state_is_named_as_the_culprit() {
    let err = Collocation::new(&half_controllable(), 10)
        .waypoints(vec![Waypoint {
            step: 5,
            position: vec![1.0, 0.0],
        }])
        .terminal_state(vec![0.0, 1.0])
        .input_bound(100.0)
        .solve()
        .unwrap_err();
    assert!(
        matches!(
            err,
            OptError::Infeasible {
                culprit: Infeasibility::TerminalState
            }
        ),
        "{err:?}"
    );
}

#[test]
fn unreachable_waypoints_are_named_as_the_culprit() {
    let err = Collocation::new(&half_controllable(), 10)
        .waypoints(vec![Waypoint {
            step: 5,
            position: vec![1.0, 1.0],
        }])
        .solve()
        .unwrap_err();
    assert!(
        matches!(
            err,
            OptError::Infeasible {
                culprit: Infeasibility::Waypoints
            }
        ),
        "{err:?}"
    );
}

fn wp(step: usize, position: Vec<f64>) -> Vec<Waypoint> {
    vec![Waypoint { step, position }]
}

#[test]
fn invalid_builder_input_is_rejected() {
    let base = || Collocation::new(&plant(1.0), 20);
    let invalid_waypoint = |c: Collocation, step: usize| match c.solve() {
        Err(OptError::InvalidWaypoint { step: s, .. }) => assert_eq!(s, step),
        other => panic!("expected InvalidWaypoint at {step}, got {other:?}"),
    };
    invalid_waypoint(base().waypoints(wp(0, vec![0.0; 2])), 0);
    invalid_waypoint(base().waypoints(wp(21, vec![0.0; 2])), 21);
    invalid_waypoint(base().waypoints(wp(5, vec![0.0; 3])), 5);
    invalid_waypoint(base().waypoints(wp(5, vec![f64::NAN, 0.0])), 5);
    let mut twice = wp(5, vec![0.0; 2]);
    twice.extend(wp(5, vec![1.0; 2]));
    invalid_waypoint(base().waypoints(twice), 5);

    for u_max in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            base().input_bound(u_max).solve(),
            Err(OptError::InvalidParameter { .. })
        ));
    }
    let not_pd = Mat::from_fn(2, 2, |i, j| [[1.0, 2.0], [2.0, 1.0]][i][j]);
    let not_sym = Mat::from_fn(2, 2, |i, j| [[1.0, 0.1], [0.0, 1.0]][i][j]);
    for w in [not_pd, not_sym, Mat::zeros(2, 2)] {
        assert!(matches!(
            base().input_weight(w).solve(),
            Err(OptError::WeightNotPositiveDefinite { .. })
        ));
    }
    assert!(matches!(
        base().input_weight(Mat::identity(3, 3)).solve(),
        Err(OptError::Dimension { .. })
    ));
    assert!(matches!(
        base().initial_state(vec![0.0; 3]).solve(),
        Err(OptError::Dimension { .. })
    ));
    assert!(matches!(
        base()
            .terminal_state(vec![0.0, f64::INFINITY, 0.0, 0.0])
            .solve(),
        Err(OptError::NonFinite { .. })
    ));
    assert!(matches!(
        Collocation::new(&plant(1.0), 0).solve(),
        Err(OptError::InvalidParameter { .. })
    ));
    let continuous = StateSpace::double_integrator_2d(1.0).unwrap();
    assert!(matches!(
        Collocation::new(&continuous, 20).solve(),
        Err(OptError::Model(ModelError::WrongTimeDomain { .. }))
    ));
}
