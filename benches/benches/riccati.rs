//! Criterion benches of the ILC-LQR gain (ilc-laws::riccati) on the seed plant (planar double
//! integrator, ZOH, dt = 0.05, q = 10, r = 0.1):
//!
//! - `lqr/dare/N`: the general DARE solver (structure-preserving doubling + Newton
//!   refinement) on the 2N×2N iteration-domain system;
//! - `lqr/structured/N`: the closed form on the dense 2N×2N G (`ilc_lqr_gain`): Kronecker
//!   detection G = G_s ⊗ I₂, the symmetric eigenproblem of the exchanged N×N G_s (its SVD),
//!   and the 2N×2N K formed;
//! - `lqr/design/N`: what `ilc run` builds (`LqrParams::design_lqr`): G_s read off the Markov
//!   parameters, the same closed form, K kept as K_s (never 2N×2N);
//! - `lqr/svd/N` and `lqr/factored/N`: K_s on the dense G by the thin SVD of G_s
//!   (`ilc_lqr_gain_factor_svd`, the path the eigenproblem replaced) and by the eigenproblem
//!   (`ilc_lqr_gain_factor`), side by side;
//! - `lqr/structured_generic/N`: the closed form on a G without structure (the SVD of the
//!   whole 2N×2N G).
//!
//! `cargo bench -p ilc-bench --bench riccati -- --sample-size 10`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::{seed_g, seed_nominal};
use ilc_laws::riccati::{
    ilc_lqr_gain, ilc_lqr_gain_dare, ilc_lqr_gain_factor, ilc_lqr_gain_factor_svd, DareSettings,
};
use ilc_laws::LqrParams;
use std::hint::black_box;

const Q: f64 = 10.0;
const R: f64 = 0.1;

fn lqr_dare(c: &mut Criterion) {
    let mut group = c.benchmark_group("lqr/dare");
    let settings = DareSettings::default();
    for n in [100, 200] {
        let g = seed_g(n);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| ilc_lqr_gain_dare(black_box(g.as_ref()), Q, R, &settings).expect("DARE"));
        });
    }
    group.finish();
}

fn lqr_structured(c: &mut Criterion) {
    let mut group = c.benchmark_group("lqr/structured");
    for n in [200, 500, 1000] {
        let g = seed_g(n);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| ilc_lqr_gain(black_box(g.as_ref()), Q, R).expect("SVD closed form"));
        });
    }
    group.finish();
}

type GainPath = fn(
    faer::MatRef<'_, f64>,
    f64,
    f64,
) -> Result<
    (faer::Mat<f64>, usize, Vec<ilc_laws::riccati::LqrMode>),
    ilc_laws::riccati::RiccatiError,
>;

/// The SVD path and the eigen path side by side on the same dense G, K kept as K_s.
fn lqr_svd(c: &mut Criterion) {
    for (name, path) in [
        ("lqr/svd", ilc_lqr_gain_factor_svd as GainPath),
        ("lqr/factored", ilc_lqr_gain_factor),
    ] {
        let mut group = c.benchmark_group(name);
        for n in [200, 1000] {
            let g = seed_g(n);
            group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                b.iter(|| path(black_box(g.as_ref()), Q, R).expect("closed form"));
            });
        }
        group.finish();
    }
}

fn lqr_design(c: &mut Criterion) {
    let mut group = c.benchmark_group("lqr/design");
    let params = LqrParams {
        q: Q,
        r: R,
        ..LqrParams::default()
    };
    for n in [200, 500, 1000, 2000] {
        let nominal = seed_nominal(n);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| params.design_lqr(black_box(&nominal)).expect("LQR design"));
        });
    }
    group.finish();
}

/// The same closed form on a G whose Kronecker structure is broken (one entry perturbed), so
/// the SVD of the full 2N×2N matrix is computed: what the structure detection saves.
fn lqr_structured_generic(c: &mut Criterion) {
    let mut group = c.benchmark_group("lqr/structured_generic");
    for n in [200, 500] {
        let mut g = seed_g(n);
        g[(1, 0)] += 1e-3 * g[(0, 0)];
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| ilc_lqr_gain(black_box(g.as_ref()), Q, R).expect("SVD closed form"));
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    lqr_dare,
    lqr_structured,
    lqr_design,
    lqr_svd,
    lqr_structured_generic
);
criterion_main!(benches);
