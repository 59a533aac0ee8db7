//! `ilc learn`: the file-based loop driven by a stand-in for the machine (the config's
//! simulated actual plant, reading each input file and writing the output file the folder
//! asks for) gives exactly the error history of `ilc run` on the same config, for every
//! learning law of the seed (the model-free gradient with its probe trials) and a
//! constrained run; bad measurements are refused with nothing changed; a `step` killed at
//! random moments leaves a folder that reads and gives the same result.

use crate::common::machine::{drive, next, Machine};
use crate::common::{arg, assert_contains, assert_exit, ilc, read_json, run_named, show, stderr};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The seed with a constrained run added (the model-free gradient runs its full 2000
/// iterations: a `step` reads one measurement and does one update, whatever the trial).
fn seed_config(dir: &Path) -> PathBuf {
    let text =
        std::fs::read_to_string(crate::common::workspace().join("configs/seed.toml")).unwrap();
    assert!(text.contains("max_iterations = 2000"));
    let text = format!(
        "{text}\n[[run]]\nname = \"ilc-con\"\nkind = \"constrained\"\nq = 1.0\nr = 1e-6\nalpha = 2.0\nu_max = 2.0\nmax_iterations = 30\n"
    );
    let path = dir.join("seed-learn.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn errors(run: &Value) -> Vec<f64> {
    run["error_norms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

#[test]
fn the_learn_loop_reproduces_ilc_run() {
    let tmp = tempfile::tempdir().unwrap();
    let config = seed_config(tmp.path());
    let o = ilc(
        tmp.path(),
        &["run", arg(&config), "--out", "run", "--no-plots", "--quiet"],
    );
    assert_exit(&o, 0);
    let summary = read_json(&tmp.path().join("run/summary.json"));
    for (name, cli) in [
        ("ilc-qp", true),
        ("ilc-lqr", false),
        ("ilc-mf", false),
        ("ilc-pd", false),
        ("ilc-con", false),
    ] {
        let dir = tmp.path().join(name);
        let o = ilc(
            tmp.path(),
            &["learn", "init", arg(&config), "--run", name, "--out", name],
        );
        assert_exit(&o, 0);
        assert!(dir.join("u_000.csv").is_file() && dir.join("u_000.npy").is_file());
        let mut machine = Machine::new(&config);
        let probes = drive(&dir, &mut machine, cli);
        let want = run_named(&summary, name);
        let got = read_json(&dir.join("summary.json"));
        let (w, g) = (errors(want), errors(&got["result"]));
        assert_eq!(w.len(), g.len(), "{name}: {w:?} vs {g:?}");
        let gap = w
            .iter()
            .zip(&g)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "{name}: {} trials, {probes} probes, max |Δ‖e_k‖₂| = {gap:e}",
            w.len()
        );
        assert!(gap <= 1e-12, "{name}: max |Δ‖e‖| = {gap:e}");
        assert_eq!(got["status"], want["status"], "{name}");
        assert_eq!(got["result"]["iterations"], want["iterations"], "{name}");
        assert_eq!(got["result"]["trials"], want["trials"], "{name}");
        if name == "ilc-mf" {
            // One probe (the time-reversed error) per update.
            assert_eq!(probes, want["iterations"].as_u64().unwrap() as usize);
            assert!(dir.join("probe_000.csv").is_file() && dir.join("y_probe_000.csv").is_file());
        } else {
            assert_eq!(probes, 0, "{name}");
        }
        // history.csv has `ilc run`'s columns and one row per measured trial.
        let h = std::fs::read_to_string(dir.join("history.csv")).unwrap();
        let ours =
            std::fs::read_to_string(tmp.path().join(format!("run/{name}/history.csv"))).unwrap();
        assert_eq!(h.lines().next(), ours.lines().next());
        assert_eq!(h.lines().count(), w.len() + 1);
        // The status command agrees, and a step with nothing new changes nothing.
        let o = ilc(&dir, &["learn", "status", "."]);
        assert_exit(&o, 0);
        assert_contains(
            &crate::common::stdout(&o),
            &format!("status: {}", want["status"].as_str().unwrap()),
        );
        let before = files(&dir);
        assert_exit(&ilc(&dir, &["learn", "step", ".", "--no-plots"]), 0);
        same_files(&before, &files(&dir), &format!("{name}: a repeated step"));
        // Replaying every recorded trial from u_0 gives the stored loop, and the same files.
        let o = ilc(&dir, &["learn", "step", "--verify", ".", "--no-plots"]);
        assert_exit(&o, 0);
        same_files(&before, &files(&dir), &format!("{name}: --verify"));
        // So does a folder without its loop.json (an older folder, or one copied without it).
        std::fs::remove_file(dir.join("loop.json")).unwrap();
        let state = ilc_run::learn::step(&dir, false).unwrap();
        assert_eq!(
            state.read,
            w.len() + probes,
            "{name}: the replay reads every output"
        );
        same_files(
            &before,
            &files(&dir),
            &format!("{name}: replayed without loop.json"),
        );
    }
}

/// Every file of a folder but the figures, by name.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.ends_with(".png") && !n.ends_with(".svg"))
        .map(|n| {
            let bytes = std::fs::read(dir.join(&n)).unwrap();
            (n, bytes)
        })
        .collect()
}

/// A copy of folder `from` (its files but the figures) at `to`.
fn copied(from: &Path, to: &Path) -> PathBuf {
    std::fs::create_dir(to).unwrap();
    for (name, bytes) in files(from) {
        std::fs::write(to.join(name), bytes).unwrap();
    }
    to.to_path_buf()
}

/// Asserts that two folders' files are the same, naming the first difference.
fn same_files(a: &BTreeMap<String, Vec<u8>>, b: &BTreeMap<String, Vec<u8>>, what: &str) {
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}"
    );
    for (name, bytes) in a {
        if bytes != &b[name] {
            let (x, y) = (
                String::from_utf8_lossy(bytes),
                String::from_utf8_lossy(&b[name]),
            );
            let line = x.lines().zip(y.lines()).find(|(p, q)| p != q);
            panic!("{what}: {name} differs: {line:?}");
        }
    }
}

