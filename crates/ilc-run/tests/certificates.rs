//! The matrix-free contraction certificate (Lanczos on G, G⁻¹ and I − G_a G_n⁻¹, the spectral
//! radius from the first Markov parameters) against the dense SVDs and eigenvalues, on plants
//! whose mismatch is not proportional (so no shortcut applies) and N·p above the dense default.
use ilc_run::batch::build_scenario;
use ilc_run::schema::load_str;
use proptest::prelude::*;
use std::path::Path;

fn config(nominal: &str, actual: &str, steps: usize) -> String {
    format!(
        r#"name = "cert"
[time]
dt = 0.05
steps = {steps}
[plant.nominal]
{nominal}
[plant.actual]
{actual}
[reference]
kind = "circle"
center = [-1.0, 0.0]
radius = 1.0
[[run]]
name = "qp"
kind = "qp"
"#
    )
}

/// (Lanczos, dense) certificates of a config.
fn both(text: String) -> (ilc_model::Contraction, ilc_model::Contraction, usize) {
    let loaded = load_str(Path::new("cert.toml"), text).expect("config");
    of_scenario(&loaded)
}

fn of_scenario(
    loaded: &ilc_run::schema::Loaded,
) -> (ilc_model::Contraction, ilc_model::Contraction, usize) {
    let scenario = build_scenario(loaded).expect("scenario");
    let (fast, how) = scenario.lanczos_contraction().expect("lanczos");
    assert_eq!(how.method, "lanczos");
    assert!(how.converged, "{how:?}");
    let (dense, _) = scenario.dense_contraction().expect("dense");
    (fast, dense, how.iterations)
}

/// The configs as shipped (N = 200, where the default is dense): the seed (proportional, the
/// dense side takes its exact shortcut) and the general plant.
#[test]
fn lanczos_equals_the_dense_certificate_on_the_seed_and_the_general_plant_configs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for name in ["seed", "general-plant"] {
        let loaded =
            ilc_run::schema::load(&root.join(format!("configs/{name}.toml"))).expect("config");
        let (fast, dense, _) = of_scenario(&loaded);
        agree(&fast, &dense, 1e-6);
        close(
            fast.spectral_radius,
            dense.spectral_radius,
            1e-9,
            "spectral radius",
        );
    }
}

fn close(a: f64, b: f64, rel: f64, what: &str) {
    assert!(
        (a - b).abs() <= rel * b.abs().max(1e-300),
        "{what}: Lanczos {a} vs dense {b}"
    );
}

/// The four numbers agree: σ_max to 1e-9, the others to `rel` (σ_min, the norm and the radius
/// come through G⁻¹ and carry its condition number's round-off).
fn agree(fast: &ilc_model::Contraction, dense: &ilc_model::Contraction, rel: f64) {
    close(fast.sigma_max, dense.sigma_max, 1e-9, "σ_max");
    close(fast.sigma_min, dense.sigma_min, rel, "σ_min");
    close(fast.norm, dense.norm, rel, "‖I − G_a G_n⁻¹‖₂");
    close(
        fast.spectral_radius,
        dense.spectral_radius,
        rel,
        "spectral radius",
    );
}

/// The general-plant pair (a damped model, a discrete actual plant) at N = 300 (N·p = 600).
#[test]
fn lanczos_equals_the_dense_certificate_on_the_general_plant() {
    let nominal = r#"kind = "state_space"
time = "continuous"
a = [[0.0, 1.0, 0.0, 0.0], [0.0, -0.2, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -0.2]]
b = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]
c = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]"#;
    let actual = r#"kind = "state_space"
