//! `ilc identify`, `[plant.nominal] kind = "identified"` and `[identification]` (issue "models
//! from the machine's own trials"), against independent figures: the spec's Markov parameters
//! (`../shared/spec/real-machines.md` §1), each config's actual plant lifted by `ilc_model`,
//! the noise σ that generated the data, and the smallest error a bounded input can reach on
//! robot-lag, from a dense SVD of its lifted G.
use crate::common::{
    arg, assert_contains, assert_exit, ilc, in_workspace, read_json, run_named, stderr, workspace,
};
use ilc_ident::frequency::{grid, response};
use ilc_model::{DenseLifted, LiftedOperator};
use ilc_run::identify::spec::identify_on;
use ilc_run::scenario::Scenario;

/// A config of the workspace with `extra` appended (e.g. an [identification] table).
fn scenario_with(config: &str, extra: &str) -> Scenario {
    let path = workspace().join("configs").join(config);
    let text = std::fs::read_to_string(&path).unwrap() + extra;
    let loaded = ilc_run::schema::load_str(&path, text).unwrap();
    ilc_run::batch::build_scenario(&loaded).unwrap()
}

/// The actual plant's blocks over the scenario's window, flattened (k, c, j).
fn actual_blocks(s: &Scenario, l: usize) -> Vec<f64> {
    let r = s.reference.window().step(0);
    let h = s.actual_model.markov_parameters(r + l).unwrap();
    let (p, m) = (s.actual_model.n_outputs(), s.actual_model.n_inputs());
    h[r..]
        .iter()
        .flat_map(|b| (0..p).flat_map(move |c| (0..m).map(move |j| b[(c, j)])))
        .collect()
}

fn max_block_error(est: &[f64], truth: &[f64], pm: usize) -> f64 {
    est.chunks(pm)
        .zip(truth.chunks(pm))
        .map(|(a, b)| {
            let d = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt();
            d / b
                .iter()
                .map(|y| y * y)
                .sum::<f64>()
                .sqrt()
                .max(f64::MIN_POSITIVE)
        })
        .fold(0.0, f64::max)
}

#[test]
fn three_trials_identify_robot_lag_general_plant_and_the_servo_loop_exactly() {
    // u₀ and one impulse trial per input: m + 1 trials (3 for the robots, 2 for the servo).
    for (config, trials) in [
        ("robot-lag.toml", 3),
        ("general-plant.toml", 3),
        ("servo.toml", 2),
    ] {
        let s = scenario_with(config, "\n[identification]\nexcitation = \"impulse\"\n");
        let design = identify_on(&s, s.spec.identification.as_ref().unwrap()).unwrap();
        let id = &design.identified;
        assert_eq!(design.errors.len(), trials, "{config}");
        let truth = actual_blocks(&s, id.length);
        let err = max_block_error(&id.markov, &truth, id.inputs * id.outputs);
        println!(
            "{config}: {trials} trials, {:?}, d {}, max relative block error {err:.3e}",
            id.method,
            if id.free_response.is_some() {
                "estimated"
            } else {
                "zero"
            }
        );
        assert!(err < 1e-8, "{config}: {err:e}");
        if config == "robot-lag.toml" {
            let spec = [
                4.926479319673e-4,
                2.212604460308e-3,
                4.164985316059e-3,
                6.122012940690e-3,
                8.065105207288e-3,
                9.992850879377e-3,
            ];
            for (k, want) in spec.iter().enumerate() {
                for axis in 0..2 {
                    let got = id.markov[(k * 2 + axis) * 2 + axis];
                    assert!((got - want).abs() <= 1e-8 * want, "H_{} = {got}", k + 1);
                }
            }
        }
        if config == "servo.toml" {
            assert!(
                id.free_response.is_some(),
                "the loop's response to its reference is d"
            );
        }
    }
}

