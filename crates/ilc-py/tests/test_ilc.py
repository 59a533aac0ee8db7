"""Tests of the Python package against closed forms and the runner's own results.

The seed's plants: nominal and actual planar double integrators with velocity gains 1 and
0.8, so G_actual = 0.8 G_nominal and ILC-QP (gain 1) shrinks the error by |1 - 0.8| = 0.2
exactly at every iteration: ||e_k|| = 0.2^k ||e_0||.
"""
import json
import math
import pathlib

import numpy as np
import pytest

import ilc

ROOT = pathlib.Path(__file__).resolve().parents[3]
SEED = ROOT / "configs" / "seed.toml"
N, DT = 200, 0.05


def seed_models():
    nominal = ilc.StateSpace.double_integrator_2d(1.0).discretize(DT)
    actual = ilc.StateSpace.double_integrator_2d(0.8).discretize(DT)
    return nominal, actual


def circle(first_step):
    t = (np.arange(N) + first_step) * DT
    th = 2 * math.pi * t / (N * DT)
    return np.column_stack([np.cos(th) - 2.0, np.sin(th)])


def by_name(summary, name):
    return next(r for r in summary["runs"] if r["name"] == name)


def test_the_seed_from_python():
    s = ilc.run(SEED)
    assert s["runs"][1]["iterations"] == 4
    qp = by_name(s, "ilc-qp")
    assert qp["status"] == "converged"
    e = qp["error_norms"]
    for k, v in enumerate(e):
        assert v == pytest.approx(0.2**k * e[0], rel=1e-9)
    assert s["contraction"]["norm"] == pytest.approx(0.2, abs=1e-9)
    # The other laws of Table 1 end as the runner says they do.
    assert by_name(s, "ilc-pd")["status"] == "converged"
    assert by_name(s, "ilc-mf")["status"] == "max_iterations"
    assert by_name(s, "mpc")["status"] == "no_learning"


def test_run_with_out_writes_the_same_summary(tmp_path):
    s = ilc.run(str(SEED), out=tmp_path / "seed")
    written = json.loads((tmp_path / "seed" / "summary.json").read_text())
    assert [r["error_norms"] for r in s["runs"]] == [r["error_norms"] for r in written["runs"]]
    assert (tmp_path / "seed" / "ilc-qp" / "history.csv").is_file()
    with pytest.raises(ValueError, match="already exists and is not empty"):
        ilc.run(SEED, out=tmp_path / "seed")


def test_lift_is_the_markov_parameters():
    nominal, _ = seed_models()
    G, d = ilc.lift(nominal, 5)
    assert G.shape == (10, 10) and d.shape == (10,)
    assert np.all(d == 0.0)
    # Position after ZOH of a double integrator: C A^k B = (k + 1/2) dt^2, block-lower
    # Toeplitz, one block per (output step, input step), relative degree 1.
    for i in range(5):
        for j in range(5):
            block = G[2 * i : 2 * i + 2, 2 * j : 2 * j + 2]
            want = (i - j + 0.5) * DT**2 if i >= j else 0.0
            assert block == pytest.approx(np.eye(2) * want, abs=1e-15)


def qp_loop(plant):
    nominal, _ = seed_models()
    nom = ilc.Nominal(nominal, N)
    law = ilc.law("qp", nom)
    r = circle(nom.first_output_step)
    out = ilc.TrialLoop(tolerance=1e-10, max_iterations=8).run(
        law, plant=plant, reference=r, u0=np.zeros((N, 2))
    )
    return out


def test_a_python_callable_plant_reproduces_ilc_run(tmp_path):
    """The seed's ILC-QP and ILC-LQR runs again, from Python, on a Python callable that plays
    the actual plant: the error histories of ``ilc run`` (its u_0 and reference from the
    files it writes)."""
    s = ilc.run(SEED, out=tmp_path / "seed")
    u0 = np.load(tmp_path / "seed" / "u0.npy")
    r = np.load(tmp_path / "seed" / "y_ref.npy")
    nominal, actual = seed_models()
    nom = ilc.Nominal(nominal, N)
    for name, law, cap in [
        ("ilc-qp", ilc.law("qp", nom), 100),
        ("ilc-lqr", ilc.law("lqr", nom, q=10.0, r=0.1), 1000),
        ("ilc-pd", ilc.law("filter", nom, learning="d2", gamma=1.0, q_filter="none"), 100),
    ]:
        sim = ilc.simulate_plant(actual, N)
        calls = []

        def machine(u):
            calls.append(u.shape)
            return sim(u)

        out = ilc.TrialLoop(tolerance=0.01, max_iterations=cap).run(
            law, plant=machine, reference=r, u0=u0
        )
        want = by_name(s, name)
        assert out["status"] == want["status"] == "converged"
        np.testing.assert_allclose(out["error_norms"], want["error_norms"], rtol=0, atol=1e-12)
        assert calls == [(N, 2)] * want["trials"]