/// A folder of the QP run with u_000 measured, u_001 asked for.
fn started(tmp: &Path) -> (PathBuf, Machine) {
    let config = seed_config(tmp);
    let o = ilc(
        tmp,
        &[
            "learn",
            "init",
            arg(&config),
            "--run",
            "ilc-qp",
            "--out",
            "qp",
        ],
    );
    assert_exit(&o, 0);
    let dir = tmp.join("qp");
    let mut machine = Machine::new(&config);
    machine.run(&dir, "u_000.csv", "y_000.csv");
    assert_exit(&ilc(&dir, &["learn", "step", "."]), 0);
    (dir, machine)
}

/// One bad input of `ilc learn step`: what is done to a good folder, and the message.
struct Bad {
    class: &'static str,
    input: &'static str,
    spoil: Box<dyn Fn(&Path)>,
    message: &'static str,
}

const DOC_BEGIN: &str = "<!-- BEGIN GENERATED by crates/ilc-run/tests/cli/learn.rs -->";
const DOC_END: &str = "<!-- END GENERATED -->";

/// Every class of bad input of `ilc learn step`: exit 2, one `error:` line with the message,
/// nothing in the folder changed. The table in `docs/learn.md` is generated here
/// (`ILC_BLESS=1 cargo test -p ilc-run --test cli` rewrites it).
#[test]
fn bad_measurements_are_refused_and_nothing_changes() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, mut machine) = started(tmp.path());
    machine.run(&dir, "u_001.csv", "y_001.csv");
    let good = std::fs::read_to_string(dir.join("y_001.csv")).unwrap();
    let u1 = std::fs::read_to_string(dir.join("u_001.csv")).unwrap();
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let lines: Vec<String> = good.lines().map(str::to_string).collect();
    let y = move |text: String| -> Box<dyn Fn(&Path)> {
        Box::new(move |d: &Path| std::fs::write(d.join("y_001.csv"), &text).unwrap())
    };
    let row5 = lines[5][lines[5].find(',').unwrap()..].to_string();
    let cases = vec![
        Bad {
            class: "output too short",
            input: "`y_001.csv` with 199 of 200 rows",
            spoil: y(lines[..lines.len() - 1].join("\n")),
            message: "y_001.csv: 199 data rows, expected 200 (one per output step)",
        },
        Bad {
            class: "output with a column missing",
            input: "`t,y1` for 2 outputs",
            spoil: y(lines
                .iter()
                .map(|l| l.rsplit_once(',').map_or(l.as_str(), |(a, _)| a))
                .collect::<Vec<_>>()
                .join("\n")),
            message: "y_001.csv: 2 columns (t, y1), expected 2 columns (one per output), optionally after a `t` column",
        },
        Bad {
            class: "NaN in an output",
            input: "`NaN` in row 4",
            spoil: y(good.replacen(&row5, ",NaN,0.5", 1)),
            message: "y_001.csv: line 6, column 2 (`y1`): not finite: NaN",
        },
        Bad {
            class: "not a number",
            input: "`x` in row 4",
            spoil: y(good.replacen(&row5, ",0.5,x", 1)),
            message: "y_001.csv: line 6, column 3 (`y2`): not a number: \"x\"",
        },
        Bad {
            class: "no header row",
            input: "numbers on the first line",
            spoil: y(lines[2..].join("\n")),
            message: "y_001.csv: line 1 is numbers, not a header row",
        },
        Bad {
            class: "another folder's measurement",
            input: "`# ilc learn: fingerprint=` of another config or run",
            spoil: y(good.replacen("fingerprint=", "fingerprint=0", 1)),
            message: "is not this folder's",
        },
        Bad {
            class: "another input's measurement",
            input: "`input=u_000` in `y_001.csv`",
            spoil: y(good.replacen("input=u_001", "input=u_000", 1)),
            message: "says it is the output of u_000.csv, not of u_001.csv",
        },
        Bad {
            class: "an output without its input",
            input: "`y_007.csv`, no `u_007.csv`",
            spoil: {
                let good = good.clone();
                Box::new(move |d: &Path| std::fs::write(d.join("y_007.csv"), &good).unwrap())
            },
            message: "there is no u_007.csv it could be the output of",
        },
        Bad {
            class: "an unknown output name",
            input: "`y_1.csv`",
            spoil: {
                let good = good.clone();
                Box::new(move |d: &Path| std::fs::write(d.join("y_1.csv"), &good).unwrap())
            },
            message: "not an output name `ilc learn` asks for",
        },
        Bad {
            class: "a numpy output of the wrong shape",
            input: "`y_001.npy` of shape (200, 3), no `y_001.csv`",
            spoil: Box::new(|d: &Path| {
                std::fs::remove_file(d.join("y_001.csv")).unwrap();
                let bytes = ilc_run::results::npy_2d(&[0.5; 600], 200, 3).unwrap();
                std::fs::write(d.join("y_001.npy"), bytes).unwrap()
            }),
            message: "y_001.npy: shape (200, 3), expected (200, 2)",
        },
        Bad {
            class: "two outputs of one input",
            input: "`y_001.csv` and `y_001.npy`",
            spoil: Box::new(|d: &Path| {
                let bytes = ilc_run::results::npy_2d(&[0.5; 400], 200, 2).unwrap();
                std::fs::write(d.join("y_001.npy"), bytes).unwrap()
            }),
            message: "are the output of u_001.csv; keep one",
        },
        Bad {
            class: "an edited input",
            input: "`u_001.csv` changed by hand",
            spoil: {
                let u1 = u1.clone();
                Box::new(move |d: &Path| {
                    let i = u1.rfind(',').unwrap();
                    let text = format!("{}1.5\n", &u1[..=i]);
                    std::fs::write(d.join("u_001.csv"), text).unwrap()
                })
            },
            message: "u_001.csv is not the input the law computes now",
        },
        Bad {
            class: "an edited config",
            input: "`config.toml` changed after `init`",
            spoil: {
                let config = config.clone();
                Box::new(move |d: &Path| {
                    std::fs::write(d.join("config.toml"), format!("{config}\n")).unwrap()
                })
            },
            message: "config.toml: edited after `ilc learn init`",
        },
        Bad {
            class: "not a learn folder",
            input: "no `learn.json`",
            spoil: Box::new(|d: &Path| std::fs::remove_file(d.join("learn.json")).unwrap()),
            message: "not an `ilc learn` folder",
        },
    ];
    let mut table =
        String::from("| class | input | what the user sees (stderr) |\n|---|---|---|\n");
    let pristine = files(&dir);
    for c in cases {
        (c.spoil)(&dir);
        let before = files(&dir);
        let o = ilc(&dir, &["learn", "step", "."]);
        let err = stderr(&o).trim_end().to_string();
        assert_exit(&o, 2);
        assert_contains(&err, c.message);
        assert!(
            err.lines().count() == 1 && err.starts_with("error: "),
            "{}: {}",
            c.class,
            show(&o)
        );
        assert!(crate::common::stdout(&o).is_empty(), "{}", c.class);
        same_files(&before, &files(&dir), c.class);
        table.push_str(&format!(
            "| {} | {} | {} |\n",
            c.class,
            c.input.replace('|', "\\|"),
            err.replace('|', "\\|")
        ));
        // Back to the good folder.
        for name in files(&dir).keys() {
            if !pristine.contains_key(name) {
                std::fs::remove_file(dir.join(name)).unwrap();
            }
        }
        for (name, bytes) in &pristine {
            std::fs::write(dir.join(name), bytes).unwrap();
        }
    }
    assert_exit(&ilc(&dir, &["learn", "step", "."]), 0);
    assert!(dir.join("u_002.csv").is_file());
    let path = crate::common::workspace().join("docs/learn.md");
    let doc = std::fs::read_to_string(&path).unwrap_or_default();
    let (Some(a), Some(b)) = (doc.find(DOC_BEGIN), doc.find(DOC_END)) else {
        panic!("{} lacks the generated-table markers", path.display());
    };
    let fresh = format!("{}{DOC_BEGIN}\n\n{table}\n{}", &doc[..a], &doc[b..]);
    if std::env::var_os("ILC_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(&path, &fresh).unwrap();
    } else {
        assert!(
            fresh == doc,
            "docs/learn.md is stale: run `ILC_BLESS=1 cargo test -p ilc-run --test cli`"
        );
    }
}

