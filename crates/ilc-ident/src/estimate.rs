//! The estimator: Markov blocks T_0 … T_{L−1} of y = G u + d from trials, exactly when the data
//! determine them, else with a kernel prior whose hyperparameters maximize the marginal
//! likelihood (empirical Bayes; Pillonetto, Chen & Ljung).
//!
//! Per output channel c the unknowns are θ_c = (T_k[c, j]) ordered (k, j); the regressor of a
//! contrast v is Φ[i, k·m + j] = v[i − k, j] (zero for i < k), the same for every c.
use crate::kernel;
use crate::{IdentError, Trials};
use faer::Mat;
use serde::{Deserialize, Serialize};

/// What is known of the free response d (the response to the initial state).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FreeResponse {
    /// x₀ = 0, so d = 0: every trial carries G.
    Zero,
    /// d unknown (the same in every trial): removed by contrasts orthogonal to the mean
    /// trial (one trial fewer carries G), then estimated as the mean of y_k − Ĝ u_k.
    #[default]
    Estimate,
}

/// How the estimate is regularized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prior {
    /// Exact when the data determine the blocks without noise (the least-squares residual
    /// is at round-off, or the system is square), else the kernel estimate.
    #[default]
    Auto,
    /// Least squares, never regularized (a rank-deficient problem is an error).
    None,
    /// The kernel estimate.
    Kernel,
}

/// Estimator settings: defaults and a builder.
///
/// ```
/// use ilc_ident::{FreeResponse, Prior, Settings};
/// let s = Settings::default().free_response(FreeResponse::Zero).prior(Prior::Kernel).length(50);
/// assert_eq!(s.length_or(200), 50);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Markov blocks estimated, L (None: the window's N, which makes the lifted G exact).
    pub length: Option<usize>,
    /// What is known of d.
    pub free_response: FreeResponse,
    /// Regularization.
    pub prior: Prior,
    /// How many times the kernel's impulse response is integrated (0: a stable plant's
    /// decaying response, 1 or 2: integrating plants, whose Markov blocks grow); None: the
    /// marginal likelihood chooses among 0, 1, 2.
    pub integrators: Option<usize>,
    /// The band's probability per frequency (0.99).
    pub band_level: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            length: None,
            free_response: FreeResponse::Estimate,
            prior: Prior::Auto,
            integrators: None,
            band_level: 0.99,
        }
    }
}

impl Settings {
    /// Sets L.
    pub fn length(mut self, l: usize) -> Self {
        self.length = Some(l);
        self
    }
    /// Sets what is known of d.
    pub fn free_response(mut self, f: FreeResponse) -> Self {
        self.free_response = f;
        self
    }
    /// Sets the prior.
    pub fn prior(mut self, p: Prior) -> Self {
        self.prior = p;
        self
    }
    /// Fixes the kernel's integrators.
    pub fn integrators(mut self, d: usize) -> Self {
        self.integrators = Some(d);
        self
    }
    /// L for a window of `n_steps`.
    pub fn length_or(&self, n_steps: usize) -> usize {
        self.length.unwrap_or(n_steps)
    }
}

/// How the blocks were found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Method {
    /// Exactly determined or over-determined and unregularized.
    Exact {
        /// `least_squares` (SVD of the regressor) or `triangular` (the block recursion on m
        /// contrasts, O(N²) for long windows).
        solver: String,
        /// The regressor's condition number (least squares) or of its leading block.
        condition: f64,
    },
    /// Regularized with the TC kernel λ α^max(i,j) on the `integrators`-times differenced
    /// impulse response, hyperparameters by marginal likelihood.
    Kernel {
        /// 0, 1 or 2.
        integrators: usize,
        /// TC decay α.
        alpha: f64,
        /// Prior scale λ.
        scale: f64,
        /// −2 log marginal likelihood (up to a constant) of the chosen hyperparameters.
        neg2_log_likelihood: f64,
    },
}

