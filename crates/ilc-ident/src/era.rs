//! A state-space realization of a Markov sequence by the eigensystem realization algorithm
//! (Ho–Kalman with an SVD; Juang & Pappa 1985), with the Hankel singular values that choose
//! its order.
use crate::IdentError;
use faer::Mat;
use ilc_model::{StateSpace, TimeDomain};
use serde::{Deserialize, Serialize};

/// A realization and how it was chosen.
#[derive(Debug, Clone)]
pub struct Realization {
    /// x⁺ = A x + B u, y = C x + D u, sample time dt.
    pub system: StateSpace,
    /// Its order n.
    pub order: usize,
    /// The Hankel matrix's singular values, largest first.
    pub hankel_singular_values: Vec<f64>,
    /// σ_n / σ_{n+1}: how clearly the data choose n (∞ when σ_{n+1} = 0).
    pub gap: f64,
    /// max_k ‖C A^(k−1) B − H_k‖_F / max_k ‖H_k‖_F over the blocks given.
    pub markov_error: f64,
}

/// The order picked from Hankel singular values `s`: the largest ratio σ_n/σ_{n+1} among
/// those with σ_n above round-off (1e−13·σ_1).
pub fn order_by_gap(s: &[f64]) -> usize {
    let floor = s.first().copied().unwrap_or(0.0) * 1e-13;
    let mut best = (1usize, 0.0f64);
    for n in 1..s.len() {
        if s[n - 1] <= floor {
            break;
        }
        let ratio = s[n - 1] / s[n].max(f64::MIN_POSITIVE);
        if ratio > best.1 {
            best = (n, ratio);
        }
    }
    best.0
}

/// How ERA's order is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    /// The largest gap of the Hankel singular values ([`order_by_gap`]).
    Gap,
    /// This order.
    Fixed(usize),
}

/// Realizes h_0 = D, h_1, … (p×m each; `markov[0]` is D) with sample time `dt`.
///
/// ```
/// use ilc_ident::era::{realize, Order};
/// use ilc_model::faer::Mat;
/// // h_k = 0.5^(k−1): the first-order x⁺ = 0.5x + u, y = x.
/// let h: Vec<Mat<f64>> = (0..20)
///     .map(|k| Mat::from_fn(1, 1, |_, _| if k == 0 { 0.0 } else { 0.5f64.powi(k as i32 - 1) }))
///     .collect();
/// let r = realize(&h, 0.1, Order::Gap)?;
/// assert_eq!(r.order, 1);
/// assert!((r.system.a()[(0, 0)] - 0.5).abs() < 1e-12);
/// # Ok::<(), ilc_ident::IdentError>(())
/// ```
///
/// # Errors
/// [`IdentError::Setting`] for fewer than 3 blocks or an order beyond the Hankel matrix's
/// rank, [`IdentError::Numerical`].
pub fn realize(markov: &[Mat<f64>], dt: f64, order: Order) -> Result<Realization, IdentError> {
    let count = markov.len();
    if count < 3 {
        return Err(IdentError::Setting {
            what: "markov",
            expected: format!(
                "at least 3 blocks (h_0 = D, h_1, h_2) for a realization, got {count}"
            ),
        });
    }
    let (p, m) = (markov[0].nrows(), markov[0].ncols());
    // H0[i, j] = h_{i+j+1}, H1[i, j] = h_{i+j+2}, i, j < half: needs 2·half + 1 ≤ count − 1.
    let half = (count - 2) / 2;
    let half = half.max(1);
    let h0 = Mat::from_fn(half * p, half * m, |r, c| {
        markov[r / p + c / m + 1][(r % p, c % m)]
    });
    let h1 = Mat::from_fn(half * p, half * m, |r, c| {
        let k = r / p + c / m + 2;
        if k < count {
            markov[k][(r % p, c % m)]
        } else {
            0.0
        }
    });
    let svd = h0
        .thin_svd()
        .map_err(|e| IdentError::Numerical(format!("SVD of the Hankel matrix: {e:?}")))?;
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    let n = match order {
        Order::Gap => order_by_gap(&s),
        Order::Fixed(n) => n,
    };
    if n == 0 || n > s.len() || s[n - 1] <= 0.0 {
        return Err(IdentError::Setting {
            what: "order",
            expected: format!(
                "between 1 and the Hankel matrix's numerical rank ({}), got {n}",
                s.iter().filter(|&&x| x > 0.0).count()
            ),
        });
    }
    let (u, v) = (svd.U(), svd.V());
    let sq: Vec<f64> = s[..n].iter().map(|x| x.sqrt()).collect();
    let left = Mat::from_fn(n, half * p, |i, r| u[(r, i)] / sq[i]);
    let right = Mat::from_fn(half * m, n, |c, i| v[(c, i)] / sq[i]);
    let a = &left * (&h1 * &right);
    let b = Mat::from_fn(n, m, |i, j| sq[i] * v[(j, i)]);
    let c = Mat::from_fn(p, n, |r, i| u[(r, i)] * sq[i]);
    let d = markov[0].to_owned();
    let system = StateSpace::new(a, b, c, Some(d), TimeDomain::Discrete { dt })
        .map_err(|e| IdentError::Numerical(format!("the realization: {e}")))?;
    let fitted = system
        .markov_parameters(count)
        .map_err(|e| IdentError::Numerical(format!("the realization's Markov parameters: {e}")))?;
    let scale = markov
        .iter()
        .map(|h| h.norm_l2())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let markov_error = fitted
        .iter()
        .zip(markov)
        .map(|(f, h)| (f - h).norm_l2())
        .fold(0.0, f64::max)
        / scale;
    let gap = if n < s.len() {
        s[n - 1] / s[n]
    } else {
        f64::INFINITY
    };
    Ok(Realization {
        system,
        order: n,
        hankel_singular_values: s,
        gap,
        markov_error,
    })
}

/// The exact finite-impulse-response realization of h_0 = D, h_1 … h_K (a shift register of
/// the last K inputs, K·m states): C A^(k−1) B = h_k for k ≤ K and 0 beyond.
///
/// ```
/// use ilc_ident::era::fir;
/// use ilc_model::faer::Mat;
/// let h: Vec<Mat<f64>> = [0.0, 1.0, 0.5, 0.25].iter().map(|&x| Mat::from_fn(1, 1, |_, _| x)).collect();
/// let sys = fir(&h, 0.1)?;
/// let back = sys.markov_parameters(6)?;
/// assert_eq!(back[3][(0, 0)], 0.25);
/// assert_eq!(back[5][(0, 0)], 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// [`IdentError::Setting`] for fewer than 2 blocks, [`IdentError::Numerical`].
pub fn fir(markov: &[Mat<f64>], dt: f64) -> Result<StateSpace, IdentError> {
    if markov.len() < 2 {
        return Err(IdentError::Setting {
            what: "markov",
            expected: format!("at least 2 blocks (h_0 = D, h_1), got {}", markov.len()),
        });
    }
    let (p, m) = (markov[0].nrows(), markov[0].ncols());
    let k = markov.len() - 1;
    let n = k * m;
    let a = Mat::from_fn(n, n, |r, c| if r >= m && c == r - m { 1.0 } else { 0.0 });
    let b = Mat::from_fn(n, m, |r, c| if r == c { 1.0 } else { 0.0 });
    let c = Mat::from_fn(p, n, |r, col| markov[col / m + 1][(r, col % m)]);
    StateSpace::new(
        a,
        b,
        c,
        Some(markov[0].to_owned()),
        TimeDomain::Discrete { dt },
    )
    .map_err(|e| IdentError::Numerical(format!("the FIR realization: {e}")))
}
