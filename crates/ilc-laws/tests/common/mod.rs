//! The seed scenario, built independently of the crates under test where it matters.
#![allow(dead_code, missing_docs)]
use faer::prelude::*;
use faer::Mat;
use ilc_laws::{Nominal, SimulatedPlant};
use ilc_model::{Circle, DenseLifted, Discretization, Reference, StateSpace};

pub const N: usize = 200;
pub const DT: f64 = 0.05;

pub fn zoh(m: f64) -> StateSpace {
    StateSpace::double_integrator_2d(m)
        .unwrap()
        .discretize(DT, Discretization::ZeroOrderHold)
        .unwrap()
}

pub struct Seed {
    pub nominal: Nominal,
    pub reference: Vec<f64>,
    pub u0: Vec<f64>,
}

/// The direct-collocation input in closed form: the seed's |u| ≤ 2 bound is inactive
/// (max |u| = 0.808), so u_0 is the least-norm solution of the 10 equality constraints
/// (three waypoint positions and x_N = 0): u = Mᵀ(MMᵀ)⁻¹b. No QP solver involved.
pub fn least_norm_u0(n: usize) -> Vec<f64> {
    let sys = zoh(1.0);
    let g = DenseLifted::new(&sys, n, &[0.0; 4]).unwrap();
    let g = g.matrix();
    let waypoints = [
        (n / 4, [-1.0, 1.0]),
        (n / 2, [-2.0, 0.0]),
        (3 * n / 4, [-1.0, -1.0]),
    ];
    let rows = 2 * waypoints.len() + 4;
    let mut m = Mat::<f64>::zeros(rows, 2 * n);
    let mut b = Mat::<f64>::zeros(rows, 1);
    for (w, (step, pos)) in waypoints.iter().enumerate() {
        for c in 0..2 {
            // Output block i of G is y_{i+1}.
            m.as_mut()
                .row_mut(2 * w + c)
                .copy_from(g.row(2 * (step - 1) + c));
            b[(2 * w + c, 0)] = pos[c];
        }
    }
    // x_N = Σ_j A^{N−1−j} B u_j.
    let (a, bm) = (sys.a(), sys.b());
    let mut ab = bm.to_owned();
    for j in (0..n).rev() {
        for i in 0..4 {
            for c in 0..2 {
                m[(6 + i, 2 * j + c)] = ab[(i, c)];
            }
        }
        ab = a * &ab;
    }
    let mmt = &m * m.transpose();
    let y = mmt.partial_piv_lu().solve(&b);
    let u = m.transpose() * y;
    (0..2 * n).map(|i| u[(i, 0)]).collect()
}

pub fn seed() -> Seed {
    let nominal = Nominal::new(zoh(1.0), N, vec![0.0; 4]).unwrap();
    let reference = Reference::circle(&Circle::seed(), DT, nominal.window())
        .unwrap()
        .lifted()
        .to_vec();
    Seed {
        nominal,
        reference,
        u0: least_norm_u0(N),
    }
}

pub fn actual(m: f64) -> SimulatedPlant {
    SimulatedPlant::new(&zoh(m), N, &[0.0; 4]).unwrap()
}

pub fn assert_rel(got: f64, want: f64, rel: f64, what: &str) {
    assert!(
        (got - want).abs() <= rel * want.abs(),
        "{what}: got {got}, want {want} (rel. tol. {rel})"
    );
}

pub fn assert_history(got: &[f64], want: &[f64], rel: f64) {
    assert_eq!(got.len(), want.len(), "history {got:?} vs {want:?}");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert_rel(*g, *w, rel, &format!("‖e_{k}‖"));
    }
}