time = "discrete"
a = [[1.0, 0.05, 0.0, 0.0], [0.0, 0.985, 0.0, 0.0], [0.0, 0.0, 1.0, 0.05], [0.0, 0.0, 0.0, 0.985]]
b = [[0.0011364, 0.0], [0.04545, 0.0], [0.0, 0.0011364], [0.0, 0.04545]]
c = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]"#;
    let (fast, dense, iterations) = both(config(nominal, actual, 300));
    agree(&fast, &dense, 1e-6);
    assert!(iterations < 200, "{iterations} Lanczos steps");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    /// Random stable, minimum-phase second-order plants per axis (poles and gain drawn),
    /// nominal and actual drawn independently: the two certificates agree.
    #[test]
    fn lanczos_equals_dense_on_random_stable_plants(
        wn in 0.5f64..3.0, zeta in 0.3f64..1.2, k in 0.5f64..2.0,
        wn_a in 0.5f64..3.0, zeta_a in 0.3f64..1.2, k_a in 0.5f64..2.0,
    ) {
        let plant = |wn: f64, zeta: f64, k: f64| format!(
            "kind = \"state_space\"\ntime = \"continuous\"\na = [[0.0, 1.0, 0.0, 0.0], [{a10}, {a11}, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, {a10}, {a11}]]\nb = [[0.0, 0.0], [{k}, 0.0], [0.0, 0.0], [0.0, {k}]]\nc = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]",
            a10 = -wn * wn, a11 = -2.0 * zeta * wn,
        );
        let (fast, dense, _) = both(config(&plant(wn, zeta, k), &plant(wn_a, zeta_a, k_a), 250));
        agree(&fast, &dense, 1e-7);
    }
}

// ---------------------------------------------------------------------------------------------
// Issue 27: bounds that are bounds, each run's own operator, robust verdicts over a set.

use faer::prelude::*;
use faer::{Mat, MatRef};
use ilc_laws::operator::LinearUpdate;
use ilc_model::{DenseLifted, Plant, SimulatedPlant};
use ilc_run::certify::{check_runs, CheckOptions};
use ilc_run::methods::{DesignModel, Runs};

fn root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The seed's ILC-QP at N = 200, 1000, 2000 and 10⁴: the proved upper bound is 0.2 (to
/// round-off), and the printed interval contains the dense ‖I − G_a G_n⁻¹‖₂ for N ≤ 2000,
/// computed here from one axis' lifted matrices (the seed's G is G_s ⊗ I₂), a dense SVD of
/// an N×N matrix: the certificate's code never builds it beyond N·p = 400.
#[test]
fn the_seeds_ilc_qp_is_certified_by_an_upper_bound_of_0_2_at_every_n() {
    let seed = root().join("configs/seed.toml");
    for n in [200usize, 1000, 2000, 10_000] {
        let options = CheckOptions {
            set: vec![format!("time.steps={n}")],
            ..CheckOptions::default()
        };
        let (scenario, checks) = check_runs(&seed, &options).expect("check");
        let qp = checks.iter().find(|c| c.kind == "qp").expect("a qp run");
        let c = &qp.certificate;
        assert_eq!(c.kind, ilc_model::BoundKind::UpperBound, "N = {n}: {c:?}");
        assert!(
            c.upper >= 0.2 - 1e-9 && c.upper < 0.2 + 1e-6,
            "N = {n}: {c:?}"
        );
        assert!(c.certifies_contraction());
        if n <= 2000 {
            let axis = |g: f64| {
                let sys = ilc_model::StateSpace::new(
                    faer::mat![[1.0, 0.05 * g], [0.0, 1.0]],
                    faer::mat![[0.05 * 0.05 * g / 2.0], [0.05]],
                    faer::mat![[1.0, 0.0]],
                    None,
                    ilc_model::TimeDomain::Discrete { dt: 0.05 },
                )
                .expect("axis");
                DenseLifted::new(&sys, n, &[0.0, 0.0])
                    .expect("lift")
                    .matrix()
                    .to_owned()
            };
            let (ga, gn) = (axis(0.8), axis(1.0));
            let mt = gn.partial_piv_lu().solve_transpose(ga.transpose());
            let m = Mat::from_fn(n, n, |i, j| f64::from(u8::from(i == j)) - mt[(j, i)]);
            let dense = m.singular_values().expect("svd")[0];
            // This dense value carries its own round-off: the LU of G_n makes it ≈ cond·ε
            // off (cond(G_n) ≈ 1e7 at N = 200, growing as N²).
            let sv = gn.singular_values().expect("svd");
            let cond = sv[0] / sv[sv.len() - 1];
            let slack = 10.0 * cond * f64::EPSILON;
            assert!(
                c.lower - slack <= dense && dense <= c.upper + slack,
                "N = {n}: the dense {dense} is outside [{}, {}]",
                c.lower,
                c.upper
            );
        }
        assert_eq!(scenario.spec.steps, n);
    }
}

