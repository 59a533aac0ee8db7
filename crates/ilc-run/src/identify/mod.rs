//! `ilc identify SOURCE… --out DIR`: the machine's lifted model from its own trials.
//!
//! SOURCE is an `ilc learn` folder (every experiment whose output was measured), an `ilc
//! run` result (every recorded trial of every run, or of one run's folder: the actual plant
//! is the same for all of them), or a list of input/output files in pairs (`u.csv y.csv …`,
//! CSV with a header and an optional `t` column, or `.npy` of shape (N, m) / (N, p)). The
//! estimate ([`ilc_ident::identify`]) is written to DIR, built beside it and renamed whole:
//! `markov.npy` (L × p × m, H_r first) and `markov.csv`, `model.toml` (what
//! `[plant.nominal] kind = "identified"` reads), `frequency.csv` and `bode.svg/png` (the
//! response with its band beside the nominal model's), `report.md` and `identify.json` (the
//! fit: residuals, the noise level, the band).
pub mod model_file;
pub mod spec;

use crate::figures::{self, Look, Panel, Series, PALETTE};
use crate::results::{store, write_atomic};
use crate::scenario::Scenario;
use crate::schema::InputError;
use anyhow::{Context, Result};
use ilc_ident::era::{realize, Order};
use ilc_ident::frequency::{grid, response, FrequencyResponse};
use ilc_ident::{identify, FreeResponse, Identified, Prior, Settings, Trials};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `ilc identify` was asked.
#[derive(Debug, Clone)]
pub struct Options {
    /// The sources.
    pub sources: Vec<PathBuf>,
    /// The output folder.
    pub out: PathBuf,
    /// A config for a list of files (their window and nominal model), or instead of the one
    /// a result names.
    pub config: Option<PathBuf>,
    /// L (default N).
    pub length: Option<usize>,
    /// The prior.
    pub prior: Prior,
    /// What is known of d (None: zero when a simulated machine's config says x₀ = 0 with no
    /// loop or disturbance, else estimated).
    pub free_response: Option<FreeResponse>,
    /// The kernel's integrators (None: chosen by the marginal likelihood).
    pub integrators: Option<usize>,
    /// An ERA realization of this order (None: none; `Some(None)`: by the largest gap).
    pub order: Option<Option<usize>>,
    /// Sample time for a list of files without a config or a `t` column.
    pub dt: Option<f64>,
    /// The first output step of a list of files without a config (default 1).
    pub first_output_step: Option<usize>,
    /// Write the figure.
    pub plots: bool,
    /// Replace DIR if it exists.
    pub force: bool,
}

fn input_err(msg: impl Into<String>) -> anyhow::Error {
    InputError(msg.into()).into()
}

/// The trials and what is known of the machine they came from.
struct Gathered {
    /// Where they came from, in words.
    source: String,
    /// (name, u, y).
    pairs: Vec<(String, Vec<f64>, Vec<f64>)>,
    n: usize,
    m: usize,
    p: usize,
    first_output_step: usize,
    dt: f64,
    /// The config's scenario, if any.
    scenario: Option<Scenario>,
    /// The default for d: zero when the scenario says it is.
    zero_free_response: bool,
    /// Whether the machine is simulated (its actual model can be compared).
    simulated: bool,
    notes: Vec<String>,
}

/// Runs `ilc identify`; returns the exit code.
///
/// # Errors
/// [`InputError`] (exit 2) for sources that cannot be read or do not determine a model, an
/// existing DIR without `--force`; I/O errors.
pub fn cmd_identify(o: &Options) -> Result<i32> {
    let started = Instant::now();
    if o.out.exists() && !o.force {
        return Err(input_err(format!(
            "{}: exists; pass --force to replace it",
            o.out.display()
        )));
    }
    let g = gather(o)?;
    let mut trials = Trials::new(g.n, g.m, g.p)
        .map_err(|e| input_err(e.to_string()))?
        .with_first_output_step(g.first_output_step);
    for (name, u, y) in &g.pairs {
        trials
            .push(u.clone(), y.clone())
            .map_err(|e| input_err(format!("{name}: {e}")))?;
    }
    let free = o.free_response.unwrap_or(if g.zero_free_response {
        FreeResponse::Zero
    } else {
        FreeResponse::Estimate
    });
    let mut settings = Settings::default().free_response(free).prior(o.prior);
    if let Some(l) = o.length {
        settings = settings.length(l);
    }
    if let Some(d) = o.integrators {
        settings = settings.integrators(d);
    }
    let model = identify(&trials, &settings).map_err(|e| {
        input_err(format!(
            "{}: {} trial(s) of N = {}, m = {}, p = {}: {e}",
            g.source,
            trials.len(),
            g.n,
            g.m,
            g.p
        ))
    })?;
    let realization = match o.order {
        None => None,
        Some(order) => Some(
            realize(
                &model.markov_from_zero(),
                g.dt,
                order.map_or(Order::Gap, Order::Fixed),
            )
            .map_err(|e| input_err(format!("--order: {e}")))?,
        ),
    };
    let written = write(o, &g, &trials, &model, realization.as_ref(), started)?;
    print!("{written}");
    Ok(0)
}

