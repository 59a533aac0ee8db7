//! The identification claims of `../shared/spec/real-machines.md` §1–§2, against independent
//! figures: the spec's Markov parameters of robot-lag, the true plant's own lifting, the
//! true frequency response, the noise level that generated the data.
use ilc_ident::era::{realize, Order};
use ilc_ident::excitation::{trials as excite, Excitation};
use ilc_ident::frequency::{grid, response};
use ilc_ident::{identify, FreeResponse, IdentError, Method, Prior, Settings, Trials};
use ilc_model::faer::Mat;
use ilc_model::{Discretization, StateSpace, TimeDomain};

const DT: f64 = 0.05;

/// robot-lag's actual robot: per axis ṗ = v, M v̇ = f − c v, τ ḟ = u − f (spec §1), ZOH.
fn robot_lag() -> StateSpace {
    let (mass, c, tau) = (1.25, 0.2, 0.02);
    let axis = [
        [0.0, 1.0, 0.0],
        [0.0, -c / mass, 1.0 / mass],
        [0.0, 0.0, -1.0 / tau],
    ];
    let a = Mat::from_fn(6, 6, |i, j| {
        if i / 3 == j / 3 {
            axis[i % 3][j % 3]
        } else {
            0.0
        }
    });
    let b = Mat::from_fn(6, 2, |i, j| if i == 3 * j + 2 { 1.0 / tau } else { 0.0 });
    let cm = Mat::from_fn(2, 6, |i, j| if j == 3 * i { 1.0 } else { 0.0 });
    StateSpace::new(a, b, cm, None, TimeDomain::Continuous)
        .unwrap()
        .discretize(DT, Discretization::ZeroOrderHold)
        .unwrap()
}

/// A smooth u₀ (N × 2) like a planned input: the ILC trials' starting point.
fn smooth_u0(n: usize) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let t = i as f64 * DT;
            [0.8 * (0.6 * t).cos(), -0.5 * (0.6 * t).sin() + 0.1]
        })
        .collect()
}

fn simulate(sys: &StateSpace, u: &[f64], n: usize) -> Vec<f64> {
    // The window y_1 … y_N (x₀ = 0).
    let mut padded = u.to_vec();
    padded.extend(vec![0.0; sys.n_inputs()]);
    let sim = sys.simulate(&vec![0.0; sys.n_states()], &padded).unwrap();
    sim.outputs()[sys.n_outputs()..(n + 1) * sys.n_outputs()].to_vec()
}

/// Deterministic Gaussian noise (Box–Muller on a splitmix64 stream).
fn gaussian(count: usize, seed: u64, sigma: f64) -> Vec<f64> {
    let mut s = seed;
    let mut next = || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..count)
        .map(|_| {
            let (a, b) = (next().max(1e-300), next());
            sigma * (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        })
        .collect()
}

fn max_block_error(model: &ilc_ident::Identified, truth: &[Mat<f64>]) -> f64 {
    (0..model.length)
        .map(|k| {
            let t = &truth[k + 1];
            (&model.block(k) - t).norm_l2() / t.norm_l2()
        })
        .fold(0.0, f64::max)
}

#[test]
fn the_spec_markov_parameters_are_the_plants() {
    let truth = robot_lag().markov_parameters(7).unwrap();
    let spec = [
        4.926479319673e-4,
        2.212604460308e-3,
        4.164985316059e-3,
        6.122012940690e-3,
        8.065105207288e-3,
        9.992850879377e-3,
    ];
    for (k, s) in spec.iter().enumerate() {
        let h = &truth[k + 1];
        assert!(
            (h[(0, 0)] - s).abs() <= 1e-12 * s,
            "H_{} = {}",
            k + 1,
            h[(0, 0)]
        );
        assert!((h[(1, 1)] - s).abs() <= 1e-12 * s);
        assert!(h[(0, 1)].abs() < 1e-15 && h[(1, 0)].abs() < 1e-15);
    }
}

