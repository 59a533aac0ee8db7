//! Property tests over random stable plants (nalgebra style): lifting agrees with simulation,
//! both operators satisfy the adjoint identity, and the contraction certificate bounds the
//! inverse-model iteration.
mod common;

use common::{dot, norm2, norm_fro, simulated_window, vec_max_abs, vec_max_abs_diff, EPS};
use faer::prelude::*;
use faer::Mat;
use ilc_model::{
    contraction, DenseLifted, Discretization, LiftedOperator, StateSpace, StateSpaceLifted,
    TimeDomain,
};
use proptest::prelude::*;

/// A random discrete plant: n ∈ 1..5, m = p ∈ 1..3, A scaled to ‖A‖₂ ≤ ‖A‖_F = 0.9 (so
/// ρ(A) < 1), random B, C, optionally D.
#[derive(Debug, Clone)]
struct RandomPlant {
    n: usize,
    m: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Option<Vec<f64>>,
}

impl RandomPlant {
    fn build(&self, radius: f64) -> Option<StateSpace> {
        let (n, m) = (self.n, self.m);
        let raw = Mat::from_fn(n, n, |i, j| self.a[i * n + j]);
        let f = norm_fro(raw.as_ref());
        if f < 1e-3 {
            return None;
        }
        let a = Mat::from_fn(n, n, |i, j| raw[(i, j)] * radius / f);
        let b = Mat::from_fn(n, m, |i, j| self.b[i * m + j]);
        let c = Mat::from_fn(m, n, |i, j| self.c[i * n + j]);
        let d = self
            .d
            .as_ref()
            .map(|d| Mat::from_fn(m, m, |i, j| d[i * m + j]));
        StateSpace::new(a, b, c, d, TimeDomain::Discrete { dt: 0.1 }).ok()
    }
}

fn random_plant() -> impl Strategy<Value = RandomPlant> {
    (1usize..5, 1usize..3).prop_flat_map(|(n, m)| {
        let entries = |len| proptest::collection::vec(-1.0..1.0f64, len);
        (
            entries(n * n),
            entries(n * m),
            entries(m * n),
            proptest::option::weighted(0.3, entries(m * m)),
        )
            .prop_map(move |(a, b, c, d)| RandomPlant { n, m, a, b, c, d })
    })
}

/// A plant, a trial length N ≤ 50, x0 and u.
fn lifting_case() -> impl Strategy<Value = (RandomPlant, usize, Vec<f64>, Vec<f64>, Vec<f64>)> {
    (random_plant(), 1usize..=50).prop_flat_map(|(plant, n_steps)| {
        let (n, m) = (plant.n, plant.m);
        (
            Just(plant),
            Just(n_steps),
            proptest::collection::vec(-1.0..1.0f64, n),
            proptest::collection::vec(-1.0..1.0f64, n_steps * m),
            proptest::collection::vec(-1.0..1.0f64, n_steps * m),
        )
    })
}

