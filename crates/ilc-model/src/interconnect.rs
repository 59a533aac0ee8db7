//! Interconnections of state-space models (MIMO where the dimensions allow): series,
//! parallel, negative feedback, and the two-input closed loop of a process under a
//! controller that ILC acts on.
//!
//! Both models must be in the same time domain (and sample time). States are stacked
//! `[x₁; x₂]` in the order of the arguments.
//!
//! ```
//! use ilc_model::{interconnect, tf::TransferFunction, TimeDomain};
//! // 1/s under unity feedback with gain k = 2: 2/(s + 2).
//! let p = TransferFunction::new(&[2.0], &[1.0, 0.0], TimeDomain::Continuous)?.to_state_space()?;
//! let one = interconnect::static_gain(&[vec![1.0]], TimeDomain::Continuous)?;
//! let loop_ = interconnect::feedback(&p, &one)?;
//! let g = TransferFunction::from_state_space(&loop_)?;
//! assert_eq!((g.num(), g.den()), (&[2.0][..], &[1.0, 2.0][..]));
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
#![allow(non_snake_case)]
use crate::{mat_from_rows, ModelError, StateSpace, TimeDomain};
use faer::prelude::*;
use faer::{Mat, MatRef};

fn same_domain(
    g1: &StateSpace,
    g2: &StateSpace,
    operation: &'static str,
) -> Result<(), ModelError> {
    if g1.domain() == g2.domain() {
        Ok(())
    } else {
        Err(ModelError::DomainMismatch { operation })
    }
}

fn dims(
    operation: &'static str,
    what: &'static str,
    found: usize,
    expected: usize,
) -> Result<(), ModelError> {
    if found == expected {
        Ok(())
    } else {
        Err(ModelError::Dimension {
            what,
            rows: found,
            cols: 1,
            expected: format!("{expected} for {operation}"),
        })
    }
}

/// A block matrix [[a, b], [c, d]] (the blocks' shapes must agree).
fn blocks(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    d: MatRef<'_, f64>,
) -> Mat<f64> {
    let (r1, c1) = (a.nrows(), a.ncols());
    Mat::from_fn(r1 + c.nrows(), c1 + b.ncols(), |i, j| {
        match (i < r1, j < c1) {
            (true, true) => a[(i, j)],
            (true, false) => b[(i, j - c1)],
            (false, true) => c[(i - r1, j)],
            (false, false) => d[(i - r1, j - c1)],
        }
    })
}

/// A model without states, y = D u.
///
/// # Errors
/// As [`mat_from_rows`] and [`StateSpace::new`].
pub fn static_gain(d: &[Vec<f64>], domain: TimeDomain) -> Result<StateSpace, ModelError> {
    let d = mat_from_rows("D", d)?;
    let (p, m) = (d.nrows(), d.ncols());
    StateSpace::new(
        Mat::zeros(0, 0),
        Mat::zeros(0, m),
        Mat::zeros(p, 0),
        Some(d),
        domain,
    )
}

/// u → g1 → g2 → y: A = [[A₁, 0], [B₂C₁, A₂]], B = [B₁; B₂D₁], C = [D₂C₁, C₂], D = D₂D₁.
///
/// # Errors
/// [`ModelError::DomainMismatch`], or [`ModelError::Dimension`] when g1's outputs are not g2's
/// inputs.
pub fn series(g1: &StateSpace, g2: &StateSpace) -> Result<StateSpace, ModelError> {
    same_domain(g1, g2, "series")?;
    dims(
        "series",
        "inputs of the second model",
        g2.n_inputs(),
        g1.n_outputs(),
    )?;
    let (n1, n2) = (g1.n_states(), g2.n_states());
    let a = blocks(
        g1.a(),
        Mat::zeros(n1, n2).as_ref(),
        (g2.b() * g1.c()).as_ref(),
        g2.a(),
    );
    let b = Mat::from_fn(n1 + n2, g1.n_inputs(), |i, j| {
        if i < n1 {
            g1.b()[(i, j)]
        } else {
            (g2.b() * g1.d())[(i - n1, j)]
        }
    });
    let d2c1 = g2.d() * g1.c();
    let c = Mat::from_fn(g2.n_outputs(), n1 + n2, |i, j| {
        if j < n1 {
            d2c1[(i, j)]
        } else {
            g2.c()[(i, j - n1)]
        }
    });
    StateSpace::new(a, b, c, Some(g2.d() * g1.d()), g1.domain())
}

