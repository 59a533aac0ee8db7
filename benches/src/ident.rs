//! Fixtures of the identification bench (`benches/benches/identify.rs`) and of its
//! memory/data example (`benches/examples/identify_case.rs`): robot-lag's actual robot
//! (2 inputs, 2 outputs, ZOH at dt = [`IDENT_DT`]), the trials [`Case`] records of it, and
//! the settings it identifies them with. The same plant, u₀, excitation and noise as
//! `crates/ilc-ident/tests/identify.rs`, so the bench measures what the tests check.
use ilc_ident::excitation::{trials as excite, Excitation};
use ilc_ident::{Prior, Settings, Trials};
use ilc_model::faer::Mat;
use ilc_model::{Discretization, StateSpace, TimeDomain};

/// robot-lag's sample time, in seconds.
pub const IDENT_DT: f64 = 0.05;

/// The measurement noise σ of [`Case::Kernel`]'s outputs.
pub const KERNEL_SIGMA: f64 = 0.01;

/// robot-lag's actual robot: per axis ṗ = v, M v̇ = f − c v, τ ḟ = u − f (M = 1.25,
/// c = 0.2, τ = 0.02; `../shared/spec/real-machines.md` §1), position measured, ZOH at
/// [`IDENT_DT`]. 6 states, 2 inputs, 2 outputs, relative degree 1.
pub fn robot_lag() -> StateSpace {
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
        .and_then(|s| s.discretize(IDENT_DT, Discretization::ZeroOrderHold))
        .expect("robot-lag is valid")
}

/// A smooth u₀ (N × 2, time-major) like a planned input: the trials' starting point.
pub fn smooth_u0(n: usize) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let t = i as f64 * IDENT_DT;
            [0.8 * (0.6 * t).cos(), -0.5 * (0.6 * t).sin() + 0.1]
        })
        .collect()
}

/// The output window y_1 … y_N of `sys` driven by `u` (N·m values) from x₀ = 0.
pub fn simulate(sys: &StateSpace, u: &[f64], n: usize) -> Vec<f64> {
    let mut padded = u.to_vec();
    padded.extend(vec![0.0; sys.n_inputs()]);
    let sim = sys
        .simulate(&vec![0.0; sys.n_states()], &padded)
        .expect("simulation");
    sim.outputs()[sys.n_outputs()..(n + 1) * sys.n_outputs()].to_vec()
}

/// `count` deterministic Gaussian samples of standard deviation `sigma` (Box–Muller on a
/// SplitMix64 stream from `seed`).
pub fn gaussian(count: usize, seed: u64, sigma: f64) -> Vec<f64> {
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

/// An identification case of robot-lag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// Noise-free, exactly determined: u₀ and one impulse trial per input (amplitude 1,
    /// limit 2), free response estimated, default [`Settings`] (the estimator picks least
    /// squares or the block recursion by size).
    Exact,
    /// σ = [`KERNEL_SIGMA`] on every output: u₀ and 6 PRBS trials (hold 2, seed 11,
    /// amplitude 1, limit 3), free response estimated, [`Prior::Kernel`].
    Kernel,
}

impl Case {
    /// Both cases.
    pub const ALL: [Case; 2] = [Case::Exact, Case::Kernel];

    /// `exact` or `kernel`: the bench ids' and the data folders' name.
    pub fn name(self) -> &'static str {
        match self {
            Case::Exact => "exact",
            Case::Kernel => "kernel",
        }
    }

    /// The case named `name` ([`Case::name`]).
    pub fn parse(name: &str) -> Option<Case> {
        Case::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The estimator settings of the case.
    pub fn settings(self) -> Settings {
        match self {
            Case::Exact => Settings::default(),
            Case::Kernel => Settings::default().prior(Prior::Kernel),
        }
    }

    /// The case's trials over a window of `n` steps of [`robot_lag`].
    pub fn trials(self, n: usize) -> Trials {
        let sys = robot_lag();
        let u0 = smooth_u0(n);
        let mut inputs = vec![u0.clone()];
        let (excitation, count, amplitude, limit, sigma) = match self {
            Case::Exact => (Excitation::Impulse, 2, 1.0, 2.0, 0.0),
            Case::Kernel => (
                Excitation::Prbs { hold: 2, seed: 11 },
                6,
                1.0,
                3.0,
                KERNEL_SIGMA,
            ),
        };
        inputs.extend(
            excite(&u0, 2, excitation, count, &[amplitude], Some(&[limit]))
                .expect("the excitation fits the limit"),
        );
        let mut trials = Trials::new(n, 2, 2).expect("sizes");
        for (t, u) in inputs.into_iter().enumerate() {
            let mut y = simulate(&sys, &u, n);
            if sigma > 0.0 {
                for (yi, e) in y.iter_mut().zip(gaussian(2 * n, 100 + t as u64, sigma)) {
                    *yi += e;
                }
            }
            trials.push(u, y).expect("finite trial");
        }
        trials
    }
}
