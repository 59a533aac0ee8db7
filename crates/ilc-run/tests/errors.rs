//! Every class of bad input: exit code 2, nothing written, and the exact message. The table of
//! messages in `docs/errors.md` is generated here: the test fails when the doc is stale;
//! `ILC_BLESS=1 cargo test -p ilc-run --test errors` rewrites it.
mod common;

use common::{ilc, workspace};
use std::path::{Path, PathBuf};

/// A small valid config that every case edits.
const BASE: &str = r#"name = "demo"

[time]
dt = 0.05
steps = 50

[plant.nominal]
kind = "double_integrator"

[plant.actual]
kind = "double_integrator"
velocity_gain = 0.8

[reference]
kind = "circle"
center = [-1.0, 0.0]
radius = 1.0

[initial_input]
kind = "collocation"
u_max = 2.0
waypoints = [
  { step = 10, position = [-1.0, 1.0] },
  { step = 30, position = [-2.0, 0.0] },
]

[stop]
tolerance = 0.01

[[run]]
name = "ilc-qp"
kind = "qp"

[[run]]
name = "ilc-lqr"
kind = "lqr"
q = 10.0
r = 0.1

[[run]]
name = "mpc"
kind = "mpc"
q = [10.0, 10.0]
u_max = 2.0
"#;

/// A general state-space config (2 states, 1 input, 1 output) with a CSV reference.
const STATE: &str = r#"name = "general"

[time]
dt = 0.1
steps = 3

[plant.nominal]
kind = "state_space"
a = [[0.0, 1.0], [0.0, 0.0]]
b = [[0.0], [1.0]]
c = [[1.0, 0.0]]

[plant.actual]
kind = "state_space"
a = [[0.0, 1.0], [0.0, 0.0]]
b = [[0.0], [1.2]]
c = [[1.0, 0.0]]

[reference]
kind = "csv"
path = "ref.csv"

[[run]]
name = "ilc-qp"
kind = "qp"
"#;

const CSV: &str = "y\n0.1\n0.2\n0.3\n";

/// A first-order process under a PI controller (a feedback plant), ILC at the reference.
const LOOP: &str = r#"name = "loop"

[time]
dt = 0.1
steps = 3

[plant.nominal]
kind = "feedback"
[plant.nominal.process]
kind = "transfer_function"
num = [1.0]
den = [1.0, 1.0]
[plant.nominal.controller]
kind = "pid"
kp = 1.0
ki = 1.0

[plant.actual]
kind = "feedback"
[plant.actual.process]
kind = "transfer_function"
num = [1.2]
den = [1.0, 1.0]
[plant.actual.controller]
kind = "pid"
kp = 1.0
ki = 1.0

[reference]
kind = "csv"
path = "ref.csv"

[[run]]
name = "h-ref"
kind = "filter"
signal = "reference"
learning = "inverse"
q_filter = "first_order"
time_constant = 0.1
"#;

const UNICYCLE: &str = r#"name = "robot"

[time]
dt = 0.05
steps = 20

[plant.nominal]
kind = "unicycle"

[plant.actual]
kind = "unicycle"
speed_gain = 0.8
turn_gain = 0.9

[plant]
initial_state = [0.0, 0.0, 1.5707963267948966]

[reference]
kind = "circle"
center = [-1.0, 0.0]
radius = 1.0

[initial_input]
kind = "constant"
value = [0.6, 0.6]

[[run]]
name = "newton"
kind = "newton"
"#;

fn unicycle(class: &'static str, input: &'static str, from: &str, to: &str) -> Case {
    Case {
        config: edit(UNICYCLE, from, to),
        ..case(class, input, "", "")
    }
}

fn feedback(class: &'static str, input: &'static str, from: &str, to: &str) -> Case {
    Case {
        config: edit(LOOP, from, to),
        csv: Some(CSV.into()),
        ..case(class, input, "", "")
    }
}

struct Case {
    class: &'static str,
    input: &'static str,
    config: String,
    csv: Option<String>,
    args: Vec<&'static str>,
    /// Prepare the folder (e.g. an existing output).
    setup: Option<fn(&Path)>,
    /// Whether the message must carry `bad.toml:line:col:`.
    located: bool,
}

