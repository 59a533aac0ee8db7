//! The contraction claim of the seed, as a property over the velocity gain.
mod common;
use common::*;
use ilc_laws::*;
use proptest::prelude::*;

fn qp_history(m: f64, iterations: usize) -> Vec<f64> {
    let n = 40;
    let nominal = Nominal::new(zoh(1.0), n, vec![0.0; 4]).unwrap();
    let mut plant = SimulatedPlant::new(&zoh(m), n, &[0.0; 4]).unwrap();
    let reference =
        ilc_model::Reference::circle(&ilc_model::Circle::seed(), DT, nominal.window()).unwrap();
    let mut law = InverseParams::default().design(&nominal).unwrap();
    let rules = StopRules {
        tolerance: 0.0,
        max_iterations: iterations,
        stall_window: 0,
        ..StopRules::default()
    };
    TrialLoop::new(rules)
        .run(
            law.as_mut(),
            &mut plant,
            reference.lifted(),
            &vec![0.0; 2 * n],
        )
        .unwrap()
        .history
        .error_2
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    #[test]
    fn ilc_qp_contracts_by_the_predicted_factor(m in 0.05f64..1.95) {
        let g_a = ilc_model::DenseLifted::new(&zoh(m), 40, &[0.0; 4]).unwrap();
        let g_n = ilc_model::DenseLifted::new(&zoh(1.0), 40, &[0.0; 4]).unwrap();
        let rho = ilc_model::contraction(g_a.matrix(), g_n.matrix()).unwrap().norm;
        let h = qp_history(m, 5);
        for w in h.windows(2) {
            prop_assert!(w[1] <= rho * w[0] * (1.0 + 1e-6) + 1e-12, "ρ = {rho}, {h:?}");
        }
    }

    #[test]
    fn ilc_qp_grows_beyond_m_two(m in 2.05f64..3.0) {
        let h = qp_history(m, 5);
        for w in h.windows(2) {
            prop_assert!(w[1] > w[0], "{h:?}");
        }
    }
}
