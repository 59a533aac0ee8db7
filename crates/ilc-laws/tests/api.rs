//! The API a crate user meets: boxed laws in the loop, statuses, QP failure as a status,
//! user plants, the model-free constructor and the length checks of `update`.
mod common;
use common::*;
use ilc_laws::prelude::*;
use ilc_laws::{Plant, PlantError};

fn seed_parts(n: usize) -> (Nominal, SimulatedPlant, Vec<f64>) {
    let nominal = Nominal::new(zoh(1.0), n, vec![0.0; 4]).unwrap();
    let plant = SimulatedPlant::new(&zoh(0.8), n, &[0.0; 4]).unwrap();
    let reference = Reference::circle(&Circle::seed(), DT, nominal.window())
        .unwrap()
        .lifted()
        .to_vec();
    (nominal, plant, reference)
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn a_boxed_law_runs_by_reference_like_as_mut() {
    let (nominal, mut plant, reference) = seed_parts(60);
    let mut law: Box<dyn LearningLaw> = InverseParams::default().design(&nominal).unwrap();
    let u0 = vec![0.0; nominal.n_inputs()];
    let by_ref = TrialLoop::default()
        .run(&mut law, &mut plant, &reference, &u0)
        .unwrap();
    let (_, mut plant2, _) = seed_parts(60);
    let mut law2 = InverseParams::default().design(&nominal).unwrap();
    let by_as_mut = TrialLoop::default()
        .run(law2.as_mut(), &mut plant2, &reference, &u0)
        .unwrap();
    assert_eq!(by_ref.status, Status::Converged);
    assert_eq!(
        bits(&by_ref.history.error_2),
        bits(&by_as_mut.history.error_2)
    );
    // A boxed plant is a plant too.
    let mut boxed: Box<dyn Plant> = Box::new(seed_parts(60).1);
    let mut law3 = InverseParams::default().design(&nominal).unwrap();
    let o = TrialLoop::default()
        .run(&mut law3, &mut boxed, &reference, &u0)
        .unwrap();
    assert_eq!(bits(&o.history.error_2), bits(&by_ref.history.error_2));
}

#[test]
fn status_displays_its_result_file_name() {
    for s in [
        Status::Converged,
        Status::MaxIterations,
        Status::Diverged,
        Status::Stalled,
        Status::Failed,
    ] {
        assert_eq!(s.to_string(), s.as_str());
        // The serde name is the same string.
        assert_eq!(
            serde_json::to_string(&s).unwrap(),
            format!("\"{}\"", s.as_str())
        );
    }
    assert_eq!(Status::MaxIterations.to_string(), "max_iterations");
}

/// The QP path on an ill-posed nominal model: both outputs measure the first axis, so G is
/// singular (rank N of 2N) and G Δu = e has no solution for an e whose two axes differ. The
/// QP can be set up, but does not solve: the law reports the solver's status.
#[cfg(feature = "qp")]
fn ill_posed_qp(n: usize) -> ilc_laws::InverseLaw {
    let sys = zoh(1.0);
    let mut c = faer::Mat::<f64>::zeros(2, 4);
    c[(0, 0)] = 1.0;
    c[(1, 0)] = 1.0;
    let singular = StateSpace::new(
        sys.a().to_owned(),
        sys.b().to_owned(),
        c,
        None,
        TimeDomain::Discrete { dt: DT },
    )
    .unwrap();
    let nominal = Nominal::new(singular, n, vec![0.0; 4]).unwrap();
    InverseParams {
        solver: InverseSolver::Qp,
        gain: 1.0,
    }
    .design_inverse(&nominal)
    .unwrap()
}

/// Exact (LU) updates for the first `good` iterations, then the starved QP.
#[cfg(feature = "qp")]
struct FailsLater {
    good: usize,
    lu: Box<dyn LearningLaw>,
    qp: ilc_laws::InverseLaw,
}

#[cfg(feature = "qp")]
impl LearningLaw for FailsLater {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        if trial.iteration < self.good {
            self.lu.update(trial, plant, next)
        } else {
            self.qp.update(trial, plant, next)
        }
    }
}

