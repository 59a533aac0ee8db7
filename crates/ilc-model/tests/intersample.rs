//! The intersample error of a ZOH input: the closed form of the alternating double integrator,
//! an independent evaluation of y(t) by the exponential of the augmented matrix, convergence in
//! the number of substeps towards a maximum that falls between the grid instants, and the
//! argument checks.
mod common;

use common::{vec_max_abs, vec_max_abs_diff, Rng};
use faer::Mat;
use ilc_model::{
    intersample_error, intersample_trace, Discretization, IntersampleSettings, ModelError,
    OutputWindow, StateSpace, TimeDomain,
};

/// The seed numbers: actual velocity gain m = 0.8, amplitude a = 31.9, dt = 0.05, N = 200.
const M: f64 = 0.8;
const AMP: f64 = 31.9;
const DT: f64 = 0.05;
const N: usize = 200;

fn settings(substeps: usize) -> IntersampleSettings {
    IntersampleSettings { substeps }
}

/// u_x = +a at even k, −a at odd k, u_y = 0, time-major (m = 2 inputs).
fn alternating_input(n: usize, a: f64) -> Vec<f64> {
    (0..n)
        .flat_map(|k| [if k % 2 == 0 { a } else { -a }, 0.0])
        .collect()
}

/// Closed form, for the steady alternating regime of the seed plant.
///
/// Per axis the plant is ṗ = m v, v̇ = u (state (p, v), `double_integrator_2d(m)`), so
/// p̈ = m u: the brief's ẋ = v, v̇ = m u with its velocity ẋ = m v. Take u = +a on [0, dt),
/// p(0) = 0 and v(0) = v₀. Then v(t) = v₀ + a t and p(t) = m (v₀ t + a t²/2). The chord from
/// p(0) to p(dt) is (t/dt)·p(dt), and
///
///   p(t) − (t/dt) p(dt) = m (v₀ t + a t²/2) − t·m (v₀ + a dt/2) = −(m a/2)·t (dt − t),
///
/// whatever v₀: the bulge of a parabola below its chord is fixed by its curvature m a, and its
/// extreme, at the midpoint t = dt/2, is m a dt²/8.
///
/// Periodicity: with v₀ = −a dt/2 (ṗ(0) = −m a dt/2) the velocity runs from −a dt/2 to +a dt/2
/// over the interval and p(dt) = m dt (v₀ + a dt/2) = 0. The next interval has u = −a from
/// v = +a dt/2: the mirror image, back to v = −a dt/2 and p = 0. So every sampled position is 0
/// (the reference below is the exact sampled output, all zeros, and the sampled error is 0) and
/// the continuous position reaches −m a dt²/8 and +m a dt²/8 in alternate intervals, at their
/// midpoints. An even S puts a substep on the midpoint (j = S/2), so the maximum is exactly
/// m a dt²/8 = 0.8 · 31.9 · 0.05² / 8 = 7.975 mm.
#[test]
fn alternating_double_integrator_matches_closed_form() {
    let sys = StateSpace::double_integrator_2d(M).unwrap();
    let u = alternating_input(N, AMP);
    let window = OutputWindow {
        n_steps: N,
        relative_degree: 1,
    };
    let reference = vec![0.0; 2 * N];
    let x0 = [0.0, -AMP * DT / 2.0, 0.0, 0.0];
    let bulge = M * AMP * DT * DT / 8.0;

    for substeps in [2, 8, 32, 64, 256] {
        let e =
            intersample_error(&sys, DT, &x0, &u, &reference, window, &settings(substeps)).unwrap();
        assert_eq!(e.substeps, substeps);
        let rel = (e.max - bulge).abs() / bulge;
        assert!(
            rel < 1e-12,
            "S = {substeps}: max {:.15e} m, closed form {bulge:.15e} m (rel. {rel:e})",
            e.max
        );
        assert!(
            e.sampled_max < 1e-12 * bulge,
            "S = {substeps}: sampled error {:e}",
            e.sampled_max
        );
        // At a midpoint of an interval of the window, t ∈ [dt, N·dt].
        let phase = e.time / DT;
        assert!(
            (phase.fract() - 0.5).abs() < 1e-9 && phase > 1.0 && phase < N as f64,
            "S = {substeps}: max at t = {} (t/dt = {phase})",
            e.time
        );
        if substeps == 32 {
            println!(
                "alternating ±{AMP} on the seed plant, m = {M}, dt = {DT}: intersample max \
                 {:.12} mm at t = {:.4} s, sampled max {:e} mm, closed form {:.12} mm \
                 (rel. difference {rel:e})",
                e.max * 1e3,
                e.time,
                e.sampled_max * 1e3,
                bulge * 1e3
            );
        }
    }

    // An odd S misses the midpoint: the nearest instants λ = (S ∓ 1)/(2S) see
    // 4·bulge·λ(1 − λ) = bulge·(1 − 1/S²), strictly less. The grid is what is measured.
    for substeps in [1, 3, 31] {
        let e =
            intersample_error(&sys, DT, &x0, &u, &reference, window, &settings(substeps)).unwrap();
        let s = substeps as f64;
        let expected = bulge * (1.0 - 1.0 / (s * s));
        assert!(
            (e.max - expected).abs() < 1e-12 * bulge,
            "S = {substeps}: max {:e}, expected {expected:e}",
            e.max
        );
    }

    // The reference being the exact sampled output: the sample instants of the trace agree
    // with the discrete simulation of the same plant to round-off.
    let trace = intersample_trace(&sys, DT, &x0, &u, &reference, window, &settings(32)).unwrap();
    assert_eq!(trace.len(), (N - 1) * 32 + 1);
    let sim = sys
        .discretize(DT, Discretization::ZeroOrderHold)
        .unwrap()
        .simulate(&x0, &u)
        .unwrap();
    for i in 0..N {
        let k = i * 32;
        assert!(trace.is_sample(k));
        assert!((trace.time(k) - (i + 1) as f64 * DT).abs() < 1e-12);
        let diff = vec_max_abs_diff(trace.output(k), sim.output(i + 1));
        assert!(diff < 1e-15, "sample {i}: {diff:e}");
        assert!(vec_max_abs(sim.output(i + 1)) < 1e-12 * bulge);
    }
}