/// The estimated model.
#[derive(Debug, Clone, PartialEq)]
pub struct Identified {
    /// Window length N of the data.
    pub n_steps: usize,
    /// m.
    pub inputs: usize,
    /// p.
    pub outputs: usize,
    /// r: T_0 is the Markov block H_r.
    pub first_output_step: usize,
    /// L.
    pub length: usize,
    /// T_k[c, j] at `(k·p + c)·m + j`.
    pub markov: Vec<f64>,
    /// d over the window (N·p), when estimated.
    pub free_response: Option<Vec<f64>>,
    /// How.
    pub method: Method,
    /// σ estimated from the data (None: no redundancy to estimate it from).
    pub noise_sigma: Option<f64>,
    /// RMS of the fit's residual over the contrasts' samples.
    pub residual_rms: f64,
    /// Equations per output channel (contrasts × N).
    pub equations: usize,
    /// Unknowns per output channel (L·m).
    pub unknowns: usize,
    /// Trials used.
    pub trials: usize,
    /// Things the user should know (e.g. a square system, whose noise cannot be checked).
    pub notes: Vec<String>,
    /// Cov(θ_c) = σ̂² W Wᵀ, the same for every output channel (None: no noise estimate).
    pub(crate) covariance: Option<Mat<f64>>,
}

impl Identified {
    /// Block T_k (p×m).
    pub fn block(&self, k: usize) -> Mat<f64> {
        let (p, m) = (self.outputs, self.inputs);
        Mat::from_fn(p, m, |c, j| self.markov[(k * p + c) * m + j])
    }
    /// The blocks as `ilc_model`'s Markov sequence starting at h_0 = D: zeros before
    /// h_r, then T_0 … T_{L−1}.
    pub fn markov_from_zero(&self) -> Vec<Mat<f64>> {
        let (p, m) = (self.outputs, self.inputs);
        (0..self.first_output_step)
            .map(|_| Mat::zeros(p, m))
            .chain((0..self.length).map(|k| self.block(k)))
            .collect()
    }
    /// y = Ĝ u (+ d̂ when `with_free_response`) over a window of `n_steps`.
    pub fn apply(&self, u: &[f64], n_steps: usize, with_free_response: bool) -> Vec<f64> {
        let mut y = convolve(
            &self.markov,
            self.length,
            self.outputs,
            self.inputs,
            u,
            n_steps,
        );
        if let (true, Some(d)) = (with_free_response, &self.free_response) {
            for (yi, di) in y.iter_mut().zip(d) {
                *yi += di;
            }
        }
        y
    }
    /// The dense lifted Ĝ (N·p × N·m) over `n_steps` (blocks beyond L are zero).
    pub fn lifted(&self, n_steps: usize) -> Mat<f64> {
        let (p, m) = (self.outputs, self.inputs);
        Mat::from_fn(n_steps * p, n_steps * m, |row, col| {
            let (i, c, j, jj) = (row / p, row % p, col / m, col % m);
            if i < j || i - j >= self.length {
                0.0
            } else {
                self.markov[((i - j) * p + c) * m + jj]
            }
        })
    }
    /// The posterior standard deviation of every Markov entry, in `markov`'s order (None
    /// without a noise estimate).
    pub fn markov_std(&self) -> Option<Vec<f64>> {
        let (w, sigma) = (self.covariance.as_ref()?, self.noise_sigma?);
        let (p, m) = (self.outputs, self.inputs);
        let mut out = vec![0.0; self.markov.len()];
        for k in 0..self.length {
            for j in 0..m {
                let row = k * m + j;
                let var: f64 = (0..w.ncols()).map(|q| w[(row, q)].powi(2)).sum();
                for c in 0..p {
                    out[(k * p + c) * m + j] = sigma * var.sqrt();
                }
            }
        }
        Some(out)
    }
}

/// y[i] = Σ_{k ≤ min(i, L−1)} T_k u[i − k].
pub(crate) fn convolve(
    markov: &[f64],
    length: usize,
    p: usize,
    m: usize,
    u: &[f64],
    n_steps: usize,
) -> Vec<f64> {
    let mut y = vec![0.0; n_steps * p];
    // Input-major, so that the zero samples of an impulse's difference cost nothing.
    for j in 0..n_steps {
        let uj = &u[j * m..(j + 1) * m];
        if uj.iter().all(|x| *x == 0.0) {
            continue;
        }
        for k in 0..length.min(n_steps - j) {
            let t = &markov[k * p * m..(k + 1) * p * m];
            let yi = &mut y[(j + k) * p..(j + k + 1) * p];
            for (c, out) in yi.iter_mut().enumerate() {
                *out += t[c * m..(c + 1) * m]
                    .iter()
                    .zip(uj)
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
            }
        }
    }
    y
}

