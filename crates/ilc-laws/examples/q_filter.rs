//! What a zero-phase low-pass Q-filter does to the D² learning law.
//!
//! 1. On the seed's circle (uniform ω) the reference demands a velocity jump at t = 0 — its
//!    perfect input has an impulse there — so any Q that removes high frequencies also
//!    removes part of the input the plant needs: the error stalls at a floor.
//! 2. On a smooth-ω circle with measurement noise, the unfiltered law feeds the noise,
//!    amplified by the D² taps (4γ/dt² at Nyquist), back into the input every trial; Q keeps
//!    it out and the true (noise-free) error ends lower.
//!
//! 3. With an unmodeled actuator lag (τ = 50 ms) in the actual plant, the unfiltered law
//!    has |1 − zLP| > 1 at high frequencies: those components grow from round-off and the
//!    iteration eventually diverges. Q cuts them off and the error settles at a small floor —
//!    the robustness Q is for.
//!
//! Run: `cargo run --release -p ilc-laws --example q_filter`
use faer::Mat;
use ilc_laws::{
    Design, FilterParams, LearningFunction, NoisyPlant, Nominal, Plant, QFilter, SimulatedPlant,
    StopRules, TrialLoop,
};
use ilc_model::{AngleProfile, Circle, Discretization, Reference, StateSpace, TimeDomain};

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The actual plant with a first-order actuator lag τ on each axis: states
/// [p_x, v_x, a_x, p_y, v_y, a_y], ȧ = (u − a)/τ, v̇ = a, ṗ = m v.
fn lagged(m: f64, tau: f64) -> Result<StateSpace, ilc_model::ModelError> {
    let mut a = Mat::zeros(6, 6);
    let mut b = Mat::zeros(6, 2);
    let mut c = Mat::zeros(2, 6);
    for axis in 0..2 {
        let o = 3 * axis;
        a[(o, o + 1)] = m;
        a[(o + 1, o + 2)] = 1.0;
        a[(o + 2, o + 2)] = -1.0 / tau;
        b[(o + 2, axis)] = 1.0 / tau;
        c[(axis, o)] = 1.0;
    }
    StateSpace::new(a, b, c, None, TimeDomain::Continuous)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (n, dt) = (200, 0.05);
    let zoh = |sys: StateSpace| sys.discretize(dt, Discretization::ZeroOrderHold);
    let nominal = Nominal::new(
        zoh(StateSpace::double_integrator_2d(1.0)?)?,
        n,
        vec![0.0; 4],
    )?;
    let bw = |order, cutoff_hz| QFilter::Butterworth { order, cutoff_hz };
    let filters = [
        ("none", QFilter::Identity),
        ("butterworth 2, 8 Hz", bw(2, 8.0)),
        ("butterworth 2, 4 Hz", bw(2, 4.0)),
        ("butterworth 2, 2 Hz", bw(2, 2.0)),
    ];
    let rules = StopRules {
        tolerance: 0.0,
        max_iterations: 1000,
        stall_window: 0,
        ..StopRules::default()
    };
    let scenarios = [
        (
            "seed circle (uniform ω), no noise",
            AngleProfile::Uniform,
            0.0,
            zoh(StateSpace::double_integrator_2d(0.8)?)?,
        ),
        (
            "smooth-ω circle, measurement noise σ = 1e-3",
            AngleProfile::Smooth,
            1e-3,
            zoh(StateSpace::double_integrator_2d(0.8)?)?,
        ),
        (
            "smooth-ω circle, unmodeled 50 ms actuator lag",
            AngleProfile::Smooth,
            0.0,
            zoh(lagged(0.8, 0.05)?)?,
        ),
    ];
    for (title, profile, sigma, actual) in scenarios {
        let circle = Circle {
            profile,
            ..Circle::seed()
        };
        let reference = Reference::circle(&circle, dt, nominal.window())?;
        println!("\n{title}: true (noise-free) ‖e‖₂ after k iterations from u = 0, D² law γ = 1, m = 0.8");
        println!("| Q-filter | sup_θ of the frequency criterion (actual plant) | k = 5 | k = 50 | k = 1000 | status |");
        println!("|---|---|---|---|---|---|");
        for (name, q_filter) in filters {
            let params = FilterParams {
                learning: LearningFunction::D2 { gamma: 1.0 },
                q_filter,
            };
            let sup = params.frequency_criterion(&actual, 2001)?.sup;
            let mut law = params.design(&nominal)?;
            let mut plant = NoisyPlant::new(
                SimulatedPlant::new(&actual, n, &vec![0.0; actual.n_states()])?,
                sigma,
                42,
            )?;
            let outcome = TrialLoop::new(rules).run(
                law.as_mut(),
                &mut plant,
                reference.lifted(),
                &vec![0.0; 2 * n],
            )?;
            let h = &outcome.history.error_2;
            let at = |k: usize| h.get(k).map_or("—".to_string(), |v| format!("{v:.4}"));
            // Replay the final input on the noise-free plant for the true error.
            let mut clean = SimulatedPlant::new(&actual, n, &vec![0.0; actual.n_states()])?;
            let mut y = vec![0.0; 2 * n];
            let last = outcome.last().map(|s| s.u.clone()).unwrap_or_default();
            clean.run(&last, &mut y)?;
            let e: Vec<f64> = reference
                .lifted()
                .iter()
                .zip(&y)
                .map(|(r, y)| r - y)
                .collect();
            let last_k = if outcome.iterations == 1000 {
                format!("{:.4}", norm(&e))
            } else {
                format!("{:.3e} at k = {}", norm(&e), outcome.iterations)
            };
            println!(
                "| {name} | {sup:.4} | {} | {} | {last_k} | {} |",
                at(5),
                at(50),
                outcome.status.as_str()
            );
        }
    }
    Ok(())
}