/// y = g1 u + g2 u: A = diag(A₁, A₂), B = [B₁; B₂], C = [C₁, C₂], D = D₁ + D₂.
///
/// # Errors
/// [`ModelError::DomainMismatch`], or [`ModelError::Dimension`] for different input or output
/// counts.
pub fn parallel(g1: &StateSpace, g2: &StateSpace) -> Result<StateSpace, ModelError> {
    same_domain(g1, g2, "parallel")?;
    dims(
        "parallel",
        "inputs of the second model",
        g2.n_inputs(),
        g1.n_inputs(),
    )?;
    dims(
        "parallel",
        "outputs of the second model",
        g2.n_outputs(),
        g1.n_outputs(),
    )?;
    let (n1, n2) = (g1.n_states(), g2.n_states());
    let a = blocks(
        g1.a(),
        Mat::zeros(n1, n2).as_ref(),
        Mat::zeros(n2, n1).as_ref(),
        g2.a(),
    );
    let b = Mat::from_fn(n1 + n2, g1.n_inputs(), |i, j| {
        if i < n1 {
            g1.b()[(i, j)]
        } else {
            g2.b()[(i - n1, j)]
        }
    });
    let c = Mat::from_fn(g1.n_outputs(), n1 + n2, |i, j| {
        if j < n1 {
            g1.c()[(i, j)]
        } else {
            g2.c()[(i, j - n1)]
        }
    });
    StateSpace::new(a, b, c, Some(g1.d() + g2.d()), g1.domain())
}

/// Negative feedback: y = g1 (u − g2 y), i.e. g1/(1 + g2 g1) for SISO models. With
/// E = (I + D₁D₂)⁻¹: y = E(C₁x₁ − D₁C₂x₂ + D₁u), the forward input u₁ = u − C₂x₂ − D₂y.
///
/// # Errors
/// [`ModelError::DomainMismatch`], [`ModelError::Dimension`] when g2 does not map g1's
/// outputs to its inputs, and [`ModelError::IllPosedLoop`] for a singular I + D₁D₂.
pub fn feedback(g1: &StateSpace, g2: &StateSpace) -> Result<StateSpace, ModelError> {
    same_domain(g1, g2, "feedback")?;
    dims(
        "feedback",
        "inputs of the feedback model",
        g2.n_inputs(),
        g1.n_outputs(),
    )?;
    dims(
        "feedback",
        "outputs of the feedback model",
        g2.n_outputs(),
        g1.n_inputs(),
    )?;
    let (n1, n2) = (g1.n_states(), g2.n_states());
    let (m, p) = (g1.n_inputs(), g1.n_outputs());
    let mut i_dd = g1.d() * g2.d();
    for i in 0..p {
        i_dd[(i, i)] += 1.0;
    }
    let sv = i_dd
        .singular_values()
        .map_err(|_| ModelError::NoConvergence("SVD of I + D₁D₂"))?;
    let (max, min) = (
        sv.first().copied().unwrap_or(0.0),
        sv.last().copied().unwrap_or(0.0),
    );
    if p > 0 && min <= f64::EPSILON * p as f64 * max.max(1.0) {
        return Err(ModelError::IllPosedLoop);
    }
    let E = i_dd.partial_piv_lu().solve(Mat::<f64>::identity(p, p));
    // y = Cy x + Dy u.
    let neg_d1c2 = -(g1.d() * g2.c());
    let cy_raw = blocks(
        g1.c(),
        neg_d1c2.as_ref(),
        Mat::zeros(0, n1).as_ref(),
        Mat::zeros(0, n2).as_ref(),
    );
    let Cy = &E * &cy_raw;
    let Dy = &E * g1.d();
    // u₁ = Cu x + Du u, with Cu = [0, −C₂] − D₂Cy, Du = I − D₂Dy.
    let zero_c2 = blocks(
        Mat::zeros(m, n1).as_ref(),
        (-g2.c().to_owned()).as_ref(),
        Mat::zeros(0, n1).as_ref(),
        Mat::zeros(0, n2).as_ref(),
    );
    let Cu = zero_c2 - g2.d() * &Cy;
    let mut Du = -(g2.d() * &Dy);
    for i in 0..m {
        Du[(i, i)] += 1.0;
    }
    // ẋ₁ = A₁x₁ + B₁u₁, ẋ₂ = A₂x₂ + B₂y.
    let a_diag = blocks(
        g1.a(),
        Mat::zeros(n1, n2).as_ref(),
        Mat::zeros(n2, n1).as_ref(),
        g2.a(),
    );
    let b1cu = g1.b() * &Cu;
    let b2cy = g2.b() * &Cy;
    let a = Mat::from_fn(n1 + n2, n1 + n2, |i, j| {
        a_diag[(i, j)]
            + if i < n1 {
                b1cu[(i, j)]
            } else {
                b2cy[(i - n1, j)]
            }
    });
    let b1du = g1.b() * &Du;
    let b2dy = g2.b() * &Dy;
    let b = Mat::from_fn(n1 + n2, m, |i, j| {
        if i < n1 {
            b1du[(i, j)]
        } else {
            b2dy[(i - n1, j)]
        }
    });
    StateSpace::new(a, b, Cy, Some(Dy), g1.domain())
}

