//! Why ILC-LQR with the seed's weights (q = 10, r = 0.1) needs ~100 iterations, and which
//! weights give the presentation's "< 10": a modal analysis through the SVD of G.
//!
//! With G_nominal = U S Vᵀ the LQR gain is K = −V diag(g_i) Uᵀ, so on the actual plant
//! G_actual = m·G_nominal the error obeys e_{k+1} = U diag(1 − m s_i g_i) Uᵀ e_k: every
//! left singular direction contracts on its own, by f_i = |1 − m (1 − c_i)| with the nominal
//! modal factor c_i = r / (r + s_i² p_i). The iterations to ‖e‖ ≤ tol follow exactly from
//! ξ = Uᵀ e_0: the smallest k with Σ (f_i^k ξ_i)² ≤ tol².
//!
//! Run: `cargo run --release -p ilc-laws --example lqr_modes`
use faer::Mat;
use ilc_laws::riccati::lqr_mode;
use ilc_laws::{Design, LqrParams, Nominal, SimulatedPlant, StopRules, TrialLoop};
use ilc_model::{Circle, Discretization, Reference, StateSpace};
use ilc_opt::Collocation;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (n, dt, m_actual, tol) = (200, 0.05, 0.8, 0.01);
    let zoh =
        |m: f64| StateSpace::double_integrator_2d(m)?.discretize(dt, Discretization::ZeroOrderHold);
    let nominal = Nominal::new(zoh(1.0)?, n, vec![0.0; 4])?;
    let reference = Reference::circle(&Circle::seed(), dt, nominal.window())?;
    let u0 = Collocation::new(nominal.model(), n)
        .waypoints(reference.waypoints(&[n / 4, n / 2, 3 * n / 4])?)
        .terminal_state(vec![0.0; 4])
        .input_bound(2.0)
        .solve()?
        .inputs;
    let mut plant = SimulatedPlant::new(&zoh(m_actual)?, n, &[0.0; 4])?;
    let mut y = vec![0.0; 2 * n];
    ilc_laws::Plant::run(&mut plant, &u0, &mut y)?;
    let e0: Vec<f64> = reference
        .lifted()
        .iter()
        .zip(&y)
        .map(|(r, y)| r - y)
        .collect();

    let g = nominal.dense()?.matrix();
    let svd = g.thin_svd().map_err(|e| format!("{e:?}"))?;
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    let e0m = Mat::from_fn(e0.len(), 1, |i, _| e0[i]);
    let xi = svd.U().transpose() * &e0m;
    println!(
        "G_nominal: σ_max = {:.4e}, σ_min = {:.4e}, condition number = {:.3e}",
        s[0],
        s[s.len() - 1],
        s[0] / s[s.len() - 1]
    );
    println!(
        "‖e_0‖ = {:.4}\n",
        e0.iter().map(|x| x * x).sum::<f64>().sqrt()
    );
    println!("| q | r | slowest nominal factor c_max | slowest actual factor | predicted iterations | measured iterations |");
    println!("|---|---|---|---|---|---|");
    for (q, r) in [
        (10.0, 0.1),
        (10.0, 1e-3),
        (10.0, 1e-5),
        (10.0, 1e-7),
        (10.0, 1e-9),
        (1.0, 1e-10),
    ] {
        let factors: Vec<f64> = s
            .iter()
            .map(|&si| (1.0 - m_actual * (1.0 - lqr_mode(si, q, r).contraction)).abs())
            .collect();
        let predicted = (0..=5000).find(|&k| {
            let norm2: f64 = factors
                .iter()
                .enumerate()
                .map(|(i, f)| (f.powi(k) * xi[(i, 0)]).powi(2))
                .sum();
            norm2.sqrt() <= tol
        });
        let mut law = LqrParams {
            q,
            r,
            ..LqrParams::default()
        }
        .design(&nominal)?;
        let mut plant = SimulatedPlant::new(&zoh(m_actual)?, n, &[0.0; 4])?;
        let rules = StopRules {
            max_iterations: 5000,
            stall_window: 0,
            ..StopRules::default()
        };
        let outcome =
            TrialLoop::new(rules).run(law.as_mut(), &mut plant, reference.lifted(), &u0)?;
        let c_max = s
            .iter()
            .map(|&si| lqr_mode(si, q, r).contraction)
            .fold(0.0, f64::max);
        let f_max = factors.iter().copied().fold(0.0, f64::max);
        println!(
            "| {q} | {r:e} | {c_max:.6} | {f_max:.6} | {} | {} ({}) |",
            predicted.map_or("> 5000".into(), |k| k.to_string()),
            outcome.iterations,
            outcome.status.as_str()
        );
    }
    // Where the initial error sits: the share of ‖e_0‖² in the modes that the seed's
    // weights barely move (actual factor above 0.9).
    let slow: f64 = s
        .iter()
        .enumerate()
        .filter(|(_, &si)| {
            (1.0 - m_actual * (1.0 - lqr_mode(si, 10.0, 0.1).contraction)).abs() > 0.9
        })
        .map(|(i, _)| xi[(i, 0)].powi(2))
        .sum();
    let total: f64 = (0..s.len()).map(|i| xi[(i, 0)].powi(2)).sum();
    println!(
        "\nq = 10, r = 0.1: modes with an actual factor > 0.9 hold {:.3e} of ‖e_0‖² (‖·‖ = {:.4})",
        slow / total,
        slow.sqrt()
    );
    Ok(())
}
