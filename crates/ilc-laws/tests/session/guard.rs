//! The machine guard of the trial loop: no input beyond the limits reaches the plant (checked
//! by a plant that records every input it is handed, probes included), the divergence rule
//! stops the seed's ILC-QP on the robot with an actuator lag (real-machines.md §1) at k = 4 and
//! hands back u_2 (‖e₂‖ = 3.890902), and a healthy non-monotone law (the BB gradient on the
//! seed, 2000 iterations) runs as it does unguarded, bit for bit.
use crate::common::{actual, seed, DT, N};
use faer::Mat;
use ilc_laws::guard::{Divergence, Guard};
use ilc_laws::{
    Design, Experiment, GradientParams, InverseParams, LearningLaw, NormOptimalParams, Plant,
    PlantError, SimulatedPlant, Status, StopRules, TrialLoop,
};
use ilc_model::{Discretization, StateSpace, TimeDomain};

/// A plant that records the largest |u| of every input it runs, and the inputs.
struct Recording<P> {
    inner: P,
    inputs: Vec<Vec<f64>>,
}

impl<P: Plant> Plant for Recording<P> {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        self.inputs.push(u.to_vec());
        self.inner.run(u, y)
    }
    fn trials(&self) -> usize {
        self.inner.trials()
    }
}

/// The robot-lag actual axis pair of real-machines.md §1, built here from its ODE
/// (M = 1.25, c = 0.2, τ = 0.02), state [p, v, f] per axis with ṗ = v.
fn robot_lag() -> SimulatedPlant {
    let (m, c, tau) = (1.25, 0.2, 0.02);
    let mut a = Mat::zeros(6, 6);
    let mut b = Mat::zeros(6, 2);
    let mut cm = Mat::zeros(2, 6);
    for axis in 0..2 {
        let (p, v, f) = (3 * axis, 3 * axis + 1, 3 * axis + 2);
        a[(p, v)] = 1.0;
        a[(v, v)] = -c / m;
        a[(v, f)] = 1.0 / m;
        a[(f, f)] = -1.0 / tau;
        b[(f, axis)] = 1.0 / tau;
        cm[(axis, p)] = 1.0;
    }
    let sys = StateSpace::new(a, b, cm, None, TimeDomain::Continuous)
        .unwrap()
        .discretize(DT, Discretization::ZeroOrderHold)
        .unwrap();
    SimulatedPlant::new(&sys, N, &[0.0; 6]).unwrap()
}

fn rules(max_iterations: usize) -> StopRules {
    StopRules {
        max_iterations,
        stall_window: 0,
        ..StopRules::default()
    }
}

#[test]
fn ilc_qp_on_the_lagged_robot_stops_at_its_first_sustained_growth_and_hands_back_u2() {
    let s = seed();
    let mut law = InverseParams::default().design(&s.nominal).unwrap();
    let unguarded = TrialLoop::new(rules(10))
        .keep_every_snapshot(true)
        .run(law.as_mut(), &mut robot_lag(), &s.reference, &s.u0)
        .unwrap();
    // The spec's figures, from this loop without a guard.
    let e = &unguarded.history.error_2;
    for (k, want) in [10.982385, 6.032246, 3.890902, 73.27883, 1774.029]
        .iter()
        .enumerate()
    {
        assert!((e[k] - want).abs() < 1e-6 * want, "‖e_{k}‖ = {}", e[k]);
    }
    let mut law = InverseParams::default().design(&s.nominal).unwrap();
    let guarded = TrialLoop::new(rules(10))
        .guard(Guard::machine(None))
        .run(law.as_mut(), &mut robot_lag(), &s.reference, &s.u0)
        .unwrap();
    assert_eq!(guarded.status, Status::Diverging, "{:?}", guarded.message);
    assert_eq!(
        guarded.iterations, 4,
        "73.3 and 1774: two strikes past ‖e₀‖"
    );
    let best = guarded.best.as_ref().unwrap();
    assert_eq!(best.iteration, 2);
    assert!((best.error - 3.890902).abs() < 1e-6);
    let u2 = &unguarded.snapshots[2].u;
    assert_eq!(
        guarded.next_input.as_ref(),
        Some(u2),
        "the next input is u_2 itself"
    );
    assert!(guarded.message.unwrap().contains("3.890902 at iteration 2"));
}

