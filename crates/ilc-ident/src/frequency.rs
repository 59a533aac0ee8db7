//! The frequency response of an identified (or any) Markov sequence, with its uncertainty
//! band: F(ω) = Σ_k T_k e^{−iω dt (k + r)}, the transfer function of the FIR model that
//! the lifted window sees (a plant with integrators has no finite response at ω = 0; its
//! L-block truncation does).
use crate::Identified;
use serde::{Deserialize, Serialize};

/// The response on a frequency grid, entry (ω, c, j) at `(w·p + c)·m + j`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrequencyResponse {
    /// Frequencies, rad/s.
    pub omega: Vec<f64>,
    /// Re F.
    pub re: Vec<f64>,
    /// Im F.
    pub im: Vec<f64>,
    /// Radius of the disc around F that holds the true response with probability `level`
    /// (posterior, per frequency and entry), if the estimate has a noise level.
    pub radius: Option<Vec<f64>>,
    /// The band's probability.
    pub level: f64,
    /// (p, m).
    pub shape: (usize, usize),
}

impl FrequencyResponse {
    /// |F| of entry (c, j) at every frequency.
    pub fn magnitude(&self, c: usize, j: usize) -> Vec<f64> {
        let (p, m) = self.shape;
        (0..self.omega.len())
            .map(|w| {
                let i = (w * p + c) * m + j;
                self.re[i].hypot(self.im[i])
            })
            .collect()
    }
    /// The fraction of (frequency, entry) points where `other` lies inside this response's
    /// band (None without a band).
    pub fn coverage_of(&self, other: &FrequencyResponse) -> Option<f64> {
        let r = self.radius.as_ref()?;
        let inside = r
            .iter()
            .enumerate()
            .filter(|(i, ri)| {
                (self.re[*i] - other.re[*i]).hypot(self.im[*i] - other.im[*i]) <= **ri
            })
            .count();
        Some(inside as f64 / r.len().max(1) as f64)
    }
}

/// `count` frequencies from π/(count·dt) to the Nyquist frequency π/dt, evenly spaced.
pub fn grid(count: usize, dt: f64) -> Vec<f64> {
    (1..=count)
        .map(|i| std::f64::consts::PI * i as f64 / (count as f64 * dt))
        .collect()
}

/// The response of blocks `markov` ((k·p + c)·m + j, T_0 = H_r) of length L.
pub fn response(
    markov: &[f64],
    shape: (usize, usize),
    first_output_step: usize,
    dt: f64,
    omega: &[f64],
) -> FrequencyResponse {
    let (p, m) = shape;
    let l = markov.len() / (p * m).max(1);
    let mut re = vec![0.0; omega.len() * p * m];
    let mut im = vec![0.0; omega.len() * p * m];
    for (w, &om) in omega.iter().enumerate() {
        for k in 0..l {
            let phase = -om * dt * (k + first_output_step) as f64;
            let (s, c) = phase.sin_cos();
            for e in 0..p * m {
                let t = markov[k * p * m + e];
                re[w * p * m + e] += t * c;
                im[w * p * m + e] += t * s;
            }
        }
    }
    FrequencyResponse {
        omega: omega.to_vec(),
        re,
        im,
        radius: None,
        level: 0.0,
        shape,
    }
}

impl Identified {
    /// The estimate's response on `omega` (rad/s, sample time `dt`) with its band at the
    /// settings' level (`level`: a probability in (0, 1)): the disc of radius
    /// √(−2 ln(1 − level))·√λ_max(Cov[Re F, Im F]) holds the 2-D Gaussian posterior of F with at
    /// least that probability.
    pub fn frequency_response(&self, dt: f64, omega: &[f64], level: f64) -> FrequencyResponse {
        let (p, m) = (self.outputs, self.inputs);
        let mut f = response(&self.markov, (p, m), self.first_output_step, dt, omega);
        if let (Some(w), Some(sigma)) = (&self.covariance, self.noise_sigma) {
            let rho = (-2.0 * (1.0 - level).ln()).sqrt();
            let q = w.ncols();
            let mut radius = vec![0.0; omega.len() * p * m];
            for (wi, &om) in omega.iter().enumerate() {
                for j in 0..m {
                    // aᵀθ_c with a = cos / −sin on the rows (k, j): variance σ²‖Wᵀa‖².
                    let (mut cc, mut ss, mut cs) = (0.0, 0.0, 0.0);
                    for col in 0..q {
                        let (mut x, mut y) = (0.0, 0.0);
                        for k in 0..self.length {
                            let phase = -om * dt * (k + self.first_output_step) as f64;
                            let (s, c) = phase.sin_cos();
                            let wv = w[(k * m + j, col)];
                            x += c * wv;
                            y += s * wv;
                        }
                        cc += x * x;
                        ss += y * y;
                        cs += x * y;
                    }
                    let half = 0.5 * (cc + ss);
                    let lmax = half + (0.25 * (cc - ss).powi(2) + cs * cs).sqrt();
                    for c in 0..p {
                        radius[(wi * p + c) * m + j] = rho * sigma * lmax.sqrt();
                    }
                }
            }
            f.radius = Some(radius);
            f.level = level;
        }
        f
    }
}
