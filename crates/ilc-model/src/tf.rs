//! SISO transfer functions: numerator and denominator in descending powers of s (continuous)
//! or z (discrete), their state-space realization and back, and the PID controller.
//!
//! Conventions:
//! - exactly-zero leading numerator coefficients are removed (they are not part of the
//!   degree); a zero *leading denominator* coefficient is refused
//!   ([`ModelError::ZeroLeadingDenominator`]);
//! - the denominator is normalized to be monic, so `den()` starts with 1;
//! - the relative degree is `deg den − deg num`, counted on the exact coefficients;
//! - an improper function (deg num > deg den) is refused ([`ModelError::Improper`]);
//! - [`TransferFunction::to_state_space`] is the controllable canonical form, minimal when
//!   numerator and denominator have no common root; a common factor sⁿ (trailing zeros of
//!   both) is cancelled exactly at construction.
//!
//! ```
//! use ilc_model::{tf::TransferFunction, TimeDomain};
//! // (s + 2)/(s² + 3s + 2) = 1/(s + 1) has relative degree 1.
//! let g = TransferFunction::new(&[1.0, 2.0], &[1.0, 3.0, 2.0], TimeDomain::Continuous)?;
//! assert_eq!(g.relative_degree(), 1);
//! let ss = g.to_state_space()?;
//! assert_eq!(ss.n_states(), 2);
//! let back = TransferFunction::from_state_space(&ss)?;
//! assert_eq!(back.num(), &[1.0, 2.0]);
//! assert_eq!(back.den(), &[1.0, 3.0, 2.0]);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::{ModelError, StateSpace, TimeDomain};
use faer::Mat;

/// A SISO transfer function num/den (descending powers), continuous or discrete.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    num: Vec<f64>,
    den: Vec<f64>,
    domain: TimeDomain,
}

/// `p` without its exactly-zero leading coefficients.
fn strip_leading(p: &[f64]) -> &[f64] {
    let first = p.iter().position(|c| *c != 0.0).unwrap_or(p.len());
    &p[first..]
}