/// Dense least squares only up to this many regressor entries (contrasts·N × L·m).
const DENSE_MAX: usize = 4_000_000;
/// The kernel estimate's eigendecompositions are O((L·m)³): up to this many unknowns.
pub const KERNEL_MAX: usize = 800;
/// A least-squares residual below this fraction of the data's RMS is round-off: noise-free.
const EXACT_RESIDUAL: f64 = 1e-9;

/// Identifies the Markov blocks (and d) from the trials.
///
/// ```
/// use ilc_ident::{identify, FreeResponse, Settings, Trials};
/// // y_k = 0.5 u_k + 0.25 u_{k−1}: two trials of a FIR machine with x₀ = 0.
/// let h = [0.5, 0.25];
/// let mut trials = Trials::new(4, 1, 1)?;
/// for u in [vec![1.0, 0.0, 2.0, 0.0], vec![0.0, 1.0, 1.0, -1.0]] {
///     let y: Vec<f64> = (0..4).map(|i| (0..=i.min(1)).map(|k| h[k] * u[i - k]).sum()).collect();
///     trials.push(u, y)?;
/// }
/// let model = identify(&trials, &Settings::default().free_response(FreeResponse::Zero))?;
/// assert!((model.markov[0] - 0.5).abs() < 1e-12 && (model.markov[1] - 0.25).abs() < 1e-12);
/// assert!(model.markov[2].abs() < 1e-12); // T_2 = 0
/// # Ok::<(), ilc_ident::IdentError>(())
/// ```
///
/// # Errors
/// [`IdentError::TooFewTrials`] or [`IdentError::RankDeficient`] with what would fix the data,
/// [`IdentError::Setting`] for a length outside 1..=N or a kernel problem beyond
/// [`KERNEL_MAX`] unknowns, [`IdentError::Numerical`].
pub fn identify(trials: &Trials, settings: &Settings) -> Result<Identified, IdentError> {
    let (n, m, p) = (trials.n_steps(), trials.inputs(), trials.outputs());
    let l = settings.length_or(n);
    if l == 0 || l > n {
        return Err(IdentError::Setting {
            what: "length",
            expected: format!("between 1 and the window's N = {n}, got {l}"),
        });
    }
    if !(settings.band_level > 0.0 && settings.band_level < 1.0) {
        return Err(IdentError::Setting {
            what: "band_level",
            expected: format!("in (0, 1), got {}", settings.band_level),
        });
    }
    let zero_d = settings.free_response == FreeResponse::Zero;
    let extra = usize::from(!zero_d);
    let contrasts = trials.contrasts(zero_d);
    let unknowns = l * m;
    let needed = unknowns.div_ceil(n) + extra;
    if contrasts.is_empty() {
        return Err(IdentError::TooFewTrials {
            have: trials.len(),
            need: format!(
                "{} trials are needed{}",
                1 + extra,
                if zero_d {
                    ""
                } else {
                    " (with an unknown free response d, its trials' differences carry G)"
                }
            ),
        });
    }
    let equations = contrasts.len() * n;
    let scale = rms(contrasts.iter().flat_map(|t| t.y.iter()));
    let mut notes = Vec::new();
    let exact = match settings.prior {
        Prior::Kernel => None,
        Prior::None | Prior::Auto if equations < unknowns => {
            if settings.prior == Prior::None {
                return Err(IdentError::TooFewTrials {
                    have: trials.len(),
                    need: format!(
                        "{unknowns} unknowns per output (L = {l} blocks × m = {m} inputs) need {needed} trials{}; {} give {equations} equations per output. Record {} more, or regularize (prior = kernel)",
                        if zero_d { "" } else { " (d unknown: one more than the N·trials ≥ L·m count)" },
                        trials.len(),
                        needed - trials.len()
                    ),
                });
            }
            notes.push(format!(
                "{equations} equations per output for {unknowns} unknowns: regularized (kernel prior); {} more trial(s) would determine the blocks without a prior",
                needed - trials.len()
            ));
            None
        }
        Prior::None | Prior::Auto => match exact_solve(&contrasts, n, m, p, l, zero_d) {
            Ok(fit) => Some(fit),
            Err(e @ IdentError::RankDeficient { .. })
                if settings.prior == Prior::Auto && unknowns <= KERNEL_MAX =>
            {
                notes.push(format!("{e}: regularized (kernel prior) instead"));
                None
            }
            Err(e) => return Err(e),
        },
    };
    let (theta, method, sigma, covariance, residual) = match exact {
        Some(ex) => {
            let noise_free = ex.residual_rms <= EXACT_RESIDUAL * scale.max(f64::MIN_POSITIVE);
            let redundant = equations > unknowns;
            if settings.prior == Prior::Auto && redundant && !noise_free {
                if unknowns > KERNEL_MAX {
                    notes.push(format!(
                        "the least-squares residual ({:.3e}) is noise, not round-off, but {unknowns} unknowns exceed the kernel estimate's {KERNEL_MAX}: unregularized (set `length` to regularize)",
                        ex.residual_rms
                    ));
                    let dof = (equations - unknowns) as f64;
                    let sigma = ex.residual_rms * (equations as f64 / dof).sqrt();
                    (
                        ex.theta,
                        ex.method,
                        Some(sigma),
                        ex.covariance,
                        ex.residual_rms,
                    )
                } else {
                    kernel_fit(&contrasts, n, m, p, l, settings)?
                }
            } else {
                if !redundant {
                    notes.push(format!(
                        "{equations} equations for {unknowns} unknowns per output: a square system, which the blocks solve exactly whatever the noise; its noise cannot be checked. Record one more trial to check it"
                    ));
                }
                let sigma = if redundant && !noise_free {
                    let dof = (equations - unknowns) as f64;
                    Some(ex.residual_rms * (equations as f64 / dof).sqrt())
                } else {
                    if redundant {
                        notes.push(format!(
                            "noise-free data: the least-squares residual ({:.3e}, relative {:.3e}) is round-off, so the blocks are exact and there is no noise to estimate or band to draw",
                            ex.residual_rms,
                            ex.residual_rms / scale.max(f64::MIN_POSITIVE)
                        ));
                    }
                    None
                };
                let cov = if sigma.is_some() { ex.covariance } else { None };
                (ex.theta, ex.method, sigma, cov, ex.residual_rms)
            }
        }
        None => {
            if unknowns > KERNEL_MAX {
                return Err(IdentError::Setting {
                    what: "length",
                    expected: format!(
                        "such that L·m ≤ {KERNEL_MAX} for the kernel estimate (O((L·m)³)); L = {l} with m = {m} gives {unknowns}. Blocks beyond L are then taken as zero, right for a response that has died out by step L"
                    ),
                });
            }
            kernel_fit(&contrasts, n, m, p, l, settings)?
        }
    };
    // θ_c (k·m + j) → markov (k·p + c)·m + j.
    let mut markov = vec![0.0; l * p * m];
    for c in 0..p {
        for k in 0..l {
            for j in 0..m {
                markov[(k * p + c) * m + j] = theta[(k * m + j, c)];
            }
        }
    }
    if markov.iter().any(|x| !x.is_finite()) {
        return Err(IdentError::Numerical(
            "the estimate has non-finite entries".into(),
        ));
    }
    let free_response = (!zero_d).then(|| {
        let k = trials.len() as f64;
        let mut d = vec![0.0; n * p];
        for t in trials.trials() {
            let y = convolve(&markov, l, p, m, &t.u, n);
            for ((di, yi), gi) in d.iter_mut().zip(&t.y).zip(&y) {
                *di += (yi - gi) / k;
            }
        }
        d
    });
    Ok(Identified {
        n_steps: n,
        inputs: m,
        outputs: p,
        first_output_step: trials.first_output_step(),
        length: l,
        markov,
        free_response,
        method,
        noise_sigma: sigma,
        residual_rms: residual,
        equations,
        unknowns,
        trials: trials.len(),
        notes,
        covariance,
    })
}

