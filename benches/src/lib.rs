//! Shared fixtures for the criterion benches of the ilc workspace.
//!
//! The benches all measure the seed scenario: the planar double integrator discretized with a
//! zero-order hold at dt = [`DT`] (unless a bench varies dt), nominal velocity gain m = 1,
//! actual m = 0.8, starting at rest ([`X0`]), tracking the seed's circle. The functions here
//! build those pieces once, outside the timed loops; they panic on failure, since a bench
//! with a broken fixture has nothing to measure. The identification bench measures robot-lag
//! instead; its fixtures are in [`ident`].
use faer::{Mat, Par};
use ilc_laws::{Nominal, SimulatedPlant};
use ilc_model::{
    Circle, DenseLifted, Discretization, OutputWindow, Reference, StateSpace, Waypoint,
};
use ilc_opt::{Collocation, QpSettings};
use std::path::PathBuf;

pub mod ident;

/// The seed's sample time, in seconds.
pub const DT: f64 = 0.05;

/// The seed's trial length N at [`DT`] (T = 10 s).
pub const SEED_STEPS: usize = 200;

/// The initial state of every trial: at rest at the origin (4 states).
pub const X0: [f64; 4] = [0.0; 4];

/// The nominal velocity gain of the seed model.
pub const NOMINAL_GAIN: f64 = 1.0;

/// The velocity gain of the seed's actual plant.
pub const ACTUAL_GAIN: f64 = 0.8;

/// The planar double integrator with velocity gain `velocity_gain`, discretized with a
/// zero-order hold at sample time `dt`.
pub fn double_integrator(velocity_gain: f64, dt: f64) -> StateSpace {
    StateSpace::double_integrator_2d(velocity_gain)
        .and_then(|s| s.discretize(dt, Discretization::ZeroOrderHold))
        .expect("the seed plant is valid")
}

/// The seed plant with velocity gain `velocity_gain` at dt = [`DT`] ([`NOMINAL_GAIN`] for
/// the nominal model, [`ACTUAL_GAIN`] for the actual plant).
pub fn seed_plant(velocity_gain: f64) -> StateSpace {
    double_integrator(velocity_gain, DT)
}

/// The nominal model of the seed over `n` steps, as the learning laws are designed on.
pub fn seed_nominal(n: usize) -> Nominal {
    Nominal::new(seed_plant(NOMINAL_GAIN), n, X0.to_vec()).expect("nominal")
}

/// The seed's actual plant over `n` steps, simulated trial by trial.
pub fn seed_actual(n: usize) -> SimulatedPlant {
    SimulatedPlant::new(&seed_plant(ACTUAL_GAIN), n, &X0).expect("plant")
}

/// The dense lifted G of the seed plant with velocity gain `velocity_gain` over `n` steps.
pub fn seed_lifted(velocity_gain: f64, n: usize) -> DenseLifted {
    DenseLifted::new(&seed_plant(velocity_gain), n, &X0).expect("lifting")
}

/// The dense lifted G of the nominal seed model over `n` steps, as an owned matrix.
pub fn seed_g(n: usize) -> Mat<f64> {
    seed_lifted(NOMINAL_GAIN, n).matrix().to_owned()
}

/// The output window of a trial of `n_steps` steps of the seed plant (relative degree 1).
pub fn seed_window(n_steps: usize) -> OutputWindow {
    OutputWindow {
        n_steps,
        relative_degree: 1,
    }
}

/// The seed's circle sampled at [`DT`] over `window`.
pub fn seed_reference(window: OutputWindow) -> Reference {
    Reference::circle(&Circle::seed(), DT, window).expect("reference")
}

/// The direct collocation of the seed's u_0 over `n_steps` steps of a trial of T = 10 s
/// (dt = T / N): waypoints at N/4, N/2 and 3N/4, x_N = 0, |u|∞ ≤ 2, solved with `settings`.
pub fn seed_collocation(n_steps: usize, settings: QpSettings) -> Collocation {
    let model = double_integrator(NOMINAL_GAIN, 10.0 / n_steps as f64);
    let waypoints = [
        (n_steps / 4, [-1.0, 1.0]),
        (n_steps / 2, [-2.0, 0.0]),
        (3 * n_steps / 4, [-1.0, -1.0]),
    ]
    .into_iter()
    .map(|(step, p)| Waypoint {
        step,
        position: p.to_vec(),
    })
    .collect();
    Collocation::new(&model, n_steps)
        .waypoints(waypoints)
        .terminal_state(X0.to_vec())
        .input_bound(2.0)
        .settings(settings)
}

/// `configs/seed.toml` of the workspace.
pub fn seed_config() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/seed.toml")
}

/// A fixed-seed deterministic signal in [−1, 1] (SplitMix64), so every run measures the same
/// data.
pub fn signal(len: usize, seed: u64) -> Vec<f64> {
    let mut state = seed;
    (0..len)
        .map(|_| {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        })
        .collect()
}

/// Makes faer run sequentially, so that the benches measure single-threaded kernels. The
/// workspace builds faer without its `rayon` feature, so this is what faer does anyway; the
/// call keeps the benches right should a build turn that feature on.
pub fn sequential_faer() {
    faer::set_global_parallelism(Par::Seq);
}
