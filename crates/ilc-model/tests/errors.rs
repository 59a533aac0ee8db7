//! Every invalid input is an `Err` naming what is wrong, never a panic.
mod common;

use common::seed_zoh;
use faer::{mat, Mat};
use ilc_model::{
    contraction, expm, mat_from_rows, Circle, DenseLifted, Discretization, LiftedOperator,
    ModelError, OutputWindow, Reference, StateSpace, StateSpaceLifted, TimeDomain,
};

const DISCRETE: TimeDomain = TimeDomain::Discrete { dt: 0.1 };

fn dimension_of(r: Result<StateSpace, ModelError>) -> &'static str {
    match r {
        Err(ModelError::Dimension { what, .. }) => what,
        other => panic!("expected a dimension error, got {other:?}"),
    }
}

#[test]
fn dimension_mismatches_are_errors() {
    let ok_b = Mat::<f64>::zeros(2, 1);
    let ok_c = Mat::<f64>::zeros(1, 2);
    // A not square.
    let r = StateSpace::new(Mat::zeros(2, 3), ok_b.clone(), ok_c.clone(), None, DISCRETE);
    assert_eq!(dimension_of(r), "A");
    // B rows ≠ A rows.
    let r = StateSpace::new(
        Mat::zeros(2, 2),
        Mat::zeros(3, 1),
        ok_c.clone(),
        None,
        DISCRETE,
    );
    assert_eq!(dimension_of(r), "B");
    // C cols ≠ A cols.
    let r = StateSpace::new(
        Mat::zeros(2, 2),
        ok_b.clone(),
        Mat::zeros(1, 3),
        None,
        DISCRETE,
    );
    assert_eq!(dimension_of(r), "C");
    // D not p×m (both ways).
    for d in [Mat::zeros(2, 1), Mat::zeros(1, 2)] {
        let r = StateSpace::new(
            Mat::zeros(2, 2),
            ok_b.clone(),
            ok_c.clone(),
            Some(d),
            DISCRETE,
        );
        assert_eq!(dimension_of(r), "D");
    }
    // The error message names the matrix and its shape.
    let msg = StateSpace::new(Mat::zeros(2, 3), ok_b, ok_c, None, DISCRETE)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("A is 2×3"), "{msg}");
}

#[test]
fn non_finite_entries_are_errors() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut a = Mat::<f64>::identity(2, 2);
        a[(1, 0)] = bad;
        let r = StateSpace::new(a, Mat::zeros(2, 1), Mat::zeros(1, 2), None, DISCRETE);
        assert!(
            matches!(
                r,
                Err(ModelError::NonFinite {
                    what: "A",
                    row: 1,
                    col: 0,
                    ..
                })
            ),
            "{r:?}"
        );
        let r = StateSpace::new(
            Mat::identity(2, 2),
            mat![[0.0], [bad]],
            Mat::zeros(1, 2),
            None,
            DISCRETE,
        );
        assert!(matches!(r, Err(ModelError::NonFinite { what: "B", .. })));
        let r = StateSpace::new(
            Mat::identity(2, 2),
            Mat::zeros(2, 1),
            mat![[bad, 0.0]],
            None,
            DISCRETE,
        );
        assert!(matches!(r, Err(ModelError::NonFinite { what: "C", .. })));
        let r = StateSpace::new(
            Mat::identity(2, 2),
            Mat::zeros(2, 1),
            Mat::zeros(1, 2),
            Some(mat![[bad]]),
            DISCRETE,
        );
        assert!(matches!(r, Err(ModelError::NonFinite { what: "D", .. })));
        assert!(matches!(
            StateSpace::double_integrator_2d(bad),
            Err(ModelError::NonFinite { .. })
        ));
        assert!(matches!(
            expm(mat![[0.0, bad], [0.0, 0.0]].as_ref()),
            Err(ModelError::NonFinite { .. })
        ));
        // Simulation and lifting data.
        let plant = seed_zoh(1.0, 0.05);
        assert!(matches!(
            plant.simulate(&[0.0, bad, 0.0, 0.0], &[0.0; 4]),
            Err(ModelError::NonFinite { .. })
        ));
        assert!(matches!(
            plant.simulate(&[0.0; 4], &[0.0, 1.0, bad, 0.0]),
            Err(ModelError::NonFinite { row: 2, .. })
        ));
        assert!(matches!(
            DenseLifted::new(&plant, 5, &[bad, 0.0, 0.0, 0.0]),
            Err(ModelError::NonFinite { .. })
        ));
        let g = mat![[1.0, 0.0], [bad, 1.0]];
        assert!(matches!(
            contraction(g.as_ref(), Mat::<f64>::identity(2, 2).as_ref()),
            Err(ModelError::NonFinite { .. })
        ));
        assert!(matches!(
            contraction(Mat::<f64>::identity(2, 2).as_ref(), g.as_ref()),
            Err(ModelError::NonFinite { .. })
        ));
        let w = OutputWindow {
            n_steps: 1,
            relative_degree: 1,
        };
        assert!(matches!(
            DenseLifted::from_matrix(g.clone(), w),
            Err(ModelError::NonFinite { .. })
        ));
        assert!(Reference::from_samples(2, w, vec![0.0, bad]).is_err());
    }
}

