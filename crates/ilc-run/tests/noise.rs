//! `[noise]`, `[disturbance]` and Monte Carlo through the CLI, against the closed form of
//! ../shared/spec/beyond-the-seed.md §2: on the seed G_a G_n⁻¹ = 0.8·I, so ILC-QP with gain γ
//! drives every sample of the true error by ε⁺ = (1 − 0.8γ) ε + 0.8γ n, whose stationary mean
//! square is 2N σ² (0.8γ)² / (1 − (1 − 0.8γ)²).
mod common;
use common::{arg, assert_exit, ilc_env, in_workspace, read, read_json, run_named, workspace};
use serde_json::Value;
use std::path::Path;

/// `ilc run CONFIG --out DIR` with `env`, exit 0: the summary.
fn run(config: &str, out: &Path, env: &[(&str, &str)]) -> Value {
    let o = ilc_env(
        &workspace(),
        &["run", config, "--out", arg(out), "--no-plots", "--quiet"],
        env,
    );
    assert_exit(&o, 0);
    read_json(&out.join("summary.json"))
}

fn list(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

/// The closed-form stationary E‖ε‖² of ILC-QP with gain γ on the seed (m = 0.8, N = 200).
fn floor(sigma: f64, gain: f64) -> f64 {
    let a = 0.8 * gain;
    2.0 * 200.0 * sigma * sigma * a * a / (1.0 - (1.0 - a) * (1.0 - a))
}

#[test]
fn ilc_qp_reaches_the_closed_form_noise_floor_and_threads_do_not_matter() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let v = run("configs/seed-noise.toml", &tmp.path().join("a"), &[]);
    for (name, gain, want) in [("qp", 1.0, 0.026667), ("qp-slow", 0.25, 0.0044444)] {
        assert!((floor(0.01, gain) - want).abs() < 1e-6 * want.max(1.0));
        let r = run_named(&v, name);
        // No tolerance set: a noisy run stops on max_iterations.
        assert_eq!(r["status"], "max_iterations", "{name}");
        assert_eq!(r["iterations"], 60, "{name}");
        let mc = &r["monte_carlo"];
        assert_eq!(mc["seeds"], 100);
        let ms = list(&mc["true_error_ms"]);
        assert_eq!(
            ms.len(),
            61,
            "{name}: entry k for the input after k updates"
        );
        let got = ms[60];
        assert!(
            (got - want).abs() < 0.03 * want,
            "{name}: true_error_ms[60] = {got}, closed form {want}"
        );
        // The law sees the noise on top of the true error.
        let (t, m) = (list(&mc["true_error_p50"]), list(&mc["measured_error_p50"]));
        assert!(
            m[60] > t[60],
            "{name}: measured median {} ≤ true {}",
            m[60],
            t[60]
        );
        let (p05, p95) = (list(&mc["true_error_p05"]), list(&mc["true_error_p95"]));
        assert!(
            p05[60] < t[60] && t[60] < p95[60],
            "{name}: quantiles out of order"
        );
    }
    // The slower gain buys the lower floor.
    let fast = list(&run_named(&v, "qp")["monte_carlo"]["true_error_ms"]);
    let slow = list(&run_named(&v, "qp-slow")["monte_carlo"]["true_error_ms"]);
    assert!(slow[60] < 0.25 * fast[60] && slow[3] > fast[3]);
    // One thread and two threads: the same bits.
    for threads in ["1", "2"] {
        let w = run(
            "configs/seed-noise.toml",
            &tmp.path().join(format!("t{threads}")),
            &[("RAYON_NUM_THREADS", threads)],
        );
        for r in v["runs"].as_array().expect("runs") {
            let name = r["name"].as_str().expect("name");
            assert_eq!(
                r["monte_carlo"],
                run_named(&w, name)["monte_carlo"],
                "{name} with {threads} thread(s)"
            );
            assert_eq!(r["error_norms"], run_named(&w, name)["error_norms"]);
        }
    }
}