/// An output saved by numpy (`y_k.npy`) is read like its CSV: the same next input.
#[test]
fn a_numpy_output_is_the_same_measurement() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, mut machine) = started(tmp.path());
    machine.run(&dir, "u_001.csv", "y_001.csv");
    let copy = copied(&dir, &tmp.path().join("copy"));
    // The copy gets the same output as y_001.npy (from the CSV's exact numbers).
    let text = std::fs::read_to_string(copy.join("y_001.csv")).unwrap();
    let y: Vec<f64> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .flat_map(|l| l.split(',').skip(1).map(|c| c.parse::<f64>().unwrap()))
        .collect();
    std::fs::remove_file(copy.join("y_001.csv")).unwrap();
    std::fs::write(
        copy.join("y_001.npy"),
        ilc_run::results::npy_2d(&y, 200, 2).unwrap(),
    )
    .unwrap();
    assert_exit(&ilc(&dir, &["learn", "step", "."]), 0);
    assert_exit(&ilc(&copy, &["learn", "step", "."]), 0);
    let (a, b) = (files(&dir), files(&copy));
    assert_eq!(a["u_002.csv"], b["u_002.csv"]);
    assert_eq!(a["history.csv"], b["history.csv"]);
}

/// `[noise]` and `[disturbance]` describe the simulated plant only: `ilc learn` reads the config
/// without them (the machine's measurements carry their own noise), so the loop on a noiseless
/// machine gives the noiseless `ilc run` history.
#[test]
fn simulation_only_tables_are_left_to_the_simulation() {
    let tmp = tempfile::tempdir().unwrap();
    let config = seed_config(tmp.path());
    let o = ilc(
        tmp.path(),
        &["run", arg(&config), "--out", "run", "--no-plots", "--quiet"],
    );
    assert_exit(&o, 0);
    let want = errors(run_named(
        &read_json(&tmp.path().join("run/summary.json")),
        "ilc-qp",
    ));
    let text = std::fs::read_to_string(&config).unwrap();
    let noisy = tmp.path().join("noisy.toml");
    std::fs::write(
        &noisy,
        format!("{text}\n[noise]\nmeasurement = 0.05\nseeds = 8\n"),
    )
    .unwrap();
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            arg(&noisy),
            "--run",
            "ilc-qp",
            "--out",
            "qp",
        ],
    );
    assert_exit(&o, 0);
    let dir = tmp.path().join("qp");
    drive(&dir, &mut Machine::new(&config), false);
    let got = errors(&read_json(&dir.join("summary.json"))["result"]);
    assert_eq!(want, got);
}