fn rms<'a>(v: impl Iterator<Item = &'a f64>) -> f64 {
    let (mut s, mut c) = (0.0, 0usize);
    for x in v {
        s += x * x;
        c += 1;
    }
    if c == 0 {
        0.0
    } else {
        (s / c as f64).sqrt()
    }
}

/// The regressor Φ of the contrasts (contrasts·N × L·m) and the data Z (contrasts·N × p).
fn regressor(
    contrasts: &[crate::Trial],
    n: usize,
    m: usize,
    p: usize,
    l: usize,
) -> (Mat<f64>, Mat<f64>) {
    let rows = contrasts.len() * n;
    let mut phi = Mat::zeros(rows, l * m);
    let mut z = Mat::zeros(rows, p);
    for (s, t) in contrasts.iter().enumerate() {
        for i in 0..n {
            let row = s * n + i;
            for k in 0..=i.min(l - 1) {
                for j in 0..m {
                    phi[(row, k * m + j)] = t.u[(i - k) * m + j];
                }
            }
            for c in 0..p {
                z[(row, c)] = t.y[i * p + c];
            }
        }
    }
    (phi, z)
}

struct ExactFit {
    theta: Mat<f64>,
    method: Method,
    residual_rms: f64,
    /// W with Cov(θ_c) = σ² W Wᵀ: V Σ⁻¹ of the regressor's SVD.
    covariance: Option<Mat<f64>>,
}

