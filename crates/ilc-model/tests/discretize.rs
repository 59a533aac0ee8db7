//! Discretization claims: ZOH equals the closed forms of the matrix exponential, forward Euler
//! is forward, and every branch of the Padé scaling-and-squaring `expm` is exact to round-off.
mod common;

use common::{max_abs, rel_diff, seed_zoh};
use faer::linalg::solvers::DenseSolveCore;
use faer::{mat, Mat};
use ilc_model::{expm, Discretization, StateSpace, TimeDomain};

/// Relative tolerance of the closed-form comparisons.
const TIGHT: f64 = 1e-12;

fn continuous(a: Mat<f64>, b: Mat<f64>) -> StateSpace {
    let n = a.nrows();
    StateSpace::new(a, b, Mat::identity(n, n), None, TimeDomain::Continuous).unwrap()
}

#[test]
fn zoh_double_integrator_matches_closed_form() {
    // Per axis A_d = [[1, m·dt], [0, 1]], B_d = [[m·dt²/2], [dt]]. The larger dt push the
    // augmented matrix [[A B]; [0 0]]·dt through every Padé branch, scaling included.
    for &(m, dt) in &[
        (1.0, 0.05),
        (0.8, 0.05),
        (1.0, 0.001),
        (0.8, 0.01),
        (1.0, 0.2),
        (0.8, 1.0),
        (2.5, 2.0),
        (3.0, 10.0),
    ] {
        let d = seed_zoh(m, dt);
        let mut a_exact = Mat::<f64>::identity(4, 4);
        a_exact[(0, 1)] = m * dt;
        a_exact[(2, 3)] = m * dt;
        let mut b_exact = Mat::<f64>::zeros(4, 2);
        b_exact[(0, 0)] = m * dt * dt / 2.0;
        b_exact[(1, 0)] = dt;
        b_exact[(2, 1)] = m * dt * dt / 2.0;
        b_exact[(3, 1)] = dt;
        let ea = rel_diff(d.a(), a_exact.as_ref());
        let eb = rel_diff(d.b(), b_exact.as_ref());
        assert!(ea < TIGHT, "A_d, m = {m}, dt = {dt}: rel. error {ea:e}");
        assert!(eb < TIGHT, "B_d, m = {m}, dt = {dt}: rel. error {eb:e}");
        assert_eq!(d.dt(), Some(dt));
        assert!(rel_diff(d.c(), StateSpace::double_integrator_2d(m).unwrap().c()) < TIGHT);
    }
}

/// e^{A t} of ẍ + 2ζω ẋ + ω² x = u (state [x, ẋ]) in the underdamped case 0 ≤ ζ < 1.
fn oscillator_exp(omega: f64, zeta: f64, t: f64) -> Mat<f64> {
    let sigma = zeta * omega;
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    let (s, c, e) = ((wd * t).sin(), (wd * t).cos(), (-sigma * t).exp());
    mat![
        [e * (c + sigma / wd * s), e * s / wd],
        [-e * omega * omega / wd * s, e * (c - sigma / wd * s)],
    ]
}

#[test]
fn zoh_damped_oscillator_matches_closed_form() {
    // A non-nilpotent plant: A = [[0, 1], [−ω², −2ζω]], B = [0; 1].
    for &(omega, zeta, dt) in &[
        (2.0, 0.3, 0.05),
        (2.0, 0.3, 0.5),
        (2.0, 0.3, 2.0),
        (1.0, 0.0, 0.7),
        (10.0, 0.05, 1.0),
        (5.0, 0.9, 0.3),
    ] {
        let a = mat![[0.0, 1.0], [-omega * omega, -2.0 * zeta * omega]];
        let d = continuous(a, mat![[0.0], [1.0]])
            .discretize(dt, Discretization::ZeroOrderHold)
            .unwrap();
        let ad = oscillator_exp(omega, zeta, dt);
        // B_d = A⁻¹ (e^{A dt} − I) B with A⁻¹ = [[−2ζω, −1], [ω², 0]] / ω².
        let w2 = omega * omega;
        let a_inv = mat![[-2.0 * zeta * omega / w2, -1.0 / w2], [1.0, 0.0]];
        let em_i = mat![
            [ad[(0, 0)] - 1.0, ad[(0, 1)]],
            [ad[(1, 0)], ad[(1, 1)] - 1.0]
        ];
        let bd = &a_inv * &em_i * mat![[0.0], [1.0]];
        let ea = rel_diff(d.a(), ad.as_ref());
        let eb = rel_diff(d.b(), bd.as_ref());
        assert!(
            ea < TIGHT,
            "A_d, ω = {omega}, ζ = {zeta}, dt = {dt}: {ea:e}"
        );
        assert!(
            eb < TIGHT,
            "B_d, ω = {omega}, ζ = {zeta}, dt = {dt}: {eb:e}"
        );
    }
}

