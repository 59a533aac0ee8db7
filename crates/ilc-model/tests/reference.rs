//! Reference claims: the seed circle passes its four waypoints, the smooth profile starts and
//! ends at rest after one full turn, and waypoints outside the window are errors.
mod common;

use common::vec_max_abs_diff;
use ilc_model::{AngleProfile, Circle, ModelError, OutputWindow, Reference};
use std::f64::consts::PI;

const DT: f64 = 0.05;

fn window(n_steps: usize) -> OutputWindow {
    OutputWindow {
        n_steps,
        relative_degree: 1,
    }
}

#[test]
fn seed_circle_passes_the_quarter_points() {
    for n in [200, 40, 1000] {
        let r = Reference::circle(&Circle::seed(), DT, window(n)).unwrap();
        assert_eq!(r.lifted().len(), 2 * n);
        assert_eq!(r.n_outputs(), 2);
        // (0,0) at t = 0 (before the window), (−1,1) at N/4, (−2,0) at N/2, (−1,−1) at 3N/4,
        // back to (0,0) at N.
        let start = Circle::seed().position(0.0, n as f64 * DT);
        assert!(vec_max_abs_diff(&start, &[0.0, 0.0]) < 1e-15);
        for (step, point) in [
            (n / 4, [-1.0, 1.0]),
            (n / 2, [-2.0, 0.0]),
            (3 * n / 4, [-1.0, -1.0]),
            (n, [0.0, 0.0]),
        ] {
            let at = r.at_step(step).unwrap();
            assert!(
                vec_max_abs_diff(at, &point) < 1e-12,
                "N = {n}, step {step}: {at:?}"
            );
        }
        // Every sample lies on the unit circle about (−1, 0), time-major (x, y) pairs.
        for xy in r.lifted().chunks_exact(2) {
            assert!((((xy[0] + 1.0).powi(2) + xy[1].powi(2)).sqrt() - 1.0).abs() < 1e-14);
        }
        // The lifted vector starts at output step 1.
        assert!(vec_max_abs_diff(&r.lifted()[..2], r.at_step(1).unwrap()) <= 0.0);
    }
}

#[test]
fn seed_waypoints_are_taken_from_the_reference() {
    let r = Reference::circle(&Circle::seed(), DT, window(200)).unwrap();
    let w = r.waypoints(&[50, 100, 150]).unwrap();
    assert_eq!(
        w.iter().map(|w| w.step).collect::<Vec<_>>(),
        vec![50, 100, 150]
    );
    for (w, p) in w.iter().zip([[-1.0, 1.0], [-2.0, 0.0], [-1.0, -1.0]]) {
        assert!(vec_max_abs_diff(&w.position, &p) < 1e-12);
    }
}

#[test]
fn waypoints_outside_the_window_are_errors() {
    let r = Reference::circle(&Circle::seed(), DT, window(200)).unwrap();
    for bad in [0, 201, 10_000] {
        assert!(r.at_step(bad).is_none());
        assert!(matches!(
            r.waypoints(&[50, bad]),
            Err(ModelError::InvalidParameter {
                what: "waypoint step",
                ..
            })
        ));
    }
    // A shifted window (r = 2) covers steps 2..=N+1.
    let shifted = Reference::circle(
        &Circle::seed(),
        DT,
        OutputWindow {
            n_steps: 200,
            relative_degree: 2,
        },
    )
    .unwrap();
    assert!(shifted.at_step(1).is_none() && shifted.at_step(201).is_some());
    assert!(shifted.waypoints(&[1]).is_err());
}

