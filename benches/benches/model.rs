//! Criterion benches of ilc-model: dense lifting, the lifted products (dense and matrix-free)
//! and the contraction check, on the seed plant (planar double integrator, ZOH, dt = 0.05).
//!
//! `cargo bench -p ilc-bench --bench model -- --sample-size 10`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faer::Par;
use ilc_model::{
    contraction, DenseLifted, Discretization, LiftedOperator, StateSpace, StateSpaceLifted,
};
use std::hint::black_box;

const DT: f64 = 0.05;

fn seed_plant(velocity_gain: f64) -> StateSpace {
    StateSpace::double_integrator_2d(velocity_gain)
        .and_then(|s| s.discretize(DT, Discretization::ZeroOrderHold))
        .expect("the seed plant is valid")
}

/// A fixed-seed deterministic signal in [−1, 1] (SplitMix64), so every run measures the same data.
fn signal(len: usize, seed: u64) -> Vec<f64> {
    let mut state = seed;
    (0..len)
        .map(|_| {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        })
        .collect()
}

fn lift_dense(c: &mut Criterion) {
    let plant = seed_plant(1.0);
    let mut group = c.benchmark_group("lift/dense");
    for n in [100, 200, 500, 1000, 2000] {
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter(|| DenseLifted::new(black_box(&plant), n, &[0.0; 4]).expect("lifting"));
        });
    }
    group.finish();
}

fn lift_ss_apply(c: &mut Criterion) {
    let plant = seed_plant(1.0);
    let mut group = c.benchmark_group("lift/ss_apply");
    for n in [1000, 10_000, 100_000] {
        let op = StateSpaceLifted::new(&plant, n, &[0.0; 4]).expect("lifting");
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
    let plant = seed_plant(1.0);
    let mut group = c.benchmark_group("lift/ss_apply_transpose");
    for n in [1000, 10_000, 100_000] {
        let op = StateSpaceLifted::new(&plant, n, &[0.0; 4]).expect("lifting");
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
    let plant = seed_plant(1.0);
    let mut group = c.benchmark_group("lift/dense_apply");
    for n in [200, 1000, 2000] {
        let op = DenseLifted::new(&plant, n, &[0.0; 4]).expect("lifting");
        let u = signal(op.n_inputs(), 3);
        let mut y = vec![0.0; op.n_outputs()];
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| op.apply(black_box(&u), black_box(&mut y)).expect("apply"));
        });
    }
    group.finish();
}

fn contraction_check(c: &mut Criterion) {
    let (nominal, actual) = (seed_plant(1.0), seed_plant(0.8));
    let mut group = c.benchmark_group("contraction");
    for n in [100, 200] {
        let g_n = DenseLifted::new(&nominal, n, &[0.0; 4]).expect("lifting");
        let g_a = DenseLifted::new(&actual, n, &[0.0; 4]).expect("lifting");
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                contraction(black_box(g_a.matrix()), black_box(g_n.matrix())).expect("check")
            });
        });
    }
    group.finish();
}

fn sequential() -> Criterion {
    faer::set_global_parallelism(Par::Seq);
    Criterion::default()
}

criterion_group! {
    name = benches;
    config = sequential();
    targets = lift_dense, lift_ss_apply, lift_ss_apply_transpose, lift_dense_apply, contraction_check
}
criterion_main!(benches);
