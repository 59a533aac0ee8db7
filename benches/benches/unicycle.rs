//! Criterion bench of one Newton-ILC update on the unicycle (issue 15): linearize the nominal
//! robot along u_k (the LTV Jacobian J, O(N·n²)) and solve J δu = e by the plant-inversion
//! recursion — no dense J — at N = 10³, 10⁴, 10⁵: linear in N.
//!
//! `unicycle/norm_optimal_update/N`: one update of norm-optimal ILC on the unicycle (issue 31),
//! linearize along u_k and the LQ sweep (`lq_tracking_step`, q = 1, r = 1e-3), i.e. what
//! `NonlinearNormOptimal::update` does; `unicycle/lq_sweep/N` the sweep alone.
//!
//! `cargo bench -p ilc-bench --bench unicycle -- --noplot`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ilc_bench::signal;
use ilc_laws::nonlinear::{lq_tracking_step, NewtonParams};
use ilc_model::nonlinear::{linearize, Unicycle};
use std::hint::black_box;

fn newton_step(c: &mut Criterion) {
    let x0 = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
    let mut group = c.benchmark_group("unicycle/newton_step");
    group.sample_size(20);
    for n in [1000, 10_000, 100_000] {
        let model = Unicycle::new(10.0 / n as f64, 1.0, 1.0).expect("unicycle");
        let law = NewtonParams::default()
            .design(model, &x0, n)
            .expect("design");
        let u: Vec<f64> = signal(2 * n, 1).iter().map(|s| 0.6 + 0.1 * s).collect();
        let e = signal(2 * n, 2);
        let mut du = vec![0.0; 2 * n];
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                law.step(black_box(&u), black_box(&e), &mut du)
                    .expect("step")
            });
        });
    }
    group.finish();
}

fn norm_optimal_update(c: &mut Criterion) {
    let x0 = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
    let mut group = c.benchmark_group("unicycle");
    for n in [200, 1000, 10_000] {
        // dt = 0.05 at N = 200, the unicycle config's trial; T = 10 s throughout.
        let model = Unicycle::new(10.0 / n as f64, 1.0, 1.0).expect("unicycle");
        let u: Vec<f64> = signal(2 * n, 1).iter().map(|s| 0.6 + 0.1 * s).collect();
        let e = signal(2 * n, 2);
        let mut du = vec![0.0; 2 * n];
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("norm_optimal_update", n), &n, |b, _| {
            b.iter(|| {
                let (ltv, _) = linearize(&model, &x0, black_box(&u)).expect("linearize");
                lq_tracking_step(&ltv, black_box(&e), 1.0, 1e-3, &mut du).expect("sweep")
            });
        });
        let (ltv, _) = linearize(&model, &x0, &u).expect("linearize");
        group.bench_with_input(BenchmarkId::new("lq_sweep", n), &n, |b, _| {
            b.iter(|| lq_tracking_step(&ltv, black_box(&e), 1.0, 1e-3, &mut du).expect("sweep"));
        });
    }
    group.finish();
}

criterion_group!(benches, newton_step, norm_optimal_update);
criterion_main!(benches);