fn rank_fix(m: usize, zero_d: bool) -> String {
    format!(
        "record trials whose inputs differ from each other in every input channel at the start of the trial, e.g. identification trials with a PRBS or an impulse added to u₀ (`ilc learn` with [identification], or `ilc_ident::excitation`): at least {} such trials for m = {m} input(s){}",
        m + usize::from(!zero_d),
        if zero_d { "" } else { " with d unknown" }
    )
}

fn exact_solve(
    contrasts: &[crate::Trial],
    n: usize,
    m: usize,
    p: usize,
    l: usize,
    zero_d: bool,
) -> Result<ExactFit, IdentError> {
    // Without noise every contrast's equation z = Φ(v)θ holds at any scale: equilibrate them,
    // so that a diverged trial (|u| ~ 1e11) does not bury the others in round-off.
    let scaled: Vec<crate::Trial> = contrasts
        .iter()
        .filter_map(|t| {
            let norm = t.u.iter().map(|x| x * x).sum::<f64>().sqrt();
            (norm > 0.0).then(|| crate::Trial {
                u: t.u.iter().map(|x| x / norm).collect(),
                y: t.y.iter().map(|x| x / norm).collect(),
            })
        })
        .collect();
    let residual_of = |fit: &ExactFit| {
        let flat = flatten(&fit.theta, l, p, m);
        let (mut sq, mut count) = (0.0, 0usize);
        for s in contrasts {
            let y = convolve(&flat, l, p, m, &s.u, n);
            for (a, b) in y.iter().zip(&s.y) {
                sq += (a - b).powi(2);
                count += 1;
            }
        }
        (sq / count.max(1) as f64).sqrt()
    };
    let mut fit = exact_scaled(&scaled, n, m, p, l, zero_d)?;
    fit.residual_rms = residual_of(&fit);
    let scale = rms(contrasts.iter().flat_map(|t| t.y.iter()));
    if fit.residual_rms > EXACT_RESIDUAL * scale {
        // Noise: the equations' weights are the noise model's, so solve them unscaled (the
        // covariance and σ̂ are then the least-squares ones).
        let mut plain = exact_scaled(contrasts, n, m, p, l, zero_d)?;
        plain.residual_rms = residual_of(&plain);
        return Ok(plain);
    }
    Ok(fit)
}

fn flatten(theta: &Mat<f64>, l: usize, p: usize, m: usize) -> Vec<f64> {
    let mut flat = vec![0.0; l * p * m];
    for k in 0..l {
        for c in 0..p {
            for j in 0..m {
                flat[(k * p + c) * m + j] = theta[(k * m + j, c)];
            }
        }
    }
    flat
}

