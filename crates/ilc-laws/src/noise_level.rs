//! The measurement noise's level σ, estimated from recorded trials, for the laws that weigh
//! a measurement by its noise (Kalman-filter ILC, the noise-floor gain schedule) when σ is not
//! given.
//!
//! Two estimators, for two kinds of data:
//! - **repeats** ([`from_repeats`]): trials of one input; their spread about the mean is the
//!   noise alone, whatever the plant or its model. With R repeats of N·p samples the pooled
//!   variance has (R − 1)·N·p degrees of freedom: 5 trials of the seed (400 samples) give σ to
//!   about 1.8 % (one standard deviation).
//! - **roughness** ([`from_roughness`]): one trial's error, whose noise-free part is smooth
//!   (the trial of an input that no noise has been learned into, e.g. u_0): the third
//!   difference of white noise has variance C(6, 3)·σ² = 20σ² while a smooth signal's third
//!   difference is O(dt³). Taken as the median absolute third difference, so that a few
//!   non-smooth samples do not count; the differences are correlated (Σρ² = 2.31 over the
//!   lags) and the median is worth 37 % of a mean square, so 400 samples give σ to about 6 %
//!   (one standard deviation). After learning from noisy trials the true error itself
//!   carries the noise learned into the input, so use it on a trial before learning (u_0's).
//!
//! ```
//! use ilc_laws::noise_level::{from_repeats, from_roughness};
//! // Two trials of one input: the noise is their difference.
//! let a = [1.0, 2.0, 3.0, 4.0];
//! let b = [1.2, 1.8, 3.2, 3.8];
//! let est = from_repeats(&[&a, &b]).expect("two trials");
//! // each sample's two values are ±0.1 about their mean: s² = 2·0.1²/(2 − 1) = 0.02
//! assert!((est.sigma - 0.02f64.sqrt()).abs() < 1e-12);
//! assert_eq!(est.degrees_of_freedom, 4);
//! // A straight line has no roughness at all.
//! let line: Vec<f64> = (0..50).map(|t| 0.1 * t as f64).collect();
//! assert!(from_roughness(&line, 1).expect("50 samples").sigma < 1e-12);
//! ```
use serde::Serialize;

/// An estimate of σ, the measurement noise's standard deviation per output sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseEstimate {
    /// σ̂.
    pub sigma: f64,
    /// How: `"repeats"` or `"roughness"`.
    pub method: &'static str,
    /// Trials it used.
    pub trials: usize,
    /// Samples' worth of independent information (repeats: (R − 1)·N·p; roughness: the
    /// differences taken).
    pub degrees_of_freedom: usize,
}

/// σ̂ from trials of one input (each trial's lifted error or output, all of one length):
/// the pooled sample variance about the per-sample mean. None for fewer than 2 trials,
/// trials of different lengths, empty or non-finite data.
pub fn from_repeats(trials: &[&[f64]]) -> Option<NoiseEstimate> {
    let first = trials.first()?;
    let n = first.len();
    if trials.len() < 2 || n == 0 || trials.iter().any(|t| t.len() != n) {
        return None;
    }
    let r = trials.len() as f64;
    let mut ss = 0.0;
    for i in 0..n {
        let mean = trials.iter().map(|t| t[i]).sum::<f64>() / r;
        ss += trials.iter().map(|t| (t[i] - mean).powi(2)).sum::<f64>();
    }
    let dof = (trials.len() - 1) * n;
    let sigma = (ss / dof as f64).sqrt();
    sigma.is_finite().then_some(NoiseEstimate {
        sigma,
        method: "repeats",
        trials: trials.len(),
        degrees_of_freedom: dof,
    })
}

/// C(6, 3): the variance of white noise's third difference in units of σ².
const THIRD_DIFFERENCE_VARIANCE: f64 = 20.0;
/// Σ_lag ρ² of the third difference's autocorrelation (1, −15/20, 6/20, −1/20): how many
/// samples make one degree of freedom.
const THIRD_DIFFERENCE_CORRELATION: f64 = 2.3125;