#[test]
fn smooth_profile_starts_and_ends_at_rest() {
    let circle = Circle {
        profile: AngleProfile::Smooth,
        ..Circle::seed()
    };
    let period = 200.0 * DT;
    assert!(circle.angle(0.0, period).abs() < 1e-15);
    assert!((circle.angle(period, period) - 2.0 * PI).abs() < 1e-12);
    assert!(circle.angular_rate(0.0, period).abs() < 1e-15);
    assert!(circle.angular_rate(period, period).abs() < 1e-12);
    // Peak rate 2·2π/T at T/2, never negative; ω is the derivative of θ (central differences).
    assert!((circle.angular_rate(period / 2.0, period) - 4.0 * PI / period).abs() < 1e-12);
    let h = 1e-5;
    for k in 1..100 {
        let t = period * k as f64 / 100.0;
        let w = circle.angular_rate(t, period);
        assert!(w >= 0.0);
        let fd = (circle.angle(t + h, period) - circle.angle(t - h, period)) / (2.0 * h);
        assert!(
            (fd - w).abs() < 1e-8,
            "t = {t}: ω = {w}, finite difference {fd}"
        );
    }
    // It is still a closed circle through the seed's quarter points (at other times).
    let r = Reference::circle(&circle, DT, window(200)).unwrap();
    assert!(vec_max_abs_diff(r.at_step(200).unwrap(), &[0.0, 0.0]) < 1e-12);
    assert!(vec_max_abs_diff(r.at_step(100).unwrap(), &[-2.0, 0.0]) < 1e-12);
}

#[test]
fn uniform_profile_has_constant_rate() {
    let c = Circle::seed();
    let period = 10.0;
    for t in [0.0, 2.5, 10.0] {
        assert!((c.angular_rate(t, period) - 2.0 * PI / period).abs() < 1e-15);
    }
    assert!((c.angle(period, period) - 2.0 * PI).abs() < 1e-15);
}

#[test]
fn bad_circles_are_errors() {
    for radius in [0.0, -1.0, f64::NAN] {
        let c = Circle {
            radius,
            ..Circle::seed()
        };
        assert!(Reference::circle(&c, DT, window(10)).is_err());
    }
    let c = Circle {
        center: [f64::INFINITY, 0.0],
        ..Circle::seed()
    };
    assert!(Reference::circle(&c, DT, window(10)).is_err());
}

#[test]
fn reference_from_a_closure_samples_the_window_steps() {
    // r = 2 (forward Euler): block i is output step i + 2, and the closure sees that step.
    let window = OutputWindow {
        n_steps: 5,
        relative_degree: 2,
    };
    let mut seen = Vec::new();
    let r = Reference::from_fn(window, 2, |step| {
        seen.push(step);
        vec![step as f64, -(step as f64)]
    })
    .unwrap();
    assert_eq!(seen, vec![2, 3, 4, 5, 6]);
    assert_eq!(r.n_outputs(), 2);
    assert_eq!(r.window(), window);
    assert_eq!(r.at_step(4), Some(&[4.0, -4.0][..]));
    // The same as from_samples with the samples written out; arrays work as well as Vecs.
    let from_array = Reference::from_fn(window, 2, |s| [s as f64, -(s as f64)]).unwrap();
    let samples = (2..7).flat_map(|s| [s as f64, -(s as f64)]).collect();
    assert_eq!(
        from_array,
        Reference::from_samples(2, window, samples).unwrap()
    );
    // The circle constructor is one instance of it.
    let w = OutputWindow {
        n_steps: 40,
        relative_degree: 1,
    };
    let (dt, period) = (0.05, 40.0 * 0.05);
    let circle = Circle::seed();
    let by_fn = Reference::from_fn(w, 2, |s| circle.position(s as f64 * dt, period)).unwrap();
    assert_eq!(by_fn, Reference::circle(&circle, dt, w).unwrap());
}

#[test]
fn reference_from_a_closure_rejects_bad_samples() {
    let window = OutputWindow {
        n_steps: 3,
        relative_degree: 1,
    };
    assert!(matches!(
        Reference::from_fn(window, 2, |_| vec![0.0; 3]),
        Err(ModelError::Dimension {
            what: "reference sample",
            rows: 3,
            ..
        })
    ));
    assert!(matches!(
        Reference::from_fn(window, 1, |s| [if s == 2 { f64::NAN } else { 0.0 }]),
        Err(ModelError::NonFinite { row: 1, .. })
    ));
}