/// y = M x for a run's operator on plant g, without forming M.
fn apply(update: &LinearUpdate, g: MatRef<'_, f64>, x: &Mat<f64>) -> Mat<f64> {
    match &update.input {
        None => x - g * (&update.error * x),
        Some(a) => a * x - &update.error * (g * x),
    }
}

fn apply_t(update: &LinearUpdate, g: MatRef<'_, f64>, x: &Mat<f64>) -> Mat<f64> {
    match &update.input {
        None => x - update.error.transpose() * (g.transpose() * x),
        Some(a) => a.transpose() * x - g.transpose() * (update.error.transpose() * x),
    }
}

/// ‖M‖₂'s largest Ritz value by Golub–Kahan–Lanczos on the operator's products (a lower end
/// of the norm: an attained growth), to a relative 1e-9 or `steps` steps.
fn power(update: &LinearUpdate, g: MatRef<'_, f64>, steps: usize) -> f64 {
    use ilc_model::spectral::{largest_singular_value, Lanczos};
    let n = g.ncols();
    let run = |f: &dyn Fn(&Mat<f64>) -> Mat<f64>, x: &[f64], y: &mut [f64]| {
        let out = f(&Mat::from_fn(n, 1, |i, _| x[i]));
        for (i, v) in y.iter_mut().enumerate() {
            *v = out[(i, 0)];
        }
    };
    let settings = Lanczos {
        tolerance: 1e-9,
        max_iterations: steps,
    };
    largest_singular_value(
        n,
        n,
        &mut |x, y| run(&|v| apply(update, g, v), x, y),
        &mut |x, y| run(&|v| apply_t(update, g, v), x, y),
        &settings,
    )
    .expect("lanczos")
    .value
}