#[test]
fn invalid_sample_times_are_errors() {
    let plant = StateSpace::double_integrator_2d(1.0).unwrap();
    for dt in [0.0, -0.05, f64::NAN, f64::INFINITY] {
        for method in [Discretization::ZeroOrderHold, Discretization::ForwardEuler] {
            assert!(
                matches!(
                    plant.discretize(dt, method),
                    Err(ModelError::InvalidParameter { what: "dt", .. })
                ),
                "dt = {dt}"
            );
        }
        let r = StateSpace::new(
            Mat::identity(1, 1),
            Mat::identity(1, 1),
            Mat::identity(1, 1),
            None,
            TimeDomain::Discrete { dt },
        );
        assert!(matches!(
            r,
            Err(ModelError::InvalidParameter { what: "dt", .. })
        ));
        let w = OutputWindow {
            n_steps: 8,
            relative_degree: 1,
        };
        assert!(Reference::circle(&Circle::seed(), dt, w).is_err());
    }
}

#[test]
fn wrong_time_domain_is_an_error() {
    let continuous = StateSpace::double_integrator_2d(1.0).unwrap();
    assert!(matches!(
        continuous.simulate(&[0.0; 4], &[0.0; 2]),
        Err(ModelError::WrongTimeDomain {
            expected: "discrete",
            ..
        })
    ));
    assert!(matches!(
        continuous.relative_degree(),
        Err(ModelError::WrongTimeDomain { .. })
    ));
    assert!(matches!(
        continuous.markov_parameters(3),
        Err(ModelError::WrongTimeDomain { .. })
    ));
    assert!(matches!(
        DenseLifted::new(&continuous, 10, &[0.0; 4]),
        Err(ModelError::WrongTimeDomain { .. })
    ));
    assert!(matches!(
        StateSpaceLifted::new(&continuous, 10, &[0.0; 4]),
        Err(ModelError::WrongTimeDomain { .. })
    ));
    // The message says what to do.
    let msg = DenseLifted::new(&continuous, 10, &[0.0; 4])
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("lifting needs a discrete-time model")
            && msg
                .contains("discretize it first: `.discretize(dt, Discretization::ZeroOrderHold)`"),
        "{msg}"
    );
    let discrete = seed_zoh(1.0, 0.05);
    assert!(discrete
        .discretize(0.05, Discretization::ZeroOrderHold)
        .unwrap_err()
        .to_string()
        .contains("already discrete"));
    assert!(matches!(
        discrete.discretize(0.05, Discretization::ZeroOrderHold),
        Err(ModelError::WrongTimeDomain {
            expected: "continuous",
            ..
        })
    ));
}

#[test]
fn plant_without_input_to_output_path_is_an_error() {
    // B = 0.
    let sys = StateSpace::new(
        mat![[0.5, 1.0], [0.0, 0.5]],
        Mat::zeros(2, 1),
        mat![[1.0, 0.0]],
        None,
        DISCRETE,
    )
    .unwrap();
    assert_eq!(
        sys.relative_degree(),
        Err(ModelError::NoInputToOutput { checked: 1 })
    );
    assert!(matches!(
        DenseLifted::new(&sys, 10, &[0.0; 2]),
        Err(ModelError::NoInputToOutput { .. })
    ));
    assert!(matches!(
        StateSpaceLifted::new(&sys, 10, &[0.0; 2]),
        Err(ModelError::NoInputToOutput { .. })
    ));
    // An unobservable input: u drives state 2, which never reaches y = x_1.
    let hidden = StateSpace::new(
        mat![[0.9, 0.0], [0.0, 0.5]],
        mat![[0.0], [1.0]],
        mat![[1.0, 0.0]],
        None,
        DISCRETE,
    )
    .unwrap();
    assert!(matches!(
        hidden.relative_degree(),
        Err(ModelError::NoInputToOutput { .. })
    ));
}

#[test]
fn contraction_dimension_mismatch_is_an_error() {
    let i3 = Mat::<f64>::identity(3, 3);
    let i4 = Mat::<f64>::identity(4, 4);
    assert!(matches!(
        contraction(i3.as_ref(), i4.as_ref()),
        Err(ModelError::Dimension {
            what: "G_actual",
            ..
        })
    ));
    let rect = Mat::<f64>::zeros(3, 4);
    assert!(matches!(
        contraction(i3.as_ref(), rect.as_ref()),
        Err(ModelError::Dimension {
            what: "G_nominal",
            ..
        })
    ));
    assert!(matches!(
        contraction(i3.as_ref(), Mat::<f64>::zeros(3, 3).as_ref()),
        Err(ModelError::Singular { .. })
    ));
}