/// The closed loop of `process` (m inputs, p outputs) under `controller` (p → m) with negative
/// unity feedback, inputs `[r; a]` (the reference, then a signal added at the process input)
/// and output y: u = C(r − y) + a. Its first p input columns are G_r = PC/(1 + PC), the last
/// m are G_u = P/(1 + PC). States `[x_P; x_C]`.
///
/// ```
/// use ilc_model::{interconnect::closed_loop, tf::TransferFunction, TimeDomain};
/// let p = TransferFunction::new(&[1.0], &[1.0, 0.0], TimeDomain::Continuous)?.to_state_space()?;
/// let c = TransferFunction::new(&[3.0], &[1.0], TimeDomain::Continuous)?.to_state_space()?;
/// let cl = closed_loop(&p, &c)?;
/// let gr = TransferFunction::from_state_space(&cl.input_columns(0..1)?)?;
/// let gu = TransferFunction::from_state_space(&cl.input_columns(1..2)?)?;
/// assert_eq!((gr.num(), gr.den()), (&[3.0][..], &[1.0, 3.0][..])); // 3/(s + 3)
/// assert_eq!((gu.num(), gu.den()), (&[1.0][..], &[1.0, 3.0][..])); // 1/(s + 3)
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
///
/// # Errors
/// As [`series`] and [`feedback`].
pub fn closed_loop(
    process: &StateSpace,
    controller: &StateSpace,
) -> Result<StateSpace, ModelError> {
    same_domain(process, controller, "closed_loop")?;
    let (m, p) = (process.n_inputs(), process.n_outputs());
    dims("closed_loop", "controller inputs", controller.n_inputs(), p)?;
    dims(
        "closed_loop",
        "controller outputs",
        controller.n_outputs(),
        m,
    )?;
    let domain = process.domain();
    // [e; a] → C e + a.
    let nc = controller.n_states();
    let c_ext = StateSpace::new(
        controller.a().to_owned(),
        blocks(
            controller.b(),
            Mat::zeros(nc, m).as_ref(),
            Mat::zeros(0, p).as_ref(),
            Mat::zeros(0, m).as_ref(),
        ),
        controller.c().to_owned(),
        Some(blocks(
            controller.d(),
            Mat::identity(m, m).as_ref(),
            Mat::zeros(0, p).as_ref(),
            Mat::zeros(0, m).as_ref(),
        )),
        domain,
    )?;
    let forward = series(&c_ext, process)?; // states [x_C; x_P]
                                            // y ↦ [y; 0]: e = r − y, a unchanged.
    let h = Mat::from_fn(p + m, p, |i, j| if i == j { 1.0 } else { 0.0 });
    let h = StateSpace::new(
        Mat::zeros(0, 0),
        Mat::zeros(0, p),
        Mat::zeros(p + m, 0),
        Some(h),
        domain,
    )?;
    let cl = feedback(&forward, &h)?;
    // Reorder the states to [x_P; x_C].
    let np = process.n_states();
    let perm = |i: usize| if i < np { nc + i } else { i - np };
    let n = np + nc;
    StateSpace::new(
        Mat::from_fn(n, n, |i, j| cl.a()[(perm(i), perm(j))]),
        Mat::from_fn(n, p + m, |i, j| cl.b()[(perm(i), j)]),
        Mat::from_fn(p, n, |i, j| cl.c()[(i, perm(j))]),
        Some(cl.d().to_owned()),
        domain,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tf::TransferFunction;

    fn tf(num: &[f64], den: &[f64]) -> StateSpace {
        TransferFunction::new(num, den, TimeDomain::Continuous)
            .and_then(|g| g.to_state_space())
            .unwrap()
    }
    fn back(g: &StateSpace) -> (Vec<f64>, Vec<f64>) {
        let t = TransferFunction::from_state_space(g).unwrap();
        (t.num().to_vec(), t.den().to_vec())
    }
    fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn series_and_parallel_of_first_order_lags() {
        let (g1, g2) = (tf(&[1.0], &[1.0, 1.0]), tf(&[2.0], &[1.0, 3.0]));
        let (n, d) = back(&series(&g1, &g2).unwrap());
        assert!(
            close(&n, &[2.0]) && close(&d, &[1.0, 4.0, 3.0]),
            "{n:?} {d:?}"
        );
        // 1/(s+1) + 2/(s+3) = (3s + 5)/(s² + 4s + 3).
        let (n, d) = back(&parallel(&g1, &g2).unwrap());
        assert!(
            close(&n, &[3.0, 5.0]) && close(&d, &[1.0, 4.0, 3.0]),
            "{n:?} {d:?}"
        );
    }

    #[test]
    fn feedback_with_direct_feedthrough() {
        // g1 = (s + 2)/(s + 1) (biproper), g2 = 1: g1/(1 + g1) = (s + 2)/(2s + 3).
        let g1 = tf(&[1.0, 2.0], &[1.0, 1.0]);
        let one = static_gain(&[vec![1.0]], TimeDomain::Continuous).unwrap();
        let (n, d) = back(&feedback(&g1, &one).unwrap());
        assert!(
            close(&n, &[0.5, 1.0]) && close(&d, &[1.0, 1.5]),
            "{n:?} {d:?}"
        );
        // −1 feedback of D = 1: ill-posed.
        let minus = static_gain(&[vec![-1.0]], TimeDomain::Continuous).unwrap();
        assert_eq!(
            feedback(
                &static_gain(&[vec![1.0]], TimeDomain::Continuous).unwrap(),
                &minus
            )
            .unwrap_err(),
            ModelError::IllPosedLoop
        );
    }

    #[test]
    fn closed_loop_of_a_double_integrator_under_pd() {
        // P = 1/s², C = (2s + 1)... as 1 + 2s is improper, use C = k = 4: PC/(1+PC) = 4/(s²+4).
        let p = tf(&[1.0], &[1.0, 0.0, 0.0]);
        let c = tf(&[4.0], &[1.0]);
        let cl = closed_loop(&p, &c).unwrap();
        let (n, d) = back(&cl.input_columns(0..1).unwrap());
        assert!(
            close(&n, &[4.0]) && close(&d, &[1.0, 0.0, 4.0]),
            "{n:?} {d:?}"
        );
        let (n, d) = back(&cl.input_columns(1..2).unwrap());
        assert!(
            close(&n, &[1.0]) && close(&d, &[1.0, 0.0, 4.0]),
            "{n:?} {d:?}"
        );
    }
}
