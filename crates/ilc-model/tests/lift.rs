//! Lifting claims: y = G u + d equals simulation, both operators are adjoint-consistent and
//! agree with each other, G is causal (block lower-triangular), D ≠ 0 lifts with r = 0.
mod common;

use common::{
    dot, matvec, max_abs, norm2, random_stable_plant, rel_diff, seed_zoh, simulated_window,
    vec_max_abs, vec_max_abs_diff, Rng, EPS,
};
use faer::{mat, Mat};
use ilc_model::{
    DenseLifted, Discretization, LiftedOperator, OutputWindow, StateSpace, StateSpaceLifted,
    TimeDomain,
};

/// Plants covering r = 0, 1, 2 and the seed.
fn plants() -> Vec<(&'static str, StateSpace)> {
    let mut rng = Rng::new(7);
    let euler = StateSpace::double_integrator_2d(0.8)
        .unwrap()
        .discretize(0.05, Discretization::ForwardEuler)
        .unwrap();
    vec![
        ("seed nominal", seed_zoh(1.0, 0.05)),
        ("seed actual", seed_zoh(0.8, 0.05)),
        ("forward Euler, r = 2", euler),
        (
            "random, r = 1",
            random_stable_plant(&mut rng, 4, 2, 3, 0.95, false),
        ),
        (
            "random with D, r = 0",
            random_stable_plant(&mut rng, 3, 2, 2, 0.9, true),
        ),
        (
            "random SISO",
            random_stable_plant(&mut rng, 5, 1, 1, 0.99, false),
        ),
    ]
}

#[test]
fn dense_lifting_equals_simulation_from_nonzero_x0() {
    let mut rng = Rng::new(11);
    for (name, sys) in plants() {
        for n_steps in [1, 2, 17, 60] {
            let x0 = rng.vec(sys.n_states());
            let u = rng.vec(n_steps * sys.n_inputs());
            let lifted = DenseLifted::new(&sys, n_steps, &x0).unwrap();
            let r = lifted.window().relative_degree;
            let mut y = vec![0.0; lifted.n_outputs()];
            lifted.apply(&u, &mut y).unwrap();
            for (yi, di) in y.iter_mut().zip(lifted.free_response()) {
                *yi += di;
            }
            let sim = simulated_window(&sys, &x0, &u, r);
            let err = vec_max_abs_diff(&y, &sim) / vec_max_abs(&sim);
            assert!(err < 1e-12, "{name}, N = {n_steps}: rel. error {err:e}");
            // The free response alone is the simulation with u = 0.
            let free = simulated_window(&sys, &x0, &vec![0.0; u.len()], r);
            assert!(vec_max_abs_diff(lifted.free_response(), &free) <= 1e-14 * vec_max_abs(&free));
        }
    }
}

#[test]
fn matrix_free_lifting_equals_simulation_from_nonzero_x0() {
    let mut rng = Rng::new(12);
    for (name, sys) in plants() {
        let n_steps = 45;
        let x0 = rng.vec(sys.n_states());
        let u = rng.vec(n_steps * sys.n_inputs());
        let lifted = StateSpaceLifted::new(&sys, n_steps, &x0).unwrap();
        let mut y = vec![0.0; lifted.n_outputs()];
        lifted.apply(&u, &mut y).unwrap();
        for (yi, di) in y.iter_mut().zip(lifted.free_response()) {
            *yi += di;
        }
        let sim = simulated_window(&sys, &x0, &u, lifted.window().relative_degree);
        let err = vec_max_abs_diff(&y, &sim) / vec_max_abs(&sim);
        assert!(err < 1e-12, "{name}: rel. error {err:e}");
    }
}

/// |⟨G u, e⟩ − ⟨u, Gᵀ e⟩| against a tolerance of eps·N·‖G‖_F‖u‖‖e‖ (up to a constant).
fn check_adjoint(op: &dyn LiftedOperator, u: &[f64], e: &[f64], g_norm: f64, what: &str) {
    let mut gu = vec![0.0; op.n_outputs()];
    let mut gte = vec![0.0; op.n_inputs()];
    op.apply(u, &mut gu).unwrap();
    op.apply_transpose(e, &mut gte).unwrap();
    let (lhs, rhs) = (dot(&gu, e), dot(u, &gte));
    let tol = 16.0 * EPS * u.len() as f64 * g_norm * norm2(u) * norm2(e);
    assert!(
        (lhs - rhs).abs() <= tol,
        "{what}: ⟨Gu, e⟩ = {lhs}, ⟨u, Gᵀe⟩ = {rhs}, tol {tol:e}"
    );
}

