"""The MuJoCo robot of crates/ilc-py/examples (mujoco_robot.xml, mujoco_robot.py) as a plant for
the learning laws: the short version of the example, against closed forms computed here.

Per axis the robot is ṗ = v, M v̇ = f − c v − friction, τ ḟ = u − f with M = 1.25 kg,
c = 0.2 N·s/m, τ = 0.01 s, dry friction F_c = 0.05 N, |u| ≤ 40 N, simulated at 1 ms and
sampled every dt = 0.05 s. Skipped without the ``mujoco`` package (``pip install mujoco``);
the ``ilc learn`` test needs the CLI in ``ILC_BIN`` (``cargo build --release -p ilc-run``).
"""
import importlib
import importlib.util
import os
import pathlib

import numpy as np
import pytest

import ilc

try:
    importlib.import_module("mujoco")
except ImportError as e:  # not installed (ModuleNotFoundError) or not loadable here
    pytest.skip(f"the MuJoCo robot needs the mujoco package (pip install mujoco): {e}", allow_module_level=True)

ROOT = pathlib.Path(__file__).resolve().parents[3]
CONFIG = ROOT / "configs" / "robot-mujoco.toml"
N, DT = 200, 0.05
M, C, TAU, FC, H = 1.25, 0.2, 0.01, 0.05, 0.001