/// Deterministic, well-spread points in [0, 1]³ (a Halton sequence in bases 2, 3, 5).
fn halton(i: usize, base: usize) -> f64 {
    let (mut f, mut r, mut i) = (1.0, 0.0, i + 1);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

/// The operator of `run` as the checker finds it: the method's own linear part or a probe of
/// its designed law.
fn operator_of(
    run: &ilc_run::methods::RunSpec,
    scenario: &ilc_run::scenario::Scenario,
) -> LinearUpdate {
    match run.method.linear_part(scenario) {
        Some(l) => l.expect("linear part"),
        None => {
            let Runs::Law(learn) = run.method.runs() else {
                unreachable!()
            };
            let mut law = learn.law(&DesignModel::of(scenario)).expect("law").law;
            LinearUpdate::probe(law.as_mut(), 400, 400).expect("probe")
        }
    }
}

fn lifted(model: &ilc_model::StateSpace) -> Mat<f64> {
    DenseLifted::new(model, 200, &vec![0.0; model.n_states()])
        .expect("lift")
        .matrix()
        .to_owned()
}

/// The contradictions of one verdict against simulation: for `robust == Some(true)`, any of
/// `samples` plants of the set on which the iteration grows — from this config's u_0 over 50
/// trials (the error, or the input's distance to its fixed point), or in its worst direction
/// (Lanczos on the operator's products: an attained growth); for `Some(false)`, a witness
/// outside the set or one from whose worst direction a trial does not grow. Also returns the
/// largest growth found on the samples.
fn contradictions(
    name: &str,
    check: &ilc_run::robust::RunCheck,
    update: &LinearUpdate,
    scenario: &ilc_run::scenario::Scenario,
    samples: usize,
) -> (Vec<String>, f64) {
    use rayon::prelude::*;
    let set = scenario.spec.uncertainty.clone().expect("[uncertainty]");
    match check.robust.as_ref().and_then(|r| r.robust) {
        None => (Vec::new(), f64::NAN),
        Some(false) => {
            let w = check
                .robust
                .as_ref()
                .and_then(|r| r.witness.clone())
                .expect("a witness");
            let inside = set
                .ranges
                .iter()
                .zip(&w.values)
                .all(|(r, v)| r.lo <= *v && *v <= r.hi);
            let plant = set.plant_at(&w.values).expect("witness plant");
            let g = lifted(&plant.discrete(0.05).expect("discrete"));
            // One trial from the plant's worst direction (its top right singular vector).
            let m = apply(update, g.as_ref(), &Mat::<f64>::identity(400, 400));
            let v = m.thin_svd().expect("svd").V().col(0).to_owned();
            let grows = (m.as_ref() * &v).norm_l2() / v.norm_l2();
            let bad = (!inside || grows <= 1.0).then(|| {
                format!(
                    "{name}: not robust, but its witness {} gives {grows}",
                    w.plant
                )
            });
            (bad.into_iter().collect(), grows)
        }
        Some(true) => {
            let found: Vec<(Vec<String>, f64)> = (0..samples)
                .into_par_iter()
                .map(|i| {
                    let unit = [halton(i, 2), halton(i, 3), halton(i, 5)];
                    let plant = set.sample(&unit).expect("sample");
                    let model = plant.model.discrete(0.05).expect("discrete");
                    let g = lifted(&model);
                    let mut bad = Vec::new();
                    let growth = power(update, g.as_ref(), 40);
                    if growth > 1.0 + 1e-9 {
                        bad.push(format!(
                            "{name}: robust, but ‖M‖₂ ≥ {growth} on {}",
                            plant.label
                        ));
                    }
                    let mut sim = SimulatedPlant::new(&model, 200, &vec![0.0; model.n_states()])
                        .expect("plant");
                    let mut y = vec![0.0; sim.n_outputs()];
                    sim.run(&scenario.initial.u0, &mut y).expect("trial");
                    let e = Mat::from_fn(400, 1, |i, _| scenario.reference.lifted()[i] - y[i]);
                    let mut x = match &update.input {
                        None => e,
                        Some(a) => {
                            // u_∞ solves u = A u + B (e_0 + G (u_0 − u)): z_0 = u_0 − u_∞.
                            let u0 = Mat::from_fn(400, 1, |i, _| scenario.initial.u0[i]);
                            let lhs = Mat::<f64>::identity(400, 400) - a + &update.error * &g;
                            let rhs = &update.error * (&e + &g * &u0);
                            &u0 - lhs.partial_piv_lu().solve(&rhs)
                        }
                    };
                    let mut previous = x.norm_l2();
                    for k in 0..50 {
                        x = apply(update, g.as_ref(), &x);
                        let now = x.norm_l2();
                        if now > previous * (1.0 + 1e-9) {
                            bad.push(format!(
                                "{name}: robust, but trial {k} grows on {} ({previous} → {now})",
                                plant.label
                            ));
                            break;
                        }
                        previous = now;
                    }
                    (bad, growth)
                })
                .collect();
            let worst = found.iter().map(|f| f.1).fold(0.0, f64::max);
            (found.into_iter().flat_map(|f| f.0).collect(), worst)
        }
    }
}

/// `ilc check --suggest` on robot-lag, computed once for the two tests that read it: each
/// run's verdict is the plain check's (the checker computes it before, and independently of,
/// the suggestion), so the verdict test reads it here instead of checking the 27 plants again.
fn robot_lag_suggested() -> &'static [ilc_run::robust::RunCheck] {
    static CHECKS: std::sync::OnceLock<Vec<ilc_run::robust::RunCheck>> = std::sync::OnceLock::new();
    CHECKS.get_or_init(|| {
        let options = CheckOptions {
            suggest: true,
            ..CheckOptions::default()
        };
        check_runs(&root().join("configs/robot-lag.toml"), &options)
            .expect("check")
            .1
    })
}