#[test]
fn the_bb_gradient_on_the_seed_survives_the_divergence_rule_unchanged() {
    // BB spikes to 146× its best and stays above twice its best for up to 7 trials, but never
    // grows three trials in a row above twice its best (nor twice past ‖e₀‖).
    let s = seed();
    let run = |guard: Guard| {
        let mut law = GradientParams::default().design(&s.nominal).unwrap();
        TrialLoop::new(rules(2000))
            .guard(guard)
            .run(law.as_mut(), &mut actual(0.8), &s.reference, &s.u0)
            .unwrap()
    };
    let (plain, guarded) = (run(Guard::default()), run(Guard::machine(None)));
    // How non-monotone it is: the largest ratio to the best so far, and the longest run of
    // trials above twice the best (a rule "three trials above 2× the best" would stop it).
    let (mut best, mut worst, mut streak, mut longest) = (f64::INFINITY, 0.0_f64, 0, 0);
    for &e in &plain.history.error_2 {
        worst = worst.max(e / best);
        streak = if e > 2.0 * best { streak + 1 } else { 0 };
        longest = longest.max(streak);
        best = best.min(e);
    }
    assert!(worst > 10.0, "the trace spikes: {worst}");
    assert!(
        longest >= 3,
        "it stays above twice its best for {longest} trials"
    );
    assert_eq!(
        guarded.status, plain.status,
        "{:?} (longest run above twice the best: {longest})",
        guarded.message
    );
    assert_eq!(guarded.iterations, 2000);
    assert_eq!(guarded.history.error_2, plain.history.error_2);
    assert!(guarded.clipped.is_empty());
}

#[test]
fn no_input_beyond_the_limits_reaches_the_plant_probes_included() {
    let s = seed();
    let designs: Vec<(&str, Box<dyn LearningLaw>)> = vec![
        ("qp", InverseParams::default().design(&s.nominal).unwrap()),
        ("bb", GradientParams::default().design(&s.nominal).unwrap()),
        (
            "norm-optimal",
            NormOptimalParams {
                r: 1e-4,
                ..NormOptimalParams::default()
            }
            .design(&s.nominal)
            .unwrap(),
        ),
    ];
    for (name, mut law) in designs {
        for (limit, change) in [(2.0, None), (40.0, None), (2.0, Some(0.1))] {
            let guard = Guard {
                input_limit: Some(vec![limit]),
                max_input_change: change.map(|d| vec![d]),
                divergence: Some(Divergence::default()),
            };
            let mut plant = Recording {
                inner: robot_lag(),
                inputs: Vec::new(),
            };
            let out = TrialLoop::new(rules(30))
                .guard(guard)
                .run(law.as_mut(), &mut plant, &s.reference, &s.u0)
                .unwrap();
            let max = plant
                .inputs
                .iter()
                .flatten()
                .fold(0.0_f64, |m, x| m.max(x.abs()));
            assert!(
                max <= limit,
                "{name}, limit {limit}: the plant was handed |u| = {max}"
            );
            if let Some(d) = change {
                // Consecutive trials (not probes) differ by at most d per sample.
                let trials: Vec<&Vec<f64>> = match name {
                    "bb" => plant.inputs.iter().step_by(2).collect(),
                    _ => plant.inputs.iter().collect(),
                };
                for w in trials.windows(2) {
                    let step = w[0]
                        .iter()
                        .zip(w[1])
                        .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
                    assert!(step <= d + 1e-12, "{name}: a change of {step} > {d}");
                }
            }
            // What the laws asked beyond the limit is recorded, and only that (without a
            // change limit, which acts first and may leave nothing beyond the limit).
            let asked_beyond = out.clipped.iter().any(|c| c.max_requested > limit);
            assert!(
                change.is_some() || asked_beyond == out.clipped.iter().any(|c| c.beyond_limit > 0),
                "{name}: {:?}",
                out.clipped
            );
            if name == "qp" && limit < 3.0 {
                assert!(
                    !out.clipped.is_empty(),
                    "ILC-QP asks beyond 2 on this robot"
                );
                assert!(matches!(out.clipped[0].experiment, Experiment::Trial(_)));
            }
            if name == "bb" && change.is_some() {
                assert!(
                    out.clipped
                        .iter()
                        .any(|c| matches!(c.experiment, Experiment::Probe { .. })),
                    "the probes are guarded too: {:?}",
                    out.clipped
                );
            }
        }
    }
}