#[test]
fn with_noise_the_band_covers_the_true_response_and_sigma_is_estimated() {
    let s = scenario_with(
        "robot-lag.toml",
        "\n[noise]\nmeasurement = 0.01\nseeds = 1\nseed = 5\n[identification]\nexcitation = \"prbs\"\ntrials = 6\nhold = 2\namplitude = 1.0\n",
    );
    let design = identify_on(&s, s.spec.identification.as_ref().unwrap()).unwrap();
    let id = &design.identified;
    let sigma = id.noise_sigma.unwrap();
    let omega = grid(200, s.spec.dt);
    let band = id.frequency_response(s.spec.dt, &omega, 0.99);
    let truth = response(&actual_blocks(&s, id.length), (2, 2), 1, s.spec.dt, &omega);
    let coverage = band.coverage_of(&truth).unwrap();
    println!(
        "noisy robot-lag: {}, σ̂ = {sigma:.5}, coverage {:.1} %",
        ilc_run::identify::model_file::describe(&id.method),
        100.0 * coverage
    );
    assert!((sigma - 0.01).abs() <= 0.001, "σ̂ = {sigma}");
    assert!(coverage >= 0.95, "{coverage}");
    // The band is informative: its radius is small against |F| where the plant responds.
    let mag = band.magnitude(0, 0);
    let radius: Vec<f64> = (0..omega.len())
        .map(|w| band.radius.as_ref().unwrap()[w * 4])
        .collect();
    let widest = mag
        .iter()
        .zip(&radius)
        .map(|(m, r)| r / m)
        .fold(0.0, f64::max);
    println!("widest band relative to |F₁₁|: {widest:.3}");
    assert!(widest < 0.5, "{widest}");
}

/// The smallest ‖e‖₂ any input reaches on robot-lag with |u| bounded: e₀ less its component
/// on G_a's singular directions with σ > 1e-10·σ_max (the dropped ones are the sampling zero
/// at z = −2.288's, σ ≈ 1e-20), by a dense SVD per axis — independent of the identification.
fn robot_lag_floor(s: &Scenario) -> f64 {
    let g = DenseLifted::new(&s.actual_model, s.spec.steps, &s.actual_x0).unwrap();
    let mut y = vec![0.0; g.n_outputs()];
    g.apply(&s.initial.u0, &mut y).unwrap();
    let e: Vec<f64> = s
        .reference
        .lifted()
        .iter()
        .zip(&y)
        .map(|(r, y)| r - y)
        .collect();
    let gm = g.matrix();
    let svd = gm.thin_svd().unwrap();
    let sv = svd.S().column_vector();
    let smax = sv[0];
    let u = svd.U();
    let mut floor = 0.0;
    for q in 0..gm.ncols() {
        if sv[q] < 1e-10 * smax {
            let c: f64 = (0..e.len()).map(|i| u[(i, q)] * e[i]).sum();
            floor += c * c;
        }
    }
    floor.sqrt()
}

