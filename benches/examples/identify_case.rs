//! One `ilc_ident::identify` of a case of the `identify` bench, in its own process: for its
//! peak memory (run it under `/usr/bin/time -v`: "Maximum resident set size") and for the
//! data of the Python peer (`benches/peer/identify.py`).
//!
//! ```text
//! cargo build --release -p ilc-bench --example identify_case
//! /usr/bin/time -v target/release/examples/identify_case exact 10000 --out target/ident-bench
//! ```
//!
//! Prints one JSON line: the case, N, the estimator's path, the seconds of the one call, the
//! process's peak RSS before the call (the trials) and after it (`VmHWM`, Linux), and the
//! estimate's largest relative block error against robot-lag's own Markov blocks,
//! max_k ‖T̂_k − H_{k+1}‖_F / ‖H_{k+1}‖_F. With `--out DIR` it writes into
//! `DIR/<case>-<N>/`: `u.npy` (trials × N × m), `y.npy` (trials × N × p), `markov.npy`
//! (L × p × m, T_k = H_{k+1}), `free_response.npy` (N × p) and that line as `ours.json`.
use ilc_bench::ident::{robot_lag, Case};
use ilc_ident::{identify, Method};
use npyz::WriterBuilder;
use serde_json::json;
use std::error::Error;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

type Res<T> = Result<T, Box<dyn Error>>;

/// The process's peak resident set size so far, in kB (None off Linux).
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// A C-order f64 `.npy` of `shape`.
fn write_npy(path: &Path, shape: &[usize], data: &[f64]) -> Res<()> {
    let shape: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
    let mut w = npyz::WriteOptions::<f64>::new()
        .default_dtype()
        .shape(&shape)
        .writer(BufWriter::new(File::create(path)?))
        .begin_nd()?;
    w.extend(data.iter().copied())?;
    w.finish()?;
    Ok(())
}

fn run(args: &[String]) -> Res<()> {
    let usage = "usage: identify_case <exact|kernel> <N> [--out DIR]";
    let case = args.first().and_then(|a| Case::parse(a)).ok_or(usage)?;
    let n: usize = args.get(1).ok_or(usage)?.parse()?;
    let out = match args.get(2).map(String::as_str) {
        Some("--out") => Some(PathBuf::from(args.get(3).ok_or(usage)?)),
        Some(_) => return Err(usage.into()),
        None => None,
    };
    let trials = case.trials(n);
    let before = peak_rss_kb();
    let start = Instant::now();
    let model = identify(&trials, &case.settings())?;
    let seconds = start.elapsed().as_secs_f64();
    let after = peak_rss_kb();

    let truth = robot_lag().markov_parameters(n + 1)?;
    let error = (0..model.length)
        .map(|k| {
            let t = &truth[k + 1];
            (&model.block(k) - t).norm_l2() / t.norm_l2()
        })
        .fold(0.0, f64::max);
    let path = match &model.method {
        Method::Exact { solver, .. } => solver.clone(),
        Method::Kernel { .. } => "kernel".into(),
    };
    let line = json!({
        "case": case.name(),
        "n": n,
        "trials": trials.len(),
        "path": path,
        "method": serde_json::to_value(&model.method)?,
        "seconds": seconds,
        "peak_rss_kb_before": before,
        "peak_rss_kb_after": after,
        "max_relative_block_error_vs_truth": error,
        "noise_sigma": model.noise_sigma,
        "notes": model.notes,
    });
    println!("{line}");

    if let Some(root) = out {
        let dir = root.join(format!("{}-{n}", case.name()));
        std::fs::create_dir_all(&dir)?;
        let (k, m, p) = (trials.len(), trials.inputs(), trials.outputs());
        let u: Vec<f64> = trials.trials().iter().flat_map(|t| t.u.clone()).collect();
        let y: Vec<f64> = trials.trials().iter().flat_map(|t| t.y.clone()).collect();
        write_npy(&dir.join("u.npy"), &[k, n, m], &u)?;
        write_npy(&dir.join("y.npy"), &[k, n, p], &y)?;
        write_npy(
            &dir.join("markov.npy"),
            &[model.length, p, m],
            &model.markov,
        )?;
        let d = model.free_response.clone().unwrap_or_default();
        write_npy(&dir.join("free_response.npy"), &[n, p], &d)?;
        std::fs::write(dir.join("ours.json"), format!("{line}\n"))?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("identify_case: {e}");
            ExitCode::FAILURE
        }
    }
}