/// e^M by scaling and squaring of a truncated Taylor series: a different algorithm from the
/// crate's Padé approximant, so the comparison below is not the same code path twice.
fn expm_taylor(m: &Mat<f64>) -> Mat<f64> {
    let n = m.nrows();
    let norm = (0..n)
        .map(|j| (0..n).map(|i| m[(i, j)].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let squarings = if norm > 0.25 {
        (norm / 0.25).log2().ceil() as i32
    } else {
        0
    };
    let scale = 0.5_f64.powi(squarings);
    let a = Mat::from_fn(n, n, |i, j| m[(i, j)] * scale);
    let mut term = Mat::<f64>::identity(n, n);
    let mut sum = Mat::<f64>::identity(n, n);
    for k in 1..=24 {
        let next = &term * &a;
        term = Mat::from_fn(n, n, |i, j| next[(i, j)] / k as f64);
        sum = Mat::from_fn(n, n, |i, j| sum[(i, j)] + term[(i, j)]);
    }
    for _ in 0..squarings {
        sum = &sum * &sum;
    }
    sum
}

/// y(t) of a random stable continuous system at every evaluated instant, against
/// [x(t); u] = exp([[A, B], [0, 0]]·λ dt)·[x_s; u_s] from each sample s (one exponential per
/// offset λ = j/S applied to the sample state, no substep recursion), with the samples x_s
/// themselves from exp([[A, B], [0, 0]]·dt). Relative degrees 0, 1, 2 of the window, so the
/// walk from t = 0 to the first step, D u at the samples and the zero input after the trial
/// are all covered.
#[test]
fn trace_matches_augmented_matrix_exponential() {
    let mut rng = Rng::new(0x1a7e_5a3d);
    let (n, dt, n_steps, substeps) = (3, 0.1, 40, 16);
    let mut compared = 0;
    for (m, p, with_d, r) in [
        (1, 1, false, 1),
        (1, 2, false, 2),
        (2, 2, true, 0),
        (1, 2, true, 1),
    ] {
        // ‖R‖_F < 3 for entries in [−1, 1), so every eigenvalue of R − 3 I has a negative
        // real part.
        let raw = rng.mat(n, n);
        let a = Mat::from_fn(n, n, |i, j| raw[(i, j)] - if i == j { 3.0 } else { 0.0 });
        let b = rng.mat(n, m);
        let c = rng.mat(p, n);
        let d = with_d.then(|| rng.mat(p, m));
        let sys = StateSpace::new(
            a.clone(),
            b.clone(),
            c.clone(),
            d.clone(),
            TimeDomain::Continuous,
        )
        .unwrap();
        assert!(sys.dominant_pole().unwrap().unwrap().re < 0.0);
        let d = d.unwrap_or_else(|| Mat::zeros(p, m));
        let x0 = rng.vec(n);
        let u = rng.vec(n_steps * m);
        let reference = rng.vec(n_steps * p);
        let window = OutputWindow {
            n_steps,
            relative_degree: r,
        };

        // The independent evaluation.
        let aug = |tau: f64| {
            Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
                (true, true) => a[(i, j)] * tau,
                (true, false) => b[(i, j - n)] * tau,
                _ => 0.0,
            })
        };
        let flows: Vec<Mat<f64>> = (0..=substeps)
            .map(|j| expm_taylor(&aug(j as f64 / substeps as f64 * dt)))
            .collect();
        let input = |k: usize| -> Vec<f64> {
            if k < n_steps {
                u[k * m..(k + 1) * m].to_vec()
            } else {
                vec![0.0; m]
            }
        };
        let flow = |e: &Mat<f64>, x: &[f64], uk: &[f64]| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    (0..n).map(|j| e[(i, j)] * x[j]).sum::<f64>()
                        + (0..m).map(|j| e[(i, n + j)] * uk[j]).sum::<f64>()
                })
                .collect()
        };
        let output = |x: &[f64], uk: &[f64]| -> Vec<f64> {
            (0..p)
                .map(|i| {
                    (0..n).map(|j| c[(i, j)] * x[j]).sum::<f64>()
                        + (0..m).map(|j| d[(i, j)] * uk[j]).sum::<f64>()
                })
                .collect()
        };
        let mut samples = vec![x0.clone()];
        for k in 0..r + n_steps {
            let next = flow(&flows[substeps], &samples[k], &input(k));
            samples.push(next);
        }
        let (mut times, mut ys, mut refs) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..n_steps {
            let s = r + i;
            let last = i + 1 == n_steps;
            let count = if last { 1 } else { substeps };
            for (j, e_j) in flows.iter().enumerate().take(count) {
                let lambda = j as f64 / substeps as f64;
                let x = flow(e_j, &samples[s], &input(s));
                times.push((s as f64 + lambda) * dt);
                ys.extend(output(&x, &input(s)));
                for o in 0..p {
                    let (r0, r1) = (
                        reference[i * p + o],
                        if last {
                            0.0
                        } else {
                            reference[(i + 1) * p + o]
                        },
                    );
                    refs.push((1.0 - lambda) * r0 + lambda * r1);
                }
            }
        }

        let trace =
            intersample_trace(&sys, dt, &x0, &u, &reference, window, &settings(substeps)).unwrap();
        assert_eq!(trace.len(), times.len());
        assert_eq!(trace.n_outputs(), p);
        let case = format!("m = {m}, p = {p}, D = {with_d}, r = {r}");
        let dt_err = vec_max_abs_diff(trace.times(), &times);
        assert!(dt_err < 1e-12, "{case}: times differ by {dt_err:e}");
        let scale = vec_max_abs(&ys).max(1.0);
        let y_err = vec_max_abs_diff(trace.outputs(), &ys) / scale;
        assert!(
            y_err < 1e-10,
            "{case}: outputs differ by {y_err:e} (relative)"
        );
        let r_err = vec_max_abs_diff(trace.references(), &refs);
        assert!(r_err < 1e-14, "{case}: references differ by {r_err:e}");
        // A sanity check that the comparison has teeth: the output moves between samples.
        let intersample_motion = (0..n_steps - 1)
            .map(|i| {
                vec_max_abs_diff(
                    &ys[(i * substeps + 8) * p..][..p],
                    &ys[i * substeps * p..][..p],
                )
            })
            .fold(0.0, f64::max);
        assert!(intersample_motion > 1e-3, "{case}: {intersample_motion:e}");

        // The maximum, its time and the sampled maximum against the independent values.
        let dev = |k: usize| {
            (0..p)
                .map(|o| (ys[k * p + o] - refs[k * p + o]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (mut best, mut best_k, mut sampled) = (0.0, 0, 0.0_f64);
        for k in 0..times.len() {
            if dev(k) > best {
                best = dev(k);
                best_k = k;
            }
            if k % substeps == 0 {
                sampled = sampled.max(dev(k));
            }
        }
        let e =
            intersample_error(&sys, dt, &x0, &u, &reference, window, &settings(substeps)).unwrap();
        assert!(
            (e.max - best).abs() < 1e-10 * best.max(1.0),
            "{case}: {} vs {best}",
            e.max
        );
        assert!(
            (e.sampled_max - sampled).abs() < 1e-10 * sampled.max(1.0),
            "{case}"
        );
        assert!(
            (e.time - times[best_k]).abs() < 1e-12,
            "{case}: {} vs {}",
            e.time,
            times[best_k]
        );
        assert!(e.max >= e.sampled_max);
        compared += 1;
    }
    assert_eq!(compared, 4);
}

/// A maximum between the grid instants. The alternating regime of the first test with the
/// reference r_s = ε(−1)^s instead of 0: on interval s, with τ = (t − s dt)/dt ∈ [0, 1] and
/// B = m a dt²/8, the chord-relative position is −(−1)^s·4Bτ(1 − τ) and the interpolated
/// reference ε(−1)^s(1 − 2τ), so
///
///   |y − r̂| = |f(τ)|,  f(τ) = 4Bτ(1 − τ) + ε(1 − 2τ)   (the same on every interval).
///
/// f is concave with f(0) = ε, f(1) = −ε and its peak at τ* = 1/2 − δ, δ = ε/(4B), where
/// f(τ*) = B(1 + 4δ²) ≥ ε = 4Bδ (their difference is B(1 − 2δ)²). With δ = 0.2 the true
/// maximum B·1.16 sits at τ* = 0.3, on no grid j/S with S a power of two; the grid max is
/// max_j |f(j/S)|, and it rises to B·1.16 as the nested grids refine.
#[test]
fn substep_count_converges_to_a_non_aligned_maximum() {
    let sys = StateSpace::double_integrator_2d(M).unwrap();
    let u = alternating_input(N, AMP);
    let window = OutputWindow {
        n_steps: N,
        relative_degree: 1,
    };
    let bulge = M * AMP * DT * DT / 8.0;
    let delta = 0.2;
    let eps = 4.0 * bulge * delta;
    let reference: Vec<f64> = (0..N)
        .flat_map(|i| {
            let step = window.step(i);
            [if step % 2 == 0 { eps } else { -eps }, 0.0]
        })
        .collect();
    let x0 = [0.0, -AMP * DT / 2.0, 0.0, 0.0];
    let true_max = bulge * (1.0 + 4.0 * delta * delta);
    let f = |tau: f64| 4.0 * bulge * tau * (1.0 - tau) + eps * (1.0 - 2.0 * tau);

    let mut values = Vec::new();
    for substeps in [1, 2, 4, 8, 16, 32, 64, 128, 256] {
        let e =
            intersample_error(&sys, DT, &x0, &u, &reference, window, &settings(substeps)).unwrap();
        let grid_max = (0..=substeps)
            .map(|j| f(j as f64 / substeps as f64).abs())
            .fold(0.0, f64::max);
        assert!(
            (e.max - grid_max).abs() < 1e-12 * true_max,
            "S = {substeps}: {:e} vs the grid's closed form {grid_max:e}",
            e.max
        );
        assert!(
            e.max < true_max * (1.0 - 1e-7),
            "S = {substeps}: the grid cannot reach the true max"
        );
        assert!((e.sampled_max - eps).abs() < 1e-12 * eps, "S = {substeps}");
        values.push((substeps, e.max));
    }
    for w in values.windows(2) {
        let ((s0, v0), (s1, v1)) = (w[0], w[1]);
        assert!(
            v1 >= v0 - 1e-14 * true_max,
            "S = {s1} gave {v1:e} < S = {s0}: {v0:e}"
        );
    }
    let v = |s: usize| {
        values
            .iter()
            .find(|(k, _)| *k == s)
            .map(|(_, v)| *v)
            .unwrap()
    };
    assert!(v(256) > v(1) * 1.4, "the refinement must matter here");
    let change = (v(256) - v(64)) / v(256);
    assert!(
        change > 0.0 && change < 1e-4,
        "64 → 256 changed by {change:e}"
    );
    let remaining = (true_max - v(256)) / true_max;
    assert!(
        remaining < 1e-5,
        "S = 256 is {remaining:e} below the true max"
    );
}

fn what_of<T: std::fmt::Debug>(r: Result<T, ModelError>) -> &'static str {
    match r {
        Err(ModelError::Dimension { what, .. })
        | Err(ModelError::NonFinite { what, .. })
        | Err(ModelError::InvalidParameter { what, .. }) => what,
        Err(ModelError::WrongTimeDomain { operation, .. }) => operation,
        other => panic!("expected an argument error, got {other:?}"),
    }
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    let sys = StateSpace::double_integrator_2d(M).unwrap();
    let n = 10;
    let window = OutputWindow {
        n_steps: n,
        relative_degree: 1,
    };
    let (x0, u, r) = (vec![0.0; 4], vec![1.0; 2 * n], vec![0.0; 2 * n]);
    let s = IntersampleSettings::default();
    let run =
        |sys: &StateSpace, dt, x0: &[f64], u: &[f64], r: &[f64], w, s: &IntersampleSettings| {
            let e = intersample_error(sys, dt, x0, u, r, w, s);
            let t = intersample_trace(sys, dt, x0, u, r, w, s);
            // Both entry points check the same way (compared as messages: NaN ≠ NaN).
            let message = |r: Option<&ModelError>| r.map(ToString::to_string);
            assert_eq!(message(e.as_ref().err()), message(t.as_ref().err()));
            e
        };
    assert!(run(&sys, DT, &x0, &u, &r, window, &s).is_ok());

    assert_eq!(what_of(run(&sys, DT, &x0[..3], &u, &r, window, &s)), "x0");
    assert_eq!(what_of(run(&sys, DT, &x0, &u[1..], &r, window, &s)), "u");
    assert_eq!(
        what_of(run(&sys, DT, &x0, &u, &r[..2 * n - 2], window, &s)),
        "reference"
    );
    let msg = run(&sys, DT, &x0, &u[1..], &r, window, &s)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("expected a vector of length 20"), "{msg}");

    let mut bad = u.clone();
    bad[5] = f64::NAN;
    assert_eq!(what_of(run(&sys, DT, &x0, &bad, &r, window, &s)), "u");
    let mut bad = r.clone();
    bad[3] = f64::INFINITY;
    assert_eq!(
        what_of(run(&sys, DT, &x0, &u, &bad, window, &s)),
        "reference"
    );
    let mut bad = x0.clone();
    bad[1] = f64::NEG_INFINITY;
    assert_eq!(what_of(run(&sys, DT, &bad, &u, &r, window, &s)), "x0");

    for dt in [0.0, -0.05, f64::NAN, f64::INFINITY] {
        assert_eq!(what_of(run(&sys, dt, &x0, &u, &r, window, &s)), "dt");
    }
    assert_eq!(
        what_of(run(&sys, DT, &x0, &u, &r, window, &settings(0))),
        "substeps"
    );
    let empty = OutputWindow {
        n_steps: 0,
        relative_degree: 1,
    };
    assert_eq!(
        what_of(run(&sys, DT, &x0, &[], &[], empty, &s)),
        "number of steps"
    );
    let huge = OutputWindow {
        n_steps: n,
        relative_degree: usize::MAX,
    };
    assert_eq!(
        what_of(run(&sys, DT, &x0, &u, &r, huge, &s)),
        "output window relative degree"
    );
    let discrete = sys.discretize(DT, Discretization::ZeroOrderHold).unwrap();
    assert_eq!(
        what_of(run(&discrete, DT, &x0, &u, &r, window, &s)),
        "intersample_error"
    );
    // A trace too large to allocate is refused, not a capacity-overflow panic.
    assert_eq!(
        what_of(intersample_trace(
            &sys,
            DT,
            &x0,
            &u,
            &r,
            window,
            &settings(usize::MAX / 4)
        )),
        "substeps"
    );
}