#[test]
fn designed_on_the_identified_model_robot_lag_converges_where_the_nominal_qp_diverges() {
    let out = tempfile::tempdir().unwrap();
    let o = in_workspace(&[
        "run",
        "configs/robot-lag-identified.toml",
        "--out",
        arg(out.path()),
        "--quiet",
        "--no-plots",
    ]);
    assert_exit(&o, 0);
    let summary = read_json(&out.path().join("summary.json"));
    let s = scenario_with("robot-lag.toml", "");
    let floor = robot_lag_floor(&s);
    println!("robot-lag floor (SVD): {floor:.6}");
    assert!((floor - 0.013686).abs() < 5e-6, "{floor}");
    let run = run_named(&summary, "norm-opt-identified");
    let e: Vec<f64> = run["error_norms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    println!("norm-opt on the identified model: {:?}", &e[..6]);
    let id = &run["identification"];
    assert_eq!(id["trials"], 3, "u₀ and two impulse trials");
    assert!(
        id["method_text"].as_str().unwrap().starts_with("exact"),
        "{id}"
    );
    // Within 5 updates at the floor (to 1 %), and never above it after the first.
    let k = e
        .iter()
        .position(|x| *x <= 1.01 * floor)
        .expect("reaches the floor");
    assert!(k <= 5, "update {k}: {e:?}");
    assert!(
        e[1..].iter().all(|x| *x >= floor * (1.0 - 1e-6)),
        "no error below the floor: {e:?}"
    );
    // The nominal design needs far longer: norm-optimal r = 1e-4 is at 0.0328 after 10.
    let nominal = run_named(&summary, "norm-opt-nominal");
    let en = nominal["error_norms"].as_array().unwrap();
    assert!(en[5].as_f64().unwrap() > 10.0 * floor, "{nominal}");
}

#[test]
fn ilc_qp_is_refused_on_a_non_minimum_phase_identified_model() {
    let dir = tempfile::tempdir().unwrap();
    let base =
        std::fs::read_to_string(workspace().join("configs/robot-lag-identified.toml")).unwrap();
    let text =
        base + "\n[[run]]\nname = \"qp-identified\"\nkind = \"qp\"\ndesign = \"identified\"\n";
    std::fs::write(dir.path().join("c.toml"), text).unwrap();
    let out = dir.path().join("out");
    let o = ilc(
        dir.path(),
        &["run", "c.toml", "--out", arg(&out), "--quiet", "--no-plots"],
    );
    let summary = read_json(&out.join("summary.json"));
    let run = run_named(&summary, "qp-identified");
    assert_eq!(run["status"], "failed", "{run}");
    let msg = run["message"].as_str().unwrap_or_default().to_string() + &stderr(&o);
    assert_contains(&msg, "zero outside the unit circle at z = -2.288462");
}

#[test]
fn ilc_identify_on_a_run_result_writes_a_model_a_config_designs_on() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("rl");
    let o = in_workspace(&[
        "run",
        "configs/robot-lag.toml",
        "--out",
        arg(&run),
        "--quiet",
        "--no-plots",
        "--set",
        "stop.max_iterations=3",
    ]);
    assert_exit(&o, 0);
    let model = dir.path().join("model");
    let o = in_workspace(&[
        "identify",
        arg(&run),
        "--out",
        arg(&model),
        "--order",
        "gap",
    ]);
    assert_exit(&o, 0);
    for f in [
        "markov.npy",
        "markov.csv",
        "model.toml",
        "frequency.csv",
        "bode.svg",
        "bode.png",
        "report.md",
        "identify.json",
    ] {
        assert!(model.join(f).is_file(), "{f}");
    }
    let j = read_json(&model.join("identify.json"));
    assert!(
        j["max_block_error_vs_actual"].as_f64().unwrap() < 1e-8,
        "{j}"
    );
    assert_eq!(j["realization"]["order"], 6, "3 states per axis");
    assert!(j["realization"]["gap"].as_f64().unwrap() > 1e6);
    // markov.npy against the spec's H_1 … H_6.
    let npy = std::fs::read(model.join("markov.npy")).unwrap();
    let arr = npyz::NpyFile::new(&npy[..]).unwrap();
    assert_eq!(arr.shape(), &[200, 2, 2]);
    let h: Vec<f64> = arr.into_vec().unwrap();
    assert!(
        (h[0] - 4.926479319673e-4).abs() < 1e-8 * 4.9e-4
            && (h[3] - 4.926479319673e-4).abs() < 1e-8 * 4.9e-4
    );
    assert!((h[5 * 4] - 9.992850879377e-3).abs() < 1e-8 * 1e-2);
    // A config designing on it: the ERA realization and the blocks both load and run.
    let config = std::fs::read_to_string(workspace().join("configs/robot-lag.toml")).unwrap();
    let start = config.find("[plant.nominal]").unwrap();
    let end = config.find("[plant.actual]").unwrap();
    for use_ in ["markov", "realization"] {
        let text = format!(
            "{}[plant.nominal]\nkind = \"identified\"\npath = \"model/model.toml\"\nuse = \"{use_}\"\n\n{}",
            &config[..start],
            &config[end..]
        )
        .replace("final_state = [0.0, 0.0, 0.0, 0.0]\n", "")
        .replace("kind = \"collocation\"", "kind = \"zero\"")
        .replace("u_max = 2.0\n", "");
        let text = text[..text.find("waypoints = [").unwrap()].to_string()
            + &text[text.find("[stop]").unwrap()..];
        let text = text[..text.find("[[run]]").unwrap()].to_string()
            + "[[run]]\nname = \"no\"\nkind = \"norm_optimal\"\nq = 1.0\nr = 1e-8\nmax_iterations = 3\n";
        std::fs::write(dir.path().join("on-model.toml"), &text).unwrap();
        let out = dir.path().join(format!("out-{use_}"));
        let o = ilc(
            dir.path(),
            &[
                "run",
                "on-model.toml",
                "--out",
                arg(&out),
                "--quiet",
                "--no-plots",
            ],
        );
        assert_exit(&o, 0);
        let s = read_json(&out.join("summary.json"));
        let e = run_named(&s, "no")["error_norms"]
            .as_array()
            .unwrap()
            .clone();
        println!("designed on the identified model ({use_}): {e:?}");
        assert!(e[1].as_f64().unwrap() < 0.02, "{use_}: {e:?}");
    }
}