#[test]
fn init_refuses_what_it_cannot_learn() {
    let tmp = tempfile::tempdir().unwrap();
    let config = seed_config(tmp.path());
    let o = ilc(
        tmp.path(),
        &["learn", "init", arg(&config), "--run", "mpc", "--out", "x"],
    );
    assert_exit(&o, 2);
    assert_contains(
        &stderr(&o),
        "run \"mpc\" is kind = \"mpc\", which does not learn across trials",
    );
    let o = ilc(
        tmp.path(),
        &["learn", "init", arg(&config), "--run", "nope", "--out", "x"],
    );
    assert_exit(&o, 2);
    assert_contains(
        &stderr(&o),
        "no [[run]] named \"nope\" (the config has: mpc, ilc-qp",
    );
    assert!(!tmp.path().join("x").exists());
    std::fs::create_dir(tmp.path().join("x")).unwrap();
    std::fs::write(tmp.path().join("x/keep"), "").unwrap();
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            arg(&config),
            "--run",
            "ilc-qp",
            "--out",
            "x",
        ],
    );
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "already exists and is not empty");
    let o = ilc(tmp.path(), &["learn", "step", "x"]);
    assert_exit(&o, 2);
    assert_contains(&stderr(&o), "not an `ilc learn` folder");
}

/// A small deterministic generator (xorshift), for the kill delays.
fn delays(n: usize, max_us: u64) -> Vec<u64> {
    let mut s = 0x9e37_79b9_7f4a_7c15_u64;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s % max_us
        })
        .collect()
}