/// robot-lag's set (lag ∈ [0, 30] ms, mass ∈ [1.0, 1.6] kg, damping ∈ [0, 0.5] N·s/m): the
/// verdict of every run, and 0 contradictions against simulation on 1000 plants sampled from
/// the set (a Halton sequence: none of them is a grid plant).
#[test]
fn robot_lag_verdicts_have_no_contradiction_on_1000_sampled_plants() {
    let path = root().join("configs/robot-lag.toml");
    let loaded = ilc_run::schema::load(&path).expect("config");
    // check_runs' scenario without the checks (built from the same config, no --set).
    let scenario = build_scenario(&loaded).expect("scenario");
    let checks = robot_lag_suggested();
    assert_eq!(
        scenario.spec.uncertainty.as_ref().map(|u| u.plants.len()),
        Some(27)
    );
    let verdict = |name: &str| {
        checks
            .iter()
            .find(|c| c.name == name)
            .and_then(|c| c.robust.as_ref())
            .map(|r| r.robust)
            .expect("a verdict")
    };
    // The verdicts, as the closing note of issue 27 tables them.
    for (name, expected) in [
        ("ilc-qp", Some(false)),
        ("norm-opt-1e-4", Some(false)),
        ("norm-opt-1e-3", Some(false)),
        ("ilc-lqr", Some(false)),
        ("ilc-mf", None),
        ("ilc-pd", Some(false)),
        ("ilc-pd-q2hz", Some(true)),
        ("constrained", Some(true)),
    ] {
        assert_eq!(verdict(name), expected, "{name}");
    }
    let mut all = Vec::new();
    for (run, check) in loaded.config.runs.iter().zip(checks) {
        if check.robust.as_ref().and_then(|r| r.robust).is_none() {
            continue;
        }
        let update = operator_of(run, &scenario);
        let (bad, worst) = contradictions(&run.name, check, &update, &scenario, 1000);
        eprintln!(
            "{}: {:?}; the largest growth found: {worst:.6}",
            run.name,
            check.robust.as_ref().map(|r| r.robust)
        );
        all.extend(bad);
    }
    assert!(all.is_empty(), "{all:#?}");
}

/// The probed operator is the law's own: on three plants of the set, the real trial loop
/// (the law's code on a simulated plant) and the operator's recursion give the same errors.
#[test]
fn the_probed_operator_reproduces_the_laws_own_trials() {
    use ilc_laws::{StopRules, TrialLoop};
    let path = root().join("configs/robot-lag.toml");
    let loaded = ilc_run::schema::load(&path).expect("config");
    let scenario = build_scenario(&loaded).expect("scenario");
    let set = scenario.spec.uncertainty.clone().expect("set");
    for name in ["norm-opt-1e-3", "ilc-pd-q2hz", "ilc-lqr"] {
        let run = loaded
            .config
            .runs
            .iter()
            .find(|r| r.name == name)
            .expect("run");
        let Runs::Law(learn) = run.method.runs() else {
            unreachable!()
        };
        let mut law = learn.law(&DesignModel::of(&scenario)).expect("law").law;
        let update = LinearUpdate::probe(law.as_mut(), 400, 400).expect("probe");
        for unit in [[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.3, 0.7, 0.5]] {
            let plant = set.sample(&unit).expect("sample");
            let model = plant.model.discrete(0.05).expect("discrete");
            let g = DenseLifted::new(&model, 200, &vec![0.0; model.n_states()]).expect("lift");
            let mut sim =
                SimulatedPlant::new(&model, 200, &vec![0.0; model.n_states()]).expect("sim");
            let stop = StopRules {
                max_iterations: 6,
                tolerance: 0.0,
                ..StopRules::default()
            };
            let outcome = TrialLoop::new(stop)
                .run(
                    law.as_mut(),
                    &mut sim,
                    scenario.reference.lifted(),
                    &scenario.initial.u0,
                )
                .expect("loop");
            // The operator's recursion from the same u_0.
            let mut u = Mat::from_fn(400, 1, |i, _| scenario.initial.u0[i]);
            let r = Mat::from_fn(400, 1, |i, _| scenario.reference.lifted()[i]);
            assert_eq!(outcome.history.error_2.len(), 7);
            for (k, own) in outcome.history.error_2.iter().enumerate() {
                let e = &r - g.matrix() * &u;
                let rel = (e.norm_l2() - own).abs() / own;
                assert!(
                    rel < 1e-8,
                    "{name} on {}: trial {k}: {} vs the law's {own}",
                    plant.label,
                    e.norm_l2()
                );
                u = match &update.input {
                    None => &u + &update.error * &e,
                    Some(a) => a * &u + &update.error * &e,
                };
            }
        }
    }
}