/// A bound on ‖G‖₂ for ‖A‖₂ ≤ 0.9: ‖D‖ + ‖C‖‖B‖ / (1 − 0.9).
fn g_bound(sys: &StateSpace) -> f64 {
    norm_fro(sys.d()) + 10.0 * norm_fro(sys.c()) * norm_fro(sys.b())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn prop_lifting_agrees_with_simulation((plant, n_steps, x0, u, _e) in lifting_case()) {
        let sys = plant.build(0.9);
        prop_assume!(sys.as_ref().is_some_and(|s| s.relative_degree().is_ok()));
        let sys = sys.unwrap();
        let dense = DenseLifted::new(&sys, n_steps, &x0).unwrap();
        let free = StateSpaceLifted::new(&sys, n_steps, &x0).unwrap();
        let sim = simulated_window(&sys, &x0, &u, dense.window().relative_degree);
        let scale = g_bound(&sys) * norm2(&u) + norm_fro(sys.c()) * norm2(&x0) + 1.0;
        let tol = 32.0 * EPS * (n_steps * (plant.n + plant.m)) as f64 * scale;
        for op in [&dense as &dyn LiftedOperator, &free] {
            let mut y = vec![0.0; op.n_outputs()];
            op.apply(&u, &mut y).unwrap();
            for (yi, di) in y.iter_mut().zip(dense.free_response()) {
                *yi += di;
            }
            let err = vec_max_abs_diff(&y, &sim);
            prop_assert!(err <= tol, "{op:?}: error {err:e} > tol {tol:e}");
        }
        prop_assert!(vec_max_abs_diff(dense.free_response(), free.free_response()) <= tol);
    }

    #[test]
    fn prop_adjoint_identity_for_both_operators((plant, n_steps, _x0, u, e) in lifting_case()) {
        let sys = plant.build(0.9);
        prop_assume!(sys.as_ref().is_some_and(|s| s.relative_degree().is_ok()));
        let sys = sys.unwrap();
        let x0 = vec![0.0; plant.n];
        let dense = DenseLifted::new(&sys, n_steps, &x0).unwrap();
        let free = StateSpaceLifted::new(&sys, n_steps, &x0).unwrap();
        let tol = 32.0 * EPS * (n_steps * (plant.n + plant.m)) as f64
            * g_bound(&sys) * norm2(&u) * norm2(&e);
        for op in [&dense as &dyn LiftedOperator, &free] {
            let (mut gu, mut gte) = (vec![0.0; op.n_outputs()], vec![0.0; op.n_inputs()]);
            op.apply(&u, &mut gu).unwrap();
            op.apply_transpose(&e, &mut gte).unwrap();
            let (lhs, rhs) = (dot(&gu, &e), dot(&u, &gte));
            prop_assert!((lhs - rhs).abs() <= tol, "{op:?}: {lhs} vs {rhs}, tol {tol:e}");
        }
    }

    #[test]
    fn prop_contraction_bounds_the_inverse_model_iteration(
        plant in random_plant(),
        n_steps in 1usize..=12,
        delta_a in proptest::collection::vec(-1.0..1.0f64, 16),
        delta_b in proptest::collection::vec(-1.0..1.0f64, 8),
        size in 0.0..0.5f64,
        seeds in proptest::collection::vec(proptest::collection::vec(-1.0..1.0f64, 24), 3),
    ) {
        let nominal = plant.build(0.9);
        prop_assume!(nominal.as_ref().is_some_and(|s| s.relative_degree().is_ok()));
        let nominal = nominal.unwrap();
        let (n, m) = (plant.n, plant.m);
        // The actual plant: A and B perturbed, same C and D.
        let a = Mat::from_fn(n, n, |i, j| nominal.a()[(i, j)] + size * 0.3 * delta_a[i * n + j]);
        let b = Mat::from_fn(n, m, |i, j| nominal.b()[(i, j)] * (1.0 + size * delta_b[i * m + j]));
        let actual = StateSpace::new(
            a, b, nominal.c().to_owned(), Some(nominal.d().to_owned()), TimeDomain::Discrete { dt: 0.1 },
        ).unwrap();
        let x0 = vec![0.0; n];
        let g_n = DenseLifted::new(&nominal, n_steps, &x0).unwrap();
        let r = g_n.window().relative_degree;
        prop_assume!(actual.relative_degree().ok() == Some(r));
        let g_a = DenseLifted::new(&actual, n_steps, &x0).unwrap();
        let Ok(c) = contraction(g_a.matrix(), g_n.matrix()) else {
            return Ok(()); // singular nominal: nothing is certified
        };
        // The certificate is only as accurate as the solves with G_n: skip ill-conditioned ones.
        prop_assume!(c.condition_number() < 1e6);
        prop_assert!(c.spectral_radius <= c.norm * (1.0 + 1e-9) + 1e-12);
        if c.norm < 1.0 {
            let lu = g_n.matrix().partial_piv_lu();
            let len = n_steps * m;
            for seed in &seeds {
                let mut e: Vec<f64> = (0..len).map(|i| seed[i % seed.len()] + 0.01 * i as f64).collect();
                for _ in 0..4 {
                    // e_{k+1} = (I − G_a G_n⁻¹) e_k, with G_n⁻¹ e from the LU factors.
                    let du = lu.solve(faer::MatRef::from_column_major_slice(&e, len, 1));
                    let du: Vec<f64> = (0..len).map(|i| du[(i, 0)]).collect();
                    let mut gdu = vec![0.0; len];
                    g_a.apply(&du, &mut gdu).unwrap();
                    let next: Vec<f64> = e.iter().zip(&gdu).map(|(x, y)| x - y).collect();
                    let (before, after) = (norm2(&e), norm2(&next));
                    prop_assert!(
                        after <= c.norm * before * (1.0 + 1e-9) + 1e-12 * before,
                        "‖e_k+1‖ = {after:e} > ρ‖e_k‖ = {:e} (ρ = {})", c.norm * before, c.norm
                    );
                    if vec_max_abs(&next) < 1e-200 {
                        break;
                    }
                    e = next;
                }
            }
        }
    }

    #[test]
    fn prop_seed_family_contraction_is_one_minus_gain_ratio(
        m_actual in 0.05..3.0f64,
        m_nominal in 0.5..2.0f64,
        n_steps in 5usize..=30,
        dt in 0.01..0.2f64,
    ) {
        // G is linear in the velocity gain (C A_d^k B_d = m dt² (k + 1/2) per axis), so
        // G_a = (m_a / m_n) G_n and I − G_a G_n⁻¹ = (1 − m_a/m_n) I.
        let lift = |m: f64| {
            let sys = StateSpace::double_integrator_2d(m)
                .unwrap()
                .discretize(dt, Discretization::ZeroOrderHold)
                .unwrap();
            DenseLifted::new(&sys, n_steps, &[0.0; 4]).unwrap()
        };
        let (g_a, g_n) = (lift(m_actual), lift(m_nominal));
        let ratio = m_actual / m_nominal;
        let scaled = g_n.matrix() * faer::Scale(ratio);
        prop_assert!(common::rel_diff(g_a.matrix(), scaled.as_ref()) < 1e-13);
        let c = contraction(g_a.matrix(), g_n.matrix()).unwrap();
        let expected = (1.0 - ratio).abs();
        prop_assert!((c.norm - expected).abs() < 1e-8, "norm {} vs {expected}", c.norm);
        prop_assert!((c.spectral_radius - expected).abs() < 1e-8);
        prop_assert_eq!(c.is_contraction(), expected < 1.0);
    }
}