def load_example():
    spec = importlib.util.spec_from_file_location("mujoco_robot", ROOT / "crates" / "ilc-py" / "examples" / "mujoco_robot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ex = load_example()


def step_response(t, u, tau=TAU):
    """p(t) of ṗ = v, M v̇ = f − c v, τ ḟ = u − f from rest under a constant u (closed form)."""
    a, b = C / M, 1.0 / tau
    return (u / M) * (
        t / a - (1 - np.exp(-a * t)) / a**2 - ((1 - np.exp(-a * t)) / a - (1 - np.exp(-b * t)) / b) / (b - a)
    )


def step_response_coulomb(t, u, tau=TAU, fc=FC):
    """The same with ideal Coulomb friction fc, u > fc: the body sticks until f = fc (at
    t* = −τ ln(1 − fc/u)); after it the net force f − fc = (u − fc)(1 − e^{−(t − t*)/τ}) is the lag's
    response to a step of u − fc at t*, and v > 0 from there on (the net force never falls)."""
    t_stick = -tau * np.log(1 - fc / u)
    return np.where(t > t_stick, step_response(np.clip(t - t_stick, 0, None), u - fc, tau), 0.0)


def test_zero_input_stays_at_rest():
    robot = ex.MujocoRobot()
    y = robot(np.zeros((N, 2)))
    assert y.shape == (N, 2)
    assert np.all(y == 0.0)
    assert robot.trials == 1 and robot.max_abs_input == 0.0 and robot.clamped_trials == 0


def test_a_constant_force_follows_the_closed_form():
    """1 N on x for 10 s. The 1 ms Euler step shifts the response by about a physics step: the
    bound is the distance covered in one step, H·max v. MuJoCo's friction takes what Coulomb
    friction does (within the same bound), and y stays at 0 (the axes are decoupled)."""
    t = np.arange(1, N + 1) * DT
    u = np.zeros((N, 2))
    u[:, 0] = 1.0
    v_max = 1.0 / C  # the terminal speed u/c bounds v
    frictionless = ex.MujocoRobot(frictionloss=0.0)(u)
    assert np.all(frictionless[:, 1] == 0.0)
    assert np.max(np.abs(frictionless[:, 0] - step_response(t, 1.0))) <= H * v_max
    with_friction = ex.MujocoRobot()(u)
    assert np.all(with_friction[:, 1] == 0.0)
    want = step_response_coulomb(t, 1.0)
    assert np.max(np.abs(with_friction[:, 0] - want)) <= H * v_max
    # The friction's share is real (1.25 m after 10 s) and MuJoCo's is Coulomb's to 1e-3 of it.
    lost = frictionless[:, 0] - with_friction[:, 0]
    assert lost[-1] == pytest.approx(step_response(t, 1.0)[-1] - want[-1], rel=1e-3)
    assert lost[-1] > 1.2


def test_rk4_is_the_ode_and_below_the_friction_the_robot_barely_creeps():
    """Under RK4 the frictionless model is the ODE to rounding; a force below F_c moves the
    body by less than a millimetre in 10 s (MuJoCo's dry friction is a soft constraint: it
    creeps, where Coulomb friction would hold it exactly)."""
    t = np.arange(1, N + 1) * DT
    u = np.zeros((N, 2))
    u[:, 0] = 1.0
    y = ex.MujocoRobot(frictionloss=0.0, integrator="RK4")(u)
    assert np.max(np.abs(y[:, 0] - step_response(t, 1.0))) <= 1e-9
    u[:, 0] = 0.8 * FC
    assert np.max(np.abs(ex.MujocoRobot()(u))) < 1e-3


def test_the_actuator_clamps_at_its_limit():
    robot = ex.MujocoRobot()
    u = np.zeros((N, 2))
    u[:40, 1] = -100.0
    y_over = robot(u)
    u[:40, 1] = -40.0
    np.testing.assert_array_equal(robot(u), y_over)
    assert robot.trials == 2 and robot.clamped_trials == 1 and robot.max_abs_input == 100.0


def test_the_spec_twin_reproduces_robot_lag():
    """τ = 0.02, no friction, no limit, RK4: shared/spec/real-machines.md §1's robot-lag, whose
    ILC-QP errors are given there: 10.982385, 6.032246, 3.890902, 73.27883 (diverges after a good
    start)."""
    nominal = ilc.Nominal.from_config(str(CONFIG))
    twin = ex.MujocoRobot(tau=0.02, frictionloss=0.0, integrator="RK4", ctrl_limit=float("inf"))
    # The spec's unguarded sequence (no limit on the twin).
    row = ex.drive("qp", {}, nominal, twin, iterations=3, guard=False)
    np.testing.assert_allclose(row["error_norms"], [10.982385, 6.032246, 3.890902, 73.27883], rtol=1e-6)


def test_norm_optimal_learns_the_robot_tenfold_in_ten_iterations():
    nominal = ilc.Nominal.from_config(str(CONFIG))
    robot = ex.MujocoRobot()
    row = ex.drive("norm_optimal", ex.KEYS["norm_optimal"], nominal, robot, iterations=10)
    e = row["error_norms"]
    assert len(e) <= 11 and row["trials"] == robot.trials == len(e)
    assert e[-1] <= e[0] / 10, e
    assert all(b < a for a, b in zip(e, e[1:])), e  # monotone on this machine
    assert row["max_abs_input"] <= 40.0 and row["clamped_trials"] == 0


def test_the_quick_loop():
    """The CI version of ``loop``, guarded as a machine is: ILC-QP is not robust to the lag
    (best at k = 1, then above ‖e₀‖ and growing): the guard stops it (``diverging``), hands
    back u_1, and never lets an input beyond ±40 N reach the robot (unguarded, ILC-QP asks
    for thousands of newtons); norm-optimal and the D² law improve."""
    rows = ex.run_loop(ex.QUICK_KINDS, ex.QUICK_ITERATIONS, CONFIG)
    by_kind = {r["kind"]: r for r in rows}
    assert list(by_kind) == list(ex.QUICK_KINDS)
    for r in rows:
        assert r["status"] in ("max_iterations", "converged", "diverged", "diverging", "stalled")
        assert r["trials"] == len(r["error_norms"]) and r["ms_per_trial"] > 0
    qp = by_kind["qp"]["error_norms"]
    assert by_kind["qp"]["best_iteration"] == 1 and max(qp) > qp[0]
    assert by_kind["qp"]["status"] == "diverging" and by_kind["qp"]["hands_back"] == 1
    assert by_kind["qp"]["guard_clipped"] > 0
    for r in rows:
        assert r["max_abs_input"] <= 40.0 and r["clamped_trials"] == 0, r["kind"]
    raw = ex.run_loop(["qp"], ex.QUICK_ITERATIONS, CONFIG, guard=False)[0]
    assert raw["max_abs_input"] > 40.0 and raw["clamped_trials"] > 0
    for kind in ("norm_optimal", "filter"):
        e = by_kind[kind]["error_norms"]
        assert e[-1] < e[0] / 10, (kind, e)


def test_a_non_finite_input_is_refused_and_the_loop_surfaces_it():
    robot = ex.MujocoRobot()
    u = np.zeros((N, 2))
    u[7, 1] = np.nan
    with pytest.raises(ex.NonFiniteInput, match=r"input u\[7, 1\] = nan is not finite"):
        robot(u)
    assert robot.trials == 0
    nominal = ilc.Nominal.from_config(str(CONFIG))
    u0 = nominal.u0.copy()
    u0[3, 0] = np.inf
    # The loop refuses it before the robot sees it, guarded or not (issue 32: strict signals).
    for guard in (True, False):
        with pytest.raises(ValueError, match=r"u0: entry \[3, 0\] \(time step 3, channel 0\) is inf"):
            ilc.TrialLoop(max_iterations=3, guard=guard).run(ilc.law("qp", nominal), plant=robot, reference=nominal.reference, u0=u0)
        assert robot.trials == 0


def test_measurement_noise_is_off_by_default_and_seeded():
    u = np.ones((N, 2))
    clean = ex.MujocoRobot()(u)
    a, b = ex.MujocoRobot(noise_std=1e-3, seed=1)(u), ex.MujocoRobot(noise_std=1e-3, seed=1)(u)
    np.testing.assert_array_equal(a, b)
    assert 0.5e-3 < np.std(a - clean) < 2e-3


def test_the_configs_runs_are_the_examples_keys():
    tomllib = pytest.importorskip("tomllib", reason="tomllib is Python >= 3.11")
    runs = tomllib.loads(CONFIG.read_text())["run"]
    for run in runs:
        keys = {k: v for k, v in run.items() if k not in ("name", "kind")}
        assert keys == ex.KEYS[run["kind"]], run["name"]
    assert {run["kind"] for run in runs} == set(ex.KEYS) - {"newton"}


ILC_BIN = os.environ.get("ILC_BIN")


@pytest.mark.skipif(not (ILC_BIN and pathlib.Path(ILC_BIN).is_file()), reason="set ILC_BIN to the ilc binary (cargo build --release -p ilc-run)")
@pytest.mark.parametrize("run,kind,iterations", [("norm-optimal", "norm_optimal", 3), ("ilc-mf", "gradient", 2)])
def test_learn_mode_is_the_trial_loop(tmp_path, run, kind, iterations):
    """``learn`` plays the machine of an ``ilc learn`` folder (the gradient's probes included):
    the folder's error history is the one ``ilc.TrialLoop`` gets on the same robot."""
    folder = tmp_path / run
    records = ex.learn(folder, ILC_BIN, iterations, init=run, config=CONFIG, echo=lambda _: None)
    probes = sum(r["probe"] for r in records)
    assert records[-1]["iteration"] == iterations
    assert probes == (iterations if kind == "gradient" else 0)
    assert len(records) == iterations + 1 + probes
    assert records[-1]["status"] == ("awaiting_probe" if kind == "gradient" else "awaiting_output")
    nominal = ilc.Nominal.from_config(str(CONFIG))
    row = ex.drive(kind, ex.KEYS[kind], nominal, ex.MujocoRobot(), iterations)
    folder_errors = [r["error"] for r in records if not r["probe"]]
    np.testing.assert_allclose(folder_errors, row["error_norms"], rtol=1e-12, atol=0)


def test_basis_feedforward_on_the_mujoco_robot(tmp_path):
    """Basis feedforward learned on the MuJoCo robot along the three training paths in turn
    (30 trials, ``law.update``), then applied to the test paths it never drove. The robot's
    inverse is u = c v + (M + τc) a + τM j + F_c sign(v) = 0.2 v + 1.252 a + 0.0125 j + 0.05
    sign(v); the ZOH adds M·dt/2 = 0.03125 to the jerk term. Without the ``coulomb`` basis the
    dry friction (a quarter of the peak force on these slow paths) throws θ off: the robot
    sticks at every start."""
    import json

    nominal = ilc.Nominal.from_config(str(CONFIG))
    data = ROOT / "configs" / "data"
    train = [data / f"{n}.csv" for n in ("train-circle", "train-eight", "train-line")]
    refs = [np.loadtxt(p, delimiter=",", skiprows=1) for p in train]

    def learn(bases):
        law = ilc.law("basis", nominal, bases=bases, references=[str(p) for p in train])
        robot, u, errors = ex.MujocoRobot(), np.zeros((N, 2)), []
        for k in range(30):
            y = robot(u)
            errors.append(float(np.linalg.norm(refs[k % 3] - y)))
            u = law.update(u, y, refs[k % 3])
        return json.loads(law.report_json())["feedforward"], errors

    without, errors_without = learn(["velocity", "acceleration", "jerk"])
    learned, errors = learn(["velocity", "acceleration", "jerk", "coulomb"])
    theta = learned["theta"]
    print("θ on MuJoCo without coulomb:", dict(zip(without["labels"], np.round(without["theta"], 4))), errors_without[-3:])
    print("θ on MuJoCo:", dict(zip(learned["labels"], np.round(theta, 4))), errors[-3:])
    for axis in range(2):
        assert abs(theta[axis] - C) < 0.01, theta
        assert abs(theta[2 + axis] - (M + TAU * C)) < 0.03, theta
        assert abs(theta[4 + axis] - (TAU * M + M * DT / 2)) < 0.01, theta
        assert abs(theta[6 + axis] - FC) < 0.005, theta
    assert max(errors[-3:]) < 0.02 * min(errors_without[-3:])
    ff = tmp_path / "mujoco-feedforward.json"
    ff.write_text(json.dumps(learned))
    head = (ROOT / "configs" / "robot-lag-feedforward.toml").read_text().split("[[run]]")[0]
    ratios = {}
    for name in ("test-ellipse", "test-sbend", "test-rose"):
        e = []
        for path in (ff, data / "nominal-feedforward.json"):
            config = tmp_path / f"{name}.toml"
            text = head.replace("data/test-ellipse.csv", str(data / f"{name}.csv")).replace(
                "data/robot-lag-feedforward.json", str(path)
            )
            config.write_text(text + '[[run]]\nname = "feedforward"\nkind = "qp"\n')
            u0 = ilc.Nominal.from_config(str(config)).u0
            r = np.loadtxt(data / f"{name}.csv", delimiter=",", skiprows=1)
            e.append(float(np.linalg.norm(r - ex.MujocoRobot()(u0))))
        ratios[name] = (e[0], e[1], e[1] / e[0])
    print("on the test paths (learned, u = a, ratio):", ratios)
    # ≥ 100× on the ellipse and the S-bend (139×, 147×); the rose reverses direction most, and
    # each reversal sticks for a moment (stick-slip the sign basis cannot time): 43×.
    assert ratios["test-ellipse"][2] >= 100 and ratios["test-sbend"][2] >= 100, ratios
    assert ratios["test-rose"][2] >= 30, ratios
