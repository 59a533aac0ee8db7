//! Criterion bench of one constrained-ILC update (issue 14): the QP
//! min_v (v − u)ᵀW(v − u) + α vᵀF, W = q GᵀG + r I, F = q Gᵀ(−e) + r u, |v|∞ ≤ 2,
//! on the seed's planar double integrator at N = 200, 1000 and 10⁴ (dt = 10/N: the seed's T = 10 s
//! at a finer grid), q = 1, r = 1e-6, α = 2, from u = 0 with e the circle reference. The
//! problem is built once at design; an update only replaces the linear term and solves.
//!
//! `benches/peer/constrained_qp.py` builds the same QP with numpy and solves it with the Python
//! clarabel (`solver.update(q=…)`, then `solve()`), for an honest ratio on one machine
//! (docs/performance.md). Both print clarabel's iteration count, so the work is the same.
//!
//! `cargo bench -p ilc-bench --bench constrained -- --noplot`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::{double_integrator, sequential_faer};
use ilc_laws::{
    ConstrainedParams, LearningLaw, Nominal, Plant, PreviousInput, SimulatedPlant, TrialView,
};
use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Duration;

/// The circle of radius 1 about (−1, 0), one turn in T = 10 s, at samples 1..N (lifted).
fn circle(n: usize) -> Vec<f64> {
    (1..=n)
        .flat_map(|k| {
            let th = 2.0 * PI * k as f64 / n as f64;
            [-1.0 + th.cos(), th.sin()]
        })
        .collect()
}

fn update(c: &mut Criterion) {
    sequential_faer();
    let params = ConstrainedParams {
        q: 1.0,
        r: 1e-6,
        alpha: 2.0,
        u_max: vec![2.0],
        du_max: None,
        previous_input: PreviousInput::Free,
        y_max: None,
    };
    let mut group = c.benchmark_group("constrained/update");
    group.sample_size(10);
    for n in [200, 1000, 10_000] {
        let model = double_integrator(1.0, 10.0 / n as f64);
        let nominal = Nominal::new(model.clone(), n, vec![0.0; 4]).expect("nominal");
        let started = std::time::Instant::now();
        let mut law = params.design_constrained(&nominal).expect("design");
        let design = started.elapsed().as_secs_f64();
        let mut plant = SimulatedPlant::new(&model, n, &[0.0; 4]).expect("plant");
        let e = circle(n);
        let (u, y) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
        let mut next = vec![0.0; 2 * n];
        let view = TrialView {
            iteration: 0,
            u: &u,
            y: &y,
            e: &e,
            error_norm: 1.0,
        };
        let info = law
            .update(&view, &mut plant as &mut dyn Plant, &mut next)
            .expect("update");
        eprintln!(
            "constrained/update/{n}: design {design:.4} s, clarabel iterations {:?}, max |v| = {:.6}",
            info.qp_iterations,
            next.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
        );
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                law.update(black_box(&view), &mut plant as &mut dyn Plant, &mut next)
                    .expect("update")
            });
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    targets = update
}
criterion_main!(benches);
