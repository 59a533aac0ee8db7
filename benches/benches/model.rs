//! Criterion benches of ilc-model: dense lifting, the lifted products (dense and matrix-free)
//! and the contraction check, on the seed plant (planar double integrator, ZOH, dt = 0.05).
//!
//! `cargo bench -p ilc-bench --bench model -- --sample-size 10`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ilc_bench::{seed_lifted, seed_plant, sequential_faer, signal, ACTUAL_GAIN, NOMINAL_GAIN, X0};
use ilc_model::{contraction, DenseLifted, LiftedOperator, StateSpaceLifted};
use std::hint::black_box;

fn lift_dense(c: &mut Criterion) {
    let plant = seed_plant(NOMINAL_GAIN);
    let mut group = c.benchmark_group("lift/dense");
    for n in [100, 200, 500, 1000, 2000] {
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter(|| DenseLifted::new(black_box(&plant), n, &X0).expect("lifting"));
        });
    }
    group.finish();
}

fn lift_ss_apply(c: &mut Criterion) {
    let plant = seed_plant(NOMINAL_GAIN);
    let mut group = c.benchmark_group("lift/ss_apply");
    for n in [1000, 10_000, 100_000] {
        let op = StateSpaceLifted::new(&plant, n, &X0).expect("lifting");
        let u = signal(op.n_inputs(), 1);
        let mut y = vec![0.0; op.n_outputs()];
        // One element = one time step of the 4-state plant.
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| op.apply(black_box(&u), black_box(&mut y)).expect("apply"));
        });
    }
    group.finish();
}

fn lift_ss_apply_transpose(c: &mut Criterion) {
    let plant = seed_plant(NOMINAL_GAIN);
    let mut group = c.benchmark_group("lift/ss_apply_transpose");
    for n in [1000, 10_000, 100_000] {
        let op = StateSpaceLifted::new(&plant, n, &X0).expect("lifting");
        let e = signal(op.n_outputs(), 2);
        let mut g = vec![0.0; op.n_inputs()];
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                op.apply_transpose(black_box(&e), black_box(&mut g))
                    .expect("apply_transpose")
            });
        });
    }
    group.finish();
}

fn lift_dense_apply(c: &mut Criterion) {
    let plant = seed_plant(NOMINAL_GAIN);
    let mut group = c.benchmark_group("lift/dense_apply");
    for n in [200, 1000, 2000] {
        let op = DenseLifted::new(&plant, n, &X0).expect("lifting");
        let u = signal(op.n_inputs(), 3);
        let mut y = vec![0.0; op.n_outputs()];
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| op.apply(black_box(&u), black_box(&mut y)).expect("apply"));
        });
    }
    group.finish();
}

fn contraction_check(c: &mut Criterion) {
    let mut group = c.benchmark_group("contraction");
    for n in [100, 200] {
        let g_n = seed_lifted(NOMINAL_GAIN, n);
        let g_a = seed_lifted(ACTUAL_GAIN, n);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                contraction(black_box(g_a.matrix()), black_box(g_n.matrix())).expect("check")
            });
        });
    }
    group.finish();
}

fn sequential() -> Criterion {
    sequential_faer();
    Criterion::default()
}

criterion_group! {
    name = benches;
    config = sequential();
    targets = lift_dense, lift_ss_apply, lift_ss_apply_transpose, lift_dense_apply, contraction_check
}
criterion_main!(benches);