#[test]
fn bad_sources_are_named_with_exit_2_and_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let write =
        |name: &str, rows: &[String]| std::fs::write(d.join(name), rows.join("\n") + "\n").unwrap();
    let sig = |n: usize, f: &dyn Fn(usize) -> f64| -> Vec<String> {
        std::iter::once("t,v".to_string())
            .chain((0..n).map(|i| format!("{},{}", i as f64 * 0.05, f(i))))
            .collect()
    };
    // Two identical trials of a SISO machine: the differences are zero, rank-deficient.
    write("u1.csv", &sig(20, &|i| (i as f64).sin()));
    write("y1.csv", &sig(20, &|i| 0.5 * (i as f64).sin()));
    write("u2.csv", &sig(20, &|i| (i as f64).sin()));
    write("y2.csv", &sig(20, &|i| 0.5 * (i as f64).sin()));
    let out = d.join("model");
    let o = ilc(
        d,
        &[
            "identify", "u1.csv", "y1.csv", "u2.csv", "y2.csv", "--out", "model", "--prior", "none",
        ],
    );
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "rank-deficient");
    assert_contains(&stderr(&o), "PRBS");
    assert!(!out.exists());
    // One trial, d unknown: too few.
    let o = ilc(d, &["identify", "u1.csv", "y1.csv", "--out", "model"]);
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "2 trials are needed");
    // Different lengths.
    write("u3.csv", &sig(19, &|i| i as f64));
    write("y3.csv", &sig(19, &|i| i as f64));
    let o = ilc(
        d,
        &[
            "identify", "u1.csv", "y1.csv", "u3.csv", "y3.csv", "--out", "model",
        ],
    );
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "different lengths");
    // NaN, named with its file, line and column.
    let mut bad = sig(20, &|i| i as f64);
    bad[4] = "0.15,nan".into();
    write("y4.csv", &bad);
    let o = ilc(
        d,
        &[
            "identify", "u1.csv", "y1.csv", "u2.csv", "y4.csv", "--out", "model",
        ],
    );
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "y4.csv: line 5, column 2 (`v`): not finite");
    // An unpaired file, and a folder that is no source.
    let o = ilc(
        d,
        &["identify", "u1.csv", "y1.csv", "u2.csv", "--out", "model"],
    );
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "in pairs");
    std::fs::create_dir(d.join("empty")).unwrap();
    let o = ilc(d, &["identify", "empty", "--out", "model"]);
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "neither an `ilc learn` folder");
    assert!(!out.exists());
    // A config naming a model file that is not there, or one of another sample time.
    let config = std::fs::read_to_string(workspace().join("configs/seed.toml")).unwrap();
    let s = config.find("[plant.nominal]").unwrap();
    let e = config.find("[plant.actual]").unwrap();
    let text = format!(
        "{}[plant.nominal]\nkind = \"identified\"\npath = \"nowhere/model.toml\"\n\n{}",
        &config[..s],
        &config[e..]
    );
    std::fs::write(d.join("c.toml"), text).unwrap();
    let o = ilc(d, &["check", "c.toml"]);
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "plant.nominal.path");
    assert_contains(&stderr(&o), "cannot read");
}