#[test]
fn zoh_scalar_matches_exponential() {
    // ẋ = a x + b u: A_d = e^{a dt}, B_d = (e^{a dt} − 1)/a · b.
    let b = 1.7;
    for &a in &[-30.0, -3.0, -0.1, 1e-6, 0.5, 2.0] {
        for &dt in &[0.01, 0.05, 0.3, 1.0, 4.0] {
            let d = continuous(mat![[a]], mat![[b]])
                .discretize(dt, Discretization::ZeroOrderHold)
                .unwrap();
            let ad = (a * dt).exp();
            let bd = (a * dt).exp_m1() / a * b;
            let ea = (d.a()[(0, 0)] - ad).abs() / ad;
            let eb = (d.b()[(0, 0)] - bd).abs() / bd.abs();
            assert!(ea < TIGHT, "A_d, a = {a}, dt = {dt}: {ea:e}");
            assert!(eb < TIGHT, "B_d, a = {a}, dt = {dt}: {eb:e}");
        }
    }
}

fn rotation_generator(theta: f64) -> Mat<f64> {
    mat![[0.0, -theta], [theta, 0.0]]
}

#[test]
fn expm_large_rotation_uses_scaling_and_squaring() {
    // ‖θ J‖₁ = θ = 30 > θ_13 ≈ 5.37: three squarings of the degree-13 approximant.
    for &theta in &[30.0, 100.0, 1000.0] {
        let e = expm(rotation_generator(theta).as_ref()).unwrap();
        let (s, c) = theta.sin_cos();
        let exact = mat![[c, -s], [s, c]];
        // Rotation by θ loses about θ·eps to the squarings (the angle's own round-off).
        let err = rel_diff(e.as_ref(), exact.as_ref());
        assert!(err < 1e-15 * theta.max(10.0), "θ = {theta}: {err:e}");
    }
}

#[test]
fn expm_diagonalizable_with_negative_eigenvalues() {
    // A = V diag(λ) V⁻¹ with explicit inverses, λ including −20; e^A = V diag(e^λ) V⁻¹.
    let cases: [(Mat<f64>, Mat<f64>, Vec<f64>); 3] = [
        (
            mat![[1.0, 2.0, 0.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]],
            mat![[1.0, -2.0, 6.0], [0.0, 1.0, -3.0], [0.0, 0.0, 1.0]],
            vec![-20.0, -1.0, 0.5],
        ),
        (
            mat![[2.0, 1.0], [1.0, 1.0]],
            mat![[1.0, -1.0], [-1.0, 2.0]],
            vec![-20.0, 0.3],
        ),
        (
            mat![[1.0, 1.0], [0.0, 1.0]],
            mat![[1.0, -1.0], [0.0, 1.0]],
            vec![-0.005, 0.002],
        ),
    ];
    for (v, v_inv, lambda) in cases {
        let n = lambda.len();
        let eye = &v * &v_inv;
        assert!(rel_diff(eye.as_ref(), Mat::<f64>::identity(n, n).as_ref()) < 1e-15);
        let a = &v * Mat::from_fn(n, n, |i, j| if i == j { lambda[i] } else { 0.0 }) * &v_inv;
        let exact =
            &v * Mat::from_fn(n, n, |i, j| if i == j { lambda[i].exp() } else { 0.0 }) * &v_inv;
        let e = expm(a.as_ref()).unwrap();
        let err = rel_diff(e.as_ref(), exact.as_ref());
        assert!(err < 1e-13, "λ = {lambda:?}: rel. error {err:e}");
    }
}

#[test]
fn expm_every_pade_branch_matches_closed_forms() {
    // 1-norms just below θ_3, θ_5, θ_7, θ_9, θ_13 and above them (with and without
    // squarings), each against three independent closed forms: rotation, hyperbolic rotation
    // and a Jordan block e^{[[λ, μ], [0, λ]]} = e^λ [[1, μ], [0, 1]]. The relative condition
    // number of e^A is about ‖A‖, so the tolerance grows with the norm (a few eps·‖A‖).
    for &norm in &[
        1e-8_f64, 0.0149, 0.02, 0.25, 0.3, 0.95, 1.0, 2.09, 2.2, 5.3, 5.4, 8.0, 20.0,
    ] {
        let tol = 8e-15 * norm.max(1.0);
        let (s, c) = norm.sin_cos();
        let rot = expm(rotation_generator(norm).as_ref()).unwrap();
        let err = rel_diff(rot.as_ref(), mat![[c, -s], [s, c]].as_ref());
        assert!(err < tol, "rotation, ‖·‖₁ = {norm}: {err:e}");

        let hyp = expm(mat![[0.0, norm], [norm, 0.0]].as_ref()).unwrap();
        let (sh, ch) = (norm.sinh(), norm.cosh());
        let err = rel_diff(hyp.as_ref(), mat![[ch, sh], [sh, ch]].as_ref());
        assert!(err < tol, "hyperbolic, ‖·‖₁ = {norm}: {err:e}");

        let (lambda, mu) = (-0.6 * norm, 0.4 * norm);
        let jordan = expm(mat![[lambda, mu], [0.0, lambda]].as_ref()).unwrap();
        let el = lambda.exp();
        let err = rel_diff(jordan.as_ref(), mat![[el, el * mu], [0.0, el]].as_ref());
        assert!(err < tol, "Jordan, ‖·‖₁ = {norm}: {err:e}");
    }
}