#[test]
fn adjoint_identity_holds_for_both_operators() {
    let mut rng = Rng::new(13);
    for (name, sys) in plants() {
        for n_steps in [1, 9, 50] {
            let dense = DenseLifted::new(&sys, n_steps, &vec![0.0; sys.n_states()]).unwrap();
            let free = StateSpaceLifted::new(&sys, n_steps, &vec![0.0; sys.n_states()]).unwrap();
            let g_norm = common::norm_fro(dense.matrix());
            for _ in 0..3 {
                let u = rng.vec(dense.n_inputs());
                let e = rng.vec(dense.n_outputs());
                check_adjoint(
                    &dense,
                    &u,
                    &e,
                    g_norm,
                    &format!("dense, {name}, N = {n_steps}"),
                );
                check_adjoint(
                    &free,
                    &u,
                    &e,
                    g_norm,
                    &format!("matrix-free, {name}, N = {n_steps}"),
                );
            }
        }
    }
}

#[test]
fn matrix_free_products_equal_dense_products() {
    let mut rng = Rng::new(14);
    for (name, sys) in plants() {
        let n_steps = 64;
        let x0 = vec![0.0; sys.n_states()];
        let dense = DenseLifted::new(&sys, n_steps, &x0).unwrap();
        let free = StateSpaceLifted::new(&sys, n_steps, &x0).unwrap();
        assert_eq!(dense.window(), free.window());
        assert_eq!(
            (dense.n_inputs(), dense.n_outputs()),
            (free.n_inputs(), free.n_outputs())
        );
        let u = rng.vec(dense.n_inputs());
        let e = rng.vec(dense.n_outputs());
        let (mut y1, mut y2) = (vec![0.0; dense.n_outputs()], vec![0.0; dense.n_outputs()]);
        dense.apply(&u, &mut y1).unwrap();
        free.apply(&u, &mut y2).unwrap();
        let tol = 16.0 * EPS * n_steps as f64 * max_abs(dense.matrix()) * norm2(&u).max(1.0);
        assert!(vec_max_abs_diff(&y1, &y2) <= tol, "apply, {name}");
        let (mut g1, mut g2) = (vec![0.0; dense.n_inputs()], vec![0.0; dense.n_inputs()]);
        dense.apply_transpose(&e, &mut g1).unwrap();
        free.apply_transpose(&e, &mut g2).unwrap();
        assert!(vec_max_abs_diff(&g1, &g2) <= tol, "apply_transpose, {name}");
        // Gᵀ e also equals the explicit transpose product.
        let gt = dense.matrix().transpose().to_owned();
        assert!(vec_max_abs_diff(&g1, &matvec(gt.as_ref(), &e)) <= tol);
        // Outputs are overwritten, not accumulated.
        let mut y3 = vec![1e3; dense.n_outputs()];
        free.apply(&u, &mut y3).unwrap();
        assert!(
            vec_max_abs_diff(&y2, &y3) <= 0.0,
            "apply must overwrite, {name}"
        );
        let mut g3 = vec![-7.0; dense.n_inputs()];
        free.apply_transpose(&e, &mut g3).unwrap();
        assert!(
            vec_max_abs_diff(&g2, &g3) <= 0.0,
            "apply_transpose must overwrite, {name}"
        );
    }
}

#[test]
fn matrix_free_to_dense_equals_dense_matrix() {
    for (name, sys) in plants() {
        for n_steps in [1, 30] {
            let x0 = vec![0.0; sys.n_states()];
            let dense = DenseLifted::new(&sys, n_steps, &x0).unwrap();
            let free = StateSpaceLifted::new(&sys, n_steps, &x0).unwrap();
            let from_free = free.to_dense();
            let err = rel_diff(from_free.as_ref(), dense.matrix());
            assert!(err < 1e-13, "{name}, N = {n_steps}: {err:e}");
            assert!(rel_diff(dense.to_dense().as_ref(), dense.matrix()) <= 0.0);
        }
    }
}

#[test]
fn lifted_g_is_block_lower_triangular_toeplitz() {
    for (name, sys) in plants() {
        let n_steps = 25;
        let dense = DenseLifted::new(&sys, n_steps, &vec![0.0; sys.n_states()]).unwrap();
        let (p, m) = dense.block();
        assert_eq!((p, m), (sys.n_outputs(), sys.n_inputs()));
        let r = dense.window().relative_degree;
        let markov = sys.markov_parameters(n_steps + r).unwrap();
        let g = dense.matrix();
        for i in 0..n_steps {
            for j in 0..n_steps {
                let block = g.submatrix(i * p, j * m, p, m);
                if j > i {
                    // Causality: u_j cannot affect y_{r+i} for j > i.
                    assert!(
                        max_abs(block) <= 0.0,
                        "{name}: block ({i}, {j}) above the diagonal"
                    );
                } else {
                    let h = &markov[i - j + r];
                    assert!(
                        common::max_abs_diff(block, h.as_ref()) <= 0.0,
                        "{name} ({i}, {j})"
                    );
                }
            }
        }
        // The first block of the window is a non-zero Markov parameter.
        assert!(max_abs(g.submatrix(0, 0, p, m)) > 0.0, "{name}");
    }
}

