//! One MPC step of the seed scenario (nominal m = 1, actual m = 0.8, dt = 0.05, N = 200,
//! Q = 10·I, R = 0.1·I, |u|∞ ≤ 2) at N_p ∈ {10, 20, 50}.
//!
//! - `mpc/step/typical/N_p`: the step the seed typically takes (k = 100, no bound active →
//!   the precomputed unconstrained map).
//! - `mpc/step/forced_qp/N_p`: the same state and preview through clarabel (`update_q` +
//!   interior point + polish), i.e. the cost of a step that cannot use the fast path.
//! - `mpc/step/bound_active/N_p`: the first step of the seed trial with an active bound (near
//!   the start, at rest while the reference speeds away), where `step` goes to the QP: the
//!   active-set method (the default), warm-started from its own last answer shifted by one
//!   input, as the next step of a trial would be.
//! - `mpc/step/bound_active_clarabel/N_p`: the same step with `qp_solver = clarabel`.
//!
//! `benches/peer/mpc_box_qp.py` measures the same steps (and a tighter bound) against osqp and
//! clarabel from Python in one run.
//!
//! State and preview come from a seed trial and are prepared outside the timed loop.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ilc_bench::{
    seed_plant, seed_reference, seed_window, sequential_faer, ACTUAL_GAIN, NOMINAL_GAIN,
    SEED_STEPS as N, X0,
};
use ilc_mpc::{Mpc, MpcSettings, QpSolverChoice, StepPath};
use std::hint::black_box;

/// The MPC, and the state and preview of step `k` of a seed trial with horizon `np`; with
/// `k = None`, of the first step whose bound is active (if any).
fn prepared(
    np: usize,
    k: Option<usize>,
    solver: QpSolverChoice,
) -> Option<(Mpc, Vec<f64>, Vec<f64>)> {
    let reference = seed_reference(seed_window(N));
    let settings = MpcSettings::default()
        .with_horizon(np)
        .with_qp_solver(solver);
    let mut mpc = Mpc::new(&seed_plant(NOMINAL_GAIN), settings).expect("design");
    let trial = mpc
        .run_trial(&seed_plant(ACTUAL_GAIN), &X0, &reference)
        .expect("seed trial");
    let mut preview = vec![0.0; 2 * np];
    let mut u = [0.0; 2];
    let wanted = k;
    let steps: Vec<usize> = match k {
        Some(k) => vec![k],
        None => (0..N).collect(),
    };
    for k in steps {
        let x = trial.states[4 * k..4 * k + 4].to_vec();
        mpc.fill_preview(&reference, k, &mut preview)
            .expect("preview");
        let info = mpc.step(&x, &preview, &mut u).expect("step");
        let wanted = match wanted {
            Some(_) => info.path == StepPath::Unconstrained && !info.bound_active,
            None => info.bound_active && info.path != StepPath::Unconstrained,
        };
        if wanted {
            println!("N_p = {np}: step k = {k}, {info:?}");
            return Some((mpc, x, preview));
        }
    }
    None
}

fn mpc_step(c: &mut Criterion) {
    sequential_faer();
    let mut group = c.benchmark_group("mpc/step");
    for np in [10, 20, 50] {
        let (mut mpc, x, preview) =
            prepared(np, Some(100), QpSolverChoice::Clarabel).expect("k = 100 is a fast-path step");
        let mut u = [0.0; 2];
        group.bench_with_input(BenchmarkId::new("typical", np), &np, |b, _| {
            b.iter(|| {
                mpc.step(black_box(&x), black_box(&preview), &mut u)
                    .expect("step")
            })
        });
        group.bench_with_input(BenchmarkId::new("forced_qp", np), &np, |b, _| {
            b.iter(|| {
                mpc.step_qp(black_box(&x), black_box(&preview), &mut u)
                    .expect("step")
            })
        });
        for (name, solver) in [
            ("bound_active", QpSolverChoice::ActiveSet),
            ("bound_active_clarabel", QpSolverChoice::Clarabel),
        ] {
            match prepared(np, None, solver) {
                Some((mut mpc, x, preview)) => {
                    group.bench_with_input(BenchmarkId::new(name, np), &np, |b, _| {
                        b.iter(|| {
                            mpc.step(black_box(&x), black_box(&preview), &mut u)
                                .expect("step")
                        })
                    });
                }
                None => println!("N_p = {np}: no step of the seed trial has an active bound"),
            }
        }
    }
    group.finish();
}

criterion_group!(benches, mpc_step);
criterion_main!(benches);
