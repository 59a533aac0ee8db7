//! What a run looks like on a machine, beside its sampled error norm: where in frequency its
//! error grew (and what would help there), and how far the continuous output strays between
//! the samples. Both go to `summary.json` (`diagnosis`, `intersample_error`, `intersample`),
//! the report and `ilc learn status`.
//!
//! **Where the error grew.** From the best trial's error e_b and the last one's e_l (both
//! recorded), per output channel the real FFT over the trial; the spectrum is split into
//! octave bands from the trial's fundamental 1/(N dt) up to Nyquist 1/(2 dt) (the first band
//! holds the mean too). The band where the error's energy grew most, Σ|E_l|² − Σ|E_b|², is
//! named with its amplitude ratio √(Σ|E_l|²/Σ|E_b|²) and its share of the last error's energy.
//! That is what an engineer acts on: a law whose model is wrong above some frequency (an
//! actuator lag, a resonance) learns the wrong way there and its error grows there; a Q-filter
//! with its cutoff below the band stops the learning in it, a regularized law (norm-optimal
//! with r > 0) shrinks it, the constrained law bounds it.
//!
//! **Between the samples.** For a linear plant given in continuous time whose discrete model
//! is its ZOH (checked, not assumed), the last input held over every sample, clamped to the
//! actuator's `input_limit` as the machine applies it ([`ilc_model::intersample`]).
use crate::record::RunResult;
use crate::scenario::Scenario;
use ilc_model::intersample::{intersample_error, IntersampleSettings};
use ilc_model::Discretization;
use realfft::RealFftPlanner;
use serde::Serialize;

/// The band where a run's error grew.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Growth {
    /// The best trial (the reference of the comparison).
    pub from_iteration: usize,
    /// The last trial.
    pub to_iteration: usize,
    /// The band's edges, Hz.
    pub band_hz: [f64; 2],
    /// √(energy now / energy at the best trial) in the band.
    pub growth: f64,
    /// The band's share of the last trial's error energy.
    pub share: f64,
    /// What would help, in words.
    pub advice: String,
}

/// The band where the error grew from `best` to `last` (lifted outputs, time-major, `p`
/// channels, sample time `dt`), if it grew anywhere.
pub fn growth_band(
    reference: &[f64],
    best: &[f64],
    last: &[f64],
    p: usize,
    dt: f64,
) -> Option<([f64; 2], f64, f64)> {
    let p = p.max(1);
    let rows = reference.len() / p;
    if rows < 4 || best.len() != reference.len() || last.len() != reference.len() {
        return None;
    }
    if last.iter().chain(best).any(|x| !x.is_finite()) {
        return None;
    }
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(rows);
    let bins = rows / 2 + 1;
    let energy = |y: &[f64]| -> Option<Vec<f64>> {
        let mut power = vec![0.0; bins];
        let mut input = fft.make_input_vec();
        let mut spectrum = fft.make_output_vec();
        for c in 0..p {
            for (t, x) in input.iter_mut().enumerate() {
                *x = reference[t * p + c] - y[t * p + c];
            }
            fft.process(&mut input, &mut spectrum).ok()?;
            for (w, z) in power.iter_mut().zip(&spectrum) {
                *w += z.norm_sqr();
            }
        }
        Some(power)
    };
    let (eb, el) = (energy(best)?, energy(last)?);
    let f1 = 1.0 / (rows as f64 * dt);
    // Octave bands of bins [1, 2), [2, 4), …, the mean (bin 0) with the first.
    let mut bands: Vec<(usize, usize)> = Vec::new();
    let mut lo = 1;
    while lo < bins {
        let hi = (2 * lo).min(bins);
        bands.push((if lo == 1 { 0 } else { lo }, hi));
        lo = hi;
    }
    let total: f64 = el.iter().sum();
    let sum = |v: &[f64], (a, b): (usize, usize)| v[a..b].iter().sum::<f64>();
    let (band, rise) = bands
        .iter()
        .map(|&b| (b, sum(&el, b) - sum(&eb, b)))
        .max_by(|x, y| x.1.total_cmp(&y.1))?;
    if rise <= 0.0 || total <= 0.0 {
        return None;
    }
    let (a, b) = band;
    let edges = [a as f64 * f1, ((b - 1) as f64 * f1).min(0.5 / dt)];
    let before = sum(&eb, band);
    let ratio = if before > 0.0 {
        (sum(&el, band) / before).sqrt()
    } else {
        f64::INFINITY
    };
    Some((edges, ratio, sum(&el, band) / total))
}

/// The advice for error growth in `band` (Hz), with Nyquist `nyquist`.
fn advice(band: [f64; 2], nyquist: f64) -> String {
    if band[0] >= 0.25 * nyquist {
        format!(
            "the error grew at high frequencies ({:.2}–{:.2} Hz, Nyquist {nyquist:.1} Hz), where the model is wrong (a lag or a resonance it lacks): learn below them with a Q-filter (kind = \"filter\", q_filter = \"butterworth\", cutoff_hz ≤ {:.2}), or use a regularized law (kind = \"norm_optimal\", r ≥ 1e-4) or the constrained law (kind = \"constrained\", u_max = the actuator's limit)",
            band[0],
            band[1],
            band[0] / 2.0
        )
    } else {
        format!(
            "the error grew at low frequencies ({:.2}–{:.2} Hz): the learning gain is too high for this machine even where the model is good; lower it (gain, alpha or gamma), or use a regularized law (kind = \"norm_optimal\", r ≥ 1e-4)",
            band[0], band[1]
        )
    }
}