fn exact_scaled(
    contrasts: &[crate::Trial],
    n: usize,
    m: usize,
    p: usize,
    l: usize,
    zero_d: bool,
) -> Result<ExactFit, IdentError> {
    let rows = contrasts.len() * n;
    // A square system (as many contrasts as inputs) has one solution, which forward
    // substitution finds backward-stably in O(N²); the SVD is for least squares.
    if contrasts.len() > m && rows * l * m <= DENSE_MAX {
        let (phi, z) = regressor(contrasts, n, m, p, l);
        let svd = phi
            .thin_svd()
            .map_err(|e| IdentError::Numerical(format!("SVD of the regressor: {e:?}")))?;
        let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
        let smax = s.first().copied().unwrap_or(0.0);
        let tol = smax * (rows.max(l * m) as f64) * f64::EPSILON * 10.0;
        let rank = s.iter().filter(|&&x| x > tol).count();
        if rank < l * m {
            return Err(IdentError::RankDeficient {
                why: format!(
                    "the regressor of the trials' inputs has rank {rank} of {} unknowns per output (singular values {:.3e} … {:.3e})",
                    l * m,
                    smax,
                    s.last().copied().unwrap_or(0.0)
                ),
                fix: rank_fix(m, zero_d),
            });
        }
        let v = svd.V();
        let w = Mat::from_fn(l * m, l * m, |i, q| v[(i, q)] / s[q]);
        let utz = svd.U().transpose() * &z;
        let theta = &w * &utz;
        let fit = &phi * &theta;
        let resid = rms((&z - &fit)
            .col_iter()
            .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
            .collect::<Vec<_>>()
            .iter());
        return Ok(ExactFit {
            theta,
            method: Method::Exact {
                solver: "least_squares".into(),
                condition: smax / s[l * m - 1],
            },
            residual_rms: resid,
            covariance: Some(w),
        });
    }
    triangular(contrasts, n, m, p, l, zero_d)
}

/// T_k = (Z_k − Σ_{i=1..k} T_{k−i} V_i) V_0⁻¹ on the first m contrasts (Z(q) = T(q) V(q) mod
/// q^N); the others, if any, validate it.
fn triangular(
    contrasts: &[crate::Trial],
    n: usize,
    m: usize,
    p: usize,
    l: usize,
    zero_d: bool,
) -> Result<ExactFit, IdentError> {
    if contrasts.len() < m {
        return Err(IdentError::RankDeficient {
            why: format!(
                "{} contrast(s) for m = {m} inputs: the blocks' columns are not all excited",
                contrasts.len()
            ),
            fix: rank_fix(m, zero_d),
        });
    }
    let used = &contrasts[..m];
    // V_i (m×m): column s = v_s[i]; Z_k (p×m): column s = z_s[k].
    let v_at = |i: usize| Mat::from_fn(m, m, |j, s| used[s].u[i * m + j]);
    let v0 = v_at(0);
    let svals = v0
        .singular_values()
        .map_err(|e| IdentError::Numerical(format!("SVD of V_0: {e:?}")))?;
    let (smax, smin) = (svals[0], svals[m - 1]);
    if smin <= smax * 1e-10 || smax == 0.0 {
        return Err(IdentError::RankDeficient {
            why: format!(
                "the first input step of the trials' differences does not excite every input channel (condition of V_0: {:.3e})",
                if smin > 0.0 { smax / smin } else { f64::INFINITY }
            ),
            fix: rank_fix(m, zero_d),
        });
    }
    let inv = {
        use faer::linalg::solvers::DenseSolveCore;
        v0.partial_piv_lu().inverse()
    };
    // Flat blocks: V_i (m×m, [j·m + s]) and T_k (p×m, [c·m + j]); the products are p·m² flops
    // each, too small for a matrix library's call overhead, and V_i = 0 (an impulse's
    // differences) is skipped, which makes impulse trials O(N).
    let vs: Vec<Vec<f64>> = (0..l)
        .map(|i| {
            let v = v_at(i);
            (0..m * m).map(|q| v[(q / m, q % m)]).collect()
        })
        .collect();
    let nonzero: Vec<usize> = (1..l)
        .filter(|&i| vs[i].iter().any(|x| *x != 0.0))
        .collect();
    let inv: Vec<f64> = (0..m * m).map(|q| inv[(q / m, q % m)]).collect();
    let mut flat = vec![0.0; l * p * m];
    let mut rhs = vec![0.0; p * m];
    for k in 0..l {
        for c in 0..p {
            for sidx in 0..m {
                rhs[c * m + sidx] = used[sidx].y[k * p + c];
            }
        }
        for &i in nonzero.iter().take_while(|&&i| i <= k) {
            let (t, v) = (&flat[(k - i) * p * m..(k - i + 1) * p * m], &vs[i]);
            for c in 0..p {
                for sidx in 0..m {
                    let mut acc = 0.0;
                    for j in 0..m {
                        acc += t[c * m + j] * v[j * m + sidx];
                    }
                    rhs[c * m + sidx] -= acc;
                }
            }
        }
        // T_k = rhs · V_0⁻¹.
        let tk = &mut flat[k * p * m..(k + 1) * p * m];
        for c in 0..p {
            for j in 0..m {
                tk[c * m + j] = (0..m).map(|q| rhs[c * m + q] * inv[q * m + j]).sum();
            }
        }
    }
    let mut theta = Mat::zeros(l * m, p);
    for k in 0..l {
        for c in 0..p {
            for j in 0..m {
                theta[(k * m + j, c)] = flat[(k * p + c) * m + j];
            }
        }
    }
    let mut sq = 0.0;
    let mut count = 0usize;
    for s in contrasts {
        let y = convolve(&flat, l, p, m, &s.u, n);
        for (a, b) in y.iter().zip(&s.y) {
            sq += (a - b).powi(2);
            count += 1;
        }
    }
    Ok(ExactFit {
        theta,
        method: Method::Exact {
            solver: "triangular".into(),
            condition: smax / smin,
        },
        residual_rms: (sq / count.max(1) as f64).sqrt(),
        covariance: None,
    })
}