#[test]
fn seed_lifting_blocks_are_c_ad_pow_b() {
    // The spec's G: block (i, j) = C A_d^{i−j} B_d, with C B_d = dt²/2 · I on the diagonal.
    let dt = 0.05;
    let sys = seed_zoh(1.0, dt);
    let dense = DenseLifted::new(&sys, 30, &[0.0; 4]).unwrap();
    assert_eq!(dense.window().relative_degree, 1);
    assert!(!dense.window().is_shifted());
    let g = dense.matrix();
    for k in 0..30 {
        // Per axis C A_d^k B_d = m dt² (k + 1/2).
        let expected = Mat::<f64>::identity(2, 2) * faer::Scale(dt * dt * (k as f64 + 0.5));
        assert!(
            rel_diff(g.submatrix(2 * k, 0, 2, 2), expected.as_ref()) < 1e-13,
            "k = {k}"
        );
    }
}

#[test]
fn feedthrough_plant_lifts_with_d_on_the_diagonal() {
    let d = mat![[0.5, -1.0], [2.0, 0.25]];
    let sys = StateSpace::new(
        mat![[0.5, 0.1], [0.0, -0.3]],
        mat![[1.0, 0.0], [0.5, 1.0]],
        mat![[1.0, 0.0], [1.0, -1.0]],
        Some(d.clone()),
        TimeDomain::Discrete { dt: 0.1 },
    )
    .unwrap();
    assert_eq!(sys.relative_degree().unwrap(), 0);
    let n_steps = 12;
    let dense = DenseLifted::new(&sys, n_steps, &[0.0; 2]).unwrap();
    assert_eq!(dense.window().relative_degree, 0);
    assert_eq!(dense.window().first_step(), 0);
    assert!(dense.window().is_shifted());
    let cb = sys.c() * sys.b();
    for k in 0..n_steps {
        let diag = dense.matrix().submatrix(2 * k, 2 * k, 2, 2);
        assert!(
            common::max_abs_diff(diag, d.as_ref()) <= 0.0,
            "diagonal block {k}"
        );
        if k + 1 < n_steps {
            let sub = dense.matrix().submatrix(2 * (k + 1), 2 * k, 2, 2);
            assert!(rel_diff(sub, cb.as_ref()) < 1e-15, "sub-diagonal block {k}");
        }
    }
    let free = StateSpaceLifted::new(&sys, n_steps, &[0.0; 2]).unwrap();
    assert!(rel_diff(free.to_dense().as_ref(), dense.matrix()) < 1e-14);
}

#[test]
fn static_gain_plant_lifts_without_panicking() {
    // n = 0: y_k = D u_k. G = blockdiag(D); both operators must handle empty state.
    let d = mat![[2.0, 0.0], [1.0, -1.0]];
    let sys = StateSpace::new(
        Mat::zeros(0, 0),
        Mat::zeros(0, 2),
        Mat::zeros(2, 0),
        Some(d.clone()),
        TimeDomain::Discrete { dt: 0.1 },
    )
    .unwrap();
    assert_eq!(sys.relative_degree().unwrap(), 0);
    let sim = sys.simulate(&[], &[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!(sim.n_steps(), 2);
    assert!(vec_max_abs_diff(sim.output(1), &[6.0, -1.0]) <= 0.0);
    let n_steps = 5;
    let dense = DenseLifted::new(&sys, n_steps, &[]).unwrap();
    let free = StateSpaceLifted::new(&sys, n_steps, &[]).unwrap();
    assert!(rel_diff(free.to_dense().as_ref(), dense.matrix()) <= 0.0);
    let mut g = vec![0.0; 10];
    free.apply_transpose(&[1.0; 10], &mut g).unwrap();
    assert!(vec_max_abs_diff(&g, &[3.0, -1.0].repeat(5)) <= 0.0);
}

#[test]
fn from_matrix_wraps_a_measured_g() {
    let sys = seed_zoh(1.0, 0.05);
    let dense = DenseLifted::new(&sys, 10, &[0.0; 4]).unwrap();
    let wrapped = DenseLifted::from_matrix(dense.matrix().to_owned(), dense.window()).unwrap();
    assert_eq!(wrapped.block(), (2, 2));
    assert!(vec_max_abs(wrapped.free_response()) <= 0.0);
    assert!(rel_diff(wrapped.matrix(), dense.matrix()) <= 0.0);
}

#[test]
fn output_window_indices() {
    let w = OutputWindow {
        n_steps: 200,
        relative_degree: 1,
    };
    assert_eq!((w.first_step(), w.step(0), w.step(199)), (1, 1, 200));
    assert!(!w.is_shifted());
}

#[test]
fn public_types_are_send_and_sync() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<StateSpace>();
    assert_send_sync::<DenseLifted>();
    assert_send_sync::<StateSpaceLifted>();
    assert_send_sync::<ilc_model::ModelError>();
    assert_send_sync::<ilc_model::Contraction>();
    assert_send_sync::<ilc_model::Reference>();
    assert_send_sync::<Box<dyn LiftedOperator>>();
}