#[test]
fn wrong_slice_lengths_are_errors() {
    let plant = seed_zoh(1.0, 0.05);
    let n_steps = 10;
    let dense = DenseLifted::new(&plant, n_steps, &[0.0; 4]).unwrap();
    let free = StateSpaceLifted::new(&plant, n_steps, &[0.0; 4]).unwrap();
    let ops: [&dyn LiftedOperator; 2] = [&dense, &free];
    for op in ops {
        let (ni, no) = (op.n_inputs(), op.n_outputs());
        assert_eq!((ni, no), (20, 20));
        let mut out = vec![0.0; no];
        for bad in [0, ni - 1, ni + 1] {
            assert!(matches!(
                op.apply(&vec![0.0; bad], &mut out),
                Err(ModelError::Dimension { .. })
            ));
            assert!(matches!(
                op.apply_transpose(&vec![0.0; bad], &mut out),
                Err(ModelError::Dimension { .. })
            ));
        }
        for bad in [0, no - 1, no + 3] {
            let mut short = vec![0.0; bad];
            assert!(matches!(
                op.apply(&vec![0.0; ni], &mut short),
                Err(ModelError::Dimension { .. })
            ));
            assert!(matches!(
                op.apply_transpose(&vec![0.0; no], &mut short),
                Err(ModelError::Dimension { .. })
            ));
        }
    }
    // x0 of the wrong length and N = 0.
    assert!(matches!(
        DenseLifted::new(&plant, n_steps, &[0.0; 3]),
        Err(ModelError::Dimension { what: "x0", .. })
    ));
    assert!(matches!(
        StateSpaceLifted::new(&plant, n_steps, &[0.0; 5]),
        Err(ModelError::Dimension { .. })
    ));
    assert!(matches!(
        DenseLifted::new(&plant, 0, &[0.0; 4]),
        Err(ModelError::InvalidParameter { .. })
    ));
    // simulate: x0 and u lengths.
    assert!(matches!(
        plant.simulate(&[0.0; 3], &[0.0; 4]),
        Err(ModelError::Dimension { what: "x0", .. })
    ));
    assert!(matches!(
        plant.simulate(&[0.0; 4], &[0.0; 3]),
        Err(ModelError::Dimension { what: "u", .. })
    ));
    // A dense matrix whose size is not a multiple of the trial length.
    let w = OutputWindow {
        n_steps: 3,
        relative_degree: 1,
    };
    assert!(matches!(
        DenseLifted::from_matrix(Mat::zeros(7, 6), w),
        Err(ModelError::Dimension { .. })
    ));
    assert!(matches!(
        Reference::from_samples(2, w, vec![0.0; 5]),
        Err(ModelError::Dimension { .. })
    ));
}

#[test]
fn ragged_rows_are_errors() {
    let ragged = vec![vec![1.0, 2.0], vec![3.0]];
    assert!(matches!(
        mat_from_rows("A", &ragged),
        Err(ModelError::Dimension { what: "A", .. })
    ));
    let one = vec![vec![1.0]];
    for (a, b, c) in [
        (&ragged, &vec![vec![1.0], vec![1.0]], &vec![vec![1.0, 0.0]]),
        (
            &vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            &vec![vec![1.0], vec![]],
            &vec![vec![1.0, 0.0]],
        ),
        (
            &vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            &vec![vec![1.0], vec![1.0]],
            &vec![vec![1.0, 0.0], vec![1.0]],
        ),
    ] {
        assert!(matches!(
            StateSpace::from_rows(a, b, c, None, DISCRETE),
            Err(ModelError::Dimension { .. })
        ));
    }
    let d_ragged = vec![vec![1.0], vec![1.0, 2.0]];
    assert!(matches!(
        StateSpace::from_rows(
            &one,
            &one,
            &[vec![1.0], vec![1.0]],
            Some(&d_ragged),
            DISCRETE
        ),
        Err(ModelError::Dimension { .. })
    ));
    // The well-formed version works.
    let sys = StateSpace::from_rows(&one, &one, &one, Some(&one), DISCRETE).unwrap();
    assert_eq!((sys.n_states(), sys.n_inputs(), sys.n_outputs()), (1, 1, 1));
}

#[test]
fn expm_of_a_non_square_matrix_is_an_error() {
    assert!(matches!(
        expm(Mat::<f64>::zeros(2, 3).as_ref()),
        Err(ModelError::Dimension { .. })
    ));
}
