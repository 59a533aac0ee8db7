//! The stepped loop (ask/tell) against the loop that owns the plant: the same laws on the same
//! plant give the same history bit for bit, also when the session and the law's memory are
//! stored after every experiment and resumed with a freshly designed law (what `ilc learn`
//! does between two trials on a machine).
mod common;
// The machine guard's tests, folded into this binary (one link instead of two).
#[path = "session/guard.rs"]
mod guard;
use common::{actual, seed, N};
use ilc_laws::{
    ConstrainedParams, Design, Experiment, GradientParams, InverseParams, LearningLaw, LqrParams,
    Nominal, Outcome, Plant, Session, StepRule, StopRules, TrialLoop,
};

type Designer = fn(&Nominal) -> Box<dyn LearningLaw>;

fn laws() -> Vec<(&'static str, Designer, usize)> {
    vec![
        ("qp", |n| InverseParams::default().design(n).unwrap(), 10),
        (
            "lqr",
            |n| Box::new(LqrParams::default().design_lqr(n).unwrap()),
            30,
        ),
        ("bb", |n| GradientParams::default().design(n).unwrap(), 60),
        (
            "safeguarded",
            |n| {
                GradientParams {
                    step: StepRule::Safeguarded { fallback: 0.01 },
                }
                .design(n)
                .unwrap()
            },
            25,
        ),
        (
            "constrained",
            |n| {
                Box::new(
                    ConstrainedParams {
                        u_max: vec![2.0],
                        ..ConstrainedParams::default()
                    }
                    .design_with_offset(n, None, &ConstrainedParams::qp_settings())
                    .unwrap(),
                )
            },
            8,
        ),
    ]
}

fn rules(max_iterations: usize) -> StopRules {
    StopRules {
        tolerance: 1e-3,
        max_iterations,
        ..StopRules::default()
    }
}

/// Everything of an outcome but the wall times.
fn same(a: &Outcome, b: &Outcome, what: &str) {
    assert_eq!(a.status, b.status, "{what}: status");
    assert_eq!(a.iterations, b.iterations, "{what}: iterations");
    assert_eq!(a.trials, b.trials, "{what}: trials");
    assert_eq!(a.message, b.message, "{what}: message");
    assert_eq!(a.history.error_2, b.history.error_2, "{what}: ‖e‖₂");
    assert_eq!(a.history.error_inf, b.history.error_inf, "{what}: ‖e‖∞");
    assert_eq!(a.history.trials, b.history.trials, "{what}: trial counts");
    assert_eq!(a.history.step, b.history.step, "{what}: steps");
    assert_eq!(a.snapshots, b.snapshots, "{what}: snapshots");
}

#[test]
fn ask_tell_equals_the_driven_loop_bit_for_bit() {
    let s = seed();
    for (name, design, cap) in laws() {
        let mut law = design(&s.nominal);
        let mut plant = actual(0.8);
        let driven = TrialLoop::new(rules(cap))
            .run(law.as_mut(), &mut plant, &s.reference, &s.u0)
            .unwrap();

        let mut law = design(&s.nominal);
        let mut machine = actual(0.8);
        let mut session = TrialLoop::new(rules(cap))
            .start(&s.reference, &s.u0)
            .unwrap();
        let mut y = vec![0.0; s.reference.len()];
        let mut probes = 0;
        while let Some((experiment, u)) = session.ask() {
            if let Experiment::Probe { .. } = experiment {
                probes += 1;
            }
            machine.run(u, &mut y).unwrap();
            session.tell(law.as_mut(), &y).unwrap();
        }
        let told = session.into_outcome();
        same(&driven, &told, name);
        assert_eq!(told.trials, told.iterations + 1 + probes, "{name}: trials");
        if name == "bb" {
            assert_eq!(probes, told.iterations, "one probe per BB update");
        }
        if name == "safeguarded" {
            assert_eq!(
                probes,
                2 * told.iterations,
                "two probes per safeguarded update"
            );
        }
    }
}

