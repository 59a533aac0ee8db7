//! Monte Carlo under measurement noise (issue 16): the QP (γ = 1) and D² runs of
//! `configs/seed-noise.toml` (σ_y = 0.01, 60 updates each), run on S = 1 and S = 100
//! independent noise streams through `ilc_run::engine::run_one`, as the binary runs them:
//! the S streams in parallel on the global rayon pool (2 cores here). Parallel efficiency =
//! S·t(1) / (cores · t(S)). The Python peer of the same loop is `benches/peer/noise_mc.py`.
//!
//! `cargo bench -p ilc-bench --bench monte_carlo -- --noplot`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_run::batch::build_scenario;
use ilc_run::engine::run_one;
use ilc_run::schema::load_with_overrides;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

fn monte_carlo(c: &mut Criterion) {
    let config = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/seed-noise.toml");
    let mut group = c.benchmark_group("monte_carlo");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(10));
    for seeds in [1_usize, 100] {
        let loaded = load_with_overrides(&config, &[format!("noise.seeds={seeds}")])
            .expect("configs/seed-noise.toml loads");
        let scenario = build_scenario(&loaded).expect("the scenario builds");
        for name in ["qp", "d2"] {
            let spec = loaded
                .config
                .runs
                .iter()
                .find(|r| r.name == name)
                .expect("the run is in the config");
            let r = run_one(&scenario, spec, &mut |_, _| {});
            assert!(r.ok() && r.extras.contains_key("monte_carlo"), "{name}");
            group.bench_with_input(BenchmarkId::new(name, seeds), &seeds, |b, _| {
                b.iter(|| black_box(run_one(&scenario, spec, &mut |_, _| {})))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, monte_carlo);
criterion_main!(benches);