/// Writes `diagnosis` (when the last trial is worse than the best by more than 10 %) and
/// `intersample_error` / `intersample` (linear plants in continuous time) into the run's
/// extras.
pub fn annotate(scenario: &Scenario, result: &mut RunResult) {
    if let Some(g) = diagnose(scenario, result) {
        if let Ok(v) = serde_json::to_value(&g) {
            result.extras.insert("diagnosis".into(), v);
        }
    }
    if let Some(last) = result.trace.snapshots.last() {
        if let Some(dev) = intersample(scenario, &last.u) {
            result
                .extras
                .insert("intersample_error".into(), finite_or_null(dev.max));
            result.extras.insert(
                "intersample".into(),
                serde_json::json!({
                    "iteration": last.iteration,
                    "max": finite_or_null(dev.max),
                    "time": dev.time,
                    "sampled_max": finite_or_null(dev.sampled_max),
                    "substeps": dev.substeps,
                }),
            );
        }
    }
}

/// A stored `diagnosis` in words, e.g. "from trial 2 to 4 the error grew most in 6.40–10.00
/// Hz (×720.195 there, 99 % of the last error's energy); the error grew at high …".
pub fn sentence(d: &serde_json::Value) -> String {
    let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    format!(
        "from trial {} to {} the error grew most in {:.2}–{:.2} Hz (×{:.3} there, {:.0} % of the last error's energy); {}",
        d["from_iteration"],
        d["to_iteration"],
        num(&d["band_hz"][0]),
        num(&d["band_hz"][1]),
        num(&d["growth"]),
        100.0 * num(&d["share"]),
        d["advice"].as_str().unwrap_or("")
    )
}

fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() {
        x.into()
    } else {
        serde_json::Value::Null
    }
}

/// The growth band of a run whose last trial is > 1.1 × its best.
fn diagnose(scenario: &Scenario, result: &RunResult) -> Option<Growth> {
    let best = result.trace.best.as_ref()?;
    let last = result.trace.snapshots.last()?;
    let last_error = *result.error_norms().get(last.iteration)?;
    if last.iteration <= best.iteration || last_error.is_nan() || last_error <= 1.1 * best.error {
        return None;
    }
    let dt = scenario.spec.dt;
    let p = scenario.nominal_model.n_outputs();
    let (band_hz, growth, share) =
        growth_band(scenario.reference.lifted(), &best.y, &last.y, p, dt)?;
    Some(Growth {
        from_iteration: best.iteration,
        to_iteration: last.iteration,
        band_hz,
        growth,
        share,
        advice: advice(band_hz, 0.5 / dt),
    })
}

/// The intersample deviation of input `u` on the actual plant, where it is defined.
fn intersample(scenario: &Scenario, u: &[f64]) -> Option<ilc_model::IntersampleDeviation> {
    let spec = &scenario.spec;
    // A points task prescribes no path between its points: nothing to interpolate.
    if scenario.nonlinear.is_some()
        || spec.actual.reference_inputs() > 0
        || scenario.reference.selection().is_some()
    {
        return None;
    }
    let continuous = spec.actual.continuous()?.ok()?;
    // Only where the simulated plant is the ZOH of this continuous model.
    let zoh = continuous
        .discretize(spec.dt, Discretization::ZeroOrderHold)
        .ok()?;
    let same = |a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>| {
        a.nrows() == b.nrows()
            && a.ncols() == b.ncols()
            && (0..a.nrows()).all(|i| {
                (0..a.ncols())
                    .all(|j| (a[(i, j)] - b[(i, j)]).abs() <= 1e-12 * (1.0 + b[(i, j)].abs()))
            })
    };
    let actual = &scenario.actual_model;
    if !(same(zoh.a(), actual.a()) && same(zoh.b(), actual.b()) && same(zoh.c(), actual.c())) {
        return None;
    }
    let mut applied = u.to_vec();
    if let Some(limit) = scenario.input_limit() {
        let m = limit.len().max(1);
        for (i, x) in applied.iter_mut().enumerate() {
            *x = x.clamp(-limit[i % m], limit[i % m]);
        }
    }
    intersample_error(
        &continuous,
        spec.dt,
        &scenario.actual_x0,
        &applied,
        scenario.reference.lifted(),
        scenario.reference.window(),
        &IntersampleSettings::default(),
    )
    .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tone_that_grew_is_found_in_its_octave() {
        // Two channels, N = 200, dt = 0.05 (f1 = 0.1 Hz): the best error is a 0.3 Hz tone, the
        // last adds a 6 Hz tone 50× larger.
        let (n, dt) = (200, 0.05);
        let t = |k: usize| k as f64 * dt;
        let reference = vec![0.0; 2 * n];
        let tone = |f: f64, a: f64, k: usize| a * (2.0 * std::f64::consts::PI * f * t(k)).sin();
        let best: Vec<f64> = (0..n).flat_map(|k| [tone(0.3, 1.0, k), 0.0]).collect();
        let last: Vec<f64> = (0..n)
            .flat_map(|k| [tone(0.3, 1.0, k) + tone(6.0, 50.0, k), tone(6.0, 50.0, k)])
            .collect();
        let (band, ratio, share) = growth_band(&reference, &best, &last, 2, dt).expect("grew");
        assert!(band[0] <= 6.0 && 6.0 <= band[1], "{band:?}");
        // Bins 32..64 of 0.1 Hz: the octave 3.2–6.3 Hz.
        assert!(
            (band[0] - 3.2).abs() < 1e-9 && (band[1] - 6.3).abs() < 1e-9,
            "{band:?}"
        );
        assert!(ratio > 1e6, "nothing was there before: {ratio}");
        assert!(share > 0.99, "{share}");
        // Nothing grew: no band.
        assert_eq!(growth_band(&reference, &last, &best, 2, dt), None);
    }
}