#[test]
fn a_session_stored_after_every_experiment_resumes_with_a_new_law() {
    let s = seed();
    for (name, design, cap) in laws() {
        let mut law = design(&s.nominal);
        let driven = TrialLoop::new(rules(cap))
            .run(law.as_mut(), &mut actual(0.8), &s.reference, &s.u0)
            .unwrap();

        let mut machine = actual(0.8);
        let mut stored = serde_json::to_string(&(
            TrialLoop::new(rules(cap))
                .start(&s.reference, &s.u0)
                .unwrap(),
            serde_json::Value::Null,
        ))
        .unwrap();
        let mut y = vec![0.0; s.reference.len()];
        let mut steps = 0;
        let outcome = loop {
            // A new process: the law designed again, the session and memory read back.
            let (mut session, memory): (Session, serde_json::Value) =
                serde_json::from_str(&stored).unwrap();
            let mut law = design(&s.nominal);
            law.restore(&memory).unwrap();
            let Some((_, u)) = session.ask() else {
                break session.into_outcome();
            };
            machine.run(u, &mut y).unwrap();
            session.tell(law.as_mut(), &y).unwrap();
            stored = serde_json::to_string(&(&session, law.memory())).unwrap();
            steps += 1;
        };
        same(&driven, &outcome, name);
        assert_eq!(steps, outcome.trials, "{name}");
    }
}

#[test]
fn a_measured_output_of_the_wrong_length_is_refused_and_changes_nothing() {
    let s = seed();
    let mut law = InverseParams::default().design(&s.nominal).unwrap();
    let mut session = TrialLoop::new(rules(5)).start(&s.reference, &s.u0).unwrap();
    let before = session.clone();
    let err = session.tell(law.as_mut(), &[0.0; 3]).unwrap_err();
    assert!(err.to_string().contains("measured output"), "{err}");
    assert_eq!(session, before);
    assert_eq!(session.ask().map(|(e, _)| e), Some(Experiment::Trial(0)));
    assert_eq!(session.ask().map(|(_, u)| u.len()), Some(2 * N));
}

#[test]
fn a_session_stopped_at_a_probe_is_driven_to_the_end_by_a_new_plant() {
    let s = seed();
    let design = || GradientParams::default().design(&s.nominal).unwrap();
    let rules = rules(20);
    let mut law = design();
    let driven = TrialLoop::new(rules)
        .run(law.as_mut(), &mut actual(0.8), &s.reference, &s.u0)
        .unwrap();
    // Trial 0 told: the BB update waits for its probe; the session goes to storage.
    let mut session = TrialLoop::new(rules).start(&s.reference, &s.u0).unwrap();
    let mut law = design();
    let mut y = vec![0.0; s.reference.len()];
    actual(0.8).run(&s.u0, &mut y).unwrap();
    session.tell(law.as_mut(), &y).unwrap();
    assert!(matches!(session.ask(), Some((Experiment::Probe { .. }, _))));
    let stored = serde_json::to_string(&(&session, law.memory())).unwrap();
    let (mut session, memory): (Session, serde_json::Value) =
        serde_json::from_str(&stored).unwrap();
    session
        .check_resumable(
            &s.reference,
            s.u0.len(),
            &rules,
            &ilc_laws::Guard::default(),
        )
        .unwrap();
    let mut law = design();
    law.restore(&memory).unwrap();
    // Driven on another plant object, which has run nothing yet.
    session.drive(law.as_mut(), &mut actual(0.8), &mut |_, _| {});
    same(&driven, &session.into_outcome(), "resumed at a probe");
}

#[test]
fn a_stored_session_that_does_not_fit_the_loop_is_refused() {
    let s = seed();
    let session = TrialLoop::new(rules(5)).start(&s.reference, &s.u0).unwrap();
    assert!(session
        .check_resumable(
            &s.reference,
            s.u0.len(),
            &rules(5),
            &ilc_laws::Guard::default()
        )
        .is_ok());
    let other_rules = session.check_resumable(
        &s.reference,
        s.u0.len(),
        &rules(6),
        &ilc_laws::Guard::default(),
    );
    assert!(other_rules
        .unwrap_err()
        .to_string()
        .contains("stopping rules"));
    let short = session.check_resumable(
        &s.reference[1..],
        s.u0.len(),
        &rules(5),
        &ilc_laws::Guard::default(),
    );
    assert!(short.unwrap_err().to_string().contains("reference"));
    // A history cut by hand: one measured trial more than its entries.
    let mut text: serde_json::Value = serde_json::to_value(&session).unwrap();
    text["k"] = serde_json::json!(3);
    let edited: Session = serde_json::from_value(text).unwrap();
    let e = edited.check_resumable(
        &s.reference,
        s.u0.len(),
        &rules(5),
        &ilc_laws::Guard::default(),
    );
    assert!(e.unwrap_err().to_string().contains("iteration"));
}