#[test]
fn overflow_is_a_non_finite_result_or_an_error_never_a_panic() {
    // ẋ = 50 x: e^{50·1} is finite, e^{50·k} overflows after ~15 samples.
    let unstable = StateSpace::from_rows(
        &[vec![50.0]],
        &[vec![1.0]],
        &[vec![1.0]],
        None,
        TimeDomain::Continuous,
    )
    .unwrap();
    let window = OutputWindow {
        n_steps: 40,
        relative_degree: 1,
    };
    let e = intersample_error(
        &unstable,
        1.0,
        &[1.0],
        &[0.0; 40],
        &[0.0; 40],
        window,
        &settings(4),
    )
    .unwrap();
    assert!(!e.max.is_finite() && !e.sampled_max.is_finite(), "{e:?}");
    // e^{1000·dt} itself overflows: the exponential reports it.
    let violent = StateSpace::from_rows(
        &[vec![1000.0]],
        &[vec![1.0]],
        &[vec![1.0]],
        None,
        TimeDomain::Continuous,
    )
    .unwrap();
    let r = intersample_error(
        &violent,
        1.0,
        &[1.0],
        &[0.0; 40],
        &[0.0; 40],
        window,
        &settings(1),
    );
    assert!(matches!(r, Err(ModelError::NoConvergence(_))), "{r:?}");
}

