//! Tests of the general DARE solver against independent closed forms.
#![allow(non_snake_case)]

use faer::{mat, Mat, MatRef};
use ilc_opt::riccati::{solve_dare, DareSettings, DareSolution, RiccatiError};

fn rel(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> f64 {
    let d = (x.to_owned() - y.to_owned()).norm_l2();
    let s = y.norm_l2();
    if s > 0.0 {
        d / s
    } else {
        d
    }
}

fn solve(a: &Mat<f64>, b: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>) -> DareSolution {
    match solve_dare(
        a.as_ref(),
        b.as_ref(),
        q.as_ref(),
        r.as_ref(),
        &DareSettings::default(),
    ) {
        Ok(s) => s,
        Err(e) => panic!("solve_dare failed: {e}"),
    }
}

/// Common checks: P matches the closed form, the residual is < 1e-12 and the closed loop is
/// stable (checked here again from the returned eigenvalues).
fn check(sol: &DareSolution, x: &Mat<f64>, tol: f64) {
    let e = rel(sol.p.as_ref(), x.as_ref());
    assert!(e < tol, "P differs from the closed form by {e:e}");
    assert!(
        sol.relative_residual < 1e-12,
        "relative residual {:e}",
        sol.relative_residual
    );
    assert!(sol
        .closed_loop_eigenvalues
        .iter()
        .all(|z| z.re.hypot(z.im) < 1.0));
    assert!(sol.spectral_radius < 1.0);
}

/// Stabilizing root of the scalar DARE b²P² + (r(1 − a²) − q b²)P − q r = 0 (cancellation
/// free), or the Lyapunov solution q / (1 − a²) for b = 0, |a| < 1.
fn scalar_dare(a: f64, b: f64, q: f64, r: f64) -> f64 {
    if b == 0.0 {
        return q / (1.0 - a * a);
    }
    let c = r * (1.0 - a * a) - q * b * b;
    let disc = (c * c + 4.0 * b * b * q * r).sqrt();
    if c <= 0.0 {
        (disc - c) / (2.0 * b * b)
    } else {
        2.0 * q * r / (c + disc)
    }
}

fn diag(d: &[f64]) -> Mat<f64> {
    Mat::from_fn(d.len(), d.len(), |i, j| if i == j { d[i] } else { 0.0 })
}

#[test]
fn golden_ratio_scalar() {
    let one = mat![[1.0]];
    let sol = solve(&one, &one, &one, &one);
    assert!((sol.p[(0, 0)] - 1.618_033_988_749_895).abs() < 1e-10);
    assert!((sol.k[(0, 0)] - 0.618_033_988_749_895).abs() < 1e-10);
    // closed loop 1 − K = 1/φ²
    assert!((sol.spectral_radius - 0.381_966_011_250_105_1).abs() < 1e-10);
    assert!(sol.relative_residual < 1e-14);
}

#[test]
fn scalar_general_closed_form() {
    for &(a, b, q, r) in &[
        (3.0, 2.0, 5.0, 0.5),   // unstable
        (-1.5, 0.3, 1.0, 2.0),  // unstable, weak input
        (0.5, 1.0, 1.0, 1.0),   // stable
        (1.0, 1e-3, 1.0, 1.0),  // marginal, weak input: slow doubling
        (0.0, 1.0, 2.0, 1.0),   // A = 0
        (20.0, 1.0, 1e-3, 1e3), // strongly unstable, cheap state
    ] {
        let sol = solve(&mat![[a]], &mat![[b]], &mat![[q]], &mat![[r]]);
        let p = scalar_dare(a, b, q, r);
        let k = a * b * p / (r + b * b * p);
        check(&sol, &mat![[p]], 1e-12);
        assert!(
            (sol.k[(0, 0)] - k).abs() <= 1e-12 * k.abs().max(1.0),
            "{a} {b} {q} {r}"
        );
        assert!((sol.spectral_radius - (a * r / (r + b * b * p)).abs()).abs() < 1e-12);
    }
}

/// DAREX example 1 (Benner, Laub, Mehrmann 1995; from Pappas, Laub, Sandell 1980): A has an
/// eigenvalue on the unit circle, Q has rank 1, X = φ·Q. Since cᵀA = cᵀ and cᵀB = 1 for
/// c = (3, 2), K = cᵀ/φ.
#[test]
fn darex_1_pappas_laub_sandell() {
    let a = mat![[4.0, 3.0], [-4.5, -3.5]];
    let b = mat![[1.0], [-1.0]];
    let q = mat![[9.0, 6.0], [6.0, 4.0]];
    let r = mat![[1.0]];
    let phi = (1.0 + 5.0_f64.sqrt()) / 2.0;
    let x = Mat::from_fn(2, 2, |i, j| phi * q[(i, j)]);
    let sol = solve(&a, &b, &q, &r);
    check(&sol, &x, 1e-12);
    let k = mat![[3.0 / phi, 2.0 / phi]];
    assert!(rel(sol.k.as_ref(), k.as_ref()) < 1e-12);
    // closed-loop eigenvalues: 1/φ² and −1/2
    assert!((sol.spectral_radius - 0.5).abs() < 1e-12);
}

/// DAREX example 5: singular (nilpotent) A, X = [[1, 2], [2, 2 + √5]].
#[test]
fn darex_5_nilpotent_a() {
    let a = mat![[0.0, 1.0], [0.0, 0.0]];
    let b = mat![[0.0], [1.0]];
    let q = mat![[1.0, 2.0], [2.0, 4.0]];
    let r = mat![[1.0]];
    let x = mat![[1.0, 2.0], [2.0, 2.0 + 5.0_f64.sqrt()]];
    let sol = solve(&a, &b, &q, &r);
    check(&sol, &x, 1e-12);
    // K = (1 + X₂₂)⁻¹ BᵀXA = [0, 2/(3 + √5)]
    let k = mat![[0.0, 2.0 / (3.0 + 5.0_f64.sqrt())]];
    assert!(rel(sol.k.as_ref(), k.as_ref()) < 1e-12);
}

/// DAREX example 12 with its default parameter d = 10⁶: X = diag(1, 1 + d²), badly scaled.
#[test]
fn darex_12_badly_scaled() {
    let d = 1e6;
    let a = mat![[0.0, d], [0.0, 0.0]];
    let b = mat![[0.0], [1.0]];
    let q = Mat::<f64>::identity(2, 2);
    let r = mat![[1.0]];
    let sol = solve(&a, &b, &q, &r);
    check(&sol, &diag(&[1.0, 1.0 + d * d]), 1e-12);
    assert!((sol.p[(0, 0)] - 1.0).abs() < 1e-9);
    assert!(sol.k.norm_max() < 1e-9);
}

/// DAREX example 13 (d = 10⁶): U = I − (2/3)·11ᵀ, A = U diag(0, 1, 3) U (singular and
/// unstable), B = I, Q = R = d·I, X = d·U diag(1, φ, (9 + √85)/2) U.
#[test]
fn darex_13_singular_unstable() {
    let d = 1e6;
    let u = Mat::from_fn(3, 3, |i, j| (if i == j { 1.0 } else { 0.0 }) - 2.0 / 3.0);
    let a = &u * diag(&[0.0, 1.0, 3.0]) * &u;
    let b = Mat::<f64>::identity(3, 3);
    let q = diag(&[d, d, d]);
    let r = diag(&[d, d, d]);
    let phi = (1.0 + 5.0_f64.sqrt()) / 2.0;
    let x = &u * diag(&[d, d * phi, d * (9.0 + 85.0_f64.sqrt()) / 2.0]) * &u;
    let sol = solve(&a, &b, &q, &r);
    check(&sol, &x, 1e-12);
}

/// DAREX example 14 (a stable first-order lag feeding a delay chain): X = I except X₁₁,
/// the root of a scalar DARE. Parameters τ = 100, D = 1, K = 1, r = 0.25.
#[test]
fn darex_14_delay_chain() {
    let (tau, dd_, kk, r) = (100.0, 1.0, 1.0, 0.25);
    let alpha = 1.0 - dd_ / tau;
    let beta = kk * dd_ / tau;
    let mut a = Mat::<f64>::zeros(4, 4);
    a[(0, 0)] = alpha;
    for i in 1..4 {
        a[(i, i - 1)] = 1.0;
    }
    let b = mat![[beta], [0.0], [0.0], [0.0]];
    let q = diag(&[0.0, 0.0, 0.0, 1.0]);
    // the benchmark's formula: d = α² − 1, dd = r τ²/(K D)², X₁₁ = dd·d/2 + 1/2 + sqrt((dd·d + 1)²/4 + dd)
    let d = (alpha + 1.0) * (alpha - 1.0);
    let dd = (r * tau / kk / dd_) * tau / kk / dd_;
    let x11 = dd * d / 2.0 + 0.5 + (0.25 * (dd * d + 1.0).powi(2) + dd).sqrt();
    let mut x = Mat::<f64>::identity(4, 4);
    x[(0, 0)] = x11;
    let sol = solve(&a, &b, &q, &mat![[r]]);
    check(&sol, &x, 1e-12);
}

/// DAREX example 15 at n = 100: shift matrix, B = e_n, Q = I, X = diag(1, …, n), K = 0.
#[test]
fn darex_15_shift_n100() {
    let n = 100;
    let a = Mat::from_fn(n, n, |i, j| if j == i + 1 { 1.0 } else { 0.0 });
    let b = Mat::from_fn(n, 1, |i, _| if i == n - 1 { 1.0 } else { 0.0 });
    let q = Mat::<f64>::identity(n, n);
    let x = Mat::from_fn(n, n, |i, j| if i == j { (i + 1) as f64 } else { 0.0 });
    let sol = solve(&a, &b, &q, &mat![[1.0]]);
    check(&sol, &x, 1e-12);
    assert!(sol.k.norm_max() < 1e-12);
    // A^(2^k) = 0 once 2^k ≥ n: 7 doubling steps, plus at most one to see the zero change
    assert!(sol.iterations <= 8, "{} iterations", sol.iterations);
}

/// Three decoupled scalar problems (one uncontrolled but stable: a Lyapunov mode), rotated by
/// orthogonal T (state) and S (input): P = T P_d Tᵀ, K = S K_d Tᵀ.
#[test]
fn rotated_decoupled_with_lyapunov_mode() {
    let (a_d, b_d, q_d, r_d) = (
        [3.0, -0.5, 0.8],
        [2.0, 0.7, 0.0],
        [1.0, 4.0, 2.0],
        [0.5, 3.0],
    );
    // T = I − (2/9) v vᵀ, v = (1, 2, 2): orthogonal and symmetric
    let v = [1.0, 2.0, 2.0];
    let t = Mat::from_fn(3, 3, |i, j| {
        let delta = if i == j { 1.0 } else { 0.0 };
        delta - 2.0 / 9.0 * v[i] * v[j]
    });
    let th: f64 = 0.7;
    let s = mat![[th.cos(), -th.sin()], [th.sin(), th.cos()]];
    let bd = mat![[b_d[0], 0.0], [0.0, b_d[1]], [0.0, 0.0]];
    let a = &t * diag(&a_d) * t.transpose();
    let b = &t * &bd * s.transpose();
    let q = &t * diag(&q_d) * t.transpose();
    let r = &s * diag(&r_d) * s.transpose();
    let p_d: Vec<f64> = (0..3)
        .map(|i| scalar_dare(a_d[i], b_d[i], q_d[i], if i < 2 { r_d[i] } else { 1.0 }))
        .collect();
    assert!((p_d[2] - 2.0 / (1.0 - 0.64)).abs() < 1e-14);
    let k_d = Mat::from_fn(2, 3, |i, j| {
        if i == j {
            a_d[i] * b_d[i] * p_d[i] / (r_d[i] + b_d[i] * b_d[i] * p_d[i])
        } else {
            0.0
        }
    });
    let x = &t * diag(&p_d) * t.transpose();
    let k = &s * &k_d * t.transpose();
    let sol = solve(&a, &b, &q, &r);
    check(&sol, &x, 1e-12);
    assert!(rel(sol.k.as_ref(), k.as_ref()) < 1e-12);
    // closed-loop eigenvalues a r/(r + b²p) per controlled mode and 0.8
    let expected = (0..2)
        .map(|i| (a_d[i] * r_d[i] / (r_d[i] + b_d[i] * b_d[i] * p_d[i])).abs())
        .fold(0.8_f64, f64::max);
    assert!((sol.spectral_radius - expected).abs() < 1e-12);
}

/// A = 0: P = Q and K = 0 for any B and R.
#[test]
fn zero_a_gives_q() {
    let a = Mat::<f64>::zeros(3, 3);
    let b = mat![[1.0], [-2.0], [0.5]];
    let q = mat![[2.0, 1.0, 0.0], [1.0, 2.0, 1.0], [0.0, 1.0, 2.0]];
    let sol = solve(&a, &b, &q, &mat![[0.3]]);
    check(&sol, &q, 1e-14);
    assert!(sol.k.norm_max() < 1e-14);
    assert!(sol.spectral_radius < 1e-14);
}

#[test]
fn unstabilizable_is_an_error() {
    let a = mat![[2.0, 0.0], [0.0, 0.5]];
    let b = mat![[0.0], [1.0]];
    let q = Mat::<f64>::identity(2, 2);
    let r = mat![[1.0]];
    let err = solve_dare(
        a.as_ref(),
        b.as_ref(),
        q.as_ref(),
        r.as_ref(),
        &DareSettings::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            RiccatiError::Diverged { .. }
                | RiccatiError::NoConvergence { .. }
                | RiccatiError::NotStabilizing { .. }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("stabiliz"), "{err}");
}

/// A = 2, B = 1, Q = 0: the iteration converges to the non-stabilizing P = 0 (K = 0, closed
/// loop 2); the stabilizing P = 3 is not a limit of the doubling iteration from H₀ = Q = 0.
#[test]
fn undetectable_unstable_mode_is_an_error() {
    let err = solve_dare(
        mat![[2.0]].as_ref(),
        mat![[1.0]].as_ref(),
        mat![[0.0]].as_ref(),
        mat![[1.0]].as_ref(),
        &DareSettings::default(),
    )
    .unwrap_err();
    match err {
        RiccatiError::NotStabilizing { spectral_radius } => {
            assert!((spectral_radius - 2.0).abs() < 1e-12)
        }
        other => panic!("unexpected {other}"),
    }
}

/// A marginally stable uncontrollable mode (A = 1, B = 0, Q = 1): H doubles each step, no
/// convergence within the cap, no hang.
#[test]
fn uncontrollable_marginal_mode_is_an_error() {
    let err = solve_dare(
        mat![[1.0]].as_ref(),
        mat![[0.0]].as_ref(),
        mat![[1.0]].as_ref(),
        mat![[1.0]].as_ref(),
        &DareSettings::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            RiccatiError::NoConvergence { .. } | RiccatiError::Diverged { .. }
        ),
        "{err}"
    );
}

