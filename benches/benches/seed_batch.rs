//! The whole seed batch as one bench: `ilc run configs/seed.toml` minus file output.
//!
//! `seed_batch/library/200` loads and validates `configs/seed.toml`, builds the scenario
//! (lifting, direct collocation of u_0, its checks on both plants) and runs what
//! `ilc_run::batch` runs before writing: the contraction certificate
//! ‖I − G_a G_n⁻¹‖₂ alongside every run of the batch (MPC, ILC-QP, ILC-LQR, ILC-MF with 2000
//! iterations, the D² law) through `ilc_run::engine::run_all`, in parallel on the global
//! rayon pool as the binary does. Results, figures and the report are not written; the
//! binary's own wall time including writing is measured with hyperfine (docs/performance.md).
//!
//! `cargo bench -p ilc-bench --bench seed_batch`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::{seed_config, sequential_faer};
use ilc_run::batch::build_scenario;
use ilc_run::engine::run_all;
use ilc_run::schema::load_with_overrides;
use std::hint::black_box;
use std::time::Duration;

fn seed_batch(c: &mut Criterion) {
    let config = seed_config();
    let batch = || {
        let loaded = load_with_overrides(&config, &[]).expect("configs/seed.toml loads");
        let scenario = build_scenario(&loaded).expect("the seed scenario builds");
        let (contraction, results) = rayon::join(
            || {
                sequential_faer();
                scenario.contraction()
            },
            || run_all(&scenario, &loaded.config.runs, |_| Box::new(|_, _| {})),
        );
        assert!(contraction.is_ok(), "contraction certificate");
        assert!(results.iter().all(|r| r.ok()), "every run completes");
        black_box((contraction, results))
    };
    // Fail before timing if the config or a run is broken.
    let steps = {
        let loaded = load_with_overrides(&config, &[]).expect("configs/seed.toml loads");
        loaded.config.scenario.steps
    };
    let _ = batch();
    let mut group = c.benchmark_group("seed_batch");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(10));
    group.bench_with_input(BenchmarkId::new("library", steps), &steps, |b, _| {
        b.iter(batch)
    });
    group.finish();
}

criterion_group!(benches, seed_batch);
criterion_main!(benches);