/// The median of |N(0, 1)|: MAD/0.6745 estimates σ of Gaussian data.
const MAD_TO_SIGMA: f64 = 0.674_489_750_196_081_7;
/// The asymptotic efficiency of the MAD against the sample standard deviation for Gaussian
/// data (2/π·… = 0.3675): the degrees of freedom it is worth.
const MAD_EFFICIENCY: f64 = 0.3675;

/// σ̂ from one trial's lifted error `e` (time-major: sample t of channel c at t·channels + c)
/// whose noise-free part is smooth, by the median absolute third difference (the MAD, as in
/// wavelet noise estimation, Donoho & Johnstone 1994): a few non-smooth samples — the seed's
/// start, where the reference demands a velocity jump, a reversal against friction — do not
/// move it, where they would move a mean square. None with fewer than 8 samples per channel,
/// or non-finite data.
pub fn from_roughness(e: &[f64], channels: usize) -> Option<NoiseEstimate> {
    if channels == 0 || e.len() % channels != 0 || e.len() / channels < 8 {
        return None;
    }
    if e.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let steps = e.len() / channels;
    let mut d: Vec<f64> = Vec::with_capacity((steps - 3) * channels);
    for c in 0..channels {
        let x = |t: usize| e[t * channels + c];
        d.extend((3..steps).map(|t| (x(t) - 3.0 * x(t - 1) + 3.0 * x(t - 2) - x(t - 3)).abs()));
    }
    let count = d.len();
    let mid = count / 2;
    let (_, median, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    let sigma = *median / (MAD_TO_SIGMA * THIRD_DIFFERENCE_VARIANCE.sqrt());
    sigma.is_finite().then_some(NoiseEstimate {
        sigma,
        method: "roughness",
        trials: 1,
        degrees_of_freedom: (count as f64 * MAD_EFFICIENCY / THIRD_DIFFERENCE_CORRELATION) as usize,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn noise(n: usize, sigma: f64, seed: u64) -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let d = Normal::new(0.0, sigma).expect("σ > 0");
        (0..n).map(|_| d.sample(&mut rng)).collect()
    }

    /// Both estimators against the σ that made the data, on a smooth signal plus noise:
    /// within 4 standard errors of the estimator (repeats: 1/√(2·dof)).
    #[test]
    fn both_estimators_find_the_sigma_that_made_the_data() {
        let sigma = 0.01;
        let smooth: Vec<f64> = (0..400)
            .map(|i| ((i / 2) as f64 * 0.05).sin() + (i % 2) as f64)
            .collect();
        let trials: Vec<Vec<f64>> = (0..5)
            .map(|s| {
                smooth
                    .iter()
                    .zip(noise(400, sigma, s))
                    .map(|(a, n)| a + n)
                    .collect()
            })
            .collect();
        let views: Vec<&[f64]> = trials.iter().map(Vec::as_slice).collect();
        let rep = from_repeats(&views).expect("5 trials");
        assert_eq!(rep.degrees_of_freedom, 1600);
        let se = 1.0 / (2.0f64 * 1600.0).sqrt();
        assert!((rep.sigma / sigma - 1.0).abs() < 4.0 * se, "{}", rep.sigma);
        for t in &trials {
            let rough = from_roughness(t, 2).expect("200 steps");
            let se = 1.0 / (2.0 * rough.degrees_of_freedom as f64).sqrt();
            assert!(
                (rough.sigma / sigma - 1.0).abs() < 4.0 * se,
                "{}",
                rough.sigma
            );
        }
        // Five kinks (slope jumps of 0.5 per sample) among 400 samples: the median does not
        // see them.
        let kinked: Vec<f64> = trials[0]
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.5 * (((i / 2) % 40) as f64))
            .collect();
        let rough = from_roughness(&kinked, 2).expect("200 steps");
        assert!((rough.sigma / sigma - 1.0).abs() < 0.15, "{}", rough.sigma);
        assert!(from_repeats(&views[..1]).is_none());
        assert!(from_roughness(&[1.0; 10], 2).is_none());
    }
}
