//! Criterion benches of ilc-opt: the direct-collocation solve of the seed's u_0.
//!
//! `collocation/solve/closed_form/N` is what `Collocation::solve` does on the seed (the bound
//! is inactive, so the exact least-norm closed form is returned without clarabel);
//! `collocation/solve/default/N` forces clarabel with its default settings,
//! `collocation/solve/tuned/N` forces clarabel with iterative refinement and equilibration off
//! (the waypoint and terminal errors, checked by re-simulation before timing, stay below 1e-8).
//! The trial length is fixed at T = 10 s, so dt = T / N, with the seed's waypoints at N/4, N/2,
//! 3N/4, x_N = 0 and |u|∞ ≤ 2.
//!
//! `cargo bench -p ilc-bench --bench opt`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::{seed_collocation, sequential_faer};
use ilc_opt::{CollocationMethod, QpSettings};
use std::hint::black_box;

fn collocation(c: &mut Criterion) {
    sequential_faer();
    let tuned = QpSettings::builder()
        .iterative_refinement_enable(false)
        .equilibrate_enable(false)
        .build()
        .expect("valid settings");
    let mut group = c.benchmark_group("collocation/solve");
    group.sample_size(20);
    for n_steps in [100, 200, 500, 1000, 2000] {
        let problem = seed_collocation(n_steps, QpSettings::default());
        let check = problem.solve().expect("the seed collocation solves");
        assert_eq!(check.method, CollocationMethod::ClosedForm, "{n_steps}");
        assert!(check.max_waypoint_error < 1e-8 && check.terminal_error.unwrap_or(0.0) < 1e-8);
        group.bench_with_input(
            BenchmarkId::new("closed_form", n_steps),
            &problem,
            |b, p| b.iter(|| black_box(p.solve().expect("solves"))),
        );
    }
    for n_steps in [200, 2000] {
        for (name, settings) in [("default", QpSettings::default()), ("tuned", tuned.clone())] {
            let problem = seed_collocation(n_steps, settings).closed_form(false);
            let check = problem.solve().expect("the seed collocation solves");
            assert!(check.max_waypoint_error < 1e-8, "{name}/{n_steps}");
            assert!(
                check.terminal_error.unwrap_or(0.0) < 1e-8,
                "{name}/{n_steps}"
            );
            group.bench_with_input(BenchmarkId::new(name, n_steps), &problem, |b, p| {
                b.iter(|| black_box(p.solve().expect("solves")))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, collocation);
criterion_main!(benches);