fn gather(o: &Options) -> Result<Gathered> {
    let first = o
        .sources
        .first()
        .ok_or_else(|| input_err("no SOURCE: give an `ilc learn` folder, an `ilc run` result, or input/output files in pairs"))?;
    if first.is_dir() {
        if o.sources.len() > 1 {
            return Err(input_err(format!(
                "{}: a folder is the only SOURCE (got {} sources); identify one folder at a time",
                first.display(),
                o.sources.len()
            )));
        }
        if first.join("learn.json").is_file() {
            let (scenario, pairs) = crate::learn::recorded(first)?;
            return Ok(from_scenario(
                format!("ilc learn folder {}", first.display()),
                pairs,
                scenario,
                false,
                Vec::new(),
            ));
        }
        return from_result(o, first);
    }
    from_files(o)
}

fn from_scenario(
    source: String,
    pairs: Vec<(String, Vec<f64>, Vec<f64>)>,
    scenario: Scenario,
    simulated: bool,
    notes: Vec<String>,
) -> Gathered {
    let s = &scenario;
    let zero = s.x0.iter().all(|x| *x == 0.0)
        && s.actual_x0.iter().all(|x| *x == 0.0)
        && s.offsets.is_none()
        && s.spec
            .noise
            .as_ref()
            .is_none_or(|n| n.disturbance.is_none() && n.initial_state == 0.0)
        && simulated;
    Gathered {
        source,
        pairs,
        n: s.spec.steps,
        m: s.nominal_model.n_inputs(),
        p: s.nominal_model.n_outputs(),
        first_output_step: s.reference.window().step(0),
        dt: s.spec.dt,
        zero_free_response: zero,
        simulated,
        notes,
        scenario: Some(scenario),
    }
}

fn load_scenario(config: &Path) -> Result<Scenario> {
    let loaded = crate::schema::load(config).map_err(|e| input_err(e.to_string()))?;
    Ok(crate::batch::build_scenario(&loaded)?)
}