#[test]
fn noise_free_robot_lag_from_three_trials_to_1e_8() {
    let n = 200;
    let sys = robot_lag();
    let truth = sys.markov_parameters(n + 1).unwrap();
    let u0 = smooth_u0(n);
    // Three trials: u₀ and one impulse per input channel; d estimated (not assumed zero).
    let mut inputs = vec![u0.clone()];
    inputs.extend(excite(&u0, 2, Excitation::Impulse, 2, &[1.0], Some(&[2.0])).unwrap());
    let mut trials = Trials::new(n, 2, 2).unwrap();
    for u in inputs {
        let y = simulate(&sys, &u, n);
        trials.push(u, y).unwrap();
    }
    let model = identify(&trials, &Settings::default()).unwrap();
    assert!(
        matches!(model.method, Method::Exact { .. }),
        "{:?}",
        model.method
    );
    let err = max_block_error(&model, &truth);
    println!("robot-lag, 3 trials (impulses), d estimated: max relative block error {err:.3e}");
    assert!(err < 1e-8, "{err:e}");
    let d = model.free_response.as_ref().unwrap();
    assert!(d.iter().all(|x| x.abs() < 1e-9), "x₀ = 0 so d = 0");

    // PRBS trials with d = 0 known: the least-squares path, over-determined.
    let mut trials = Trials::new(n, 2, 2).unwrap();
    let us = excite(
        &u0,
        2,
        Excitation::Prbs { hold: 1, seed: 3 },
        3,
        &[0.5],
        None,
    )
    .unwrap();
    for u in us {
        let y = simulate(&sys, &u, n);
        trials.push(u, y).unwrap();
    }
    let model = identify(
        &trials,
        &Settings::default().free_response(FreeResponse::Zero),
    )
    .unwrap();
    let err = max_block_error(&model, &truth);
    println!(
        "robot-lag, 3 PRBS trials, d = 0: {:?}, max relative block error {err:.3e}",
        model.method
    );
    assert!(err < 1e-8, "{err:e}");
    assert!(
        model.noise_sigma.is_none(),
        "noise-free: nothing to estimate"
    );
    assert!(
        model.notes.iter().any(|n| n.contains("noise-free")),
        "{:?}",
        model.notes
    );

    // ERA on the estimate: order 3 per axis, with a clear gap.
    let r = realize(&model.markov_from_zero(), DT, Order::Gap).unwrap();
    let s = &r.hankel_singular_values;
    println!(
        "ERA: order {}, σ_5..σ_8 = {:.3e} {:.3e} {:.3e} {:.3e}, gap {:.3e}, Markov error {:.3e}",
        r.order, s[4], s[5], s[6], s[7], r.gap, r.markov_error
    );
    assert_eq!(r.order, 6);
    assert!(r.gap > 1e6, "gap {}", r.gap);
    assert!(r.markov_error < 1e-7);
}

#[test]
fn noisy_robot_lag_band_covers_the_truth_and_sigma_is_found() {
    let (n, sigma) = (200, 0.01);
    let sys = robot_lag();
    let truth = sys.markov_parameters(n + 1).unwrap();
    let u0 = smooth_u0(n);
    let us = excite(
        &u0,
        2,
        Excitation::Prbs { hold: 2, seed: 11 },
        6,
        &[1.0],
        Some(&[3.0]),
    )
    .unwrap();
    let mut trials = Trials::new(n, 2, 2).unwrap();
    let mut inputs = vec![u0.clone()];
    inputs.extend(us);
    for (t, u) in inputs.into_iter().enumerate() {
        let mut y = simulate(&sys, &u, n);
        for (yi, ni) in y.iter_mut().zip(gaussian(2 * n, 100 + t as u64, sigma)) {
            *yi += ni;
        }
        trials.push(u, y).unwrap();
    }
    let model = identify(&trials, &Settings::default()).unwrap();
    let est = model.noise_sigma.unwrap();
    println!(
        "noisy robot-lag: {:?}, σ̂ = {est:.5} (σ = {sigma})",
        model.method
    );
    assert!(matches!(model.method, Method::Kernel { .. }));
    assert!((est - sigma).abs() <= 0.1 * sigma, "σ̂ = {est}");
    let omega = grid(200, DT);
    let f = model.frequency_response(DT, &omega, 0.99);
    let flat: Vec<f64> = (1..=n)
        .flat_map(|k| {
            let t = &truth[k];
            [t[(0, 0)], t[(0, 1)], t[(1, 0)], t[(1, 1)]]
        })
        .collect();
    let true_f = response(&flat, (2, 2), 1, DT, &omega);
    let coverage = f.coverage_of(&true_f).unwrap();
    println!(
        "band coverage of the true response: {:.1} %",
        100.0 * coverage
    );
    assert!(coverage >= 0.95, "{coverage}");
}

#[test]
fn poor_data_is_named() {
    let n = 20;
    let sys = robot_lag();
    let u0 = smooth_u0(n);
    let mut trials = Trials::new(n, 2, 2).unwrap();
    trials.push(u0.clone(), simulate(&sys, &u0, n)).unwrap();
    // One trial with d unknown: nothing carries G.
    let e = identify(&trials, &Settings::default()).unwrap_err();
    assert!(matches!(e, IdentError::TooFewTrials { have: 1, .. }), "{e}");
    // Two identical trials: rank 0 of the differences.
    trials.push(u0.clone(), simulate(&sys, &u0, n)).unwrap();
    trials.push(u0.clone(), simulate(&sys, &u0, n)).unwrap();
    let e = identify(&trials, &Settings::default().prior(Prior::None)).unwrap_err();
    assert!(matches!(e, IdentError::RankDeficient { .. }), "{e}");
    assert!(e.to_string().contains("PRBS"), "{e}");
    // NaN and lengths are named with trial, step and channel.
    let mut bad = u0.clone();
    bad[7] = f64::NAN;
    let e = trials.push(bad, simulate(&sys, &u0, n)).unwrap_err();
    assert!(
        matches!(e, IdentError::NotFinite { trial: 3, what: "u", step: 3, channel: 1, value } if value.is_nan()),
        "{e}"
    );
}
