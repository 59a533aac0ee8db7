//! Criterion benches of `ilc_ident::identify` on robot-lag's actual robot (2 inputs,
//! 2 outputs, ZOH, dt = 0.05; fixtures in `ilc_bench::ident`), the free response estimated:
//!
//! - `identify/exact/N`, N = 200, 1000, 10⁴: noise-free, exactly determined (u₀ and one
//!   impulse trial per input, 3 trials, default settings); the estimator picks least squares
//!   (the SVD of the regressor) or the O(N²) block recursion by the regressor's size, and the
//!   bench prints which;
//! - `identify/kernel/200`: σ = 0.01, u₀ and 6 PRBS trials, `Prior::Kernel` (O((L·m)³); above
//!   `KERNEL_MAX` = 800 unknowns it refuses, so N = 200 only).
//!
//! The trials are built outside the timed loop. The peak memory of each case and the data
//! of the Python peer (`benches/peer/identify.py`) come from the `identify_case` example.
//!
//! `cargo bench -p ilc-bench --bench identify -- --noplot`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::ident::Case;
use ilc_bench::sequential_faer;
use ilc_ident::{identify, Method};
use std::hint::black_box;
use std::time::Duration;

/// The cases and their windows.
const CASES: [(Case, &[usize]); 2] = [(Case::Exact, &[200, 1000, 10_000]), (Case::Kernel, &[200])];

fn path(method: &Method) -> String {
    match method {
        Method::Exact { solver, condition } => format!("{solver} (condition {condition:.3e})"),
        Method::Kernel {
            integrators, alpha, ..
        } => format!("kernel (integrators {integrators}, α = {alpha:.6})"),
    }
}

fn identify_cases(c: &mut Criterion) {
    let mut group = c.benchmark_group("identify");
    for (case, sizes) in CASES {
        let settings = case.settings();
        for &n in sizes {
            let trials = case.trials(n);
            let model = identify(&trials, &settings).expect("robot-lag identifies");
            eprintln!("identify/{}/{n}: {}", case.name(), path(&model.method));
            // Under 0.1 s a call: criterion's defaults; the slow cases 10 samples, one call
            // each (N = 10⁴ takes seconds per call).
            if n >= 1000 || case == Case::Kernel {
                group.sample_size(10);
                group.measurement_time(Duration::from_secs(10));
            } else {
                group.sample_size(50);
                group.measurement_time(Duration::from_secs(5));
            }
            group.bench_with_input(BenchmarkId::new(case.name(), n), &n, |b, _| {
                b.iter(|| identify(black_box(&trials), &settings).expect("identify"))
            });
        }
    }
    group.finish();
}

fn sequential() -> Criterion {
    sequential_faer();
    Criterion::default().warm_up_time(Duration::from_secs(1))
}

criterion_group! {
    name = benches;
    config = sequential();
    targets = identify_cases
}
criterion_main!(benches);
