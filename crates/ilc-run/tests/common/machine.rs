//! The machine of the `ilc learn` tests: a config's actual plant, simulated, reading each
//! input file a folder asks for and writing its output file.
use super::{assert_exit, ilc, read_json};
use ilc_model::Plant;
use std::path::Path;

/// The machine: the config's actual plant, simulated.
pub struct Machine {
    plant: Box<dyn Plant>,
    /// The largest |u| of every input file run so far.
    pub max_input: f64,
    /// The input files run.
    pub inputs: Vec<String>,
    m: usize,
    p: usize,
    dt: f64,
}

impl Machine {
    /// The actual plant of `config`, simulated.
    pub fn new(config: &Path) -> Self {
        let loaded = ilc_run::schema::load(config).unwrap();
        let scenario = ilc_run::batch::build_scenario(&loaded).unwrap();
        Machine {
            plant: scenario.actual_plant().unwrap(),
            max_input: 0.0,
            inputs: Vec::new(),
            m: scenario.nominal_model.n_inputs(),
            p: scenario.nominal_model.n_outputs(),
            dt: loaded.config.scenario.dt,
        }
    }

    /// Reads `input` (comment lines, a header, then `t,u1,…`), runs it, and writes `output`
    /// with the input's first comment line, a header `t,y1,…` and full-precision numbers.
    pub fn run(&mut self, dir: &Path, input: &str, output: &str) {
        let text = std::fs::read_to_string(dir.join(input)).unwrap();
        let tag = text.lines().next().unwrap().to_string();
        assert!(tag.starts_with("# ilc learn:"), "{tag}");
        let mut rows = text.lines().filter(|l| !l.starts_with('#'));
        let header = rows.next().unwrap();
        assert_eq!(header.split(',').count(), self.m + 1, "{header}");
        let u: Vec<f64> = rows
            .flat_map(|l| l.split(',').skip(1).map(|c| c.parse::<f64>().unwrap()))
            .collect();
        self.max_input = u.iter().fold(self.max_input, |m, x| m.max(x.abs()));
        self.inputs.push(input.to_string());
        let mut y = vec![0.0; self.plant.n_outputs()];
        self.plant.run(&u, &mut y).unwrap();
        let mut out = format!("{tag}\nt");
        for j in 1..=self.p {
            out.push_str(&format!(",y{j}"));
        }
        out.push('\n');
        for (i, row) in y.chunks(self.p).enumerate() {
            out.push_str(&format!("{:?}", (i + 1) as f64 * self.dt));
            for v in row {
                out.push_str(&format!(",{v:?}"));
            }
            out.push('\n');
        }
        std::fs::write(dir.join(output), out).unwrap();
    }
}

/// The folder's next experiment: (input file, output file, whether it is a probe).
pub fn next(dir: &Path) -> Option<(String, String, bool)> {
    let s = read_json(&dir.join("summary.json"));
    let n = &s["next"];
    if n.is_null() {
        return None;
    }
    Some((
        n["input"].as_str().unwrap().into(),
        n["output"].as_str().unwrap().into(),
        n["probe"].as_bool().unwrap(),
    ))
}

/// Plays the machine until the folder asks for nothing more; returns the probes run.
pub fn drive(dir: &Path, machine: &mut Machine, cli: bool) -> usize {
    let mut probes = 0;
    while let Some((input, output, probe)) = next(dir) {
        machine.run(dir, &input, &output);
        probes += usize::from(probe);
        if cli {
            let o = ilc(dir, &["learn", "step", "."]);
            assert_exit(&o, 0);
        } else {
            // One measurement read, one update: the recorded trials are not replayed.
            let state = ilc_run::learn::step(dir, false).unwrap();
            assert_eq!(state.read, 1, "{}", dir.display());
        }
    }
    probes
}