def test_the_constrained_law_from_python_is_the_runners(tmp_path):
    """A constrained [[run]] added to the seed, run by ``ilc.run``, and the same law from
    Python on a callable plant: the same error history, and every input within |u| <= 2."""
    config = tmp_path / "seed-con.toml"
    config.write_text(
        SEED.read_text()
        + '\n[[run]]\nname = "con"\nkind = "constrained"\nq = 1.0\nr = 1e-6\nalpha = 2.0\nu_max = 2.0\nmax_iterations = 20\n'
    )
    s = ilc.run(config, out=tmp_path / "out")
    want = by_name(s, "con")
    u0 = np.load(tmp_path / "out" / "u0.npy")
    r = np.load(tmp_path / "out" / "y_ref.npy")
    nominal, actual = seed_models()
    law = ilc.law("constrained", ilc.Nominal(nominal, N), q=1.0, r=1e-6, alpha=2.0, u_max=2.0)
    sim = ilc.simulate_plant(actual, N)
    inputs = []

    def machine(u):
        inputs.append(np.abs(u).max())
        return sim(u)

    out = ilc.TrialLoop(tolerance=0.01, max_iterations=20).run(law, plant=machine, reference=r, u0=u0)
    assert out["status"] == want["status"]
    np.testing.assert_allclose(out["error_norms"], want["error_norms"], rtol=0, atol=1e-12)
    assert max(inputs[1:]) <= 2.0 + 1e-9
    with pytest.raises(ValueError, match="u_max: missing: required for kind `constrained`"):
        ilc.law("constrained", ilc.Nominal(nominal, N))
    with pytest.raises(ValueError, match=r"u_max\[1\]: must be > 0, got -1"):
        ilc.law("constrained", ilc.Nominal(nominal, N), u_max=[2.0, -1.0])


def test_a_numpy_plant_follows_the_closed_form():
    """y = G u + d computed by numpy from ilc.lift: ||e_k|| = 0.2^k ||e_0|| (to the rounding
    that the inverse of the double integrator's G amplifies, ~1e-8 relative)."""
    _, actual = seed_models()
    G, d = ilc.lift(actual, N)
    py = qp_loop(lambda u: (G @ u.ravel() + d).reshape(N, 2))
    assert py["status"] == "max_iterations" and len(py["error_norms"]) == 9
    e0 = py["error_norms"][0]
    for k, v in enumerate(py["error_norms"]):
        assert v == pytest.approx(0.2**k * e0, rel=1e-6)
    assert py["trials"] == 9
    assert py["u"].shape == (N, 2) and py["y"].shape == (N, 2)


def test_update_by_hand_is_the_loop():
    nominal, actual = seed_models()
    nom = ilc.Nominal(nominal, N)
    r = circle(nom.first_output_step)
    plant = ilc.simulate_plant(actual, N)
    loop = ilc.TrialLoop(tolerance=0.0, max_iterations=5).run(
        ilc.law("lqr", nom, q=10.0, r=0.1), plant=plant, reference=r, u0=np.zeros((N, 2))
    )
    law = ilc.law("lqr", nom, q=10.0, r=0.1)
    u = np.zeros((N, 2))
    errors = []
    for _ in range(6):
        y = plant(u)
        errors.append(np.linalg.norm(r - y))
        u = law.update(u, y, r)
    assert law.iteration == 6
    np.testing.assert_allclose(errors, loop["error_norms"], rtol=1e-12)
    assert errors[-1] < errors[0]


def test_the_model_free_gradient_runs_its_probes_on_the_callable():
    nominal, actual = seed_models()
    nom = ilc.Nominal(nominal, N)
    sim = ilc.simulate_plant(actual, N)
    out = ilc.TrialLoop(tolerance=0.0, max_iterations=10).run(
        ilc.law("gradient", nom), plant=sim, reference=circle(1), u0=np.zeros((N, 2))
    )
    # One extra (time-reversed) trial per update.
    assert out["iterations"] == 10 and out["trials"] == 21 == sim.trials
    assert out["error_norms"][-1] < out["error_norms"][0]
    law = ilc.law("gradient", nom)
    y = sim(np.zeros((N, 2)))
    with pytest.raises(ValueError, match="pass plant=callable"):
        law.update(np.zeros((N, 2)), y, circle(1))
    u1 = law.update(np.zeros((N, 2)), y, circle(1), plant=sim)
    assert u1.shape == (N, 2)


