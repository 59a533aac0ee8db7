//! Tests of the DARE solver and the ILC-LQR gain against independent closed forms.
#![allow(non_snake_case)]

use faer::linalg::solvers::Solve;
use faer::{mat, Mat, MatRef};
use ilc_laws::riccati::{
    ilc_lqr_gain, ilc_lqr_gain_dare, ilc_lqr_modal_factors, kronecker_identity_factor, solve_dare,
    DareSettings, DareSolution, RiccatiError,
};
use ilc_model::{DenseLifted, Discretization, StateSpace};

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
    let g = Mat::<f64>::identity(3, 3);
    assert!(matches!(
        ilc_lqr_gain(g.as_ref(), 0.0, 1.0),
        Err(RiccatiError::InvalidParameter { what: "q", .. })
    ));
    assert!(matches!(
        ilc_lqr_gain(g.as_ref(), 1.0, f64::NAN),
        Err(RiccatiError::InvalidParameter { what: "r", .. })
    ));
    assert!(matches!(
        ilc_lqr_gain_dare(g.as_ref(), 1.0, -1.0, &s),
        Err(RiccatiError::InvalidParameter { what: "r", .. })
    ));
}

/// More error directions than inputs, or a rank-deficient G: no stabilizing solution.
#[test]
fn ilc_rank_deficient_g_is_an_error() {
    let tall = Mat::from_fn(4, 3, |i, j| if i == j { 1.0 } else { 0.0 });
    assert!(matches!(
        ilc_lqr_gain(tall.as_ref(), 1.0, 1.0),
        Err(RiccatiError::RankDeficient { .. })
    ));
    let singular = mat![[1.0, 2.0], [2.0, 4.0]];
    assert!(matches!(
        ilc_lqr_gain(singular.as_ref(), 1.0, 1.0),
        Err(RiccatiError::RankDeficient { .. })
    ));
    assert!(matches!(
        ilc_lqr_modal_factors(singular.as_ref(), 1.0, 1.0),
        Err(RiccatiError::RankDeficient { .. })
    ));
    let mut nan = Mat::<f64>::identity(2, 2);
    nan[(0, 1)] = f64::NAN;
    assert!(matches!(
        ilc_lqr_gain(nan.as_ref(), 1.0, 1.0),
        Err(RiccatiError::NonFinite { what: "G", .. })
    ));
    // the general path reports the uncontrollable direction too
    assert!(ilc_lqr_gain_dare(tall.as_ref(), 1.0, 1.0, &DareSettings::default()).is_err());
}

/// Deterministic pseudo-random numbers in (−1, 1).
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// ILC structure, scalar closed form: G = g·I gives p = q/2 + sqrt(q²/4 + q r/g²) and
/// K = −g p/(r + g² p)·I (independent of the SVD).
#[test]
fn ilc_scalar_multiple_of_identity() {
    let (gv, q, r): (f64, f64, f64) = (-0.3, 10.0, 0.1);
    let g = Mat::from_fn(6, 6, |i, j| if i == j { gv } else { 0.0 });
    let p = q / 2.0 + (q * q / 4.0 + q * r / (gv * gv)).sqrt();
    let k = -gv * p / (r + gv * gv * p);
    let lqr = ilc_lqr_gain(g.as_ref(), q, r).unwrap();
    assert_eq!(lqr.block_size(), 6);
    let k_exp = Mat::from_fn(6, 6, |i, j| if i == j { k } else { 0.0 });
    assert!(rel(lqr.k(), k_exp.as_ref()) < 1e-14);
    let p_exp = Mat::from_fn(6, 6, |i, j| if i == j { p } else { 0.0 });
    assert!(rel(lqr.riccati_solution().as_ref(), p_exp.as_ref()) < 1e-14);
    for f in lqr.modal_factors() {
        assert!((f - r / (r + gv * gv * p)).abs() < 1e-15);
    }
}

/// Structured closed form vs the general DARE on a non-Kronecker square G, a Kronecker G and
/// a wide G (more inputs than outputs).
#[test]
fn ilc_structured_matches_general_dare() {
    let mut seed = 7;
    let n = 24;
    // lower-triangular Toeplitz with a decaying random impulse response (non-Kronecker)
    let h: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 {
                1.0
            } else {
                0.5 * lcg(&mut seed) / k as f64
            }
        })
        .collect();
    let g1 = Mat::from_fn(n, n, |i, j| if i >= j { h[i - j] } else { 0.0 });
    let gs = Mat::from_fn(8, 8, |_, _| lcg(&mut seed));
    let g2 = Mat::from_fn(24, 24, |i, j| {
        if i % 3 == j % 3 {
            gs[(i / 3, j / 3)]
        } else {
            0.0
        }
    });
    let g3 = Mat::from_fn(10, 16, |_, _| lcg(&mut seed));
    for (g, block) in [(g1, 1), (g2, 3), (g3, 1)] {
        let (q, r) = (10.0, 0.1);
        let fast = ilc_lqr_gain(g.as_ref(), q, r).unwrap();
        assert_eq!(fast.block_size(), block);
        let slow = ilc_lqr_gain_dare(g.as_ref(), q, r, &DareSettings::default()).unwrap();
        assert!(slow.relative_residual < 1e-12);
        assert!(rel(fast.k(), slow.k.as_ref()) < 1e-10);
        assert!(rel(fast.riccati_solution().as_ref(), slow.p.as_ref()) < 1e-10);
        // the closed-loop spectral radius is the largest modal factor
        assert!((fast.spectral_radius() - slow.spectral_radius).abs() < 1e-10);
        let f = ilc_lqr_modal_factors(g.as_ref(), q, r).unwrap();
        assert_eq!(f.len(), g.nrows());
        assert!((f[f.len() - 1] - slow.spectral_radius).abs() < 1e-10);
    }
}