#[test]
fn ilc_learn_asks_for_the_identification_trials_then_learns_as_ilc_run_does() {
    use crate::common::machine::{drive, Machine};
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    std::fs::copy(
        workspace().join("configs/robot-lag-identified.toml"),
        &config,
    )
    .unwrap();
    let lab = dir.path().join("lab");
    let o = ilc(
        dir.path(),
        &[
            "learn",
            "init",
            "c.toml",
            "--run",
            "norm-opt-identified",
            "--out",
            "lab",
        ],
    );
    assert_exit(&o, 0);
    let mut machine = Machine::new(&config);
    drive(&lab, &mut machine, true);
    assert_eq!(
        &machine.inputs[..5],
        &[
            "ident_001.csv",
            "ident_002.csv",
            "u_000.csv",
            "u_001.csv",
            "u_002.csv"
        ],
        "the identification trials, u₀'s trial, then the loop"
    );
    let learned = read_json(&lab.join("summary.json"));
    let ran = dir.path().join("ran");
    let o = ilc(
        dir.path(),
        &["run", "c.toml", "--out", arg(&ran), "--quiet", "--no-plots"],
    );
    assert_exit(&o, 0);
    let summary = read_json(&ran.join("summary.json"));
    let want = run_named(&summary, "norm-opt-identified")["error_norms"]
        .as_array()
        .unwrap()
        .clone();
    let got = learned["result"]["error_norms"].as_array().unwrap().clone();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        let (g, w) = (g.as_f64().unwrap(), w.as_f64().unwrap());
        assert!(
            (g - w).abs() <= 1e-9 * w.max(1e-3),
            "ilc learn {g} vs ilc run {w}"
        );
    }
    assert_eq!(
        learned["result"]["identification"]["trials"], 3,
        "{}",
        learned["result"]
    );
    // The identification inputs stay within u₀ ± the amplitude (1 N at one sample).
    assert!(machine.max_input < 40.0);

    // With the guard's max_input_change, the amplitude is capped at half of it: every step
    // between two inputs the machine runs stays within it.
    let text = std::fs::read_to_string(&config).unwrap().replace(
        "[identification]",
        "[guard]\nmax_input_change = 0.5\n\n[identification]",
    );
    std::fs::write(&config, text).unwrap();
    let lab = dir.path().join("lab-guarded");
    let o = ilc(
        dir.path(),
        &[
            "learn",
            "init",
            "c.toml",
            "--run",
            "norm-opt-identified",
            "--out",
            "lab-guarded",
        ],
    );
    assert_exit(&o, 0);
    let mut machine = Machine::new(&config);
    let read = |name: &str| -> Vec<f64> {
        std::fs::read_to_string(lab.join(name))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .skip(1)
            .flat_map(|l| {
                l.split(',')
                    .skip(1)
                    .map(|c| c.parse::<f64>().unwrap())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let mut previous: Option<Vec<f64>> = None;
    for _ in 0..5 {
        let Some((input, output, _)) = crate::common::machine::next(&lab) else {
            break;
        };
        machine.run(&lab, &input, &output);
        let u = read(&input);
        if let Some(p) = &previous {
            let step = u
                .iter()
                .zip(p)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                step <= 0.5 + 1e-12,
                "{input}: a step of {step} after the previous input"
            );
        }
        previous = Some(u);
        assert_exit(&ilc(&lab, &["learn", "step", "."]), 0);
    }
    assert_eq!(
        &machine.inputs[..4],
        &["ident_001.csv", "ident_002.csv", "u_000.csv", "u_001.csv"]
    );
}