fn edit(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "{from:?} not in the base config");
    base.replacen(from, to, 1)
}

fn case(class: &'static str, input: &'static str, from: &str, to: &str) -> Case {
    Case {
        class,
        input,
        config: edit(BASE, from, to),
        csv: None,
        args: Vec::new(),
        setup: None,
        located: true,
    }
}

fn state(class: &'static str, input: &'static str, from: &str, to: &str) -> Case {
    Case {
        config: edit(STATE, from, to),
        csv: Some(CSV.into()),
        ..case(class, input, "", "")
    }
}

fn csv(class: &'static str, input: &'static str, text: &str) -> Case {
    Case {
        config: STATE.into(),
        csv: Some(text.into()),
        ..case(class, input, "", "")
    }
}

fn cases() -> Vec<Case> {
    let sweep = |body: &str| {
        format!("{BASE}\n[[sweep.axis]]\nkey = \"plant.actual.velocity_gain\"\n{body}")
    };
    vec![
        case(
            "TOML syntax error",
            "`dt = = 0.05`",
            "dt = 0.05",
            "dt = = 0.05",
        ),
        case(
            "TOML syntax error",
            "unclosed array",
            "center = [-1.0, 0.0]",
            "center = [-1.0, 0.0",
        ),
        case(
            "unknown key (top level)",
            "`nmae = \"x\"`",
            "name = \"demo\"",
            "name = \"demo\"\nnmae = \"x\"",
        ),
        case(
            "unknown key (`[time]`)",
            "`step = 50` in `[time]`",
            "steps = 50",
            "steps = 50\nstep = 50",
        ),
        case(
            "unknown key (`[plant.actual]`)",
            "`gain = 0.8`",
            "velocity_gain = 0.8",
            "gain = 0.8",
        ),
        case(
            "unknown key (inline table)",
            "`pos` in a waypoint",
            "{ step = 30, position = [-2.0, 0.0] }",
            "{ step = 30, pos = [-2.0, 0.0] }",
        ),
        case(
            "unknown key (`[[run]]`)",
            "`stpe = 2` in a run",
            "kind = \"qp\"",
            "kind = \"qp\"\nstpe = 2",
        ),
        case(
            "key of another kind",
            "`horizon` in a `qp` run",
            "kind = \"qp\"",
            "kind = \"qp\"\nhorizon = 3",
        ),
        case(
            "wrong type",
            "`steps = \"50\"`",
            "steps = 50",
            "steps = \"50\"",
        ),
        case(
            "wrong type",
            "`radius = \"big\"`",
            "radius = 1.0",
            "radius = \"big\"",
        ),
        case("wrong type", "`steps = -1`", "steps = 50", "steps = -1"),
        case(
            "missing required key",
            "no `[time]` table",
            "[time]\ndt = 0.05\nsteps = 50\n",
            "",
        ),
        case(
            "missing required key",
            "no `dt` in `[time]`",
            "dt = 0.05\n",
            "",
        ),
        case(
            "missing required key",
            "no `kind` in a run",
            "kind = \"qp\"\n",
            "",
        ),
        case("`dt` ≤ 0", "`dt = 0.0`", "dt = 0.05", "dt = 0.0"),
        case("`dt` ≤ 0", "`dt = -0.05`", "dt = 0.05", "dt = -0.05"),
        case("non-finite number", "`dt = nan`", "dt = 0.05", "dt = nan"),
        case(
            "non-finite number",
            "`velocity_gain = inf`",
            "velocity_gain = 0.8",
            "velocity_gain = inf",
        ),
        case(
            "non-finite number",
            "`center = [-1.0, nan]`",
            "center = [-1.0, 0.0]",
            "center = [-1.0, nan]",
        ),
        case(
            "non-finite number",
            "`position = [-inf, 0.0]`",
            "position = [-2.0, 0.0]",
            "position = [-inf, 0.0]",
        ),
        case(
            "non-finite number",
            "`tolerance = inf`",
            "tolerance = 0.01",
            "tolerance = inf",
        ),
        case("`steps` = 0", "`steps = 0`", "steps = 50", "steps = 0"),
        case(
            "`steps` beyond the limit",
            "`steps = 1000001`",
            "steps = 50",
            "steps = 1000001",
        ),
        case(
            "waypoint step outside 1..N",
            "`step = 0`",
            "step = 10",
            "step = 0",
        ),
        case(
            "waypoint step outside 1..N",
            "`step = 51` (N = 50)",
            "step = 30",
            "step = 51",
        ),
        case(
            "duplicated waypoint step",
            "two waypoints at step 10",
            "step = 30",
            "step = 10",
        ),
        case("zero weight", "`r = 0.0`", "r = 0.1", "r = 0.0"),
        case(
            "negative weight",
            "`q = -10.0`",
            "q = 10.0\nr",
            "q = -10.0\nr",
        ),
        case(
            "negative weight",
            "`q = [10.0, -1.0]` (MPC)",
            "q = [10.0, 10.0]",
            "q = [10.0, -1.0]",
        ),
        case(
            "weight list of the wrong length",
            "`q = [10.0]` (MPC, 2 outputs)",
            "q = [10.0, 10.0]",
            "q = [10.0]",
        ),
        case(
            "`u_max` ≤ 0",
            "`u_max = 0.0` (initial input)",
            "u_max = 2.0\nwaypoints",
            "u_max = 0.0\nwaypoints",
        ),
        case(
            "`u_max` ≤ 0",
            "`u_max = -2.0` (MPC)",
            "10.0]\nu_max = 2.0",
            "10.0]\nu_max = -2.0",
        ),
        case(
            "`divergence_factor` ≤ 1",
            "`divergence_factor = 0.5`",
            "tolerance = 0.01",
            "tolerance = 0.01\ndivergence_factor = 0.5",
        ),
        case(
            "unknown law `kind`",
            "`kind = \"lqrr\"`",
            "kind = \"lqr\"",
            "kind = \"lqrr\"",
        ),
        case(
            "unknown option",
            "`solver = \"svd\"`",
            "kind = \"qp\"",
            "kind = \"qp\"\nsolver = \"svd\"",
        ),
        case(
            "duplicate run name",
            "two runs named `ilc-qp`",
            "name = \"ilc-lqr\"",
            "name = \"ilc-qp\"",
        ),
        case(
            "invalid name",
            "`name = \"my demo\"`",
            "name = \"demo\"",
            "name = \"my demo\"",
        ),
        case(
            "`input_limit` ≤ 0",
            "`input_limit = 0.0` on the actual plant",
            "velocity_gain = 0.8",
            "velocity_gain = 0.8\ninput_limit = 0.0",
        ),
        case(
            "`[guard] growth` ≤ 1",
            "`growth = 1.0`",
            "[stop]",
            "[guard]\ngrowth = 1.0\n\n[stop]",
        ),
        case(
            "`[guard] patience` < 1",
            "`patience = 0`",
            "[stop]",
            "[guard]\npatience = 0\n\n[stop]",
        ),
        case(
            "`[guard] max_input_change` ≤ 0",
            "`max_input_change = -0.5`",
            "[stop]",
            "[guard]\nmax_input_change = -0.5\n\n[stop]",
        ),
        case(
            "`[guard] max_input_change` per channel",
            "`max_input_change = [0.5, 0.5, 0.5]` (2 inputs)",
            "[stop]",
            "[guard]\nmax_input_change = [0.5, 0.5, 0.5]\n\n[stop]",
        ),
        case(
            "`[guard]` rule settings with the rule off",
            "`divergence = false`, `growth = 3.0`",
            "[stop]",
            "[guard]\ndivergence = false\ngrowth = 3.0\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: an empty range",
            "`mass = []`",
            "[stop]",
            "[uncertainty.ranges]\nmass = []\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: an inverted range",
            "`mass = [1.6, 1.0]`",
            "[stop]",
            "[uncertainty.ranges]\nmass = [1.6, 1.0]\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: a range on a key the plant lacks",
            "`stiffness = [0.0, 1.0]` on a double integrator",
            "[stop]",
            "[uncertainty.ranges]\nstiffness = [0.0, 1.0]\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: a range the plant refuses",
            "`damping = [-0.5, 0.5]`",
            "[stop]",
            "[uncertainty.ranges]\ndamping = [-0.5, 0.5]\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: a weight that is not proper",
            "`W(s) = s²/(s + 1)`",
            "[stop]",
            "[uncertainty.weight]\nnum = [1.0, 0.0, 0.0]\nden = [1.0, 1.0]\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: a weight that is not stable",
            "`W(s) = 0.1/(s − 1)`",
            "[stop]",
            "[uncertainty.weight]\nnum = [0.1]\nden = [1.0, -1.0]\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: a plant of the wrong dimensions",
            "a 1-input, 1-output plant in a 2-input set",
            "[stop]",
            "[[uncertainty.plant]]\nkind = \"state_space\"\ntime = \"continuous\"\na = [[0.0]]\nb = [[1.0]]\nc = [[1.0]]\n\n[stop]",
        ),
        case(
            "`[uncertainty]`: too small a grid",
            "`grid = 1`",
            "[stop]",
            "[uncertainty]\ngrid = 1\n\n[stop]",
        ),
        case(
            "the machine's limit in `[guard]`",
            "`input_limit = 2.0` under `[guard]` (it belongs to `[plant.actual]`)",
            "[stop]",
            "[guard]\ninput_limit = 2.0\n\n[stop]",
        ),
        case(
            "`input_limit` per channel",
            "`input_limit = [2.0, 2.0, 2.0]` (2 inputs)",
            "velocity_gain = 0.8",
            "velocity_gain = 0.8\ninput_limit = [2.0, 2.0, 2.0]",
        ),
        case(
            "constrained: `u_max` ≤ 0",
            "`u_max = 0.0`",
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"con\"\nkind = \"constrained\"\nu_max = 0.0",
        ),
        case(
            "constrained: no `u_max`",
            "`kind = \"constrained\"` alone",
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"con\"\nkind = \"constrained\"",
        ),
        case(
            "constrained: `du_max` without a previous sample",
            "`du_max = 0.5`, no `previous_input`",
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"con\"\nkind = \"constrained\"\nu_max = 2.0\ndu_max = 0.5",
        ),
        case(
            "constrained: `y_max` on a channel that does not exist",
            "`y_max = [1.5, 1.5, 1.5]` (2 outputs)",
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"con\"\nkind = \"constrained\"\nu_max = 2.0\ny_max = [1.5, 1.5, 1.5]",
        ),
        case(
            "constrained: `alpha` outside (0, 2]",
            "`alpha = 3.0`",
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"con\"\nkind = \"constrained\"\nu_max = 2.0\nalpha = 3.0",
        ),
        state(
            "matrix: A not square",
            "`a` of 2 rows × 3 columns",
            "a = [[0.0, 1.0], [0.0, 0.0]]\nb = [[0.0], [1.0]]",
            "a = [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]\nb = [[0.0], [1.0]]",
        ),
        state(
            "matrix: ragged rows",
            "`a = [[0.0, 1.0], [0.0]]`",
            "a = [[0.0, 1.0], [0.0, 0.0]]",
            "a = [[0.0, 1.0], [0.0]]",
        ),
        state(
            "matrix: B rows ≠ A rows",
            "`b` with 3 rows",
            "b = [[0.0], [1.0]]",
            "b = [[0.0], [1.0], [0.0]]",
        ),
        state(
            "matrix: C columns ≠ A rows",
            "`c = [[1.0, 0.0, 0.0]]`",
            "c = [[1.0, 0.0]]\n\n[plant.actual]",
            "c = [[1.0, 0.0, 0.0]]\n\n[plant.actual]",
        ),
        state(
            "matrix: D of the wrong size",
            "`d = [[0.0, 0.0]]` (1 input)",
            "c = [[1.0, 0.0]]\n\n[plant.actual]",
            "c = [[1.0, 0.0]]\nd = [[0.0, 0.0]]\n\n[plant.actual]",
        ),
        state(
            "matrix: non-finite entry",
            "`b = [[0.0], [nan]]`",
            "b = [[0.0], [1.0]]",
            "b = [[0.0], [nan]]",
        ),
        state(
            "nominal and actual sizes disagree",
            "actual plant with 2 inputs",
            "b = [[0.0], [1.2]]",
            "b = [[0.0, 0.0], [1.2, 1.0]]",
        ),
        csv(
            "reference CSV: non-numeric cell",
            "`0.2x` in row 3",
            "y\n0.1\n0.2x\n0.3\n",
        ),
        csv(
            "reference CSV: missing cell",
            "empty cell in row 3",
            "y,z\n0.1,1\n,1\n0.3,1\n",
        ),
        csv(
            "reference CSV: missing cell",
            "short row 3 (two columns)",
            "y,z\n0.1,1\n0.2\n0.3,1\n",
        ),
        csv(
            "reference CSV: non-finite cell",
            "`inf` in row 2",
            "y\ninf\n0.2\n0.3\n",
        ),
        csv(
            "reference CSV: wrong number of rows",
            "2 data rows, N = 3",
            "y\n0.1\n0.2\n",
        ),
        Case {
            csv: None,
            ..state("reference CSV: missing file", "no `ref.csv`", "", "")
        },
        case(
            "constant `initial_input` of the wrong length",
            "`kind = \"constant\"`, `value = [0.6, 0.6, 0.6]` (2 inputs)",
            "[initial_input]\nkind = \"collocation\"\nu_max = 2.0\nwaypoints = [\n  { step = 10, position = [-1.0, 1.0] },\n  { step = 30, position = [-2.0, 0.0] },\n]",
            "[initial_input]\nkind = \"constant\"\nvalue = [0.6, 0.6, 0.6]",
        ),
        feedback(
            "loop: improper controller",
            "controller `num = [1.0, 0.0, 0.0]`, `den = [1.0, 1.0]`",
            "[plant.nominal.controller]\nkind = \"pid\"\nkp = 1.0\nki = 1.0",
            "[plant.nominal.controller]\nkind = \"transfer_function\"\nnum = [1.0, 0.0, 0.0]\nden = [1.0, 1.0]",
        ),
        feedback(
            "loop: improper process",
            "process `num = [1.0, 0.0]`, `den = [1.0]`",
            "num = [1.0]\nden = [1.0, 1.0]",
            "num = [1.0, 0.0]\nden = [1.0]",
        ),
        feedback(
            "loop: zero leading denominator",
            "process `den = [0.0, 1.0, 1.0]`",
            "num = [1.0]\nden = [1.0, 1.0]",
            "num = [1.0]\nden = [0.0, 1.0, 1.0]",
        ),
        feedback(
            "loop: unstable in closed loop",
            "actual controller `kp = -5.0`",
            "[plant.actual.controller]\nkind = \"pid\"\nkp = 1.0",
            "[plant.actual.controller]\nkind = \"pid\"\nkp = -5.0",
        ),
        case(
            "`signal = \"reference\"` without a loop",
            "`signal = \"reference\"` on a double integrator",
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"ilc-qp\"\nkind = \"qp\"\nsignal = \"reference\"",
        ),
        Case {
            config: edit(
                &edit(
                    &edit(LOOP, "num = [1.0]\nden = [1.0, 1.0]", "num = [-1.0, 1.0]\nden = [1.0, 3.0, 2.0]"),
                    "num = [1.2]\nden = [1.0, 1.0]",
                    "num = [-1.2, 1.2]\nden = [1.0, 3.0, 2.0]",
                ),
                "kp = 1.0\nki = 1.0",
                "kp = 0.2\nki = 0.2",
            ),
            csv: Some(CSV.into()),
            ..case(
                "inverse of a non-minimum-phase G",
                "`learning = \"inverse\"`, process (1 − s)/((s + 1)(s + 2)) under a PI",
                "",
                "",
            )
        },
        Case {
            config: sweep("values = []\n"),
            ..case("sweep grid empty", "`values = []`", "", "")
        },
        Case {
            config: sweep("from = 2.0\nto = 1.0\nstep = 0.1\n"),
            ..case("sweep grid inverted", "`from = 2.0`, `to = 1.0`", "", "")
        },
        Case {
            config: sweep("from = 1.0\nto = 2.0\nstep = 0.0\n"),
            ..case("sweep step ≤ 0", "`step = 0.0`", "", "")
        },
        Case {
            config: sweep("from = 1.0\nto = 2.0\n"),
            ..case("sweep axis incomplete", "`from`, `to`, no `step`", "", "")
        },
        Case {
            setup: Some(|dir| std::fs::write(dir.join("blocker"), "a file").expect("write")),
            args: vec!["--out", "blocker/out"],
            located: false,
            ..case(
                "output folder cannot be written",
                "`--out blocker/out`, `blocker` a file",
                "",
                "",
            )
        },
        Case {
            setup: Some(|dir| {
                std::fs::create_dir_all(dir.join("out")).expect("mkdir");
                std::fs::write(dir.join("out/summary.json"), "{}").expect("write");
            }),
            located: false,
            ..case(
                "output folder exists",
                "`out/` from an earlier run, no `--force`/`--resume`",
                "",
                "",
            )
        },
        case(
            "noise: negative σ",
            "`measurement = -0.01`",
            "[[run]]",
            "[noise]\nmeasurement = -0.01\n\n[[run]]",
        ),
        case(
            "noise: no seeds",
            "`seeds = 0`",
            "[[run]]",
            "[noise]\nmeasurement = 0.01\nseeds = 0\n\n[[run]]",
        ),
        case(
            "noise: unknown key",
            "`sigma = 0.01`",
            "[[run]]",
            "[noise]\nsigma = 0.01\n\n[[run]]",
        ),
        Case {
            csv: Some("x,y\n0.0,0.0\n0.1,0.1\n0.2,0.2\n".into()),
            ..case(
                "disturbance CSV: wrong row count",
                "3 rows for `steps = 50`",
                "[[run]]",
                "[disturbance]\npath = \"ref.csv\"\n\n[[run]]",
            )
        },
        Case {
            csv: Some(format!("x\n{}", "0.0\n".repeat(50))),
            ..case(
                "disturbance CSV: wrong columns",
                "one column for two outputs",
                "[[run]]",
                "[disturbance]\npath = \"ref.csv\"\n\n[[run]]",
            )
        },
        unicycle(
            "unicycle: state of the wrong length",
            "`initial_state = [0.0, 0.0]`",
            "initial_state = [0.0, 0.0, 1.5707963267948966]",
            "initial_state = [0.0, 0.0]",
        ),
        unicycle(
            "unicycle: constant input of the wrong length",
            "`value = [0.6, 0.6, 0.6]`",
            "value = [0.6, 0.6]",
            "value = [0.6, 0.6, 0.6]",
        ),
        unicycle(
            "unicycle: gain not > 0",
            "`speed_gain = 0.0`",
            "speed_gain = 0.8",
            "speed_gain = 0.0",
        ),
        unicycle(
            "nonlinear nominal, linear actual",
            "actual `kind = \"double_integrator\"`",
            "kind = \"unicycle\"\nspeed_gain = 0.8\nturn_gain = 0.9",
            "kind = \"double_integrator\"",
        ),
        unicycle(
            "collocation on a nonlinear plant",
            "`[initial_input] kind = \"collocation\"`",
            "kind = \"constant\"\nvalue = [0.6, 0.6]",
            "kind = \"collocation\"\nwaypoints = []",
        ),
        unicycle(
            "MPC on a nonlinear plant",
            "`kind = \"mpc\"` on `unicycle`",
            "kind = \"newton\"",
            "kind = \"mpc\"",
        ),
        unicycle(
            "model-free gradient on a nonlinear plant",
            "`kind = \"gradient\"` on `unicycle`",
            "kind = \"newton\"",
            "kind = \"gradient\"",
        ),
        unicycle(
            "constrained with `du_max` on a nonlinear plant",
            "`du_max = 0.1` on `unicycle`",
            "kind = \"newton\"",
            "kind = \"constrained\"\nu_max = 1.0\ndu_max = 0.1\nprevious_input = \"free\"",
        ),
        case(
            "Newton on a linear plant",
            "`kind = \"newton\"` on `double_integrator`",
            "kind = \"qp\"",
            "kind = \"newton\"",
        ),
        case(
            "points: a step outside the trial",
            "`points = [{ step = 51, … }]` with `steps = 50`",
            "kind = \"circle\"\ncenter = [-1.0, 0.0]\nradius = 1.0",
            "kind = \"points\"\npoints = [{ step = 10, position = [-1.0, 1.0] }, { step = 51, position = [0.0, 0.0] }]",
        ),
        case(
            "points: two points at one step",
            "two `points` with `step = 10`",
            "kind = \"circle\"\ncenter = [-1.0, 0.0]\nradius = 1.0",
            "kind = \"points\"\npoints = [{ step = 10, position = [-1.0, 1.0] }, { step = 10, position = [0.0, 0.0] }]",
        ),
        case(
            "points: a law of whole trajectories",
            "`kind = \"lqr\"` on a points reference",
            "kind = \"circle\"\ncenter = [-1.0, 0.0]\nradius = 1.0",
            "kind = \"points\"\npoints = [{ step = 10, position = [-1.0, 1.0] }]",
        ),
        case(
            "`smoothness` on a trajectory",
            "`kind = \"norm_optimal\"`, `smoothness = 10.0` on a circle",
            "kind = \"qp\"",
            "kind = \"norm_optimal\"\nsmoothness = 10.0",
        ),
        Case {
            setup: Some(|dir: &Path| {
                let flat: String = std::iter::once("x,y\n".to_string())
                    .chain((1..=50).map(|k| format!("{},0.0\n", f64::from(k) / 50.0)))
                    .collect();
                std::fs::write(dir.join("flat.csv"), flat).expect("write flat.csv");
            }),
            ..case(
                "basis: zero on every training reference",
                "`bases = [\"velocity\"]`, a reference whose y never moves",
                "kind = \"qp\"",
                "kind = \"basis\"\nbases = [\"velocity\"]\nreferences = [\"flat.csv\"]",
            )
        },
        Case {
            setup: Some(|dir: &Path| {
                let ff = r#"{"labels": ["acceleration[0]"], "spec": {"bases": [{"derivative": "acceleration"}], "dt": 0.05, "inputs": 1, "outputs": 1}, "theta": [1.0]}"#;
                std::fs::write(dir.join("ff.json"), ff).expect("write ff.json");
            }),
            ..case(
                "feedforward of another plant",
                "`[initial_input] kind = \"feedforward\"`, a file of a 1-input plant",
                "kind = \"collocation\"\nu_max = 2.0\nwaypoints = [\n  { step = 10, position = [-1.0, 1.0] },\n  { step = 30, position = [-2.0, 0.0] },\n]",
                "kind = \"feedforward\"\npath = \"ff.json\"",
            )
        },
        case(
            "gain schedule: non-positive a",
            "`gain_schedule = { kind = \"harmonic\", a = 0.0, b = 1.0 }`",
            "kind = \"qp\"",
            "kind = \"qp\"\ngain_schedule = { kind = \"harmonic\", a = 0.0, b = 1.0 }",
        ),
        case(
            "gain schedule: non-positive b",
            "`gain_schedule = { kind = \"harmonic\", a = 1.0, b = -1.0 }`",
            "kind = \"qp\"",
            "kind = \"qp\"\ngain_schedule = { kind = \"harmonic\", a = 1.0, b = -1.0 }",
        ),
        case(
            "gain schedule: non-positive noise-floor factor",
            "`gain_schedule = { kind = \"noise_floor\", factor = 0.0 }`",
            "kind = \"qp\"",
            "kind = \"qp\"\ngain_schedule = { kind = \"noise_floor\", factor = 0.0 }",
        ),
        case(
            "gain schedule: unknown key",
            "`gain_schedule = { kind = \"noise_floor\", facotr = 3.0 }`",
            "kind = \"qp\"",
            "kind = \"qp\"\ngain_schedule = { kind = \"noise_floor\", facotr = 3.0 }",
        ),
        case(
            "Kalman ILC: too few trials to estimate σ",
            "`kind = \"kalman\"`, no `sigma`, `repeats = 1`",
            "kind = \"qp\"",
            "kind = \"kalman\"\nrepeats = 1",
        ),
        case(
            "Kalman ILC: σ given and estimated",
            "`kind = \"kalman\"`, `sigma = 0.01`, `repeats = 5`",
            "kind = \"qp\"",
            "kind = \"kalman\"\nsigma = 0.01\nrepeats = 5",
        ),
        unicycle(
            "Newton: negative damping",
            "`kind = \"newton\"`, `damping = -1e-3`",
            "kind = \"newton\"",
            "kind = \"newton\"\ndamping = -1e-3",
        ),
        unicycle(
            "Newton: backtrack without damping",
            "`kind = \"newton\"`, `backtrack = true`",
            "kind = \"newton\"",
            "kind = \"newton\"\nbacktrack = true",
        ),
        Case {
            args: vec!["--set", "time.dt=-1"],
            ..case("`--set` value invalid", "`--set time.dt=-1`", "", "")
        },
    ]
}

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|")
}