/// `ilc check --suggest` on robot-lag: norm-optimal's suggested effort is robust for the set,
/// and the run with it reaches ‖e‖₂ ≤ 0.05 within 50 iterations on the actual plant (run by
/// `ilc run`, the law's own trials).
#[test]
fn the_suggested_design_is_robust_and_reaches_0_05_on_robot_lag() {
    let path = root().join("configs/robot-lag.toml");
    let checks = robot_lag_suggested();
    let i = checks
        .iter()
        .position(|c| c.name == "norm-opt-1e-4")
        .expect("run");
    let s = checks[i].suggestion.clone().expect("a suggestion");
    assert_eq!(s.key, "effort");
    let value = s.value.expect("a value");
    assert_eq!(
        s.robust.as_ref().and_then(|r| r.robust),
        Some(true),
        "{s:?}"
    );
    let out = std::env::temp_dir().join(format!("ilc-suggest-{}", std::process::id()));
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_ilc"))
        .args([
            "run",
            path.to_str().expect("path"),
            "--quiet",
            "--no-plots",
            "--force",
            "--out",
        ])
        .arg(&out)
        .args([
            "--set",
            &format!("run[{i}].effort={value}"),
            "--set",
            "guard.enabled=false",
        ])
        .status()
        .expect("ilc run");
    assert!(status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    let run = summary["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .find(|r| r["name"] == "norm-opt-1e-4")
        .expect("run")
        .clone();
    let errors: Vec<f64> = run["error_norms"]
        .as_array()
        .expect("errors")
        .iter()
        .filter_map(|v| v.as_f64())
        .collect();
    let first = errors.iter().position(|e| *e <= 0.05);
    assert!(
        first.is_some_and(|k| k <= 50),
        "effort = {value}: {errors:?}"
    );
    // The simulated errors `ilc check` printed are the run's own.
    for (a, b) in s.errors.iter().zip(&errors).take(20) {
        assert!((a - b).abs() <= 1e-6 * b.max(1.0), "{a} vs {b}");
    }
    let _ = std::fs::remove_dir_all(&out);
    // On the 1000 sampled plants of the set: no contradiction either.
    let options = CheckOptions {
        set: vec![format!("run[{i}].effort={value}")],
        ..CheckOptions::default()
    };
    let loaded = ilc_run::schema::load_with_overrides(&path, &options.set).expect("config");
    // check_runs' check of run i alone (its run_checks loop, the other seven runs skipped):
    // robot-lag's runs act on the reference channel, so for_signal gives no other scenario.
    let scenario = build_scenario(&loaded).expect("scenario");
    let run = &loaded.config.runs[i];
    assert!(scenario.for_signal(run.signal).expect("signal").is_none());
    let check = ilc_run::robust::Checker::new(&scenario)
        .expect("checker")
        .check(run, false, None);
    assert_eq!(check.robust.as_ref().and_then(|r| r.robust), Some(true));
    let update = operator_of(run, &scenario);
    let (bad, worst) = contradictions("suggested", &check, &update, &scenario, 1000);
    eprintln!("effort = {value}: the largest growth found on 1000 sampled plants: {worst:.6}");
    assert!(bad.is_empty(), "{bad:#?}");
}
