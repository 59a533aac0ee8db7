//! `model.toml`, the identified model a config can design on (`[plant.nominal] kind =
//! "identified"`): the Markov blocks (`markov.npy` beside it, shape L × p × m, H_r first), the
//! window they were identified on, and optionally an ERA realization.
use anyhow::{anyhow, bail, Context, Result};
use ilc_ident::Identified;
use ilc_model::faer::Mat;
use ilc_model::{StateSpace, TimeDomain};
use npyz::WriterBuilder;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file's format version.
pub const FORMAT: u32 = 1;

/// `model.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Format version (1).
    pub format: u32,
    /// Sample time of the trials, s.
    pub dt: f64,
    /// m.
    pub inputs: usize,
    /// p.
    pub outputs: usize,
    /// r: `markov.npy`'s first block is H_r.
    pub first_output_step: usize,
    /// L, the blocks in `markov`.
    pub length: usize,
    /// The blocks' file, relative to this one.
    pub markov: String,
    /// How they were estimated, in words.
    pub method: String,
    /// σ estimated from the trials, if the data had redundancy for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<f64>,
    /// Trials used.
    pub trials: usize,
    /// An ERA realization, if one was asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realization: Option<RealizationFile>,
}

/// `[realization]` of `model.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealizationFile {
    /// n.
    pub order: usize,
    /// σ_n / σ_{n+1} of the Hankel matrix.
    pub gap: f64,
    /// Hankel singular values, largest first (the first 40).
    pub hankel_singular_values: Vec<f64>,
    /// max_k ‖C A^(k−1) B − H_k‖_F / max_k ‖H_k‖_F.
    pub markov_error: f64,
    /// Rows of A.
    pub a: Vec<Vec<f64>>,
    /// Rows of B.
    pub b: Vec<Vec<f64>>,
    /// Rows of C.
    pub c: Vec<Vec<f64>>,
    /// Rows of D.
    pub d: Vec<Vec<f64>>,
}

fn rows(m: ilc_model::faer::MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

impl RealizationFile {
    /// From an ERA realization.
    pub fn of(r: &ilc_ident::era::Realization) -> Self {
        let s = &r.system;
        Self {
            order: r.order,
            gap: if r.gap.is_finite() { r.gap } else { f64::MAX },
            hankel_singular_values: r.hankel_singular_values.iter().take(40).copied().collect(),
            markov_error: r.markov_error,
            a: rows(s.a()),
            b: rows(s.b()),
            c: rows(s.c()),
            d: rows(s.d()),
        }
    }
}

/// Which model of the file a plant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Use {
    /// The Markov blocks, as their exact FIR realization: the lifted Ĝ over N ≤ L steps is
    /// exactly the estimate.
    #[default]
    Markov,
    /// The ERA realization of `[realization]` (n states).
    Realization,
}

/// An identified model read back: the file and its blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Loaded {
    /// `model.toml`.
    pub file: ModelFile,
    /// The blocks, `(k·p + c)·m + j`.
    pub markov: Vec<f64>,
}

/// The `.npy` of an array of `shape` (C order).
///
/// # Errors
/// npyz's.
pub fn npy(data: &[f64], shape: &[u64]) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(shape)
            .writer(&mut buf)
            .begin_nd()?;
        w.extend(data.iter().copied())?;
        w.finish()?;
    }
    Ok(buf)
}

