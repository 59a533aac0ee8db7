//! `[noise]` and `[disturbance]`: the actual plant as a real machine. Every trial is measured
//! with noise, receives a noisy input, starts from a perturbed state, and carries an output
//! disturbance that repeats every trial. With `seeds = S` every run repeats with S independent
//! noise streams (Monte Carlo, in the engine).
//!
//! `[noise]`:
//!
//! | key | default | range |
//! |---|---|---|
//! | `measurement` | 0 | σ_y ≥ 0: white Gaussian noise on every measured output sample (and on every state MPC measures) |
//! | `input` | 0 | σ_u ≥ 0: white noise added to every applied input sample |
//! | `initial_state` | 0 | σ_x0 ≥ 0: each trial starts from x_0 plus a Gaussian draw |
//! | `seeds` | 1 | S ≥ 1 independent noise streams per run |
//! | `seed` | 0 | an integer ≥ 0; stream i of run `name` is ChaCha8 seeded from (seed, name, i) |
//!
//! `[disturbance]`: `path` (relative to the config file) to a CSV like a `csv` reference — a
//! header row and one row per output step, one column per output (`columns` picks them by
//! name). It is added to the true output of every trial: ILC can learn to cancel it, MPC
//! (which feeds back the state) cannot see it.
//!
//! A stream's draws depend only on (seed, run name, stream index): results do not depend on
//! the thread count, the order the streams run in, or how a sweep is sharded.
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::plant::{Plant, PlantError};
use ilc_model::ModelError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The most Monte Carlo streams per run: each keeps its main trials' errors until the run ends.
pub const MAX_SEEDS: usize = 100_000;

/// A validated `[noise]` + `[disturbance]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoiseSpec {
    /// σ_y.
    pub measurement: f64,
    /// σ_u.
    pub input: f64,
    /// σ_x0.
    pub initial_state: f64,
    /// S.
    pub seeds: usize,
    /// The config's seed.
    pub seed: u64,
    /// The repeating output disturbance.
    #[serde(skip)]
    pub disturbance: Option<Disturbance>,
}

impl NoiseSpec {
    /// Whether any σ is > 0 (a disturbance alone is deterministic).
    pub fn is_random(&self) -> bool {
        self.measurement > 0.0 || self.input > 0.0 || self.initial_state > 0.0
    }
}

/// A repeating additive output disturbance, read from a CSV file.
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    /// The file read.
    pub path: PathBuf,
    /// d at the output steps of the trial, lifted (N·p, time-major).
    pub lifted: Vec<f64>,
}

/// The keys of `[noise]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseKeys {
    measurement: Option<f64>,
    input: Option<f64>,
    initial_state: Option<f64>,
    seeds: Option<i64>,
    seed: Option<i64>,
}

/// The keys of `[disturbance]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DisturbanceKeys {
    path: String,
    columns: Option<Vec<String>>,
}

/// Reads `[noise]` and `[disturbance]` (None when neither is there) for a plant with
/// `outputs` outputs over `steps` output steps.
///
/// # Errors
/// A negative or non-finite σ, `seeds` < 1, a negative `seed`, an unknown key, or a
/// disturbance file that cannot be read or has the wrong rows or columns — located in the
/// config.
pub fn parse(
    ctx: &Ctx<'_>,
    noise: Option<&toml::Table>,
    disturbance: Option<&toml::Table>,
    steps: usize,
    outputs: usize,
) -> Result<Option<NoiseSpec>, ConfigError> {
    if noise.is_none() && disturbance.is_none() {
        return Ok(None);
    }
    let path = KeyPath::root().key("noise");
    let k: NoiseKeys = match noise {
        Some(t) => ctx.plain(&path, t.clone())?,
        None => NoiseKeys {
            measurement: None,
            input: None,
            initial_state: None,
            seeds: None,
            seed: None,
        },
    };
    let sigma = |key: &str, v: Option<f64>| -> Result<f64, ConfigError> {
        let v = v.unwrap_or(0.0);
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ctx.err(
                &path.key(key),
                format!("a standard deviation: must be finite and ≥ 0, got {v}"),
            ))
        }
    };
    let seeds = k.seeds.unwrap_or(1);
    if !(1..=MAX_SEEDS as i64).contains(&seeds) {
        return Err(ctx.err(
            &path.key("seeds"),
            format!("must be in 1..={MAX_SEEDS}, got {seeds}"),
        ));
    }
    let seed = k.seed.unwrap_or(0);
    if seed < 0 {
        return Err(ctx.err(&path.key("seed"), format!("must be ≥ 0, got {seed}")));
    }
    let disturbance = disturbance
        .map(|t| read_disturbance(ctx, t, steps, outputs))
        .transpose()?;
    Ok(Some(NoiseSpec {
        measurement: sigma("measurement", k.measurement)?,
        input: sigma("input", k.input)?,
        initial_state: sigma("initial_state", k.initial_state)?,
        seeds: usize::try_from(seeds).unwrap_or(usize::MAX),
        seed: u64::try_from(seed).unwrap_or(0),
        disturbance,
    }))
}