impl TransferFunction {
    /// Builds and validates num/den (descending powers).
    ///
    /// ```
    /// use ilc_model::{tf::TransferFunction, ModelError, TimeDomain};
    /// let improper = TransferFunction::new(&[1.0, 0.0, 0.0], &[1.0, 1.0], TimeDomain::Continuous);
    /// assert_eq!(improper, Err(ModelError::Improper { num_degree: 2, den_degree: 1 }));
    /// let zero_lead = TransferFunction::new(&[1.0], &[0.0, 1.0], TimeDomain::Continuous);
    /// assert_eq!(zero_lead, Err(ModelError::ZeroLeadingDenominator));
    /// ```
    ///
    /// # Errors
    /// [`ModelError::NonFinite`], [`ModelError::ZeroPolynomial`] (an empty or zero
    /// denominator; an empty numerator), [`ModelError::ZeroLeadingDenominator`],
    /// [`ModelError::Improper`], and [`ModelError::InvalidParameter`] for a bad sample time.
    pub fn new(num: &[f64], den: &[f64], domain: TimeDomain) -> Result<Self, ModelError> {
        check::finite_slice("numerator", num)?;
        check::finite_slice("denominator", den)?;
        if num.is_empty() {
            return Err(ModelError::ZeroPolynomial { what: "numerator" });
        }
        if den.iter().all(|c| *c == 0.0) {
            return Err(ModelError::ZeroPolynomial {
                what: "denominator",
            });
        }
        if den[0] == 0.0 {
            return Err(ModelError::ZeroLeadingDenominator);
        }
        if let TimeDomain::Discrete { dt } = domain {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(ModelError::InvalidParameter {
                    what: "dt",
                    expected: "finite and > 0",
                    value: dt,
                });
            }
        }
        let mut num = strip_leading(num).to_vec();
        if num.is_empty() {
            num.push(0.0);
        }
        let lead = den[0];
        let mut den: Vec<f64> = den.iter().map(|c| c / lead).collect();
        for c in &mut num {
            *c /= lead;
        }
        // Cancel a common factor sⁿ (znⁿ) exactly: trailing zeros of both.
        while den.len() > 1 && num.len() > 1 && den.last() == Some(&0.0) && num.last() == Some(&0.0)
        {
            den.pop();
            num.pop();
        }
        if num.len() > den.len() {
            return Err(ModelError::Improper {
                num_degree: num.len() - 1,
                den_degree: den.len() - 1,
            });
        }
        Ok(Self { num, den, domain })
    }

    /// The numerator, descending powers, without leading zeros (scaled by the denominator's
    /// leading coefficient).
    pub fn num(&self) -> &[f64] {
        &self.num
    }
    /// The monic denominator, descending powers.
    pub fn den(&self) -> &[f64] {
        &self.den
    }
    /// Continuous or discrete.
    pub fn domain(&self) -> TimeDomain {
        self.domain
    }
    /// deg den − deg num, on the exact coefficients (0 for a biproper function; the degree
    /// of the denominator for a zero numerator, which never reaches the output).
    pub fn relative_degree(&self) -> usize {
        if self.num.iter().all(|c| *c == 0.0) {
            return self.den.len() - 1;
        }
        self.den.len() - self.num.len()
    }

    /// The controllable canonical realization: with den = sⁿ + a₁sⁿ⁻¹ + … + aₙ and
    /// num = b₀sⁿ + … + bₙ (padded), D = b₀, A has first row (−a₁ … −aₙ) and ones on the
    /// subdiagonal, B = e₁ and C = (b₁ − b₀a₁, …, bₙ − b₀aₙ).
    ///
    /// ```
    /// use ilc_model::{tf::TransferFunction, TimeDomain};
    /// let g = TransferFunction::new(&[2.0], &[1.0, 3.0], TimeDomain::Continuous)?.to_state_space()?;
    /// assert_eq!((g.a()[(0, 0)], g.b()[(0, 0)], g.c()[(0, 0)]), (-3.0, 1.0, 2.0));
    /// # Ok::<(), ilc_model::ModelError>(())
    /// ```
    ///
    /// # Errors
    /// As [`StateSpace::new`] (not expected for a validated function).
    pub fn to_state_space(&self) -> Result<StateSpace, ModelError> {
        let n = self.den.len() - 1;
        let mut b_pad = vec![0.0; n + 1 - self.num.len()];
        b_pad.extend_from_slice(&self.num);
        let d0 = b_pad[0];
        let a = Mat::from_fn(n, n, |i, j| {
            if i == 0 {
                -self.den[j + 1]
            } else if i == j + 1 {
                1.0
            } else {
                0.0
            }
        });
        let b = Mat::from_fn(n, 1, |i, _| if i == 0 { 1.0 } else { 0.0 });
        let c = Mat::from_fn(1, n, |_, j| b_pad[j + 1] - d0 * self.den[j + 1]);
        let d = Mat::from_fn(1, 1, |_, _| d0);
        StateSpace::new(a, b, c, Some(d), self.domain)
    }

    /// The transfer function C(sI − A)⁻¹B + D of a SISO model, by the Faddeev–LeVerrier
    /// recursion (adj(sI − A) = Σ s^{n−1−k} N_k, N₀ = I, N_k = A N_{k−1} + c_k I,
    /// c_k = −tr(A N_{k−1})/k): exact for matrices of small integers.
    ///
    /// # Errors
    /// [`ModelError::NotSiso`] for a model with several inputs or outputs.
    pub fn from_state_space(sys: &StateSpace) -> Result<Self, ModelError> {
        if sys.n_inputs() != 1 || sys.n_outputs() != 1 {
            return Err(ModelError::NotSiso {
                operation: "the transfer function of a model",
                inputs: sys.n_inputs(),
                outputs: sys.n_outputs(),
            });
        }
        let n = sys.n_states();
        let a = sys.a();
        let d = sys.d()[(0, 0)];
        let mut den = vec![1.0];
        let mut adj_num = Vec::with_capacity(n);
        let mut nk = Mat::<f64>::identity(n, n);
        for k in 1..=n {
            let cb = (sys.c() * &nk * sys.b())[(0, 0)];
            adj_num.push(cb);
            let an = a * &nk;
            let trace: f64 = (0..n).map(|i| an[(i, i)]).sum();
            let ck = -trace / k as f64;
            den.push(ck);
            nk = an;
            for i in 0..n {
                nk[(i, i)] += ck;
            }
        }
        // num = D·den + [0, C N₀ B, …, C N_{n−1} B].
        let num: Vec<f64> = (0..=n)
            .map(|i| d * den[i] + if i == 0 { 0.0 } else { adj_num[i - 1] })
            .collect();
        Self::new(&num, &den, sys.domain())
    }

    /// The value at a complex point, num(x)/den(x) (x = s, or z = e^{iθ} for discrete).
    pub fn eval(&self, x: faer::c64) -> faer::c64 {
        let horner = |p: &[f64]| {
            p.iter().fold(faer::c64::new(0.0, 0.0), |acc, c| {
                acc * x + faer::c64::new(*c, 0.0)
            })
        };
        horner(&self.num) / horner(&self.den)
    }
}