/// An `ilc run` result: the experiment folder (every run) or one run's folder.
fn from_result(o: &Options, dir: &Path) -> Result<Gathered> {
    let (exp_dir, run_dirs): (PathBuf, Vec<PathBuf>) = if dir.join(store::RUN_MARKER).is_file() {
        (store::parent_of(dir), vec![dir.to_path_buf()])
    } else if dir.join("summary.json").is_file() {
        let mut runs: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.join(store::RUN_MARKER).is_file())
            .collect();
        runs.sort();
        (dir.to_path_buf(), runs)
    } else {
        return Err(input_err(format!(
            "{}: neither an `ilc learn` folder (learn.json), an `ilc run` result (summary.json) nor a run's folder (run.json)",
            dir.display()
        )));
    };
    let config = match &o.config {
        Some(c) => c.clone(),
        None => {
            let summary = exp_dir.join("summary.json");
            let text = std::fs::read_to_string(&summary).map_err(|e| {
                input_err(format!(
                    "{}: cannot read: {e} (or pass --config)",
                    summary.display()
                ))
            })?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| input_err(format!("{}: {e}", summary.display())))?;
            let named = v["config"].as_str().map(PathBuf::from).ok_or_else(|| {
                input_err(format!("{}: no `config`; pass --config", summary.display()))
            })?;
            if !named.is_file() {
                return Err(input_err(format!(
                    "{}: its config {} is not there (from this folder); pass --config",
                    summary.display(),
                    named.display()
                )));
            }
            named
        }
    };
    let scenario = load_scenario(&config)?;
    let limit = scenario.input_limit();
    let m = scenario.nominal_model.n_inputs();
    let mut pairs: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    let mut notes = Vec::new();
    let (mut clipped, mut skipped) = (0usize, 0usize);
    for run in &run_dirs {
        let path = run.join(store::RUN_MARKER);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| input_err(format!("{}: {e}", path.display())))?;
        let snaps: Vec<ilc_laws::Snapshot> = serde_json::from_value(v["snapshots"].clone())
            .map_err(|e| input_err(format!("{}: snapshots: {e}", path.display())))?;
        let name = run
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        for s in snaps {
            let finite = s.u.iter().chain(&s.y).all(|x| x.is_finite());
            let full = s.u.len() == scenario.nominal.n_inputs()
                && s.y.len() == scenario.reference.lifted().len();
            if !finite || !full {
                skipped += 1;
                continue;
            }
            let mut u = s.u;
            if let Some(l) = &limit {
                for (i, x) in u.iter_mut().enumerate() {
                    let c = l[i % m];
                    if x.abs() > c {
                        *x = x.clamp(-c, c);
                        clipped += 1;
                    }
                }
            }
            if pairs.iter().any(|(_, pu, py)| *pu == u && *py == s.y) {
                continue;
            }
            pairs.push((format!("{name} trial {}", s.iteration), u, s.y));
        }
    }
    if clipped > 0 {
        notes.push(format!(
            "{clipped} input sample(s) beyond the actual plant's input_limit: identified with the input the actuator applied (clamped)"
        ));
    }
    if skipped > 0 {
        notes.push(format!(
            "{skipped} recorded trial(s) left out: non-finite values (a diverged run) or not a full trial"
        ));
    }
    if scenario.nonlinear.is_some() {
        notes.push("the plant is nonlinear: the estimate is the LTI model that fits these trials best, valid near them".into());
    }
    Ok(from_scenario(
        format!("ilc run result {}", dir.display()),
        pairs,
        scenario,
        true,
        notes,
    ))
}

