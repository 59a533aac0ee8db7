//! The QPs of the seed's MPC trial, solved and timed by both of our solvers, and written out
//! for `benches/peer/mpc_box_qp.py`, which times osqp and clarabel (Python) on the same QPs in
//! the same run.
//!
//! ```text
//! cargo build --release -p ilc-bench --example mpc_qps
//! target/release/examples/mpc_qps target/mpc-qps.json [reps]
//! ```
//!
//! Cases: the seed (N_p = 20, |u|∞ ≤ 2: 3 steps with an active bound) and the same MPC with
//! |u|∞ ≤ 0.5 (most steps constrained, the active set moving along the horizon). For every
//! step k of the active-set trial the file holds q_k (the QP is min ½UᵀHU + q_kᵀU,
//! |U|∞ ≤ u_max, with H once per case), whether a bound is active, and the whole plans U of
//! both solvers. Timing: the trial's states are replayed `reps` times through `Mpc::step`
//! (fast path, then the QP), each step clocked; the figure is the median over replays of the
//! mean time of a bound-active step, the fast-path steps between them included in the replay
//! as in a real trial (they reset the warm start).
use ilc_bench::{seed_plant, seed_reference, seed_window, ACTUAL_GAIN, NOMINAL_GAIN, X0};
use ilc_mpc::{Mpc, MpcSettings, QpSolverChoice, StepPath};
use serde_json::json;
use std::error::Error;
use std::process::ExitCode;
use std::time::Instant;

type Res<T> = Result<T, Box<dyn Error>>;

const N: usize = ilc_bench::SEED_STEPS;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Mean seconds per bound-active step over one replay of `states`, median over `reps`.
fn time_replay(mpc: &mut Mpc, states: &[f64], previews: &[Vec<f64>], reps: usize) -> Res<f64> {
    let mut u = [0.0; 2];
    let mut per_replay = Vec::with_capacity(reps);
    for _ in 0..reps {
        let (mut total, mut count) = (0.0, 0);
        for (k, preview) in previews.iter().enumerate() {
            let x = &states[4 * k..4 * k + 4];
            let start = Instant::now();
            let info = mpc.step(x, preview, &mut u)?;
            let t = start.elapsed().as_secs_f64();
            if info.bound_active {
                total += t;
                count += 1;
            }
        }
        per_replay.push(total / f64::from(count.max(1)));
    }
    Ok(median(per_replay))
}

fn case(name: &str, u_max: f64, reps: usize) -> Res<serde_json::Value> {
    let reference = seed_reference(seed_window(N));
    let base = MpcSettings::default().with_u_max(Some(u_max));
    let mut fast = Mpc::new(&seed_plant(NOMINAL_GAIN), base.clone())?;
    let mut ipm = Mpc::new(
        &seed_plant(NOMINAL_GAIN),
        base.clone().with_qp_solver(QpSolverChoice::Clarabel),
    )?;
    // q of every step (the fast path does not form it), from a third MPC forced to the QP.
    let mut forced = Mpc::new(
        &seed_plant(NOMINAL_GAIN),
        base.with_qp_solver(QpSolverChoice::Clarabel),
    )?;
    let trial = fast.run_trial(&seed_plant(ACTUAL_GAIN), &X0, &reference)?;
    let mut previews = Vec::with_capacity(N);
    let mut steps = Vec::with_capacity(N);
    let (mut u_a, mut u_c) = ([0.0; 2], [0.0; 2]);
    let (mut worst, mut guesses, mut constrained, mut fallbacks) = (0.0_f64, 0, 0, 0);
    for k in 0..N {
        let x = &trial.states[4 * k..4 * k + 4];
        let mut preview = vec![0.0; 2 * fast.horizon()];
        fast.fill_preview(&reference, k, &mut preview)?;
        let a = fast.step(x, &preview, &mut u_a)?;
        let c = ipm.step(x, &preview, &mut u_c)?;
        forced.step_qp(x, &preview, &mut u_c)?;
        match a.path {
            StepPath::ActiveSet { iterations, .. } => {
                constrained += 1;
                guesses += iterations;
            }
            StepPath::Qp { .. } => fallbacks += 1,
            StepPath::Unconstrained => {}
        }
        let (ua, uc) = (fast.planned_sequence(), ipm.planned_sequence());
        worst = ua
            .iter()
            .zip(uc)
            .fold(worst, |w, (p, q)| w.max((p - q).abs()));
        steps.push(json!({
            "k": k,
            "bound_active": a.bound_active && c.bound_active,
            "q": forced.qp_linear_term(),
            "u_active_set": ua,
            "u_clarabel": uc,
        }));
        previews.push(preview);
    }
    let t_active = time_replay(&mut fast, &trial.states, &previews, reps)?;
    let t_clarabel = time_replay(&mut ipm, &trial.states, &previews, reps.div_ceil(10))?;
    let h = fast.hessian();
    let hessian: Vec<Vec<f64>> = (0..h.nrows())
        .map(|i| (0..h.ncols()).map(|j| h[(i, j)]).collect())
        .collect();
    eprintln!(
        "{name}: |u| <= {u_max}, {constrained} bound-active steps ({guesses} active-set solves, {fallbacks} to clarabel), max |U_active_set - U_clarabel| = {worst:.2e}, error {:.6}; per bound-active step: active set {:.2} us, clarabel {:.1} us",
        trial.error_norm_2,
        1e6 * t_active,
        1e6 * t_clarabel
    );
    Ok(json!({
        "name": name,
        "u_max": u_max,
        "horizon": fast.horizon(),
        "hessian": hessian,
        "error_norm_2": trial.error_norm_2,
        "bound_active_steps": constrained,
        "active_set_solves": guesses,
        "fallbacks": fallbacks,
        "max_abs_plan_difference": worst,
        "rust_seconds_per_bound_active_step": {
            "active_set": t_active,
            "clarabel": t_clarabel,
            "replays": reps,
        },
        "steps": steps,
    }))
}

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let Some(out) = args.next() else {
        eprintln!("usage: mpc_qps OUT.json [reps]");
        return ExitCode::from(2);
    };
    let reps = match args.next().map(|r| r.parse::<usize>()) {
        None => 2000,
        Some(Ok(r)) if r > 0 => r,
        Some(_) => {
            eprintln!("reps must be a positive integer");
            return ExitCode::from(2);
        }
    };
    let run = || -> Res<()> {
        let cases = vec![case("seed", 2.0, reps)?, case("tight", 0.5, reps)?];
        std::fs::write(&out, serde_json::to_string(&json!({ "cases": cases }))?)?;
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mpc_qps: {e}");
            ExitCode::FAILURE
        }
    }
}
