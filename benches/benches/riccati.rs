//! Criterion benches of the ILC-LQR gain (ilc-laws::riccati) on the seed plant (planar double
//! integrator, ZOH, dt = 0.05, q = 10, r = 0.1): the general DARE solver (structure-preserving
//! doubling + Newton refinement) on the 2N×2N iteration-domain system, and the structured SVD
//! closed form (Kronecker-detected G = G_s ⊗ I₂, SVD of the N×N G_s only).
//!
//! `cargo bench -p ilc-bench --bench riccati -- --sample-size 10`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::seed_g;
use ilc_laws::riccati::{ilc_lqr_gain, ilc_lqr_gain_dare, DareSettings};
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

criterion_group!(benches, lqr_dare, lqr_structured, lqr_structured_generic);
criterion_main!(benches);