fn doc_path() -> PathBuf {
    workspace().join("docs/errors.md")
}

const BEGIN: &str = "<!-- BEGIN GENERATED by crates/ilc-run/tests/errors.rs -->";
const END: &str = "<!-- END GENERATED -->";

#[test]
fn every_bad_input_exits_2_with_its_message_and_the_doc_is_current() {
    let mut table =
        String::from("| class | input | what the user sees (stderr) |\n|---|---|---|\n");
    let mut failures = Vec::new();
    for c in cases() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let dir = tmp.path();
        std::fs::write(dir.join("bad.toml"), &c.config).expect("write config");
        if let Some(text) = &c.csv {
            std::fs::write(dir.join("ref.csv"), text).expect("write csv");
        }
        if let Some(f) = c.setup {
            f(dir);
        }
        let mut args = vec!["run", "bad.toml", "--no-plots"];
        if !c.args.contains(&"--out") {
            args.extend(["--out", "out"]);
        }
        args.extend(c.args.iter().copied());
        let before: Vec<_> = list(dir);
        let o = ilc(dir, &args);
        let stderr = String::from_utf8_lossy(&o.stderr).trim_end().to_string();
        let what = format!("{} ({})", c.class, c.input);
        if o.status.code() != Some(2) {
            failures.push(format!(
                "{what}: exit {:?}, stderr {stderr}",
                o.status.code()
            ));
        }
        if list(dir) != before {
            failures.push(format!("{what}: something was written"));
        }
        if !o.stdout.is_empty() {
            failures.push(format!("{what}: stdout not empty"));
        }
        if stderr.lines().count() != 1 || !stderr.starts_with("error: ") {
            failures.push(format!("{what}: not one `error:` line: {stderr}"));
        }
        if c.located {
            // bad.toml:LINE:COL: key: message
            let rest = stderr.strip_prefix("error: bad.toml:").unwrap_or("");
            let mut parts = rest.splitn(3, ':');
            let line = parts.next().and_then(|s| s.parse::<usize>().ok());
            let col = parts.next().and_then(|s| s.parse::<usize>().ok());
            let tail = parts.next().unwrap_or("");
            let key_and_msg = tail.trim_start().split_once(": ");
            if line.is_none() || col.is_none() || key_and_msg.is_none() {
                failures.push(format!(
                    "{what}: not `bad.toml:line:col: key: message`: {stderr}"
                ));
            }
        }
        let _ = writeln_row(&mut table, c.class, c.input, &stderr);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let path = doc_path();
    let doc = std::fs::read_to_string(&path).unwrap_or_default();
    let (Some(a), Some(b)) = (doc.find(BEGIN), doc.find(END)) else {
        panic!("{} lacks the generated-table markers", path.display());
    };
    let fresh = format!("{}{BEGIN}\n\n{table}\n{}", &doc[..a], &doc[b..]);
    if std::env::var_os("ILC_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(&path, &fresh).expect("write docs/errors.md");
    } else {
        assert!(
            fresh == doc,
            "docs/errors.md is stale: run `ILC_BLESS=1 cargo test -p ilc-run --test errors`"
        );
    }
}

fn writeln_row(table: &mut String, class: &str, input: &str, stderr: &str) -> std::fmt::Result {
    use std::fmt::Write as _;
    writeln!(
        table,
        "| {} | {} | {} |",
        md_escape(class),
        md_escape(input),
        md_escape(stderr)
    )
}

fn list(dir: &Path) -> Vec<(PathBuf, u64)> {
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p.clone());
            }
            let len = e.metadata().map(|m| m.len()).unwrap_or(0);
            v.push((p, len));
        }
    }
    v.sort();
    v
}