/// A disturbance that repeats every trial: ILC-QP cancels it to the noise floor, MPC (which
/// feeds back the state and cannot see an output disturbance) keeps all of it.
#[test]
fn ilc_cancels_a_repeating_disturbance_and_mpc_does_not() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let with = run("configs/seed-disturbance.toml", &tmp.path().join("d"), &[]);
    let without = run("configs/seed-noise.toml", &tmp.path().join("n"), &[]);
    // ‖d‖², independently from the file.
    let text = String::from_utf8(read(&workspace().join("configs/data/disturbance-3hz.csv")))
        .expect("utf-8");
    let d2: f64 = text
        .lines()
        .skip(1)
        .flat_map(|l| {
            l.split(',')
                .map(|c| c.trim().parse::<f64>().expect("number"))
        })
        .map(|x| x * x)
        .sum();
    assert!((d2 - 0.5).abs() < 0.01, "‖d‖² = {d2}");
    let last = |v: &Value, name: &str| {
        *list(&run_named(v, name)["monte_carlo"]["true_error_ms"])
            .last()
            .expect("an entry")
    };
    let qp = last(&with, "qp");
    assert!(
        (qp - floor(0.01, 1.0)).abs() < 0.05 * floor(0.01, 1.0),
        "ILC-QP with the disturbance: {qp}, noise floor {}",
        floor(0.01, 1.0)
    );
    let (mpc_d, mpc_n) = (last(&with, "mpc"), last(&without, "mpc"));
    assert!(
        mpc_d - mpc_n > 0.8 * d2,
        "MPC: {mpc_d} with the disturbance, {mpc_n} without; ‖d‖² = {d2}"
    );
}

/// `seeds = 10` run as one sweep and as 4 shards merged: the same `sweep.csv`, whose
/// `true_error_ms` column is filled.
#[test]
fn a_noisy_sweep_gives_the_same_bits_in_shards() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let text =
        std::fs::read_to_string(workspace().join("configs/seed-noise.toml")).expect("config");
    let cut = text
        .find("[[run]]\nname = \"qp-slow\"")
        .expect("qp-slow run");
    let config = tmp.path().join("noisy.toml");
    std::fs::write(&config, text[..cut].replace("seeds = 100", "seeds = 10")).expect("write");
    let grid = "plant.actual.velocity_gain=0.6:1.0:0.1";
    let sweep = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "sweep",
            arg(&config),
            "--set",
            grid,
            "--out",
            arg(out),
            "--quiet",
            "--no-plots",
        ];
        args.extend_from_slice(extra);
        assert_exit(&ilc_env(&workspace(), &args, &[]), 0);
    };
    let whole = tmp.path().join("whole");
    sweep(&whole, &[]);
    let shards = tmp.path().join("shards");
    for i in 0..4 {
        sweep(&shards, &["--shard", &format!("{i}/4")]);
    }
    assert_exit(&in_workspace(&["merge", arg(&shards), "--no-plots"]), 0);
    for f in ["sweep.csv", "sweep.json"] {
        assert!(
            read(&whole.join(f)) == read(&shards.join(f)),
            "merged {f} differs from the whole sweep"
        );
    }
    let csv = String::from_utf8(read(&whole.join("sweep.csv"))).expect("utf-8");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 5);
    for row in rows {
        let ms: f64 = row
            .rsplit(',')
            .next()
            .and_then(|c| c.parse().ok())
            .expect("true_error_ms");
        assert!(ms.is_finite() && ms > 0.0 && ms < 0.1, "{row}");
    }
}

/// Input noise w ~ σ_u and initial-state noise δ ~ σ_x0, each alone, have closed forms too.
/// With η_k the noise's output (G_a w_k, or the free response F δ_k), the true error of ILC-QP
/// follows ε⁺ = (1 − a) ε + η_k − η_{k+1}, a = 0.8γ, whose stationary mean square is
/// tr Cov(η) · (1 + a/(2 − a)) = σ² ‖M‖_F² · 2/(2 − a) with M = G_a or F. ‖M‖_F² from the
/// seed's Markov parameters: h_k = 0.8 dt² (k + ½) per axis for G_a; F = [1, 0.8 dt (k + 1)]
/// per axis (position and velocity at x_0). 200 seeds.
#[test]
fn input_and_initial_state_noise_reach_their_closed_forms() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let text =
        std::fs::read_to_string(workspace().join("configs/seed-noise.toml")).expect("config");
    let cut = text
        .find("[[run]]\nname = \"qp-slow\"")
        .expect("qp-slow run");
    let (n, dt, a) = (200_usize, 0.05_f64, 0.8_f64);
    let g_frob: f64 = 2.0
        * (0..n)
            .map(|k| (n - k) as f64 * (0.8 * dt * dt * (k as f64 + 0.5)).powi(2))
            .sum::<f64>();
    let f_frob: f64 = 2.0
        * (0..n)
            .map(|k| 1.0 + (0.8 * dt * (k as f64 + 1.0)).powi(2))
            .sum::<f64>();
    for (what, sigma, frob) in [("input", 0.01, g_frob), ("initial_state", 0.001, f_frob)] {
        let config = tmp.path().join(format!("{what}.toml"));
        let body = text[..cut]
            .replace(
                "measurement = 0.01",
                &format!("measurement = 0.0\n{what} = {sigma}"),
            )
            .replace("seeds = 100", "seeds = 200");
        std::fs::write(&config, body).expect("write");
        let v = run(arg(&config), &tmp.path().join(what), &[]);
        let ms = list(&run_named(&v, "qp")["monte_carlo"]["true_error_ms"]);
        let want = sigma * sigma * frob * 2.0 / (2.0 - a);
        // A few large singular directions of G_a (and F) carry most of ‖M‖_F², so one
        // seed's ‖ε‖² has few degrees of freedom: average the stationary iterations 31..60
        // (nearly independent: the error forgets by 1 − a = 0.2 per iteration) over the seeds.
        let got = ms[31..].iter().sum::<f64>() / ms[31..].len() as f64;
        eprintln!("{what} noise σ = {sigma}: true_error_ms {got:.6}, closed form {want:.6}");
        assert!(
            (got - want).abs() < 0.05 * want,
            "{what} noise: true_error_ms = {got}, closed form {want}"
        );
    }
}

