//! Criterion bench of one Newton-ILC update on the unicycle (issue 15): linearize the nominal
//! robot along u_k (the LTV Jacobian J, O(N·n²)) and solve J δu = e by the plant-inversion
//! recursion — no dense J — at N = 10³, 10⁴, 10⁵: linear in N.
//!
//! `cargo bench -p ilc-bench --bench unicycle -- --noplot`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ilc_bench::signal;
use ilc_laws::nonlinear::NewtonParams;
use ilc_model::nonlinear::Unicycle;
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

criterion_group!(benches, newton_step);
criterion_main!(benches);