#[cfg(feature = "qp")]
#[test]
fn a_qp_that_does_not_solve_ends_the_loop_with_its_status_and_the_history() {
    let (nominal, mut plant, reference) = seed_parts(40);
    let u0 = vec![0.0; nominal.n_inputs()];
    let rules = StopRules {
        tolerance: 0.0,
        max_iterations: 10,
        stall_window: 0,
        ..StopRules::default()
    };
    let mut law = FailsLater {
        good: 2,
        lu: InverseParams::default().design(&nominal).unwrap(),
        qp: ill_posed_qp(40),
    };
    let o = TrialLoop::new(rules)
        .run(&mut law, &mut plant, &reference, &u0)
        .unwrap();
    let Status::QpFailed { status } = o.status else {
        panic!("expected qp_failed, got {} ({:?})", o.status, o.message);
    };
    // G Δu = e has no solution: clarabel certifies infeasibility (PrimalInfeasible here).
    assert!(
        !status.has_solution() && status.is_infeasible(),
        "{status:?}"
    );
    let want = Status::QpFailed { status };
    assert_eq!(o.status.as_str(), "qp_failed");
    assert_eq!(o.status.to_string(), format!("qp_failed ({status:?})"));
    assert!(o
        .message
        .as_deref()
        .unwrap_or("")
        .contains(&format!("{status:?}")));
    // Two good updates: trials of u_0, u_1, u_2 are kept, the same as the exact law's.
    assert_eq!(o.iterations, 2);
    assert_eq!(o.history.error_2.len(), 3);
    assert_eq!(o.history.trials, vec![1, 2, 3]);
    let (_, mut plant2, _) = seed_parts(40);
    let mut exact = InverseParams::default().design(&nominal).unwrap();
    let e = TrialLoop::new(StopRules {
        max_iterations: 2,
        ..rules
    })
    .run(&mut exact, &mut plant2, &reference, &u0)
    .unwrap();
    assert_eq!(bits(&o.history.error_2), bits(&e.history.error_2));
    assert_eq!(o.last().map(|s| s.iteration), Some(2));
    // Serialized with the solver's status.
    assert_eq!(
        serde_json::to_string(&o.status).unwrap(),
        format!(
            r#"{{"qp_failed":{{"status":{}}}}}"#,
            serde_json::to_string(&status).unwrap()
        )
    );

    // Failing at the very first update keeps the initial trial.
    let (_, mut plant3, _) = seed_parts(40);
    let mut qp = ill_posed_qp(40);
    let o = TrialLoop::new(rules)
        .run(&mut qp, &mut plant3, &reference, &u0)
        .unwrap();
    assert_eq!(o.status, want);
    assert_eq!((o.iterations, o.history.error_2.len()), (0, 1));
}

#[cfg(feature = "qp")]
#[test]
fn qp_setup_errors_carry_the_typed_opt_error() {
    let (nominal, _, _) = seed_parts(10);
    let settings = ilc_opt::QpSettings {
        tol_feas: -1.0,
        ..Default::default()
    };
    let err = InverseParams {
        solver: InverseSolver::Qp,
        gain: 1.0,
    }
    .design_with_qp_settings(&nominal, &settings);
    assert!(
        matches!(err, Err(LawError::Qp(_))),
        "{:?}",
        err.err().map(|e| e.to_string())
    );
}