#[test]
fn a_killed_step_leaves_the_folder_readable() {
    let tmp = tempfile::tempdir().unwrap();
    let config = seed_config(tmp.path());
    // The LQR run 30 trials in: each step replays them all and writes the figure.
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            arg(&config),
            "--run",
            "ilc-lqr",
            "--out",
            "a",
        ],
    );
    assert_exit(&o, 0);
    let a = tmp.path().join("a");
    let mut machine = Machine::new(&config);
    for _ in 0..30 {
        let (input, output, _) = next(&a).unwrap();
        machine.run(&a, &input, &output);
        ilc_run::learn::step(&a, true).unwrap();
    }
    let (input, output, _) = next(&a).unwrap();
    machine.run(&a, &input, &output);
    // b: a copy; a is stepped to the end once, b is killed at random moments first.
    let b = copied(&a, &tmp.path().join("b"));
    let started = std::time::Instant::now();
    assert_exit(&ilc(&a, &["learn", "step", "."]), 0);
    let full = started.elapsed().as_micros() as u64;
    let mut killed = 0;
    for d in delays(25, (full * 3 / 2).max(1000)) {
        let mut child = crate::common::spawn(&b, &["learn", "step", "."]);
        std::thread::sleep(std::time::Duration::from_micros(d));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            killed += 1;
        }
        child.wait().unwrap();
        let o = ilc(&b, &["learn", "status", "."]);
        assert_exit(&o, 0);
    }
    assert!(killed >= 5, "only {killed} of 25 steps were killed");
    assert_exit(&ilc(&b, &["learn", "step", "."]), 0);
    same_files(&files(&a), &files(&b), "after the killed steps");
}

/// `--verify` with a new measurement in the folder reads it as `step` does (the replay passes
/// through the stored loop first); an output edited after it was read is found by `--verify`
/// only; an output deleted to measure its trial again makes `step` replay the files.
#[test]
fn verify_step_and_a_trial_measured_again() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, mut machine) = started(tmp.path());
    machine.run(&dir, "u_001.csv", "y_001.csv");
    let copy = copied(&dir, &tmp.path().join("copy"));
    let plain = ilc_run::learn::step(&copy, false).unwrap();
    let verified = ilc_run::learn::step_verified(&dir, false).unwrap();
    assert_eq!((plain.read, verified.read), (1, 2));
    same_files(
        &files(&copy),
        &files(&dir),
        "--verify with a new measurement",
    );
    // y_000 edited after it was read: a plain step does not read it again, --verify refuses.
    let y0 = std::fs::read_to_string(dir.join("y_000.csv")).unwrap();
    let i = y0.rfind(',').unwrap();
    std::fs::write(dir.join("y_000.csv"), format!("{}0.125\n", &y0[..=i])).unwrap();
    let before = files(&dir);
    let e = ilc_run::learn::step_verified(&dir, false).unwrap_err();
    // The replay of the edited y_000 computes another u_001 than the one on file.
    assert_contains(
        &format!("{e:#}"),
        "u_001.csv is not the input the law computes now",
    );
    same_files(&before, &files(&dir), "a refused --verify");
    std::fs::write(dir.join("y_000.csv"), &y0).unwrap();
    // Trial 1 measured again: its output and the input computed from it are removed.
    for name in ["y_001.csv", "u_002.csv", "u_002.npy"] {
        std::fs::remove_file(dir.join(name)).unwrap();
    }
    let state = ilc_run::learn::step(&dir, false).unwrap();
    assert_eq!(state.read, 1, "the replay reads y_000 only");
    assert_eq!(
        state.next.as_ref().map(|n| n.output.as_str()),
        Some("y_001.csv")
    );
    machine.run(&dir, "u_001.csv", "y_001.csv");
    let state = ilc_run::learn::step(&dir, false).unwrap();
    assert_eq!(state.read, 1);
    same_files(&files(&copy), &files(&dir), "trial 1 measured again");
}