fn read_disturbance(
    ctx: &Ctx<'_>,
    table: &toml::Table,
    steps: usize,
    outputs: usize,
) -> Result<Disturbance, ConfigError> {
    let path = KeyPath::root().key("disturbance");
    let k: DisturbanceKeys = ctx.plain(&path, table.clone())?;
    let key = path.key("path");
    let base = ctx.source.path().parent().unwrap_or(Path::new(""));
    let file = base.join(&k.path);
    let (columns, rows) = crate::references::csv::read_csv(&file, k.columns.as_deref())
        .map_err(|m| ctx.err(&key, m))?;
    if columns.len() != outputs {
        return Err(ctx.err(
            &key,
            format!(
                "{}: {} columns used ({}), but the plant has {outputs} outputs",
                file.display(),
                columns.len(),
                columns.join(", ")
            ),
        ));
    }
    if rows.len() != steps {
        return Err(ctx.err(
            &key,
            format!(
                "{}: {} data rows, expected time.steps = {steps} (one per output step)",
                file.display(),
                rows.len()
            ),
        ));
    }
    Ok(Disturbance {
        path: file,
        lifted: rows.into_iter().flatten().collect(),
    })
}

/// What one trial of a noisy run did: the squared errors against the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialRecord {
    /// ‖r − y_true‖² (y_true: the noise-free output, the disturbance included).
    pub true_sq: f64,
    /// ‖r − y_measured‖², what the law saw.
    pub measured_sq: f64,
}

/// The trials of one stream, in the order they ran (main trials and a law's extra ones).
pub type TrialLog = Arc<Mutex<Vec<TrialRecord>>>;

/// Stream `index` of run `run`: the noise spec, its generator's seed and its trial log.
#[derive(Debug, Clone)]
pub struct Stream {
    /// The noise.
    pub spec: Arc<NoiseSpec>,
    /// The stream's index among the run's S.
    pub index: usize,
    key: [u8; 32],
    /// Every trial's errors, appended by the noisy plant.
    pub log: TrialLog,
}

impl Stream {
    /// Stream `index` of run `run` under `spec`.
    pub fn new(spec: Arc<NoiseSpec>, run: &str, index: usize) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&spec.seed.to_le_bytes());
        key[8..16].copy_from_slice(&crate::encoding::fnv1a64(run).to_le_bytes());
        key[16..24].copy_from_slice(&(index as u64).to_le_bytes());
        Self {
            spec,
            index,
            key,
            log: Arc::new(Mutex::new(Vec::new())),
        }
    }
    /// A fresh generator at the start of the stream.
    pub fn rng(&self) -> ChaCha8Rng {
        ChaCha8Rng::from_seed(self.key)
    }
    /// Appends a trial's record.
    pub fn record(&self, r: TrialRecord) {
        if let Ok(mut log) = self.log.lock() {
            log.push(r);
        }
    }
}

/// Adds σ·N(0, 1) to every entry (nothing, and no draw, for σ = 0).
pub fn add_noise(rng: &mut ChaCha8Rng, sigma: f64, v: &mut [f64]) {
    if sigma > 0.0 {
        for x in v {
            let w: f64 = StandardNormal.sample(rng);
            *x += sigma * w;
        }
    }
}

/// Builds the actual plant from a given initial state (for σ_x0 > 0: once per trial).
pub type PlantAt = Box<dyn FnMut(&[f64]) -> Result<Box<dyn Plant>, ModelError> + Send>;

/// The actual plant as a noisy machine: input noise, a perturbed initial state, the
/// repeating disturbance and measurement noise, in that order of draws per trial; every
/// trial's true and measured error logged to its [`Stream`].
pub struct NoisyTrials {
    stream: Stream,
    rng: ChaCha8Rng,
    plant: Box<dyn Plant>,
    at: PlantAt,
    x0: Vec<f64>,
    reference: Vec<f64>,
    applied: Vec<f64>,
    trials: usize,
}

impl std::fmt::Debug for NoisyTrials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NoisyTrials")
            .field("stream", &self.stream.index)
            .field("trials", &self.trials)
            .finish_non_exhaustive()
    }
}

impl NoisyTrials {
    /// `plant` (at `x0`) as a noisy machine tracking `reference`; `at` rebuilds it from a
    /// perturbed initial state.
    pub fn new(
        stream: Stream,
        plant: Box<dyn Plant>,
        at: PlantAt,
        x0: &[f64],
        reference: &[f64],
    ) -> Self {
        let rng = stream.rng();
        Self {
            stream,
            rng,
            applied: vec![0.0; plant.n_inputs()],
            plant,
            at,
            x0: x0.to_vec(),
            reference: reference.to_vec(),
            trials: 0,
        }
    }
}

