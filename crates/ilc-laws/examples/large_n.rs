//! The matrix-free laws at a trial length where the dense G cannot exist: N = 10⁵ steps of
//! the seed plant (dt = 0.05) would need a 2·10⁵ × 2·10⁵ G (320 GB). The model-free gradient
//! (`mf`) and the D² learning function (`pd`) only ever simulate, so memory stays O(N).
//!
//! ```text
//! cargo build --release -p ilc-laws --example large_n
//! /usr/bin/time -v target/release/examples/large_n mf 100000 5
//! /usr/bin/time -v target/release/examples/large_n pd 100000 5
//! ```
//!
//! Arguments: the law (`mf`, `pd` or `both`, default `both`), N (default 100000) and the
//! number of iterations (default 5). Prints ‖e‖₂ per iteration and the time per iteration.
use ilc_laws::{
    Design, FilterParams, GradientParams, Nominal, SimulatedPlant, StepRule, StopRules, TrialLoop,
};
use ilc_model::{Circle, Discretization, Reference, StateSpace};
use std::process::ExitCode;
use std::time::Instant;

const DT: f64 = 0.05;

fn run(law_name: &str, n: usize, iterations: usize) -> Result<(), Box<dyn std::error::Error>> {
    let zoh =
        |m: f64| StateSpace::double_integrator_2d(m)?.discretize(DT, Discretization::ZeroOrderHold);
    let nominal = Nominal::new(zoh(1.0)?, n, vec![0.0; 4])?;
    let mut plant = SimulatedPlant::new(&zoh(0.8)?, n, &[0.0; 4])?;
    let reference = Reference::circle(&Circle::seed(), DT, nominal.window())?;
    let design: Box<dyn Design> = match law_name {
        // The seed's BB fallback α = 0.01 is far above 2/σ_max(G)² once T = N·dt is long
        // (σ_max grows like T²): take a fallback below it, BB picks the steps after that.
        "mf" => Box::new(GradientParams {
            step: StepRule::BarzilaiBorwein {
                fallback: 1.0 / (n as f64 * DT).powi(4),
            },
        }),
        "pd" => Box::new(FilterParams::default()),
        other => return Err(format!("unknown law {other:?} (mf, pd or both)").into()),
    };
    let mut law = design.design(&nominal)?;
    let rules = StopRules {
        max_iterations: iterations,
        tolerance: 1e-12,
        stall_window: 0,
        ..StopRules::default()
    };
    let started = Instant::now();
    let outcome = TrialLoop::new(rules).run(
        law.as_mut(),
        &mut plant,
        reference.lifted(),
        &vec![0.0; nominal.n_inputs()],
    )?;
    let seconds = started.elapsed().as_secs_f64();
    // history.seconds[k ≥ 1]: update k plus its trial (entry 0 is the trial of u_0)
    let clocked = outcome.history.seconds.get(1..).unwrap_or_default();
    println!(
        "{law_name}: N = {n}, {} iterations, {} trials, {:.3} ms per iteration ({:.3} s in all), ‖e‖₂: {:?}",
        outcome.iterations,
        outcome.trials,
        1e3 * clocked.iter().sum::<f64>() / clocked.len().max(1) as f64,
        seconds,
        outcome
            .history
            .error_2
            .iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let which = args.first().map_or("both", String::as_str);
    let parse = |i: usize, default: usize| -> Result<usize, String> {
        args.get(i).map_or(Ok(default), |s| {
            s.parse().map_err(|e| format!("argument {s:?}: {e}"))
        })
    };
    let (n, iterations) = match (parse(1, 100_000), parse(2, 5)) {
        (Ok(n), Ok(k)) => (n, k),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let laws: &[&str] = if which == "both" {
        &["mf", "pd"]
    } else {
        &[which]
    };
    for law in laws {
        if let Err(e) = run(law, n, iterations) {
            eprintln!("{law}: {e}");
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