/// A decreasing gain γ_k = 1/(k + 1) (`gain_schedule`, ../shared/spec/real-machines.md §4):
/// per sample ε⁺ = (1 − 0.8γ_k) ε + 0.8γ_k n, so after 60 updates
/// E‖ε₆₀‖² = ‖ε₀‖² Π(1 − 0.8γ_k)² + 2Nσ² Σ_j (0.8γ_j)² Π_{i>j}(1 − 0.8γ_i)² = 0.0021342,
/// 12.5× below the constant gain; the Monte Carlo mean over 100 seeds is within 10 % of it.
/// A constant schedule changes nothing, bit for bit.
#[test]
fn a_harmonic_gain_beats_the_noise_floor() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let v = run("configs/seed-noise.toml", &tmp.path().join("h"), &[]);
    let ms = |name: &str| list(&run_named(&v, name)["monte_carlo"]["true_error_ms"]);
    let harmonic = ms("qp-harmonic");
    let e0 = harmonic[0];
    assert!((e0.sqrt() - 4.6250).abs() < 1e-3, "‖ε₀‖ = {}", e0.sqrt());
    let gamma = |k: usize| 1.0 / (k as f64 + 1.0);
    let decay = |from: usize| {
        (from..60)
            .map(|i| (1.0 - 0.8 * gamma(i)).powi(2))
            .product::<f64>()
    };
    let transient = e0 * decay(0);
    let noise: f64 = (0..60)
        .map(|j| 2.0 * 200.0 * 1e-4 * (0.8 * gamma(j)).powi(2) * decay(j + 1))
        .sum();
    assert!(
        (transient - 0.0014462).abs() < 2e-7,
        "transient {transient}"
    );
    assert!((noise - 0.00068800).abs() < 1e-7, "noise {noise}");
    let want = transient + noise;
    assert!(
        (harmonic[60] - want).abs() < 0.1 * want,
        "true_error_ms[60] = {}, closed form {want}",
        harmonic[60]
    );
    let constant = ms("qp");
    assert!(
        harmonic[60] * 10.0 < constant[60],
        "{} vs {}",
        harmonic[60],
        constant[60]
    );
    // Norm-optimal (r = 1e-4) with the same schedule: ≈ 0.0026 (spec §4).
    let no = ms("norm-optimal-harmonic");
    assert!(
        (no[60] - 0.0026).abs() < 0.15 * 0.0026,
        "norm-optimal: {}",
        no[60]
    );
    // The last input of stream 0: the random walk in the sampling zero's directions shrinks.
    let peak = |name: &str| {
        list(&run_named(&v, name)["max_abs_input"])
            .into_iter()
            .fold(0.0, f64::max)
    };
    eprintln!(
        "max|u₆₀| (stream 0): qp {:.1}, qp-harmonic {:.1}, norm-optimal {:.1}, norm-optimal-harmonic {:.1}",
        peak("qp"),
        peak("qp-harmonic"),
        peak("norm-optimal"),
        peak("norm-optimal-harmonic")
    );
    assert!(peak("qp-harmonic") < 0.5 * peak("qp"));
    // A constant schedule is the law as designed: the same bits.
    let text =
        std::fs::read_to_string(workspace().join("configs/seed-noise.toml")).expect("config");
    let constant_schedule = text.replacen(
        "name = \"qp\"\nkind = \"qp\"\n",
        "name = \"qp\"\nkind = \"qp\"\ngain_schedule = { kind = \"constant\" }\n",
        1,
    );
    assert_ne!(text, constant_schedule);
    let dir = common::folder_with(&[("noise.toml", &constant_schedule)]);
    let o = common::ilc(
        dir.path(),
        &["run", "noise.toml", "--out", "out", "--no-plots", "--quiet"],
    );
    assert_exit(&o, 0);
    let w = read_json(&dir.path().join("out/summary.json"));
    assert_eq!(
        run_named(&w, "qp")["monte_carlo"],
        run_named(&v, "qp")["monte_carlo"]
    );
    assert_eq!(
        run_named(&w, "qp")["error_norms"],
        run_named(&v, "qp")["error_norms"]
    );
}