#[test]
fn invalid_inputs_are_errors() {
    let s = DareSettings::default();
    let i2 = Mat::<f64>::identity(2, 2);
    let b = mat![[0.0], [1.0]];
    let r = mat![[1.0]];
    let run = |a: &Mat<f64>, b: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: &DareSettings| {
        solve_dare(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), s).unwrap_err()
    };
    assert!(matches!(
        run(&mat![[1.0, 0.0]], &b, &i2, &r, &s),
        RiccatiError::Dimension { what: "A", .. }
    ));
    assert!(matches!(
        run(&i2, &mat![[1.0]], &i2, &r, &s),
        RiccatiError::Dimension { what: "B", .. }
    ));
    assert!(matches!(
        run(&i2, &b, &i2, &i2, &s),
        RiccatiError::Dimension { what: "R", .. }
    ));
    let mut nan_a = i2.clone();
    nan_a[(1, 0)] = f64::NAN;
    assert!(matches!(
        run(&nan_a, &b, &i2, &r, &s),
        RiccatiError::NonFinite {
            what: "A",
            row: 1,
            col: 0
        }
    ));
    assert!(matches!(
        run(&i2, &b, &i2, &mat![[f64::INFINITY]], &s),
        RiccatiError::NonFinite { what: "R", .. }
    ));
    assert!(matches!(
        run(&i2, &b, &i2, &mat![[-1.0]], &s),
        RiccatiError::RNotPositiveDefinite { .. }
    ));
    assert!(matches!(
        run(&i2, &b, &i2, &mat![[0.0]], &s),
        RiccatiError::RNotPositiveDefinite { .. }
    ));
    let b2 = Mat::<f64>::identity(2, 2);
    assert!(matches!(
        run(&i2, &b2, &i2, &mat![[1.0, 0.5], [0.0, 1.0]], &s),
        RiccatiError::RNotPositiveDefinite { .. }
    ));
    assert!(matches!(
        run(&i2, &b, &mat![[1.0, 0.5], [0.0, 1.0]], &r, &s),
        RiccatiError::QNotSymmetric { .. }
    ));
    match run(&i2, &b, &mat![[1.0, 2.0], [2.0, 1.0]], &r, &s) {
        RiccatiError::QNotPositiveSemidefinite { min_eigenvalue } => {
            assert!((min_eigenvalue + 1.0).abs() < 1e-12)
        }
        other => panic!("unexpected {other}"),
    }
    assert!(matches!(
        run(&i2, &b, &diag(&[1.0, -1e-3]), &r, &s),
        RiccatiError::QNotPositiveSemidefinite { .. }
    ));
    let bad = DareSettings {
        tolerance: f64::NAN,
        ..s
    };
    assert!(matches!(
        run(&i2, &b, &i2, &r, &bad),
        RiccatiError::InvalidParameter {
            what: "tolerance",
            ..
        }
    ));
}

#[test]
fn empty_state_space_is_trivial() {
    let e = Mat::<f64>::zeros(0, 0);
    let sol = solve_dare(
        e.as_ref(),
        Mat::<f64>::zeros(0, 1).as_ref(),
        e.as_ref(),
        mat![[1.0]].as_ref(),
        &DareSettings::default(),
    )
    .unwrap();
    assert_eq!((sol.p.shape(), sol.k.shape()), ((0, 0), (1, 0)));
    assert!(sol.closed_loop_eigenvalues.is_empty());
}
