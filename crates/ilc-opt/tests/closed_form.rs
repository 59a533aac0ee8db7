//! The closed-form path of `Collocation::solve` against clarabel on the same problems.
use faer::Mat;
use ilc_model::{Discretization, StateSpace, TimeDomain, Waypoint};
use ilc_opt::{Collocation, CollocationMethod, QpSettings, QpStatus};

fn plant(dt: f64) -> StateSpace {
    StateSpace::double_integrator_2d(1.0)
        .unwrap()
        .discretize(dt, Discretization::ZeroOrderHold)
        .unwrap()
}

/// The seed problem over N steps of T = 10 s (dt = 10/N): waypoints at ⌊N/4⌋, ⌊N/2⌋, ⌊3N/4⌋,
/// x_N = 0, |u|∞ ≤ 2.
fn seed(n: usize) -> Collocation {
    let waypoints = [
        (n / 4, [-1.0, 1.0]),
        (n / 2, [-2.0, 0.0]),
        (3 * n / 4, [-1.0, -1.0]),
    ]
    .into_iter()
    .map(|(step, p)| Waypoint {
        step,
        position: p.to_vec(),
    })
    .collect();
    Collocation::new(&plant(10.0 / n as f64), n)
        .initial_state(vec![0.0; 4])
        .waypoints(waypoints)
        .terminal_state(vec![0.0; 4])
        .input_bound(2.0)
}

/// clarabel at tight tolerances, so that its own error stays well below the comparison's.
fn tight() -> QpSettings {
    QpSettings::builder()
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .unwrap()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn seed_closed_form_equals_clarabel() {
    for n in [200, 2000] {
        let fast = seed(n).solve().unwrap();
        let slow = seed(n)
            .settings(tight())
            .closed_form(false)
            .solve()
            .unwrap();
        assert_eq!(fast.method, CollocationMethod::ClosedForm, "N = {n}");
        assert_eq!(fast.iterations, 0);
        assert_eq!(fast.status, QpStatus::Solved);
        assert_eq!(slow.method, CollocationMethod::InteriorPoint);
        assert!(slow.iterations > 0);
        let d = max_diff(&fast.inputs, &slow.inputs);
        assert!(d < 1e-8, "N = {n}: max |u_fast − u_clarabel| = {d:e}");
        assert!(
            (fast.objective - slow.objective).abs() < 1e-8 * slow.objective,
            "N = {n}: {} vs {}",
            fast.objective,
            slow.objective
        );
        assert!(
            fast.max_waypoint_error < 1e-10,
            "{}",
            fast.max_waypoint_error
        );
        assert!(fast.terminal_error.unwrap() < 1e-10);
    }
    // The seed's reference figures (N = 200).
    let sol = seed(200).solve().unwrap();
    assert!((sol.objective - 50.479).abs() < 1e-3, "{}", sol.objective);
    assert!((sol.max_abs_input - 0.808).abs() < 1e-3);
}

#[test]
fn an_active_bound_goes_through_clarabel() {
    // The unconstrained optimum peaks at 0.808 > 0.7.
    let sol = seed(200).input_bound(0.7).solve().unwrap();
    assert_eq!(sol.method, CollocationMethod::InteriorPoint);
    assert!(sol.iterations > 0);
    assert!(sol.max_abs_input <= 0.7 + 1e-7 && sol.max_abs_input > 0.7 - 1e-4);
    assert!(sol.objective > 50.479);
    // A bound that only just holds keeps the closed form.
    let sol = seed(200).input_bound(0.81).solve().unwrap();
    assert_eq!(sol.method, CollocationMethod::ClosedForm);
}

#[test]
fn dependent_rows_fall_back_to_clarabel() {
    // A waypoint at step N repeats two rows of x_N = x_f (consistently): the Gram matrix is
    // singular, so the closed form declines and clarabel solves it.
    let sol = Collocation::new(&plant(0.05), 40)
        .waypoints(vec![
            Waypoint {
                step: 20,
                position: vec![1.0, -1.0],
            },
            Waypoint {
                step: 40,
                position: vec![0.0, 0.0],
            },
        ])
        .terminal_state(vec![0.0; 4])
        .solve()
        .unwrap();
    assert_eq!(sol.method, CollocationMethod::InteriorPoint);
    assert!(sol.max_waypoint_error < 1e-8);
}

#[test]
fn weighted_feedthrough_problem_agrees_with_clarabel() {
    // D ≠ 0 (y_s = C x_s + D u_s, u_N = 0), a non-identity W and a non-zero x_0.
    let model = StateSpace::from_rows(
        &[vec![1.0, 0.1], vec![0.0, 0.9]],
        &[vec![0.0, 0.02], vec![0.1, 0.0]],
        &[vec![1.0, 0.0]],
        Some(&[vec![0.5, 0.1]]),
        TimeDomain::Discrete { dt: 0.1 },
    )
    .unwrap();
    let w = Mat::from_fn(2, 2, |i, j| [[2.0, 0.5], [0.5, 1.0]][i][j]);
    let problem = Collocation::new(&model, 30)
        .initial_state(vec![0.2, -0.1])
        .waypoints(vec![
            Waypoint {
                step: 3,
                position: vec![0.7],
            },
            Waypoint {
                step: 20,
                position: vec![-0.4],
            },
        ])
        .terminal_state(vec![-0.2, 0.3])
        .input_weight(w)
        .input_bound(100.0);
    let fast = problem.solve().unwrap();
    let slow = problem
        .clone()
        .settings(tight())
        .closed_form(false)
        .solve()
        .unwrap();
    assert_eq!(fast.method, CollocationMethod::ClosedForm);
    let d = max_diff(&fast.inputs, &slow.inputs);
    assert!(d < 1e-8, "max |u_fast − u_clarabel| = {d:e}");
    assert!(fast.max_waypoint_error < 1e-10 && fast.terminal_error.unwrap() < 1e-10);
}