/// The shape of a signal file: rows, columns (without a time column), its time step.
fn file_shape(path: &Path) -> Result<(usize, usize, Option<f64>)> {
    let shown = path.display();
    if path.extension().is_some_and(|x| x == "npy") {
        let bytes =
            std::fs::read(path).map_err(|e| input_err(format!("{shown}: cannot read: {e}")))?;
        let npy = npyz::NpyFile::new(&bytes[..])
            .map_err(|e| input_err(format!("{shown}: not a .npy file: {e}")))?;
        return match npy.shape() {
            [r] => Ok((*r as usize, 1, None)),
            [r, c] => Ok((*r as usize, *c as usize, None)),
            s => Err(input_err(format!(
                "{shown}: shape {s:?}: expected (N, channels) or (N,)"
            ))),
        };
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| input_err(format!("{shown}: cannot read: {e}")))?;
    let mut reader = ::csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(::csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers: Vec<String> = reader
        .headers()
        .map_err(|e| input_err(format!("{shown}: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    let timed = headers
        .first()
        .is_some_and(|h| matches!(h.to_ascii_lowercase().as_str(), "t" | "time"));
    let mut times = Vec::new();
    let mut rows = 0;
    for r in reader.records() {
        let r = r.map_err(|e| input_err(format!("{shown}: {e}")))?;
        if timed && times.len() < 2 {
            times.push(r.get(0).and_then(|c| c.parse::<f64>().ok()));
        }
        rows += 1;
    }
    let dt = match times.as_slice() {
        [Some(a), Some(b)] if b > a => Some(b - a),
        _ => None,
    };
    Ok((rows, headers.len() - usize::from(timed), dt))
}

fn read_file(path: &Path, rows: usize, cols: usize, what: &str) -> Result<Vec<f64>> {
    if path.extension().is_some_and(|x| x == "npy") {
        return crate::learn::files::read_npy(path, rows, cols)
            .map_err(|m| input_err(format!("{}: {m}", store::parent_of(path).display())));
    }
    crate::learn::files::read_signal(path, rows, cols, what)
        .map(|s| s.values)
        .map_err(|m| input_err(format!("{}/{m}", store::parent_of(path).display())))
}

/// Input/output files in pairs.
fn from_files(o: &Options) -> Result<Gathered> {
    if o.sources.len() % 2 != 0 {
        return Err(input_err(format!(
            "{} files: input/output files come in pairs (u_1 y_1 u_2 y_2 …); {} has no output",
            o.sources.len(),
            o.sources[o.sources.len() - 1].display()
        )));
    }
    let scenario = o.config.as_deref().map(load_scenario).transpose()?;
    let mut shape: Option<(usize, usize, usize)> = None;
    let mut dt_files = None;
    let mut pairs = Vec::new();
    for pair in o.sources.chunks(2) {
        let (uf, yf) = (&pair[0], &pair[1]);
        let (nu, m, dtu) = file_shape(uf)?;
        let (ny, p, _) = file_shape(yf)?;
        if nu != ny {
            return Err(input_err(format!(
                "{} has {nu} rows and {} has {ny}: a trial's input and output must have one row per step of the same window",
                uf.display(),
                yf.display()
            )));
        }
        if let Some((n0, m0, p0)) = shape {
            if (n0, m0, p0) != (nu, m, p) {
                return Err(input_err(format!(
                    "{}, {}: {nu} steps × {m} inputs → {p} outputs, but the first pair has {n0} × {m0} → {p0}: trials of different lengths or channels cannot identify one lifted model",
                    uf.display(),
                    yf.display()
                )));
            }
        }
        shape = Some((nu, m, p));
        dt_files = dt_files.or(dtu);
        let u = read_file(uf, nu, m, "input step")?;
        let y = read_file(yf, ny, p, "output step")?;
        pairs.push((format!("{} → {}", uf.display(), yf.display()), u, y));
    }
    let (n, m, p) = shape.unwrap_or((0, 0, 0));
    if let Some(s) = scenario {
        let (sm, sp) = (s.nominal_model.n_inputs(), s.nominal_model.n_outputs());
        if (s.spec.steps, sm, sp) != (n, m, p) {
            return Err(input_err(format!(
                "the files are {n} steps × {m} inputs → {p} outputs, the config's window {} × {sm} → {sp}",
                s.spec.steps
            )));
        }
        return Ok(from_scenario(
            "input/output files".into(),
            pairs,
            s,
            false,
            Vec::new(),
        ));
    }
    let dt = o.dt.or(dt_files).ok_or_else(|| {
        input_err("the sample time: the input files have no `t` column; pass --dt (or --config)")
    })?;
    Ok(Gathered {
        source: "input/output files".into(),
        pairs,
        n,
        m,
        p,
        first_output_step: o.first_output_step.unwrap_or(1),
        dt,
        scenario: None,
        zero_free_response: false,
        simulated: false,
        notes: Vec::new(),
    })
}

/// Markov blocks of a discrete model over the window (flattened as the estimate's).
fn blocks_of(model: &ilc_model::StateSpace, first: usize, l: usize) -> Option<Vec<f64>> {
    let h = model.markov_parameters(first + l).ok()?;
    let (p, m) = (model.n_outputs(), model.n_inputs());
    let mut out = Vec::with_capacity(l * p * m);
    for hk in h.iter().skip(first).take(l) {
        for c in 0..p {
            for j in 0..m {
                out.push(hk[(c, j)]);
            }
        }
    }
    Some(out)
}

fn max_block_error(est: &[f64], truth: &[f64], pm: usize) -> f64 {
    est.chunks(pm)
        .zip(truth.chunks(pm))
        .map(|(a, b)| {
            let d: f64 = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt();
            let t: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
            if t > 0.0 {
                d / t
            } else {
                d
            }
        })
        .fold(0.0, f64::max)
}

fn write(
    o: &Options,
    g: &Gathered,
    trials: &Trials,
    model: &Identified,
    realization: Option<&ilc_ident::era::Realization>,
    started: Instant,
) -> Result<String> {
    let (p, m, l) = (g.p, g.m, model.length);
    let stage = store::sibling(&o.out, "partial")?;
    if stage.exists() {
        std::fs::remove_dir_all(&stage).ok();
    }
    std::fs::create_dir_all(&stage).with_context(|| format!("creating {}", stage.display()))?;
    let result = (|| -> Result<String> {
        write_atomic(
            &stage.join("markov.npy"),
            &model_file::npy(&model.markov, &[l as u64, p as u64, m as u64])?,
        )?;
        let std = model.markov_std();
        let mut csv = String::from("k,step");
        for c in 1..=p {
            for j in 1..=m {
                let _ = write!(csv, ",h_{c}_{j}");
            }
        }
        if std.is_some() {
            for c in 1..=p {
                for j in 1..=m {
                    let _ = write!(csv, ",std_{c}_{j}");
                }
            }
        }
        csv.push('\n');
        for k in 0..l {
            let _ = write!(csv, "{k},{}", k + g.first_output_step);
            for v in &model.markov[k * p * m..(k + 1) * p * m] {
                let _ = write!(csv, ",{v:?}");
            }
            if let Some(s) = &std {
                for v in &s[k * p * m..(k + 1) * p * m] {
                    let _ = write!(csv, ",{v:?}");
                }
            }
            csv.push('\n');
        }
        write_atomic(&stage.join("markov.csv"), csv.as_bytes())?;
        if let Some(d) = &model.free_response {
            write_atomic(
                &stage.join("free_response.npy"),
                &crate::results::npy_2d(d, g.n, p)?,
            )?;
        }
        let file = model_file::of(
            model,
            g.dt,
            "markov.npy",
            realization.map(model_file::RealizationFile::of),
        );
        let toml_text = format!(
            "# The model `ilc identify` found ({}).\n# Design on it with\n#   [plant.nominal]\n#   kind = \"identified\"\n#   path = \"<this folder>/model.toml\"\n{}",
            g.source,
            toml::to_string(&file).context("model.toml")?
        );
        write_atomic(&stage.join("model.toml"), toml_text.as_bytes())?;

        // Frequency responses: the estimate with its band, the nominal model's, and on a
        // simulated machine the actual plant's (which a real machine never shows).
        let omega = grid(200, g.dt);
        let f = model.frequency_response(g.dt, &omega, 0.99);
        let nominal = g
            .scenario
            .as_ref()
            .and_then(|s| blocks_of(&s.nominal_model, g.first_output_step, l));
        let actual = g
            .scenario
            .as_ref()
            .filter(|_| g.simulated)
            .and_then(|s| blocks_of(&s.actual_model, g.first_output_step, l));
        let f_nom = nominal
            .as_ref()
            .map(|b| response(b, (p, m), g.first_output_step, g.dt, &omega));
        let f_act = actual
            .as_ref()
            .map(|b| response(b, (p, m), g.first_output_step, g.dt, &omega));
        write_atomic(
            &stage.join("frequency.csv"),
            frequency_csv(&f, f_nom.as_ref(), f_act.as_ref()).as_bytes(),
        )?;

        // Residuals of every trial against the estimate (with d̂).
        let mut residual = Vec::new();
        for t in trials.trials() {
            let y = model.apply(&t.u, g.n, true);
            residual.extend(y.iter().zip(&t.y).map(|(a, b)| b - a));
        }
        let rms =
            (residual.iter().map(|r| r * r).sum::<f64>() / residual.len().max(1) as f64).sqrt();
        let within = model.noise_sigma.filter(|s| *s > 0.0).map(|s| {
            residual.iter().filter(|r| r.abs() <= 2.576 * s).count() as f64
                / residual.len().max(1) as f64
        });
        let coverage_nominal = f_nom.as_ref().and_then(|fnm| f.coverage_of(fnm));
        let coverage_actual = f_act.as_ref().and_then(|fa| f.coverage_of(fa));
        let error_actual = actual
            .as_ref()
            .map(|a| max_block_error(&model.markov, a, p * m));
        let summary = json!({
            "format": 1,
            "source": g.source,
            "trials": g.pairs.iter().map(|(n, _, _)| n.clone()).collect::<Vec<_>>(),
            "n_steps": g.n, "inputs": m, "outputs": p,
            "first_output_step": g.first_output_step,
            "dt": g.dt,
            "length": l,
            "free_response": if model.free_response.is_some() { "estimated" } else { "zero" },
            "method": model.method,
            "method_text": model_file::describe(&model.method),
            "equations": model.equations,
            "unknowns": model.unknowns,
            "noise_sigma": model.noise_sigma,
            "residual_rms": rms,
            "residuals_within_99_percent": within,
            "band_level": 0.99,
            "band_coverage_of_nominal": coverage_nominal,
            "band_coverage_of_actual": coverage_actual,
            "max_block_error_vs_actual": error_actual,
            "realization": realization.map(|r| json!({
                "order": r.order,
                "gap": if r.gap.is_finite() { Some(r.gap) } else { None },
                "hankel_singular_values": r.hankel_singular_values.iter().take(20).collect::<Vec<_>>(),
                "markov_error": r.markov_error,
            })),
            "notes": g.notes.iter().chain(&model.notes).collect::<Vec<_>>(),
            "seconds": started.elapsed().as_secs_f64(),
        });
        write_atomic(
            &stage.join("identify.json"),
            serde_json::to_string_pretty(&summary)?.as_bytes(),
        )?;
        let report = report_md(
            g,
            model,
            realization,
            rms,
            within,
            coverage_nominal,
            coverage_actual,
            error_actual,
        );
        write_atomic(&stage.join("report.md"), report.as_bytes())?;
        if o.plots {
            bode(&stage, &f, f_nom.as_ref(), f_act.as_ref())?;
        }
        Ok(report)
    })();
    match result {
        Ok(report) => {
            store::replace_dir(&stage, &o.out)?;
            Ok(format!("{report}\nwritten: {}\n", o.out.display()))
        }
        Err(e) => {
            std::fs::remove_dir_all(&stage).ok();
            Err(e)
        }
    }
}

fn frequency_csv(
    f: &FrequencyResponse,
    nom: Option<&FrequencyResponse>,
    act: Option<&FrequencyResponse>,
) -> String {
    let (p, m) = f.shape;
    let mut s = String::from("omega_rad_s,hz");
    for c in 1..=p {
        for j in 1..=m {
            let _ = write!(s, ",mag_{c}_{j},phase_deg_{c}_{j},band_radius_{c}_{j}");
            if nom.is_some() {
                let _ = write!(s, ",nominal_mag_{c}_{j}");
            }
            if act.is_some() {
                let _ = write!(s, ",actual_mag_{c}_{j}");
            }
        }
    }
    s.push('\n');
    for (w, om) in f.omega.iter().enumerate() {
        let _ = write!(s, "{om:?},{:?}", om / std::f64::consts::TAU);
        for e in 0..p * m {
            let i = w * p * m + e;
            let _ = write!(
                s,
                ",{:?},{:?},{:?}",
                f.re[i].hypot(f.im[i]),
                f.im[i].atan2(f.re[i]).to_degrees(),
                f.radius.as_ref().map_or(f64::NAN, |r| r[i])
            );
            for other in [nom, act].into_iter().flatten() {
                let _ = write!(s, ",{:?}", other.re[i].hypot(other.im[i]));
            }
        }
        s.push('\n');
    }
    s
}

#[allow(clippy::too_many_arguments)]
fn report_md(
    g: &Gathered,
    model: &Identified,
    realization: Option<&ilc_ident::era::Realization>,
    rms: f64,
    within: Option<f64>,
    cov_nom: Option<f64>,
    cov_act: Option<f64>,
    err_act: Option<f64>,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Identified model\n");
    let _ = writeln!(s, "- source: {} ({} trial(s))", g.source, g.pairs.len());
    let _ = writeln!(
        s,
        "- window: N = {} steps, m = {} input(s), p = {} output(s), first output step r = {}, dt = {} s",
        g.n, g.m, g.p, g.first_output_step, g.dt
    );
    let _ = writeln!(
        s,
        "- estimate: L = {} Markov blocks H_{}…H_{}, {}; free response d {}",
        model.length,
        g.first_output_step,
        g.first_output_step + model.length - 1,
        model_file::describe(&model.method),
        if model.free_response.is_some() {
            "estimated (unknown x₀ or offsets)"
        } else {
            "zero (x₀ = 0, no loop, no disturbance)"
        }
    );
    let _ = writeln!(
        s,
        "- data: {} equations per output for {} unknowns per output",
        model.equations, model.unknowns
    );
    match model.noise_sigma {
        Some(sigma) => {
            let _ = writeln!(s, "- noise level estimated from the data: σ̂ = {sigma:.4e}");
        }
        None => {
            let _ = writeln!(s, "- noise level: not estimated (see the notes)");
        }
    }
    let _ = writeln!(s, "- residual RMS over the trials: {rms:.4e}");
    if let Some(w) = within {
        let _ = writeln!(
            s,
            "- residuals within ±2.576 σ̂ (the 99 % noise interval): {:.1} %",
            100.0 * w
        );
    }
    if let Some(c) = cov_nom {
        let _ = writeln!(
            s,
            "- the nominal model's frequency response inside the 99 % band: {:.1} % of 200 frequencies × entries{}",
            100.0 * c,
            if c < 0.5 { " (the data say the nominal model is wrong there)" } else { "" }
        );
    }
    if let Some(e) = err_act {
        let _ = writeln!(
            s,
            "- the simulated machine's own model (not known on a real machine): max relative block error {e:.3e}{}",
            cov_act.map_or(String::new(), |c| format!(", its response inside the band at {:.1} % of the grid", 100.0 * c))
        );
    }
    if let Some(r) = realization {
        let shown: Vec<String> = r
            .hankel_singular_values
            .iter()
            .take(10)
            .map(|x| format!("{x:.3e}"))
            .collect();
        let _ = writeln!(
            s,
            "- ERA realization: order {} (σ_n/σ_(n+1) = {:.3e}), Markov blocks reproduced to {:.3e}; Hankel singular values {}",
            r.order,
            r.gap,
            r.markov_error,
            shown.join(", ")
        );
    }
    for n in g.notes.iter().chain(&model.notes) {
        let _ = writeln!(s, "- note: {n}");
    }
    s
}

fn bode(
    dir: &Path,
    f: &FrequencyResponse,
    nom: Option<&FrequencyResponse>,
    act: Option<&FrequencyResponse>,
) -> Result<()> {
    let (p, m) = f.shape;
    let peak = |fr: &FrequencyResponse, c: usize, j: usize| {
        fr.magnitude(c, j).into_iter().fold(0.0, f64::max)
    };
    let overall = (0..p)
        .flat_map(|c| (0..m).map(move |j| (c, j)))
        .map(|(c, j)| peak(f, c, j))
        .fold(0.0, f64::max);
    let hz: Vec<f64> = f.omega.iter().map(|w| w / std::f64::consts::TAU).collect();
    let mut panels = Vec::new();
    for c in 0..p {
        for j in 0..m {
            let nominal_peak = nom.map_or(0.0, |n| peak(n, c, j));
            // Entries that are zero in the data and the model (a decoupled axis) say nothing.
            if peak(f, c, j) < 1e-3 * overall && nominal_peak < 1e-3 * overall {
                continue;
            }
            let mag = f.magnitude(c, j);
            let pts = |v: &[f64]| {
                hz.iter()
                    .copied()
                    .zip(v.iter().copied())
                    .collect::<Vec<_>>()
            };
            let mut series = vec![Series {
                label: "identified".into(),
                points: pts(&mag),
                color: PALETTE[0],
                look: Look::Line,
            }];
            if let Some(r) = &f.radius {
                let rad: Vec<f64> = (0..f.omega.len()).map(|w| r[(w * p + c) * m + j]).collect();
                let up: Vec<f64> = mag.iter().zip(&rad).map(|(a, b)| a + b).collect();
                let lo: Vec<f64> = mag.iter().zip(&rad).map(|(a, b)| a - b).collect();
                series.push(Series {
                    label: "99 % band".into(),
                    points: pts(&up),
                    color: PALETTE[7],
                    look: Look::Dashed,
                });
                series.push(Series {
                    label: String::new(),
                    points: pts(&lo),
                    color: PALETTE[7],
                    look: Look::Dashed,
                });
            }
            if let Some(n) = nom {
                series.push(Series {
                    label: "nominal model".into(),
                    points: pts(&n.magnitude(c, j)),
                    color: PALETTE[1],
                    look: Look::Dashed,
                });
            }
            if let Some(a) = act {
                series.push(Series {
                    label: "simulated machine".into(),
                    points: pts(&a.magnitude(c, j)),
                    color: PALETTE[2],
                    look: Look::Dashed,
                });
            }
            panels.push(Panel {
                title: format!("|H(e^jωdt)|: input {} → output {}", j + 1, c + 1),
                x_label: "frequency [Hz]".into(),
                y_label: "magnitude".into(),
                series,
                log_y: true,
                equal: false,
            });
        }
    }
    figures::save(dir, "bode", panels.len().clamp(1, 2), &panels)?;
    Ok(())
}
