//! The seed scenario's MPC trial, summarised: `cargo run -p ilc-mpc --release --example seed`.
use ilc_model::{Circle, Discretization, OutputWindow, Reference, StateSpace};
use ilc_mpc::{Mpc, MpcSettings};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let zoh = |m: f64| {
        StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold)
    };
    let window = OutputWindow {
        n_steps: 200,
        relative_degree: 1,
    };
    let reference = Reference::circle(&Circle::seed(), 0.05, window)?;
    for (label, settings) in [
        ("fast path", MpcSettings::default()),
        ("forced QP", MpcSettings::default().with_fast_path(false)),
    ] {
        let mut mpc = Mpc::new(&zoh(1.0)?, settings)?;
        for m in [0.8, 1.0, 0.9, 0.6] {
            let trial = mpc.run_trial(&zoh(m)?, &[0.0; 4], &reference)?;
            let mut times = trial.step_seconds.clone();
            times.sort_by(f64::total_cmp);
            println!(
                "{label:9} m = {m:.1}: ‖e‖₂ = {:.6}, ‖e‖∞ = {:.6}, bound active {} steps, \
                 saturated {} steps, {:?}, {:?}, step median {:.2} µs / mean {:.2} µs / max {:.2} µs",
                trial.error_norm_2,
                trial.error_norm_inf,
                trial.bound_active_steps,
                trial.saturated_steps,
                trial.status,
                trial.counts,
                1e6 * times[times.len() / 2],
                1e6 * trial.mean_step_seconds,
                1e6 * trial.max_step_seconds,
            );
        }
    }
    Ok(())
}