#[test]
fn an_initial_input_beyond_the_limit_is_refused() {
    let s = seed();
    let max = s.u0.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let guard = Guard::machine(Some(vec![0.5 * max]));
    let err = TrialLoop::new(rules(5))
        .guard(guard)
        .start(&s.reference, &s.u0)
        .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("input_limit"), "{text}");
    // Bad settings are refused before anything runs.
    for bad in [
        Guard {
            input_limit: Some(vec![0.0]),
            ..Guard::default()
        },
        Guard {
            divergence: Some(Divergence {
                window: 0,
                ..Divergence::default()
            }),
            ..Guard::default()
        },
        Guard {
            max_input_change: Some(vec![f64::NAN]),
            ..Guard::default()
        },
        Guard {
            divergence: Some(Divergence {
                growth: 1.0,
                ..Divergence::default()
            }),
            ..Guard::default()
        },
        Guard {
            divergence: Some(Divergence {
                patience: 0,
                ..Divergence::default()
            }),
            ..Guard::default()
        },
    ] {
        assert!(
            TrialLoop::new(rules(5))
                .guard(bad.clone())
                .start(&s.reference, &s.u0)
                .is_err(),
            "{bad:?}"
        );
    }
}

/// A law whose second update puts a NaN into its input, and whose updates ask for a probe.
struct Broken {
    updates: usize,
    probe: bool,
}

impl LearningLaw for Broken {
    fn update(
        &mut self,
        trial: &ilc_laws::TrialView<'_>,
        plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<ilc_laws::UpdateInfo, ilc_laws::LawError> {
        self.updates += 1;
        next.copy_from_slice(trial.u);
        if self.updates == 2 {
            next[3] = f64::NAN;
            if self.probe {
                let mut y = vec![0.0; trial.y.len()];
                plant.run(next, &mut y)?;
            }
        }
        Ok(ilc_laws::UpdateInfo::default())
    }
}

#[test]
fn a_non_finite_input_never_reaches_the_machine_even_without_a_limit() {
    let s = seed();
    for probe in [false, true] {
        let mut plant = Recording {
            inner: actual(0.8),
            inputs: Vec::new(),
        };
        let mut law = Broken { updates: 0, probe };
        let out = TrialLoop::new(rules(10))
            .guard(Guard::machine(None))
            .run(&mut law, &mut plant, &s.reference, &s.u0)
            .unwrap();
        assert_eq!(out.status, Status::Failed, "{:?}", out.message);
        assert!(out.message.unwrap().contains("not handed to the machine"));
        assert!(
            plant.inputs.iter().flatten().all(|x| x.is_finite()),
            "probe {probe}: a NaN reached the plant"
        );
    }
    // A non-finite u_0 is refused when the guard is on, with or without a limit.
    let mut u0 = s.u0.clone();
    u0[5] = f64::INFINITY;
    assert!(TrialLoop::new(rules(3))
        .guard(Guard::machine(None))
        .start(&s.reference, &u0)
        .is_err());
}