/// The chord error of a curved reference, as documented: an undamped oscillator
/// ẋ = ω [[0, −1], [1, 0]] x from x(0) = (R, 0), output y = x, runs exactly round the circle
/// of radius R once in T = N·dt, and the reference is that circle sampled. The sampled error
/// is 0; between two samples the arc bulges out of the chord by the sagitta R(1 − cos(Δθ/2)),
/// Δθ = 2π/N, at the midpoint: 1.2337e-4 for the seed circle's R = 1, N = 200 (0.123 mm).
#[test]
fn exact_circle_shows_the_chord_error() {
    use ilc_model::{AngleProfile, Circle, Reference};
    let (radius, n, dt) = (1.0, N, DT);
    let omega = 2.0 * std::f64::consts::PI / (n as f64 * dt);
    let sys = StateSpace::from_rows(
        &[vec![0.0, -omega], vec![omega, 0.0]],
        &[vec![0.0], vec![0.0]],
        &[vec![1.0, 0.0], vec![0.0, 1.0]],
        None,
        TimeDomain::Continuous,
    )
    .unwrap();
    let window = OutputWindow {
        n_steps: n,
        relative_degree: 1,
    };
    let circle = Circle {
        center: [0.0, 0.0],
        radius,
        profile: AngleProfile::Uniform,
    };
    let reference = Reference::circle(&circle, dt, window).unwrap();
    let e = intersample_error(
        &sys,
        dt,
        &[radius, 0.0],
        &vec![0.0; n],
        reference.lifted(),
        reference.window(),
        &IntersampleSettings::default(),
    )
    .unwrap();
    let sagitta = radius * (1.0 - (std::f64::consts::PI / n as f64).cos());
    assert!(e.sampled_max < 1e-12, "{e:?}");
    assert!(
        (e.max - sagitta).abs() < 1e-9 * sagitta,
        "max {:e} vs the sagitta {sagitta:e}",
        e.max
    );
    assert!((sagitta * 1e3 - 0.1234).abs() < 1e-4, "{sagitta:e}");
}