/// The PID controller in parallel form with a filtered derivative (MATLAB's
/// `pid(Kp, Ki, Kd, Tf)`): Kp + Ki/s + Kd·s/(Tf·s + 1), continuous time, as one transfer
/// function ((Kp·Tf + Kd)s² + (Kp + Ki·Tf)s + Ki) / (Tf·s² + s).
///
/// `ki = 0` cancels the integrator exactly; `tf = 0` is an unfiltered derivative, which is
/// improper unless `kd = 0`.
///
/// ```
/// use ilc_model::tf::pid;
/// let c = pid(1.0, 2.0, 0.5, 0.1)?;
/// assert_eq!(c.den(), &[1.0, 10.0, 0.0]);
/// assert!((c.num()[0] - 6.0).abs() < 1e-15); // (Kp·Tf + Kd)/Tf
/// # Ok::<(), ilc_model::ModelError>(())
/// ```
///
/// # Errors
/// [`ModelError::InvalidParameter`] for a negative or non-finite `tf`, non-finite gains, and
/// [`ModelError::Improper`] for `tf = 0` with `kd ≠ 0`.
pub fn pid(kp: f64, ki: f64, kd: f64, tf: f64) -> Result<TransferFunction, ModelError> {
    if !(tf.is_finite() && tf >= 0.0) {
        return Err(ModelError::InvalidParameter {
            what: "tf",
            expected: "finite and ≥ 0",
            value: tf,
        });
    }
    let num = [kp * tf + kd, kp + ki * tf, ki];
    if tf == 0.0 {
        TransferFunction::new(&num, &[1.0, 0.0], TimeDomain::Continuous)
    } else {
        TransferFunction::new(&num, &[tf, 1.0, 0.0], TimeDomain::Continuous)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Discretization;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn round_trip_of_the_servo_controller() {
        let c = TransferFunction::new(
            &[10.0, 20.0, 10.0],
            &[0.02, 1.0, 0.0],
            TimeDomain::Continuous,
        )
        .unwrap();
        assert_eq!(c.relative_degree(), 0);
        let ss = c.to_state_space().unwrap();
        assert_eq!(ss.n_states(), 2);
        let back = TransferFunction::from_state_space(&ss).unwrap();
        assert!(close(back.num(), c.num(), 1e-9), "{:?}", back.num());
        assert!(close(back.den(), c.den(), 1e-12), "{:?}", back.den());
    }

    #[test]
    fn relative_degree_is_exact() {
        let g = TransferFunction::new(&[0.0, 0.0, 3.0], &[1.0, 2.0, 1.0], TimeDomain::Continuous)
            .unwrap();
        assert_eq!(g.relative_degree(), 2);
        assert_eq!(g.num(), &[3.0]);
        let ss = g.to_state_space().unwrap();
        assert!(ss.d()[(0, 0)] == 0.0);
        // Exact zero leading Markov parameter CB for relative degree 2.
        assert!((ss.c() * ss.b())[(0, 0)] == 0.0);
    }

    #[test]
    fn zoh_of_a_first_order_lag_is_the_closed_form() {
        let (tau, ts) = (0.05, 0.02);
        let lag = TransferFunction::new(&[1.0], &[tau, 1.0], TimeDomain::Continuous).unwrap();
        let d = lag
            .to_state_space()
            .unwrap()
            .discretize(ts, Discretization::ZeroOrderHold)
            .unwrap();
        let g = TransferFunction::from_state_space(&d).unwrap();
        let p = (-ts / tau).exp();
        assert!(close(g.den(), &[1.0, -p], 1e-14), "{:?}", g.den());
        assert!(close(g.num(), &[1.0 - p], 1e-14), "{:?}", g.num());
        assert_eq!(g.relative_degree(), 1);
    }

    #[test]
    fn pid_closed_form_and_errors() {
        let c = pid(2.0, 0.0, 0.0, 0.0).unwrap();
        assert_eq!((c.num(), c.den()), (&[2.0][..], &[1.0][..]));
        assert_eq!(
            pid(1.0, 1.0, 1.0, 0.0),
            Err(ModelError::Improper {
                num_degree: 2,
                den_degree: 1
            })
        );
        assert!(pid(1.0, 1.0, 1.0, -1.0).is_err());
    }
}
