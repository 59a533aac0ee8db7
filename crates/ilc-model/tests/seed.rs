//! The seed scenario's model claims (shared/spec/seed-scenario.md): G_actual = 0.8·G_nominal,
//! ‖I − G_actual G_nominal⁻¹‖₂ = |1 − m| = 0.2 at N = 200, and the conditioning of G_nominal.
mod common;

use common::{rel_diff, seed_zoh};
use faer::Mat;
use ilc_model::{
    contraction, Contraction, DenseLifted, LiftedOperator, ModelError, StateSpaceLifted,
};
use std::sync::OnceLock;

const N: usize = 200;
const DT: f64 = 0.05;

fn lifted(m: f64, n_steps: usize) -> DenseLifted {
    DenseLifted::new(&seed_zoh(m, DT), n_steps, &[0.0; 4]).unwrap()
}

fn seed_lifted(m: f64) -> DenseLifted {
    lifted(m, N)
}

/// The seed's check at N = 200, computed once: a 400×400 SVD and eigenvalue problem is slow in
/// an unoptimized test build.
fn seed_contraction() -> &'static Contraction {
    static C: OnceLock<Contraction> = OnceLock::new();
    C.get_or_init(|| contraction(seed_lifted(0.8).matrix(), seed_lifted(1.0).matrix()).unwrap())
}

#[test]
fn seed_actual_is_0_8_times_nominal() {
    let (nominal, actual) = (seed_lifted(1.0), seed_lifted(0.8));
    assert_eq!(
        (nominal.matrix().nrows(), nominal.matrix().ncols()),
        (2 * N, 2 * N)
    );
    let scaled = nominal.matrix() * faer::Scale(0.8);
    let err = rel_diff(actual.matrix(), scaled.as_ref());
    assert!(err < 1e-14, "G_actual vs 0.8·G_nominal: rel. error {err:e}");
    // x_0 = 0: no free response.
    assert!(common::vec_max_abs(nominal.free_response()) <= 0.0);
    // The matrix-free operator gives the same matrix.
    let free = StateSpaceLifted::new(&seed_zoh(0.8, DT), N, &[0.0; 4]).unwrap();
    assert!(rel_diff(free.to_dense().as_ref(), actual.matrix()) < 1e-13);
}

#[test]
fn seed_contraction_norm_is_0_2() {
    let c = seed_contraction();
    assert!((c.norm - 0.2).abs() < 1e-9, "‖I − G_a G_n⁻¹‖₂ = {}", c.norm);
    assert!(
        (c.spectral_radius - 0.2).abs() < 1e-9,
        "ρ = {}",
        c.spectral_radius
    );
    assert!(c.is_contraction());
    // Exact model: M = 0 (N = 50 keeps the unoptimized test build fast).
    let exact = contraction(lifted(1.0, 50).matrix(), lifted(1.0, 50).matrix()).unwrap();
    assert!(exact.norm < 1e-9 && exact.spectral_radius < 1e-9);
    // m = 2.2 is outside the convergence range 0 < m < 2: |1 − m| = 1.2.
    let far = contraction(lifted(2.2, 50).matrix(), lifted(1.0, 50).matrix()).unwrap();
    assert!((far.norm - 1.2).abs() < 1e-8 && !far.is_contraction());
}

#[test]
fn seed_nominal_g_is_badly_conditioned() {
    // Measured (faer 0.24.4, N = 200, dt = 0.05, m = 1): σ_max = 28.583, σ_min = 2.4606e-6,
    // κ(G_nominal) = σ_max/σ_min = 1.1617e7 (the sampling zero of the double integrator sits at
    // z = −1). The laws must therefore solve with a factorization, never form G⁻¹.
    let c = seed_contraction();
    let kappa = c.condition_number();
    println!(
        "seed G_nominal: σ_max = {:e}, σ_min = {:e}, κ = {:e}",
        c.sigma_max, c.sigma_min, kappa
    );
    assert!(c.sigma_min > 0.0 && c.sigma_max > c.sigma_min);
    assert!((1e6..1e8).contains(&kappa), "κ(G_nominal) = {kappa:e}");
    assert!(
        (c.sigma_max - 28.583).abs() < 1e-3,
        "σ_max = {}",
        c.sigma_max
    );
    assert!(
        (c.sigma_min - 2.4606e-6).abs() < 1e-9,
        "σ_min = {:e}",
        c.sigma_min
    );
    // σ_max is bracketed by the largest column norm and the Frobenius norm of G_nominal.
    let g = seed_lifted(1.0);
    let g = g.matrix();
    let col_max = (0..g.ncols())
        .map(|j| {
            (0..g.nrows())
                .map(|i| g[(i, j)] * g[(i, j)])
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max);
    assert!(col_max <= c.sigma_max * (1.0 + 1e-12));
    assert!(c.sigma_max <= common::norm_fro(g));
}

#[test]
fn contraction_of_singular_nominal_is_an_error() {
    let zero = Mat::<f64>::zeros(4, 4);
    assert!(matches!(
        contraction(Mat::<f64>::identity(4, 4).as_ref(), zero.as_ref()),
        Err(ModelError::Singular { .. })
    ));
    // Rank-deficient: two equal columns.
    let g = faer::mat![[1.0, 1.0, 0.0], [2.0, 2.0, 1.0], [0.0, 0.0, 3.0]];
    assert!(matches!(
        contraction(Mat::<f64>::identity(3, 3).as_ref(), g.as_ref()),
        Err(ModelError::Singular { .. })
    ));
}