impl Loaded {
    /// Reads `model.toml` and its `markov.npy`, checking their agreement.
    ///
    /// # Errors
    /// An unreadable or malformed file, a format other than 1, blocks of another shape
    /// than the file says, non-finite numbers; each names the file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        let file: ModelFile =
            toml::from_str(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
        if file.format != FORMAT {
            bail!(
                "{}: format = {}, expected {FORMAT} (written by another version of ilc identify)",
                path.display(),
                file.format
            );
        }
        if !(file.dt > 0.0 && file.dt.is_finite()) {
            bail!("{}: dt = {}: must be a number > 0", path.display(), file.dt);
        }
        if file.inputs == 0 || file.outputs == 0 || file.length == 0 {
            bail!(
                "{}: inputs, outputs and length must be at least 1",
                path.display()
            );
        }
        let npy_path = path.parent().unwrap_or(Path::new("")).join(&file.markov);
        let bytes = std::fs::read(&npy_path).with_context(|| {
            format!(
                "{}: cannot read (`markov` of {})",
                npy_path.display(),
                path.display()
            )
        })?;
        let arr = npyz::NpyFile::new(&bytes[..])
            .map_err(|e| anyhow!("{}: not a .npy file: {e}", npy_path.display()))?;
        let expected = [file.length as u64, file.outputs as u64, file.inputs as u64];
        if arr.shape() != expected {
            bail!(
                "{}: shape {:?}, expected {:?} (length × outputs × inputs, as {} says)",
                npy_path.display(),
                arr.shape(),
                expected,
                path.display()
            );
        }
        if arr.order() != npyz::Order::C {
            bail!("{}: Fortran order; expected C order", npy_path.display());
        }
        let markov: Vec<f64> = arr
            .into_vec::<f64>()
            .map_err(|e| anyhow!("{}: expected float64: {e}", npy_path.display()))?;
        if let Some(i) = markov.iter().position(|x| !x.is_finite()) {
            bail!("{}: entry {i} is not finite", npy_path.display());
        }
        if let Some(r) = &file.realization {
            let n = r.order;
            let shape_ok = r.a.len() == n
                && r.a.iter().all(|row| row.len() == n)
                && r.b.len() == n
                && r.b.iter().all(|row| row.len() == file.inputs)
                && r.c.len() == file.outputs
                && r.c.iter().all(|row| row.len() == n)
                && r.d.len() == file.outputs
                && r.d.iter().all(|row| row.len() == file.inputs);
            if !shape_ok {
                bail!(
                    "{}: [realization]: A must be {n}×{n}, B {n}×{}, C {}×{n}, D {}×{}",
                    path.display(),
                    file.inputs,
                    file.outputs,
                    file.outputs,
                    file.inputs
                );
            }
        }
        Ok(Self { file, markov })
    }

    /// The discrete model: the FIR realization of the blocks or the ERA realization.
    ///
    /// # Errors
    /// `use = "realization"` without one in the file, or an invalid matrix.
    pub fn model(&self, use_: Use) -> Result<StateSpace> {
        let f = &self.file;
        match use_ {
            Use::Markov => {
                let (p, m) = (f.outputs, f.inputs);
                let block = |k: usize| Mat::from_fn(p, m, |c, j| self.markov[(k * p + c) * m + j]);
                let mut seq: Vec<Mat<f64>> = (0..f.first_output_step)
                    .map(|_| Mat::zeros(p, m))
                    .chain((0..f.length).map(block))
                    .collect();
                if seq.len() < 2 {
                    // One block that is D alone: a static gain, realized with one dummy state.
                    seq.push(Mat::zeros(p, m));
                }
                ilc_ident::era::fir(&seq, f.dt).map_err(|e| anyhow!("{e}"))
            }
            Use::Realization => {
                let r = f.realization.as_ref().ok_or_else(|| {
                    anyhow!("the file has no [realization] (identify with --order to write one)")
                })?;
                StateSpace::from_rows(
                    &r.a,
                    &r.b,
                    &r.c,
                    Some(&r.d),
                    TimeDomain::Discrete { dt: f.dt },
                )
                .map_err(|e| anyhow!("[realization]: {e}"))
            }
        }
    }
}

/// The model file of an estimate.
pub fn of(
    id: &Identified,
    dt: f64,
    markov: &str,
    realization: Option<RealizationFile>,
) -> ModelFile {
    ModelFile {
        format: FORMAT,
        dt,
        inputs: id.inputs,
        outputs: id.outputs,
        first_output_step: id.first_output_step,
        length: id.length,
        markov: markov.to_string(),
        method: describe(&id.method),
        noise_sigma: id.noise_sigma,
        trials: id.trials,
        realization,
    }
}

/// The method in words, e.g. `exact (least squares, condition 6.4e4)`.
pub fn describe(m: &ilc_ident::Method) -> String {
    match m {
        ilc_ident::Method::Exact { solver, condition } => {
            format!("exact ({}, condition {condition:.2e})", solver.replace('_', " "))
        }
        ilc_ident::Method::Kernel {
            integrators,
            alpha,
            scale,
            ..
        } => format!(
            "kernel (TC on the {}impulse response, α = {alpha:.6}, λ = {scale:.3e}, by marginal likelihood)",
            match integrators {
                0 => "",
                1 => "first difference of the ",
                _ => "second difference of the ",
            }
        ),
    }
}