/// Returns (θ, method, σ̂, W, residual RMS).
type KernelOut = (Mat<f64>, Method, Option<f64>, Option<Mat<f64>>, f64);

fn kernel_fit(
    contrasts: &[crate::Trial],
    n: usize,
    m: usize,
    p: usize,
    l: usize,
    settings: &Settings,
) -> Result<KernelOut, IdentError> {
    let (phi, z) = regressor(contrasts, n, m, p, l);
    let gram = phi.transpose() * &phi;
    let b = phi.transpose() * &z;
    let zz: Vec<f64> = (0..p)
        .map(|c| z.col(c).iter().map(|x| x * x).sum())
        .collect();
    let rows = phi.nrows();
    let orders: Vec<usize> = match settings.integrators {
        Some(d) if d <= 2 => vec![d],
        Some(d) => {
            return Err(IdentError::Setting {
                what: "integrators",
                expected: format!("0, 1 or 2, got {d}"),
            })
        }
        None => vec![0, 1, 2],
    };
    let mut best: Option<(f64, kernel::Evaluated)> = None;
    for &d in &orders {
        let eval = |x: f64| kernel::evaluate(&gram, &b, &zz, rows, m, l, d, kernel::alpha_of(x));
        // A coarse grid over x = −log10(1 − α), then golden-section refinement.
        let grid: Vec<f64> = (0..14).map(|i| 0.05 + 4.0 * i as f64 / 13.0).collect();
        let mut scored = Vec::with_capacity(grid.len());
        for &x in &grid {
            let e = eval(x)?;
            scored.push((x, e.objective));
        }
        let (ibest, _) = scored
            .iter()
            .enumerate()
            .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
            .map(|(i, s)| (i, s.1))
            .unwrap_or((0, f64::INFINITY));
        let lo = grid[ibest.saturating_sub(1)];
        let hi = grid[(ibest + 1).min(grid.len() - 1)];
        let x = kernel::golden(lo, hi, 10, |x| {
            eval(x).map(|e| e.objective).unwrap_or(f64::INFINITY)
        });
        let e = eval(x)?;
        if best.as_ref().is_none_or(|(o, _)| e.objective < *o) {
            best = Some((e.objective, e));
        }
    }
    let (_, e) = best.ok_or_else(|| IdentError::Numerical("no kernel evaluated".into()))?;
    let (theta, w) = e.posterior();
    let fit = &phi * &theta;
    let resid = {
        let diff = &z - &fit;
        let mut s = 0.0;
        for c in 0..p {
            s += diff.col(c).iter().map(|x| x * x).sum::<f64>();
        }
        (s / (rows * p) as f64).sqrt()
    };
    Ok((
        theta,
        Method::Kernel {
            integrators: e.integrators,
            alpha: e.alpha,
            scale: e.sigma2 / e.gamma,
            neg2_log_likelihood: e.objective,
        },
        Some(e.sigma2.sqrt()),
        Some(w),
        resid,
    ))
}