/// ‖r − y‖².
pub fn squared_error(r: &[f64], y: &[f64]) -> f64 {
    r.iter().zip(y).map(|(r, y)| (r - y) * (r - y)).sum()
}

impl Plant for NoisyTrials {
    fn n_inputs(&self) -> usize {
        self.plant.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.plant.n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        let spec = Arc::clone(&self.stream.spec);
        ilc_model::check_len("trial input", u, self.applied.len()).map_err(ModelError::from)?;
        self.applied.copy_from_slice(u);
        add_noise(&mut self.rng, spec.input, &mut self.applied);
        if spec.initial_state > 0.0 {
            let mut x0 = self.x0.clone();
            add_noise(&mut self.rng, spec.initial_state, &mut x0);
            self.plant = (self.at)(&x0)?;
        }
        self.plant.run(&self.applied, y)?;
        if let Some(d) = &spec.disturbance {
            for (y, d) in y.iter_mut().zip(&d.lifted) {
                *y += d;
            }
        }
        let true_sq = squared_error(&self.reference, y);
        add_noise(&mut self.rng, spec.measurement, y);
        self.stream.record(TrialRecord {
            true_sq,
            measured_sq: squared_error(&self.reference, y),
        });
        self.trials += 1;
        Ok(())
    }
    fn trials(&self) -> usize {
        self.trials
    }
}

/// What `summary.json` reports of a noisy run: `runs[].monte_carlo`. Entry k of each list
/// is for the input after k updates (MPC: trial k), over the seeds whose trial k was finite
/// (`seeds_reached` of them; `non_finite` counts the others, e.g. diverged seeds). A
/// statistic over no seed is NaN, written as `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonteCarlo {
    /// S.
    pub seeds: usize,
    /// Mean over seeds of ‖r − y_true,k‖².
    #[serde(with = "crate::encoding::nan_vec")]
    pub true_error_ms: Vec<f64>,
    /// Mean over seeds of ‖r − y_true,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub true_error_mean: Vec<f64>,
    /// The 5 % quantile over seeds of ‖r − y_true,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub true_error_p05: Vec<f64>,
    /// The median of ‖r − y_true,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub true_error_p50: Vec<f64>,
    /// The 95 % quantile of ‖r − y_true,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub true_error_p95: Vec<f64>,
    /// The 5 % quantile of the measured ‖r − y_measured,k‖₂ (what the law saw).
    #[serde(with = "crate::encoding::nan_vec")]
    pub measured_error_p05: Vec<f64>,
    /// The median of the measured ‖r − y_measured,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub measured_error_p50: Vec<f64>,
    /// The 95 % quantile of the measured ‖r − y_measured,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub measured_error_p95: Vec<f64>,
    /// Mean over seeds of ‖r − y_measured,k‖².
    #[serde(with = "crate::encoding::nan_vec")]
    pub measured_error_ms: Vec<f64>,
    /// Mean over seeds of ‖r − y_measured,k‖₂.
    #[serde(with = "crate::encoding::nan_vec")]
    pub measured_error_mean: Vec<f64>,
    /// How many seeds reached iteration k with a finite error.
    pub seeds_reached: Vec<usize>,
    /// How many seeds reached iteration k with a non-finite error (left out of the rest).
    pub non_finite: Vec<usize>,
    /// The last iteration's true ‖e‖₂ over the seeds (finite ones): mean …
    #[serde(with = "crate::encoding::nan_f64")]
    pub final_true_error_mean: f64,
    /// … and standard deviation (the floor's spread).
    #[serde(with = "crate::encoding::nan_f64")]
    pub final_true_error_std: f64,
}

/// The q-quantile of sorted values, linearly interpolated (numpy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (pos - lo as f64) * (sorted[hi] - sorted[lo])
}