def test_bad_inputs_raise_value_error_with_the_message(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        ilc.run(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text(SEED.read_text().replace("steps = 200", "steps = -3"))
    with pytest.raises(ValueError, match=r"bad\.toml:7:9: time\.steps: invalid value: integer `-3`, expected usize"):
        ilc.run(bad)
    nominal, _ = seed_models()
    nom = ilc.Nominal(nominal, N)
    with pytest.raises(ValueError, match="law \"nope\": kind: unknown variant `nope`"):
        ilc.law("nope", nom)
    with pytest.raises(ValueError, match="gain: must be > 0, got -1"):
        ilc.law("qp", nom, gain=-1.0)
    with pytest.raises(ValueError, match="gian: not a key of kind `qp`"):
        ilc.law("qp", nom, gian=0.5)
    # A [[run]] key around the law (its stopping rules) belongs to the trial loop.
    with pytest.raises(ValueError, match="max_iterations: a key of the \\[\\[run\\]\\] table around the law"):
        ilc.law("qp", nom, max_iterations=5)
    with pytest.raises(ValueError, match="needs `step = \"fixed\"`"):
        ilc.law("gradient", nom, model="nominal")
    with pytest.raises(ValueError, match="A"):
        ilc.StateSpace([[1.0, 0.0]], [[1.0]], [[1.0]])
    with pytest.raises(ValueError, match="not finite"):
        ilc.StateSpace([[float("nan")]], [[1.0]], [[1.0]], dt=0.1)
    with pytest.raises(ValueError, match="dt"):
        ilc.StateSpace([[1.0]], [[1.0]], [[1.0]], dt=-1.0)


def test_arrays_of_the_wrong_shape_are_refused():
    nominal, actual = seed_models()
    nom = ilc.Nominal(nominal, N)
    law = ilc.law("qp", nom)
    r = circle(1)
    u = np.zeros((N, 2))
    with pytest.raises(ValueError, match=r"u: shape \(199, 2\), expected \(200, 2\) — time-major, one row per step — or \(400,\)"):
        law.update(np.zeros((N - 1, 2)), r, r)
    with pytest.raises(ValueError, match=r"y: shape \(200, 3\)"):
        law.update(u, np.zeros((N, 3)), r)
    with pytest.raises(ValueError, match=r"reference: shape \(400, 1\)"):
        law.update(u, r, np.zeros((2 * N, 1)))
    # Flat vectors, lists and Fortran-ordered or strided arrays are read too (in C order).
    y = r + 0.01
    a = law.update(u.ravel(), y.ravel().tolist(), np.asfortranarray(r))
    b = ilc.law("qp", nom).update(u, y, r)
    c = ilc.law("qp", nom).update(np.zeros((N, 4))[:, ::2], y, r)
    assert np.abs(b).max() > 0
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(c, b)
    with pytest.raises(ValueError, match=r"^plant output: shape \(3,\), expected \(200, 2\) — time-major, one row per step — or \(400,\) \(y\[k\] is the output at step k \+ first_output_step"):
        ilc.TrialLoop().run(law, plant=lambda u: np.zeros(3), reference=r, u0=u)


def test_an_exception_in_the_plant_is_reraised():
    nominal, _ = seed_models()
    nom = ilc.Nominal(nominal, N)

    def machine(u):
        raise RuntimeError("limit switch hit")

    with pytest.raises(RuntimeError, match="limit switch hit"):
        ilc.TrialLoop().run(ilc.law("qp", nom), plant=machine, reference=circle(1), u0=np.zeros((N, 2)))


def test_the_quickstart_prints_table_1(tmp_path):
    import subprocess
    import sys

    script = ROOT / "crates" / "ilc-py" / "examples" / "quickstart.py"
    out = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, check=True
    ).stdout
    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:6]}
    assert rows["ilc-qp"][1:4] == ["qp", "converged", "4"]
    assert rows["ilc-pd"][1:4] == ["filter", "converged", "4"]
    assert rows["ilc-lqr"][1:4] == ["lqr", "converged", "100"]
    assert rows["mpc"][2] == "no_learning"
    assert "ILC-QP (gain 0.5) on a Python plant: converged" in out
