//! Tests of the ILC-LQR gain (closed form vs the general DARE of ilc-opt, which has its own tests in crates/ilc-opt/tests/riccati.rs).
#![allow(non_snake_case)]

use faer::linalg::solvers::Solve;
use faer::{mat, Mat, MatRef};
use ilc_laws::riccati::{
    ilc_lqr_gain, ilc_lqr_gain_dare, ilc_lqr_modal_factors, kronecker_identity_factor,
    DareSettings, RiccatiError,
};
use ilc_model::{DenseLifted, Discretization, StateSpace};

fn rel(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> f64 {
    let d = (x.to_owned() - y.to_owned()).norm_l2();
    let s = y.norm_l2();
    if s > 0.0 {
        d / s
    } else {
        d
    }
}

#[test]
fn ilc_invalid_inputs_are_errors() {
    let s = DareSettings::default();
    let g = Mat::<f64>::identity(3, 3);
    assert!(matches!(
        ilc_lqr_gain(g.as_ref(), 0.0, 1.0),
        Err(RiccatiError::InvalidParameter { what: "q", .. })
    ));
    assert!(matches!(
        ilc_lqr_gain(g.as_ref(), 1.0, f64::NAN),
        Err(RiccatiError::InvalidParameter { what: "r", .. })
    ));
    assert!(matches!(
        ilc_lqr_gain_dare(g.as_ref(), 1.0, -1.0, &s),
        Err(RiccatiError::InvalidParameter { what: "r", .. })
    ));
}

/// More error directions than inputs, or a rank-deficient G: no stabilizing solution.
#[test]
fn ilc_rank_deficient_g_is_an_error() {
    let tall = Mat::from_fn(4, 3, |i, j| if i == j { 1.0 } else { 0.0 });
    assert!(matches!(
        ilc_lqr_gain(tall.as_ref(), 1.0, 1.0),
        Err(RiccatiError::RankDeficient { .. })
    ));
    let singular = mat![[1.0, 2.0], [2.0, 4.0]];
    assert!(matches!(
        ilc_lqr_gain(singular.as_ref(), 1.0, 1.0),
        Err(RiccatiError::RankDeficient { .. })
    ));
    assert!(matches!(
        ilc_lqr_modal_factors(singular.as_ref(), 1.0, 1.0),
        Err(RiccatiError::RankDeficient { .. })
    ));
    let mut nan = Mat::<f64>::identity(2, 2);
    nan[(0, 1)] = f64::NAN;
    assert!(matches!(
        ilc_lqr_gain(nan.as_ref(), 1.0, 1.0),
        Err(RiccatiError::NonFinite { what: "G", .. })
    ));
    // the general path reports the uncontrollable direction too
    assert!(ilc_lqr_gain_dare(tall.as_ref(), 1.0, 1.0, &DareSettings::default()).is_err());
}

/// Deterministic pseudo-random numbers in (−1, 1).
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// ILC structure, scalar closed form: G = g·I gives p = q/2 + sqrt(q²/4 + q r/g²) and
/// K = −g p/(r + g² p)·I (independent of the SVD).
#[test]
fn ilc_scalar_multiple_of_identity() {
    let (gv, q, r): (f64, f64, f64) = (-0.3, 10.0, 0.1);
    let g = Mat::from_fn(6, 6, |i, j| if i == j { gv } else { 0.0 });
    let p = q / 2.0 + (q * q / 4.0 + q * r / (gv * gv)).sqrt();
    let k = -gv * p / (r + gv * gv * p);
    let lqr = ilc_lqr_gain(g.as_ref(), q, r).unwrap();
    assert_eq!(lqr.block_size(), 6);
    let k_exp = Mat::from_fn(6, 6, |i, j| if i == j { k } else { 0.0 });
    assert!(rel(lqr.k(), k_exp.as_ref()) < 1e-14);
    let p_exp = Mat::from_fn(6, 6, |i, j| if i == j { p } else { 0.0 });
    assert!(rel(lqr.riccati_solution().as_ref(), p_exp.as_ref()) < 1e-14);
    for f in lqr.modal_factors() {
        assert!((f - r / (r + gv * gv * p)).abs() < 1e-15);
    }
}

/// Structured closed form vs the general DARE on a non-Kronecker square G, a Kronecker G and
/// a wide G (more inputs than outputs).
#[test]
fn ilc_structured_matches_general_dare() {
    let mut seed = 7;
    let n = 24;
    // lower-triangular Toeplitz with a decaying random impulse response (non-Kronecker)
    let h: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 {
                1.0
            } else {
                0.5 * lcg(&mut seed) / k as f64
            }
        })
        .collect();
    let g1 = Mat::from_fn(n, n, |i, j| if i >= j { h[i - j] } else { 0.0 });
    let gs = Mat::from_fn(8, 8, |_, _| lcg(&mut seed));
    let g2 = Mat::from_fn(24, 24, |i, j| {
        if i % 3 == j % 3 {
            gs[(i / 3, j / 3)]
        } else {
            0.0
        }
    });
    let g3 = Mat::from_fn(10, 16, |_, _| lcg(&mut seed));
    for (g, block) in [(g1, 1), (g2, 3), (g3, 1)] {
        let (q, r) = (10.0, 0.1);
        let fast = ilc_lqr_gain(g.as_ref(), q, r).unwrap();
        assert_eq!(fast.block_size(), block);
        let slow = ilc_lqr_gain_dare(g.as_ref(), q, r, &DareSettings::default()).unwrap();
        assert!(slow.relative_residual < 1e-12);
        assert!(rel(fast.k(), slow.k.as_ref()) < 1e-10);
        assert!(rel(fast.riccati_solution().as_ref(), slow.p.as_ref()) < 1e-10);
        // the closed-loop spectral radius is the largest modal factor
        assert!((fast.spectral_radius() - slow.spectral_radius).abs() < 1e-10);
        let f = ilc_lqr_modal_factors(g.as_ref(), q, r).unwrap();
        assert_eq!(f.len(), g.nrows());
        assert!((f[f.len() - 1] - slow.spectral_radius).abs() < 1e-10);
    }
}