impl MonteCarlo {
    /// The statistics of S streams, each given as its main trials' records in order.
    pub fn from_streams(streams: &[Vec<TrialRecord>]) -> Self {
        let longest = streams.iter().map(Vec::len).max().unwrap_or(0);
        let list = || Vec::with_capacity(longest);
        let mut mc = MonteCarlo {
            seeds: streams.len(),
            true_error_ms: list(),
            true_error_mean: list(),
            true_error_p05: list(),
            true_error_p50: list(),
            true_error_p95: list(),
            measured_error_p05: list(),
            measured_error_p50: list(),
            measured_error_p95: list(),
            measured_error_ms: list(),
            measured_error_mean: list(),
            seeds_reached: Vec::with_capacity(longest),
            non_finite: Vec::with_capacity(longest),
            final_true_error_mean: f64::NAN,
            final_true_error_std: f64::NAN,
        };
        let finite = |r: &TrialRecord| r.true_sq.is_finite() && r.measured_sq.is_finite();
        for k in 0..longest {
            let reached: Vec<TrialRecord> =
                streams.iter().filter_map(|s| s.get(k).copied()).collect();
            let at: Vec<TrialRecord> = reached.iter().copied().filter(finite).collect();
            mc.seeds_reached.push(at.len());
            mc.non_finite.push(reached.len() - at.len());
            let mean = |f: &dyn Fn(&TrialRecord) -> f64| -> f64 {
                if at.is_empty() {
                    f64::NAN
                } else {
                    at.iter().map(f).sum::<f64>() / at.len() as f64
                }
            };
            mc.true_error_ms.push(mean(&|r| r.true_sq));
            mc.true_error_mean.push(mean(&|r| r.true_sq.sqrt()));
            mc.measured_error_ms.push(mean(&|r| r.measured_sq));
            mc.measured_error_mean.push(mean(&|r| r.measured_sq.sqrt()));
            let sorted = |f: &dyn Fn(&TrialRecord) -> f64| {
                let mut v: Vec<f64> = at.iter().map(f).collect();
                v.sort_by(f64::total_cmp);
                v
            };
            let t = sorted(&|r| r.true_sq.sqrt());
            mc.true_error_p05.push(quantile(&t, 0.05));
            mc.true_error_p50.push(quantile(&t, 0.50));
            mc.true_error_p95.push(quantile(&t, 0.95));
            let m = sorted(&|r| r.measured_sq.sqrt());
            mc.measured_error_p05.push(quantile(&m, 0.05));
            mc.measured_error_p50.push(quantile(&m, 0.50));
            mc.measured_error_p95.push(quantile(&m, 0.95));
        }
        let last: Vec<f64> = streams
            .iter()
            .filter_map(|s| s.last().filter(|r| finite(r)).map(|r| r.true_sq.sqrt()))
            .collect();
        if !last.is_empty() {
            let n = last.len() as f64;
            let mean = last.iter().sum::<f64>() / n;
            let var =
                last.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0).max(1.0);
            mc.final_true_error_mean = mean;
            mc.final_true_error_std = var.sqrt();
        }
        mc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_as_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        // numpy.quantile([1, 2, 3, 4, 10], [0.05, 0.5, 0.95]) = [1.2, 3.0, 8.8]
        assert!((quantile(&v, 0.05) - 1.2).abs() < 1e-12);
        assert!((quantile(&v, 0.5) - 3.0).abs() < 1e-12);
        assert!((quantile(&v, 0.95) - 8.8).abs() < 1e-12);
    }

    /// A diverged seed (∞ or NaN) is counted, left out of the statistics, and the JSON has
    /// no non-finite number (it reads back).
    #[test]
    fn non_finite_seeds_are_counted_not_averaged() {
        let rec = |t: f64| TrialRecord {
            true_sq: t,
            measured_sq: t,
        };
        let mc = MonteCarlo::from_streams(&[
            vec![rec(4.0), rec(1.0)],
            vec![rec(4.0), rec(f64::INFINITY)],
            vec![rec(16.0), rec(f64::NAN)],
        ]);
        assert_eq!(mc.seeds_reached, vec![3, 1]);
        assert_eq!(mc.non_finite, vec![0, 2]);
        assert!((mc.true_error_ms[0] - 8.0).abs() < 1e-12);
        assert!((mc.true_error_ms[1] - 1.0).abs() < 1e-15);
        assert!((mc.final_true_error_mean - 1.0).abs() < 1e-15);
        let text = serde_json::to_string(&mc).expect("json");
        let back: MonteCarlo = serde_json::from_str(&text).expect("reads back");
        assert_eq!(back.true_error_p50, mc.true_error_p50);
        let none = MonteCarlo::from_streams(&[vec![rec(f64::NAN)]]);
        let text = serde_json::to_string(&none).expect("json");
        assert!(text.contains("null"), "{text}");
        let back: MonteCarlo = serde_json::from_str(&text).expect("reads back");
        assert!(back.true_error_ms[0].is_nan() && back.final_true_error_mean.is_nan());
    }

    #[test]
    fn streams_differ_by_run_and_index_and_repeat_exactly() {
        let spec = Arc::new(NoiseSpec {
            measurement: 1.0,
            input: 0.0,
            initial_state: 0.0,
            seeds: 2,
            seed: 7,
            disturbance: None,
        });
        let draw = |run: &str, i: usize| {
            let mut v = vec![0.0; 4];
            add_noise(&mut Stream::new(spec.clone(), run, i).rng(), 1.0, &mut v);
            v
        };
        assert_eq!(draw("a", 0), draw("a", 0));
        assert_ne!(draw("a", 0), draw("a", 1));
        assert_ne!(draw("a", 0), draw("b", 0));
    }
}
