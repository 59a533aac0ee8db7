//! The QP layer, in the manner of Clarabel.rs's own test suite: closed forms, known active
//! sets, infeasibility certificates, rejected data, and data updating.
use faer::prelude::Solve;
use faer::{Mat, Side};
use ilc_opt::{OptError, QpMatrix, QpProblem, QpSettings, QpSolver, QpStatus};
use proptest::prelude::*;

fn dense(rows: &[&[f64]]) -> QpMatrix {
    let m = Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j]);
    QpMatrix::from_dense(m.as_ref())
}

fn identity(n: usize) -> QpMatrix {
    QpMatrix::from_dense(Mat::<f64>::identity(n, n).as_ref())
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

const A_ROWS: [[f64; 5]; 3] = [
    [1.0, 2.0, 0.0, -1.0, 0.5],
    [0.0, 1.0, 3.0, 1.0, -2.0],
    [2.0, -1.0, 1.0, 0.0, 1.0],
];

#[test]
fn equality_only_qp_matches_least_norm_closed_form() {
    let a = Mat::from_fn(3, 5, |i, j| A_ROWS[i][j]);
    let b = [1.0, -2.0, 0.5];
    // Closed form x = Aᵀ(AAᵀ)⁻¹b by a Cholesky factorization of AAᵀ.
    let aat = &a * a.transpose();
    let rhs = Mat::from_fn(3, 1, |i, _| b[i]);
    let y = aat.llt(Side::Lower).unwrap().solve(&rhs);
    let x_ref = a.transpose() * &y;
    let x_ref: Vec<f64> = (0..5).map(|i| x_ref[(i, 0)]).collect();

    let problem = QpProblem::new(identity(5), vec![0.0; 5])
        .with_equalities(QpMatrix::from_dense(a.as_ref()), b.to_vec());
    let sol = problem.solve(&QpSettings::default()).unwrap();
    assert_eq!(sol.status, QpStatus::Solved);
    assert!(max_diff(&sol.x, &x_ref) < 1e-7, "{:?} vs {x_ref:?}", sol.x);
    let norm2: f64 = x_ref.iter().map(|v| v * v).sum();
    assert!((sol.objective - 0.5 * norm2).abs() < 1e-7);
    // clarabel's initial point solves an equality-only QP's KKT system exactly: 0 iterations.
}

#[test]
fn unconstrained_qp_matches_newton_step() {
    // min ½xᵀPx + qᵀx without constraints: x = −P⁻¹q.
    let p = [[4.0, 1.0], [1.0, 3.0]];
    let q = [1.0, 2.0];
    let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
    let x_ref = [
        -(p[1][1] * q[0] - p[0][1] * q[1]) / det,
        -(-p[1][0] * q[0] + p[0][0] * q[1]) / det,
    ];
    let sol = QpProblem::new(dense(&[&p[0], &p[1]]), q.to_vec())
        .solve(&QpSettings::default())
        .unwrap();
    assert_eq!(sol.status, QpStatus::Solved);
    assert!(max_diff(&sol.x, &x_ref) < 1e-7);
}

#[test]
fn box_constrained_qp_has_the_known_active_set() {
    // min ½‖x − c‖² s.t. 0 ≤ x ≤ 1: x = clamp(c, 0, 1); entries 0 and 2 are active.
    let c: [f64; 4] = [-0.5, 0.3, 1.7, 0.9];
    let q: Vec<f64> = c.iter().map(|v| -v).collect();
    let sol = QpProblem::new(identity(4), q)
        .with_bounds(vec![0.0; 4], vec![1.0; 4])
        .solve(&QpSettings::default())
        .unwrap();
    assert_eq!(sol.status, QpStatus::Solved);
    let x_ref: Vec<f64> = c.iter().map(|v| v.clamp(0.0, 1.0)).collect();
    assert!(max_diff(&sol.x, &x_ref) < 1e-7, "{:?}", sol.x);
}

#[test]
fn half_bounded_variables_and_general_inequalities() {
    // min ½‖x‖² s.t. x_0 + x_1 ≥ 1 (as −x_0 − x_1 ≤ −1), x_2 ≤ −2 (upper bound only):
    // KKT gives x = (½, ½, −2).
    let g = dense(&[&[-1.0, -1.0, 0.0]]);
    let sol = QpProblem::new(identity(3), vec![0.0; 3])
        .with_inequalities(g, vec![-1.0])
        .with_bounds(
            vec![f64::NEG_INFINITY; 3],
            vec![f64::INFINITY, f64::INFINITY, -2.0],
        )
        .solve(&QpSettings::default())
        .unwrap();
    assert_eq!(sol.status, QpStatus::Solved);
    assert!(max_diff(&sol.x, &[0.5, 0.5, -2.0]) < 1e-7, "{:?}", sol.x);
}

#[test]
fn primal_infeasible_problem_is_reported_as_such() {
    // x ≥ 0 (bounds) and x_0 + x_1 ≤ −1.
    let sol = QpProblem::new(identity(2), vec![0.0; 2])
        .with_inequalities(dense(&[&[1.0, 1.0]]), vec![-1.0])
        .with_bounds(vec![0.0; 2], vec![f64::INFINITY; 2])
        .solve(&QpSettings::default())
        .unwrap();
    assert_eq!(sol.status, QpStatus::PrimalInfeasible);
    assert!(sol.status.is_infeasible() && !sol.status.has_solution());
}

#[test]
fn inconsistent_equalities_are_primal_infeasible() {
    let a = dense(&[&[1.0, 1.0], &[1.0, 1.0]]);
    let sol = QpProblem::new(identity(2), vec![0.0; 2])
        .with_equalities(a, vec![1.0, 2.0])
        .solve(&QpSettings::default())
        .unwrap();
    assert_eq!(sol.status, QpStatus::PrimalInfeasible);
}

#[test]
fn dual_infeasible_problem_is_reported_as_such() {
    // min −x_0 + x_1² over x_0 ≥ 0: unbounded below along x_0.
    let p = dense(&[&[0.0, 0.0], &[0.0, 2.0]]);
    let sol = QpProblem::new(p, vec![-1.0, 0.0])
        .with_bounds(vec![0.0, f64::NEG_INFINITY], vec![f64::INFINITY; 2])
        .solve(&QpSettings::default())
        .unwrap();
    assert_eq!(sol.status, QpStatus::DualInfeasible);
}

#[test]
fn iteration_limit_is_a_status() {
    let settings = QpSettings::builder().max_iter(1).build().unwrap();
    let problem = QpProblem::new(identity(4), vec![1.0, -1.0, 2.0, 0.5])
        .with_bounds(vec![0.0; 4], vec![1.0; 4]);
    let sol = problem.solve(&settings).unwrap();
    assert_eq!(sol.status, QpStatus::MaxIterations);
    assert_eq!(sol.iterations, 1);
}

#[test]
fn indefinite_p_is_rejected() {
    // Eigenvalues 3 and −1.
    let p = dense(&[&[1.0, 2.0], &[2.0, 1.0]]);
    let err = QpSolver::new(&QpProblem::new(p, vec![0.0; 2]), &QpSettings::default()).unwrap_err();
    match err {
        OptError::NotPositiveSemidefinite {
            min_eigenvalue,
            block_size,
            ..
        } => {
            assert!((min_eigenvalue + 1.0).abs() < 1e-12);
            assert_eq!(block_size, 2);
        }
        other => panic!("expected NotPositiveSemidefinite, got {other:?}"),
    }
}

#[test]
fn indefinite_block_is_found_among_many_psd_blocks() {
    // 300 PSD 2×2 blocks and one indefinite one at the end: the componentwise check finds it.
    let mut t = Vec::new();
    for k in 0..300 {
        t.extend([(2 * k, 2 * k, 1.0), (2 * k + 1, 2 * k + 1, 1.0)]);
        t.extend([(2 * k, 2 * k + 1, 0.5), (2 * k + 1, 2 * k, 0.5)]);
    }
    t.extend([
        (600, 600, 1.0),
        (601, 601, 1.0),
        (600, 601, 1.5),
        (601, 600, 1.5),
    ]);
    let p = QpMatrix::from_triplets(602, 602, &t).unwrap();
    let err = QpSolver::new(&QpProblem::new(p, vec![0.0; 602]), &QpSettings::default());
    assert!(
        matches!(err, Err(OptError::NotPositiveSemidefinite { min_eigenvalue, .. }) if (min_eigenvalue + 0.5).abs() < 1e-12)
    );
}

#[test]
fn large_blocks_get_the_documented_necessary_conditions() {
    // With psd_check_max_block = 0 every block takes the cheap path: a violated 2×2 minor is
    // still caught, but a matrix whose 2×2 minors are all fine passes (documented limitation).
    let cheap = QpSettings::builder()
        .psd_check_max_block(0)
        .build()
        .unwrap();
    let minor = dense(&[&[1.0, 2.0], &[2.0, 1.0]]);
    assert!(matches!(
        QpSolver::new(&QpProblem::new(minor, vec![0.0; 2]), &cheap),
        Err(OptError::NotPositiveSemidefinite { .. })
    ));
    // [[1, .9, −.9], [.9, 1, .9], [−.9, .9, 1]] is indefinite (vᵀPv < 0 for v = (1, −1, 1)).
    let rows: [&[f64]; 3] = [&[1.0, 0.9, -0.9], &[0.9, 1.0, 0.9], &[-0.9, 0.9, 1.0]];
    assert!(QpSolver::new(&QpProblem::new(dense(&rows), vec![0.0; 3]), &cheap).is_ok());
    assert!(matches!(
        QpSolver::new(
            &QpProblem::new(dense(&rows), vec![0.0; 3]),
            &QpSettings::default()
        ),
        Err(OptError::NotPositiveSemidefinite { .. })
    ));
}

#[test]
fn semidefinite_p_is_accepted() {
    // P = vvᵀ with v = (1, 2): rank one, eigenvalues 0 and 5.
    let p = dense(&[&[1.0, 2.0], &[2.0, 4.0]]);
    let problem = QpProblem::new(p, vec![0.0; 2]).with_bounds(vec![-1.0; 2], vec![1.0; 2]);
    assert!(QpSolver::new(&problem, &QpSettings::default()).is_ok());
}

#[test]
fn nonsymmetric_p_is_rejected() {
    let p = dense(&[&[2.0, 1.0], &[0.0, 2.0]]);
    let err = QpSolver::new(&QpProblem::new(p, vec![0.0; 2]), &QpSettings::default());
    assert!(matches!(
        err,
        Err(OptError::NotSymmetric { row: 0, col: 1, .. })
    ));
}

#[test]
fn nan_data_is_rejected() {
    let s = QpSettings::default();
    let nan = f64::NAN;
    let base = || QpProblem::new(identity(2), vec![0.0; 2]);
    let cases = [
        ("q", QpProblem::new(identity(2), vec![0.0, nan])),
        (
            "P",
            QpProblem::new(dense(&[&[1.0, 0.0], &[0.0, nan]]), vec![0.0; 2]),
        ),
        (
            "A_eq",
            base().with_equalities(dense(&[&[nan, 1.0]]), vec![1.0]),
        ),
        (
            "b",
            base().with_equalities(dense(&[&[1.0, 1.0]]), vec![nan]),
        ),
        (
            "h",
            base().with_inequalities(dense(&[&[1.0, 1.0]]), vec![f64::INFINITY]),
        ),
        ("lower", base().with_bounds(vec![nan, 0.0], vec![1.0; 2])),
    ];
    for (what, problem) in cases {
        match QpSolver::new(&problem, &s) {
            Err(OptError::NonFinite { what: w, .. }) => assert_eq!(w, what),
            other => panic!("{what}: expected NonFinite, got {other:?}"),
        }
    }
}

#[test]
fn dimension_mismatches_are_rejected() {
    let s = QpSettings::default();
    let cases = [
        QpProblem::new(identity(3), vec![0.0; 2]),
        QpProblem::new(identity(2), vec![0.0; 2]).with_equalities(identity(3), vec![0.0; 3]),
        QpProblem::new(identity(2), vec![0.0; 2]).with_equalities(identity(2), vec![0.0; 3]),
        QpProblem::new(identity(2), vec![0.0; 2]).with_inequalities(identity(2), vec![0.0]),
        QpProblem::new(identity(2), vec![0.0; 2]).with_bounds(vec![0.0; 3], vec![1.0; 2]),
    ];
    for problem in cases {
        assert!(matches!(
            QpSolver::new(&problem, &s),
            Err(OptError::Dimension { .. })
        ));
    }
    assert!(matches!(
        QpMatrix::from_triplets(2, 2, &[(2, 0, 1.0)]),
        Err(OptError::Dimension { .. })
    ));
    let mut solver = QpSolver::new(
        &QpProblem::new(identity(2), vec![0.0; 2]).with_equalities(identity(2), vec![0.0; 2]),
        &s,
    )
    .unwrap();
    assert!(matches!(
        solver.update_q(&[0.0; 3]),
        Err(OptError::Dimension { .. })
    ));
    assert!(matches!(
        solver.update_b(&[0.0]),
        Err(OptError::Dimension { .. })
    ));
    assert!(matches!(
        solver.update_q(&[0.0, f64::NAN]),
        Err(OptError::NonFinite { .. })
    ));
}

#[test]
fn invalid_settings_are_rejected() {
    assert!(QpSettings::builder().max_iter(0).build().is_err());
    assert!(QpSettings::builder().tol_gap_abs(0.0).build().is_err());
    assert!(QpSettings::builder().time_limit(f64::NAN).build().is_err());
    let bad = QpSettings {
        tol_feas: -1.0,
        ..QpSettings::default()
    };
    assert!(matches!(
        QpSolver::new(&QpProblem::new(identity(1), vec![0.0]), &bad),
        Err(OptError::InvalidParameter {
            what: "tol_feas",
            ..
        })
    ));
}

/// A QP with every kind of constraint, P = LLᵀ + I (SPD).
fn mixed_problem(q: Vec<f64>, b: Vec<f64>, h: Vec<f64>, bound: f64) -> QpProblem {
    let l = Mat::from_fn(4, 4, |i, j| {
        if i >= j {
            1.0 + (i * 4 + j) as f64 * 0.1
        } else {
            0.0
        }
    });
    let p = &l * l.transpose() + Mat::<f64>::identity(4, 4);
    QpProblem::new(QpMatrix::from_dense(p.as_ref()), q)
        .with_equalities(dense(&[&[1.0, 1.0, 1.0, 1.0]]), b)
        .with_inequalities(dense(&[&[1.0, -1.0, 0.0, 0.0], &[0.0, 0.0, 1.0, 2.0]]), h)
        .with_bounds(vec![-bound; 4], vec![bound; 4])
}

#[test]
fn updated_bounds_and_h_match_a_fresh_solver() {
    let s = QpSettings::default();
    let q = vec![1.0, -2.0, 0.5, 3.0];
    let mut solver = QpSolver::new(
        &mixed_problem(q.clone(), vec![0.5], vec![0.2, 1.0], 2.0),
        &s,
    )
    .unwrap();
    solver.solve();
    solver.update_h(&[0.0, 0.3]).unwrap();
    solver.update_bounds(&[-0.6; 4], &[0.6; 4]).unwrap();
    let updated = solver.solve();
    let fresh = mixed_problem(q, vec![0.5], vec![0.0, 0.3], 0.6)
        .solve(&s)
        .unwrap();
    assert_eq!(updated.status, QpStatus::Solved);
    assert_eq!(fresh.status, QpStatus::Solved);
    assert!(max_diff(&updated.x, &fresh.x) < 1e-6);
    // A bound that was infinite has no row: changing the pattern is refused.
    let mut half = QpSolver::new(
        &QpProblem::new(identity(2), vec![0.0; 2])
            .with_bounds(vec![0.0, f64::NEG_INFINITY], vec![1.0; 2]),
        &s,
    )
    .unwrap();
    assert!(matches!(
        half.update_bounds(&[0.0, 0.0], &[1.0; 2]),
        Err(OptError::BoundPattern { variable: 1 })
    ));
}

#[test]
fn solver_types_are_send_and_sync() {
    fn send<T: Send>() {}
    fn sync<T: Sync>() {}
    send::<QpSolver>();
    send::<QpProblem>();
    sync::<QpProblem>();
    send::<QpSettings>();
    sync::<QpSettings>();
    send::<OptError>();
    sync::<OptError>();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// clarabel's `test_update_q`/`test_update_b`: an updated solver equals a fresh one.
    #[test]
    fn updated_q_and_b_match_a_fresh_solver(
        q in proptest::collection::vec(-5.0..5.0_f64, 4),
        b in -1.0..1.0_f64,
    ) {
        let s = QpSettings::default();
        let h = vec![0.2, 1.0];
        let mut solver = QpSolver::new(&mixed_problem(vec![0.0; 4], vec![0.0], h.clone(), 1.0), &s).unwrap();
        solver.solve();
        solver.update_q(&q).unwrap();
        solver.update_b(&[b]).unwrap();
        let updated = solver.solve();
        let fresh = mixed_problem(q, vec![b], h, 1.0).solve(&s).unwrap();
        prop_assert_eq!(updated.status, QpStatus::Solved);
        prop_assert_eq!(fresh.status, QpStatus::Solved);
        // Both are interior-point solutions to clarabel's default tolerances: on an active
        // bound x is only accurate to about the square root of the complementarity gap
        // (seen: 4e-6), while the objective is accurate to the gap itself.
        prop_assert!(max_diff(&updated.x, &fresh.x) < 1e-4, "{:?} vs {:?}", updated.x, fresh.x);
        prop_assert!((updated.objective - fresh.objective).abs() < 1e-6 * (1.0 + fresh.objective.abs()));
    }
}