fn seed_g(n: usize) -> Mat<f64> {
    let p = StateSpace::double_integrator_2d(1.0)
        .unwrap()
        .discretize(0.05, Discretization::ZeroOrderHold)
        .unwrap();
    let g = DenseLifted::new(&p, n, &[0.0; 4]).unwrap();
    g.matrix().to_owned()
}

/// Relative residual of the ILC DARE (A = I, B = −G, Q = qI, R = rI) at P, computed here
/// independently of the library: Q − P G (rI + GᵀPG)⁻¹ GᵀP = 0.
fn ilc_residual(g: MatRef<'_, f64>, p: MatRef<'_, f64>, q: f64, r: f64) -> f64 {
    let pg = p * g;
    let mut s = g.transpose() * &pg;
    for i in 0..s.nrows() {
        s[(i, i)] += r;
    }
    let x = s.partial_piv_lu().solve(pg.transpose());
    let term = &pg * &x;
    let qm = Mat::from_fn(p.nrows(), p.nrows(), |i, j| if i == j { q } else { 0.0 });
    (&qm - &term).norm_l2() / (qm.norm_l2() + term.norm_l2() + 2.0 * p.norm_l2())
}

#[test]
fn seed_n200_structured_vs_dare() {
    let (q, r) = (10.0, 0.1);
    let g = seed_g(200);
    assert_eq!(g.shape(), (400, 400));
    let (gs, p) = kronecker_identity_factor(g.as_ref()).expect("the seed G is G_s ⊗ I₂");
    assert_eq!((p, gs.nrows()), (2, 200));

    let fast = ilc_lqr_gain(g.as_ref(), q, r).unwrap();
    assert_eq!(fast.block_size(), 2);
    let slow = ilc_lqr_gain_dare(g.as_ref(), q, r, &DareSettings::default()).unwrap();
    let dk = rel(fast.k(), slow.k.as_ref());
    eprintln!(
        "seed N=200: ‖K_svd − K_dare‖_F/‖K_dare‖_F = {dk:e}, DARE residual {:e}, {} doubling + {} Newton steps, ρ = {}",
        slow.relative_residual, slow.iterations, slow.refinement_steps, slow.spectral_radius
    );
    assert!(dk < 1e-7, "K differs by {dk:e}");
    assert!(slow.relative_residual < 1e-12);

    // the structured P satisfies the DARE (residual computed independently)
    let p_fast = fast.riccati_solution();
    let res_fast = ilc_residual(g.as_ref(), p_fast.as_ref(), q, r);
    let res_slow = ilc_residual(g.as_ref(), slow.p.as_ref(), q, r);
    eprintln!("independent residuals: structured P {res_fast:e}, DARE P {res_slow:e}");
    assert!(res_fast < 1e-10 && res_slow < 1e-10);

    // modal factors: all in (0, 1), the largest one (smallest s) close to 1, and equal to the
    // spectral radius of the nominal closed loop I + G K computed by the general solver
    let f = fast.modal_factors();
    assert_eq!(f.len(), 400);
    assert!(f.iter().all(|&x| x > 0.0 && x < 1.0));
    let largest = f[f.len() - 1];
    let s = fast.singular_values();
    eprintln!(
        "largest modal factor {largest} (s_min = {:e}, s_max = {}), smallest {}",
        s[s.len() - 1],
        s[0],
        f[0]
    );
    assert!(largest > 0.9999 && largest < 1.0);
    assert!((largest - slow.spectral_radius).abs() < 1e-9);
    let f2 = ilc_lqr_modal_factors(g.as_ref(), q, r).unwrap();
    assert!(f.iter().zip(&f2).all(|(a, b)| (a - b).abs() < 1e-12));

    // independent check of the modal picture: I + G K is symmetric with singular values
    // equal to the modal factors
    let mut cl = g.as_ref() * fast.k();
    for i in 0..400 {
        cl[(i, i)] += 1.0;
    }
    let mut sv = cl.singular_values().unwrap();
    sv.sort_by(f64::total_cmp);
    let worst = sv
        .iter()
        .zip(&f)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "closed-loop singular values off by {worst:e}");
}