#[test]
fn expm_of_zero_and_nilpotent_is_exact() {
    let e = expm(Mat::<f64>::zeros(3, 3).as_ref()).unwrap();
    assert!(rel_diff(e.as_ref(), Mat::<f64>::identity(3, 3).as_ref()) < 1e-16);
    // N³ = 0: e^N = I + N + N²/2.
    let n = mat![[0.0, 1.0, 2.0], [0.0, 0.0, 3.0], [0.0, 0.0, 0.0]];
    let exact = mat![[1.0, 1.0, 3.5], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]];
    let e = expm(n.as_ref()).unwrap();
    assert!(rel_diff(e.as_ref(), exact.as_ref()) < 1e-15);
    assert_eq!(expm(Mat::<f64>::zeros(0, 0).as_ref()).unwrap().nrows(), 0);
}

#[test]
fn forward_euler_is_forward_not_backward() {
    // A_d = I + A dt and B_d = B dt exactly; backward Euler would give (I − A dt)⁻¹.
    let a = mat![[-2.0, 1.0], [0.5, -3.0]];
    let b = mat![[1.0], [2.0]];
    let dt = 0.1;
    let d = continuous(a.clone(), b.clone())
        .discretize(dt, Discretization::ForwardEuler)
        .unwrap();
    let forward = Mat::from_fn(2, 2, |i, j| f64::from(u8::from(i == j)) + a[(i, j)] * dt);
    assert!(common::max_abs_diff(d.a(), forward.as_ref()) <= 1e-16);
    assert!(common::max_abs_diff(d.b(), (&b * faer::Scale(dt)).as_ref()) <= 1e-16);
    let backward = Mat::from_fn(2, 2, |i, j| f64::from(u8::from(i == j)) - a[(i, j)] * dt)
        .partial_piv_lu()
        .inverse();
    assert!(common::max_abs_diff(d.a(), backward.as_ref()) > 1e-2);

    // Scalar: 1 + a dt = 0.8, not 1 / (1 − a dt) = 0.8333….
    let s = continuous(mat![[-2.0]], mat![[1.0]])
        .discretize(0.1, Discretization::ForwardEuler)
        .unwrap();
    assert!((s.a()[(0, 0)] - 0.8).abs() < 1e-15);
    assert!((s.b()[(0, 0)] - 0.1).abs() < 1e-17);
    assert!((s.a()[(0, 0)] - 1.0 / 1.2).abs() > 1e-2);
}

#[test]
fn forward_euler_double_integrator_has_relative_degree_two() {
    // C·B_d = C·B·dt = 0, so r = 2: the window is y_2 … y_{N+1} and the diagonal blocks are
    // C A_d B_d = C A B dt² = m dt² I, making G invertible.
    for &(m, dt) in &[(1.0, 0.05), (0.8, 0.05), (1.3, 0.2)] {
        let d = StateSpace::double_integrator_2d(m)
            .unwrap()
            .discretize(dt, Discretization::ForwardEuler)
            .unwrap();
        let cb = d.c() * d.b();
        assert!(max_abs(cb.as_ref()) <= 0.0, "C·B_d must vanish exactly");
        assert_eq!(d.relative_degree().unwrap(), 2);
        let n_steps = 40;
        let lifted = ilc_model::DenseLifted::new(&d, n_steps, &[0.0; 4]).unwrap();
        assert_eq!(lifted.window().relative_degree, 2);
        assert!(lifted.window().is_shifted());
        assert_eq!(lifted.window().first_step(), 2);
        let g = lifted.matrix();
        let diag = Mat::<f64>::identity(2, 2) * faer::Scale(m * dt * dt);
        for k in 0..n_steps {
            let block = g.submatrix(2 * k, 2 * k, 2, 2);
            assert!(rel_diff(block, diag.as_ref()) < 1e-14, "block {k}");
        }
        let sv = g.singular_values().unwrap();
        let (smax, smin) = (sv[0], sv[sv.len() - 1]);
        assert!(
            smin > 1e-10 * smax,
            "G must be invertible: σ_min/σ_max = {}",
            smin / smax
        );
        // The ZOH model keeps r = 1 (C·B_d = m dt²/2 · I ≠ 0).
        let zoh = seed_zoh(m, dt);
        assert_eq!(zoh.relative_degree().unwrap(), 1);
    }
}
