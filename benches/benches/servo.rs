//! Criterion benches of the feedback-loop paths (issue 13) on the servo case of
//! IterativeLearningControl2.jl (docs/servo.md): a transfer function to state space, the loop
//! closed in continuous time and ZOH-discretized whole, and one filter-law update with the
//! inverse learning function L = γ G_nominal⁻¹ (the O(N·n²) plant-inversion recursion) and the
//! zero-phase first-order Q, at N = 10³..10⁵: the update is O(N).
//!
//! `cargo bench -p ilc-bench --bench servo -- --noplot`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ilc_bench::{sequential_faer, signal};
use ilc_laws::{
    Design, FilterParams, LearningFunction, Nominal, Plant, QFilter, SimulatedPlant, TrialView,
};
use ilc_model::interconnect::closed_loop;
use ilc_model::{Discretization, StateSpace, TimeDomain, TransferFunction};
use std::hint::black_box;

const TS: f64 = 0.02;

/// The double-mass servo with load inertia `jl` (motor torque → motor position).
fn process(jl: f64) -> StateSpace {
    let (k, c1, c2) = (100.0, 1.0, 1.0);
    StateSpace::from_rows(
        &[
            vec![0.0, 1.0, 0.0, 0.0],
            vec![-k, -2.0, k, c1],
            vec![0.0, 0.0, 0.0, 1.0],
            vec![k / jl, c1 / jl, -k / jl, -(c1 + c2) / jl],
        ],
        &[vec![0.0], vec![1.0], vec![0.0], vec![0.0]],
        &[vec![1.0, 0.0, 0.0, 0.0]],
        None,
        TimeDomain::Continuous,
    )
    .expect("servo model")
}

/// The PID with filter, (10 s² + 20 s + 10)/(0.02 s² + s).
fn controller() -> TransferFunction {
    TransferFunction::new(
        &[10.0, 20.0, 10.0],
        &[0.02, 1.0, 0.0],
        TimeDomain::Continuous,
    )
    .expect("controller")
}

/// The discrete loop seen from the plant input (G_u), closed and discretized whole.
fn loop_gu() -> StateSpace {
    let c = controller().to_state_space().expect("tf → ss");
    closed_loop(&process(1.0), &c)
        .and_then(|cl| cl.discretize(TS, Discretization::ZeroOrderHold))
        .and_then(|d| d.input_columns(1..2))
        .expect("loop")
}

fn tf_to_ss(c: &mut Criterion) {
    let tf = controller();
    c.bench_function("servo/tf_to_ss", |b| {
        b.iter(|| black_box(&tf).to_state_space().expect("tf → ss"));
    });
}

fn loop_zoh(c: &mut Criterion) {
    let p = process(1.0);
    let ctrl = controller().to_state_space().expect("tf → ss");
    c.bench_function("servo/loop_close_and_zoh", |b| {
        b.iter(|| {
            closed_loop(black_box(&p), black_box(&ctrl))
                .and_then(|cl| cl.discretize(TS, Discretization::ZeroOrderHold))
                .expect("loop")
        });
    });
}

fn inverse_filter_update(c: &mut Criterion) {
    let gu = loop_gu();
    let x0 = vec![0.0; gu.n_states()];
    let params = FilterParams {
        learning: LearningFunction::Inverse { gamma: 0.5 },
        q_filter: QFilter::FirstOrder { time_constant: 0.1 },
    };
    let mut group = c.benchmark_group("servo/filter_inverse_update");
    for n in [1000, 10_000, 100_000] {
        let nominal = Nominal::new(gu.clone(), n, x0.clone()).expect("nominal");
        let mut law = params.design(&nominal).expect("design");
        let mut plant = SimulatedPlant::new(&gu, n, &x0).expect("plant");
        let (u, e) = (signal(n, 1), signal(n, 2));
        let y = vec![0.0; n];
        let mut next = vec![0.0; n];
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                let view = TrialView {
                    iteration: 0,
                    u: &u,
                    y: &y,
                    e: black_box(&e),
                    error_norm: 1.0,
                };
                law.update(&view, &mut plant as &mut dyn Plant, &mut next)
                    .expect("update")
            });
        });
    }
    group.finish();
}

fn setup(c: &mut Criterion) {
    sequential_faer();
    tf_to_ss(c);
    loop_zoh(c);
    inverse_filter_update(c);
}

criterion_group!(benches, setup);
criterion_main!(benches);