fn seed_g(n: usize) -> Mat<f64> {
    let p = StateSpace::double_integrator_2d(1.0)
        .unwrap()
        .discretize(0.05, Discretization::ZeroOrderHold)
        .unwrap();
    let g = DenseLifted::new(&p, n, &[0.0; 4]).unwrap();
    g.matrix().to_owned()
}

/// Relative residual of the ILC DARE (A = I, B = −G, Q = qI, R = rI) at P, computed here
/// independently of the library: Q − P G (rI + GᵀPG)⁻¹ GᵀP = 0.
fn ilc_residual(g: MatRef<'_, f64>, p: MatRef<'_, f64>, q: f64, r: f64) -> f64 {
    let pg = p * g;
    let mut s = g.transpose() * &pg;
    for i in 0..s.nrows() {
        s[(i, i)] += r;
    }
    let x = s.partial_piv_lu().solve(pg.transpose());
    let term = &pg * &x;
    let qm = Mat::from_fn(p.nrows(), p.nrows(), |i, j| if i == j { q } else { 0.0 });
    (&qm - &term).norm_l2() / (qm.norm_l2() + term.norm_l2() + 2.0 * p.norm_l2())
}

#[test]
fn seed_n200_structured_vs_dare() {
    let (q, r) = (10.0, 0.1);
    let g = seed_g(200);
    assert_eq!(g.shape(), (400, 400));
    let (gs, p) = kronecker_identity_factor(g.as_ref()).expect("the seed G is G_s ⊗ I₂");
    assert_eq!((p, gs.nrows()), (2, 200));

    let fast = ilc_lqr_gain(g.as_ref(), q, r).unwrap();
    assert_eq!(fast.block_size(), 2);
    let slow = ilc_lqr_gain_dare(g.as_ref(), q, r, &DareSettings::default()).unwrap();
    let dk = rel(fast.k(), slow.k.as_ref());
    eprintln!(
        "seed N=200: ‖K_svd − K_dare‖_F/‖K_dare‖_F = {dk:e}, DARE residual {:e}, {} doubling + {} Newton steps, ρ = {}",
        slow.relative_residual, slow.iterations, slow.refinement_steps, slow.spectral_radius
    );
    assert!(dk < 1e-7, "K differs by {dk:e}");
    assert!(slow.relative_residual < 1e-12);

    // the structured P satisfies the DARE (residual computed independently)
    let p_fast = fast.riccati_solution();
    let res_fast = ilc_residual(g.as_ref(), p_fast.as_ref(), q, r);
    let res_slow = ilc_residual(g.as_ref(), slow.p.as_ref(), q, r);
    eprintln!("independent residuals: structured P {res_fast:e}, DARE P {res_slow:e}");
    assert!(res_fast < 1e-10 && res_slow < 1e-10);

    // modal factors: all in (0, 1), the largest one (smallest s) close to 1, and equal to the
    // spectral radius of the nominal closed loop I + G K computed by the general solver
    let f = fast.modal_factors();
    assert_eq!(f.len(), 400);
    assert!(f.iter().all(|&x| x > 0.0 && x < 1.0));
    let largest = f[f.len() - 1];
    let s = fast.singular_values();
    eprintln!(
        "largest modal factor {largest} (s_min = {:e}, s_max = {}), smallest {}",
        s[s.len() - 1],
        s[0],
        f[0]
    );
    assert!(largest > 0.9999 && largest < 1.0);
    assert!((largest - slow.spectral_radius).abs() < 1e-9);
    let f2 = ilc_lqr_modal_factors(g.as_ref(), q, r).unwrap();
    assert!(f.iter().zip(&f2).all(|(a, b)| (a - b).abs() < 1e-12));

    // independent check of the modal picture: I + G K is symmetric with singular values
    // equal to the modal factors
    let mut cl = g.as_ref() * fast.k();
    for i in 0..400 {
        cl[(i, i)] += 1.0;
    }
    let mut sv = cl.singular_values().unwrap();
    sv.sort_by(f64::total_cmp);
    let worst = sv
        .iter()
        .zip(&f)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "closed-loop singular values off by {worst:e}");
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