#[test]
fn the_model_free_constructor_equals_the_designed_gradient_law() {
    let (nominal, _, reference) = seed_parts(50);
    let params = GradientParams {
        step: StepRule::Safeguarded { fallback: 0.5 },
    };
    let u0 = vec![0.0; nominal.n_inputs()];
    let rules = StopRules {
        max_iterations: 8,
        ..StopRules::default()
    };
    let mut designed = params.design(&nominal).unwrap();
    let mut free = params.design_model_free(50, 2, 2).unwrap();
    let (_, mut p1, _) = seed_parts(50);
    let (_, mut p2, _) = seed_parts(50);
    let a = TrialLoop::new(rules)
        .run(&mut designed, &mut p1, &reference, &u0)
        .unwrap();
    let b = TrialLoop::new(rules)
        .run(&mut free, &mut p2, &reference, &u0)
        .unwrap();
    assert_eq!(bits(&a.history.error_2), bits(&b.history.error_2));
    assert_eq!(a.trials, b.trials);
    assert!(matches!(
        GradientParams::default().design_model_free(50, 2, 1),
        Err(LawError::Unsupported(_))
    ));
    assert!(matches!(
        GradientParams {
            step: StepRule::Fixed { alpha: -1.0 }
        }
        .design_model_free(50, 2, 2),
        Err(LawError::InvalidParameter { .. })
    ));
}

#[test]
fn every_law_checks_the_lengths_of_the_trial_it_is_given() {
    let (nominal, mut plant, _) = seed_parts(20);
    let laws: Vec<Box<dyn LearningLaw>> = vec![
        InverseParams::default().design(&nominal).unwrap(),
        InverseParams {
            solver: InverseSolver::Recursion,
            gain: 1.0,
        }
        .design(&nominal)
        .unwrap(),
        NormOptimalParams::default().design(&nominal).unwrap(),
        LqrParams::default().design(&nominal).unwrap(),
        FilterParams::default().design(&nominal).unwrap(),
        GradientParams::default().design(&nominal).unwrap(),
    ];
    let ok = vec![0.0; 40];
    let short = vec![0.0; 39];
    let names = [
        "qp-lu",
        "qp-recursion",
        "norm_optimal",
        "lqr",
        "filter",
        "gradient",
    ];
    for (name, mut law) in names.into_iter().zip(laws) {
        for (u, e, next_len, what) in [
            (&short, &ok, 40, "trial input u_k"),
            (&ok, &short, 40, "trial error e_k"),
            (&ok, &ok, 39, "next input"),
        ] {
            let view = TrialView {
                iteration: 0,
                u,
                y: &ok,
                e,
                error_norm: 1.0,
            };
            let mut next = vec![0.0; next_len];
            match law.update(&view, &mut plant, &mut next) {
                Err(LawError::Length { what: w, .. }) => assert_eq!(w, what, "{name}"),
                other => panic!("{name}: {what} too short gave {:?}", other.map(|_| ())),
            }
        }
    }
}

/// A user plant standing for hardware that faults on the third trial.
struct Flaky {
    inner: SimulatedPlant,
}

impl Plant for Flaky {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        if self.inner.trials() == 2 {
            return Err(PlantError::trial("encoder lost"));
        }
        self.inner.run(u, y)
    }
    fn trials(&self) -> usize {
        self.inner.trials()
    }
}

#[test]
fn a_plant_fault_fails_the_run_with_the_plants_message() {
    let (nominal, plant, reference) = seed_parts(30);
    let mut plant = Flaky { inner: plant };
    let mut law = InverseParams::default().design(&nominal).unwrap();
    let o = TrialLoop::default()
        .run(&mut law, &mut plant, &reference, &vec![0.0; 60])
        .unwrap();
    assert_eq!(o.status, Status::Failed);
    assert_eq!(o.history.error_2.len(), 2);
    assert_eq!(
        o.message.as_deref(),
        Some("plant trial failed: encoder lost")
    );
    // A wrong length from the plant is a model (dimension) error, as before the move.
    let mut sim = SimulatedPlant::new(&zoh(1.0), 30, &[0.0; 4]).unwrap();
    let err: LawError = sim.run(&[0.0; 3], &mut [0.0; 60]).unwrap_err().into();
    assert!(matches!(err, LawError::Model(ModelError::Dimension { .. })));
}

#[test]
fn public_api_types_are_send_and_sync() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Status>();
    send_sync::<LawError>();
    send_sync::<PlantError>();
    send_sync::<Outcome>();
    send::<Box<dyn LearningLaw>>();
    send::<Box<dyn Plant>>();
}