/// Kalman-filter ILC on the same 100 streams: per singular direction of G the gain from the
/// propagated covariance and σ², with the innovation gate resetting the directions where the
/// model's error (not the noise) dominates. It ends below the harmonic schedule's mean
/// square with an input that does not random-walk in the sampling zero's directions; with σ
/// estimated from 5 trials of u₀ the estimate is within 10 % and the result as good.
#[test]
fn kalman_ilc_learns_below_the_harmonic_schedule() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let v = run("configs/seed-noise.toml", &tmp.path().join("k"), &[]);
    let ms = |name: &str| list(&run_named(&v, name)["monte_carlo"]["true_error_ms"]);
    let peak = |name: &str| {
        list(&run_named(&v, name)["max_abs_input"])
            .into_iter()
            .fold(0.0, f64::max)
    };
    let harmonic = ms("qp-harmonic")[60];
    for name in ["kalman", "kalman-estimated"] {
        let t = ms(name);
        let last = t[60];
        let settled = (0..t.len())
            .find(|&i| t[i..].iter().all(|x| (x - last).abs() <= 0.1 * last))
            .unwrap_or(t.len());
        eprintln!(
            "{name}: true_error_ms[60] = {last:.7} (qp-harmonic {harmonic:.7}, ratio {:.2}), within 10 % of it from iteration {settled}, max|u₆₀| {:.1} (qp-harmonic {:.1})",
            harmonic / last,
            peak(name),
            peak("qp-harmonic")
        );
        assert!(last <= harmonic, "{name}: {last} vs harmonic {harmonic}");
        assert!(peak(name) < 0.25 * peak("qp-harmonic"), "{name}");
        // Faster too: at iteration 5 the harmonic gain is still learning the model's error.
        assert!(t[5] < 0.2 * ms("qp-harmonic")[5], "{name}: {}", t[5]);
    }
    // The noise-floor schedule: γ = 1 until ‖e_k‖² ≤ 2·n·σ̂² (σ̂ from u₀'s error's roughness),
    // then 1/(k − k₀ + 1). Per sample that is the harmonic closed form started at k₀ from the
    // constant gain's error, so it ends below the harmonic schedule's 0.0021342.
    let floor = run_named(&v, "qp-floor");
    let at = floor["noise_floor_at"]
        .as_u64()
        .expect("the floor was reached");
    let rough = floor["noise_estimate"]["sigma"].as_f64().expect("σ̂");
    assert_eq!(floor["noise_estimate"]["method"], "roughness");
    eprintln!(
        "qp-floor: floor at iteration {at}, σ̂ = {rough:.5} (roughness of e₀), true_error_ms[60] = {:.7}, max|u₆₀| {:.1}",
        ms("qp-floor")[60],
        peak("qp-floor")
    );
    // One trial's MAD of 394 third differences: about 9 % standard error.
    assert!((rough / 0.01 - 1.0).abs() < 0.3, "σ̂ = {rough}");
    assert!((1..=6).contains(&at), "floor at {at}");
    assert!(
        ms("qp-floor")[60] < 0.5 * harmonic,
        "{}",
        ms("qp-floor")[60]
    );
    let estimated = run_named(&v, "kalman-estimated");
    let est = &estimated["noise_estimate"];
    let sigma = est["sigma"].as_f64().expect("sigma");
    assert_eq!(est["trials"], 5);
    assert_eq!(est["method"], "repeats");
    assert!((sigma - 0.01).abs() < 0.1 * 0.01, "σ̂ = {sigma}");
    // The 4 extra trials of u₀ are counted.
    assert_eq!(estimated["trials"], 65);
    assert_eq!(run_named(&v, "kalman")["trials"], 61);
}
