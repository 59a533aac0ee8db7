"""Issue 32: signals checked before they reach a machine, stop rules validated, errors with
Python's exception types, and python-control / scipy systems taken as they come.

Each bad input below is one a new user actually made (the issue lists them); each must raise
a ValueError or TypeError whose message names the argument and the fix, and none may reach
the plant.
"""
import math
import pathlib
import pickle
import types

import numpy as np
import pytest

import ilc

ROOT = pathlib.Path(__file__).resolve().parents[3]
N, DT = 200, 0.05


def seed():
    nominal = ilc.StateSpace.double_integrator_2d(1.0).discretize(DT)
    actual = ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(DT), N)
    nom = ilc.Nominal(nominal, N)
    t = (np.arange(N) + nom.first_output_step) * DT
    th = 2 * math.pi * t / (N * DT)
    return nom, actual, np.column_stack([np.cos(th) - 2.0, np.sin(th)])


class Counting:
    """A plant that counts its calls (nothing bad may reach it)."""

    def __init__(self, plant, transform=lambda y: y):
        self.plant, self.transform, self.calls = plant, transform, 0

    def __call__(self, u):
        self.calls += 1
        return self.transform(self.plant(u))


def test_a_channel_major_plant_output_is_refused_with_the_fix():
    nom, actual, ref = seed()
    plant = Counting(actual, lambda y: np.asarray(y).T)  # (p, N), as forced_response gives
    law = ilc.law("qp", nom)
    with pytest.raises(ValueError) as err:
        ilc.TrialLoop(tolerance=1e-3, max_iterations=20).run(law, plant, ref, np.zeros((N, 2)))
    msg = str(err.value)
    assert "plant output: shape (2, 200) is channel-major" in msg
    assert "plant output.T" in msg and "first_output_step" in msg
    assert plant.calls == 1  # the first trial's answer was refused; no update was made from it
    # The outcome so far is attached to the exception.
    assert err.value.ilc_outcome["trials"] == 0 or "error_norms" in err.value.ilc_outcome


def test_the_time_major_plant_output_converges():
    nom, actual, ref = seed()
    out = ilc.TrialLoop(tolerance=1e-3, max_iterations=20).run(
        ilc.law("qp", nom), Counting(actual), ref, np.zeros((N, 2)))
    assert out["status"] == "converged"


@pytest.mark.parametrize("where", ["u0", "reference"])
def test_nan_is_refused_before_anything_reaches_the_plant(where):
    nom, actual, ref = seed()
    u0 = np.zeros((N, 2))
    (u0 if where == "u0" else ref)[17, 1] = np.nan
    plant = Counting(actual)
    with pytest.raises(ValueError, match=rf"{where}: entry \[17, 1\] \(time step 17, channel 1\) is NaN"):
        ilc.TrialLoop().run(ilc.law("qp", nom), plant, ref, u0)
    assert plant.calls == 0


def test_a_plant_that_returns_nan_is_a_status_with_its_history():
    # A measurement with inf in it is the machine's trouble, not the caller's mistake: the
    # loop stops as diverged and keeps what it measured (test_guard.py has the same for NaN).
    nom, actual, ref = seed()
    calls = {"n": 0}

    def plant(u):
        calls["n"] += 1
        y = actual(u)
        if calls["n"] == 3:
            y[5, 0] = np.inf
        return y

    out = ilc.TrialLoop(tolerance=1e-12, max_iterations=20).run(
        ilc.law("qp", nom), plant, ref, np.zeros((N, 2)))
    assert out["status"] == "diverged" and "non-finite" in out["message"]
    assert len(out["error_norms"]) == 3 and np.all(np.isfinite(out["error_norms"][:2]))
    assert calls["n"] == 3


def test_update_refuses_nan_and_transposed_arguments():
    nom, actual, ref = seed()
    law = ilc.law("qp", nom)
    u = np.zeros((N, 2))
    y = actual(u)
    bad = y.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"y: entry \[0, 0\]"):
        law.update(u, bad, ref)
    with pytest.raises(ValueError, match=r"u: shape \(2, 200\) is channel-major.*u\.T"):
        law.update(u.T, y, ref)
    assert law.iteration == 0
    assert np.all(np.isfinite(law.update(u, y, ref)))


@pytest.mark.parametrize("kwargs, words", [
    ({"divergence_factor": 0.5}, "divergence_factor must be finite and > 1"),
    ({"divergence_factor": float("nan")}, "divergence_factor must be finite and > 1"),
    ({"tolerance": float("nan")}, "tolerance"),
    ({"max_iterations": -1}, "max_iterations = -1: must be an integer ≥ 0"),
    ({"stall_window": -3}, "stall_window = -3"),
])
def test_stop_rules_are_validated(kwargs, words):
    with pytest.raises(ValueError, match=words):
        ilc.TrialLoop(**kwargs)


def test_a_negative_n_is_a_value_error():
    sys = ilc.StateSpace.double_integrator_2d(1.0).discretize(DT)
    with pytest.raises(ValueError, match="n = -5: must be an integer ≥ 0"):
        ilc.Nominal(sys, -5)


def test_a_wrong_type_is_a_type_error():
    nom, actual, ref = seed()
    with pytest.raises(TypeError, match="u0: not an array of numbers"):
        ilc.TrialLoop().run(ilc.law("qp", nom), actual, ref, "zeros")
    with pytest.raises(TypeError, match="neither A, B, C attributes nor num, den"):
        ilc.StateSpace(object())


def test_a_growing_error_is_diverging_not_stalled():
    # ILC-QP with gain 2.6 on the seed: e_{k+1} = (1 − 0.8·2.6) e_k = −1.08 e_k, exactly. It
    # grows 8 % per trial, far below the divergence factor; the stall window (5) sees no
    # progress from k = 10 on, when ‖e‖ = 1.08¹⁰ ‖e₀‖ = 2.16 ‖e₀‖: growth, not a plateau.
    nom, actual, ref = seed()
    law = ilc.law("qp", nom, gain=2.6)
    out = ilc.TrialLoop(tolerance=1e-6, max_iterations=200, stall_window=5, guard=False).run(
        law, actual, ref, np.zeros((N, 2)))
    e = out["error_norms"]
    assert out["iterations"] == 10, e
    assert abs(e[10] / e[0] - 1.08 ** 10) < 1e-9
    # the best input (u_0) is handed back, not the grown one
    assert out["best_iteration"] == 0 and out["next_input"] is not None
    assert out["status"] == "diverging", (out["status"], out["message"])
    assert "the error grew" in out["message"]


def test_state_space_attributes_pickle_and_objects():
    sys = ilc.StateSpace.double_integrator_2d(0.8).discretize(DT)
    assert sys.A.shape == (4, 4) and sys.B.shape == (4, 2)
    assert sys.C.shape == (2, 4) and sys.D.shape == (2, 2) and sys.dt == DT
    back = pickle.loads(pickle.dumps(sys))
    for k in "ABCD":
        assert np.array_equal(getattr(back, k), getattr(sys, k))
    assert back.dt == sys.dt
    like = types.SimpleNamespace(A=sys.A, B=sys.B, C=sys.C, D=sys.D, dt=DT)
    same = ilc.StateSpace(like)
    assert np.array_equal(same.A, sys.A) and same.dt == DT
    cont = ilc.StateSpace(types.SimpleNamespace(A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], dt=0))
    assert cont.dt is None
    with pytest.raises(ValueError, match="dt = True"):
        ilc.StateSpace(types.SimpleNamespace(A=[[0.5]], B=[[1.0]], C=[[1.0]], D=[[0.0]], dt=True))


def test_scipy_systems():
    signal = pytest.importorskip("scipy.signal")
    d = signal.StateSpace([[0.9]], [[1.0]], [[1.0]], [[0.0]], dt=0.1)
    sys = ilc.StateSpace(d)
    assert sys.dt == 0.1 and sys.A[0, 0] == 0.9
    tf = signal.TransferFunction([1.0], [1.0, -0.5], dt=0.1)
    g = ilc.StateSpace(tf)
    assert g.dt == 0.1 and abs(g.A[0, 0] - 0.5) < 1e-15


def test_version():
    assert isinstance(ilc.__version__, str) and ilc.__version__.count(".") == 2


def test_the_whole_run_comes_back():
    # ILC-QP on the seed: ‖e_k‖ = 0.2^k ‖e_0‖ exactly; every u_k, y_k kept.
    nom, actual, ref = seed()
    law = ilc.law("qp", nom)
    out = ilc.TrialLoop(tolerance=1e-3, max_iterations=20).run(
        law, actual, ref, np.zeros((N, 2)), keep_every=True)
    k = out["iterations"]
    assert out["inputs"].shape == (k + 1, N, 2) and out["outputs"].shape == (k + 1, N, 2)
    for i in range(k + 1):
        e = np.linalg.norm(ref - out["outputs"][i])
        assert abs(e - out["error_norms"][i]) <= 1e-12 * max(e, 1.0)
    np.testing.assert_array_equal(out["inputs"][-1], out["u"])
    assert out["best_iteration"] == k
    np.testing.assert_array_equal(out["best_u"], out["inputs"][k])
    # replaying a kept input gives its kept output
    np.testing.assert_allclose(actual(out["inputs"][2]), out["outputs"][2], rtol=0, atol=1e-12)


def test_a_callback_sees_every_iteration_and_can_stop_the_loop():
    nom, actual, ref = seed()
    seen = []

    def callback(k, u, y, e):
        seen.append((k, float(np.linalg.norm(e))))
        np.testing.assert_allclose(e, ref - y, rtol=0, atol=1e-15)
        return k == 2  # enough

    plant = Counting(actual)
    out = ilc.TrialLoop(tolerance=1e-9, max_iterations=50).run(
        ilc.law("qp", nom), plant, ref, np.zeros((N, 2)), callback=callback)
    assert [k for k, _ in seen] == [0, 1, 2]
    assert out["status"] == "stopped" and "after iteration 2" in out["stop_reason"]
    assert plant.calls == 3  # the fourth trial was never run
    assert [e for _, e in seen] == pytest.approx(out["error_norms"], rel=1e-12)


def test_a_callback_that_raises_stops_the_loop_with_the_record():
    nom, actual, ref = seed()

    def callback(k, u, y, e):
        if k == 1:
            raise RuntimeError("operator abort")

    with pytest.raises(RuntimeError, match="operator abort") as err:
        ilc.TrialLoop(tolerance=1e-9, max_iterations=50).run(
            ilc.law("qp", nom), actual, ref, np.zeros((N, 2)), callback=callback)
    kept = err.value.ilc_outcome
    assert kept["status"] == "stopped" and len(kept["error_norms"]) == 2
    with pytest.raises(TypeError, match="callback: must be callable"):
        ilc.TrialLoop().run(ilc.law("qp", nom), actual, ref, np.zeros((N, 2)), callback=3)


def test_keep_every_memory_at_n_10000():
    # Issue 32's figure: 50 iterations at N = 10⁴ (m = p = 2) keep 51 inputs and 51 outputs,
    # 2 · 51 · 10⁴ · 2 · 8 bytes = 16.3 MB of arrays.
    n = 10_000
    nominal = ilc.StateSpace.double_integrator_2d(1.0).discretize(DT)
    nom = ilc.Nominal(nominal, n)
    plant = ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(DT), n)
    t = (np.arange(n) + 1) * DT
    ref = np.column_stack([np.cos(t / 50) - 1, np.sin(t / 50)])
    out = ilc.TrialLoop(tolerance=0.0, max_iterations=50, stall_window=0).run(
        ilc.law("qp", nom, gain=0.1), plant, ref, np.zeros((n, 2)), keep_every=True)
    assert out["inputs"].shape == (51, n, 2)
    assert out["inputs"].nbytes + out["outputs"].nbytes == 2 * 51 * n * 2 * 8


def test_check_gives_the_certificates_as_a_dict():
    # ILC-QP on the seed: e_{k+1} = (1 − 0.8) e_k, so ‖I − G_a G_n⁻¹‖₂ = 0.2 exactly.
    doc = ilc.check(ROOT / "configs" / "seed.toml")
    assert doc["valid"] and doc["steps"] == 200
    qp = next(r for r in doc["runs"] if r["name"] == "ilc-qp")
    assert qp["certificate"]["kind"] == "upper_bound"
    assert 0.2 <= qp["certificate"]["upper"] <= 0.2 + 1e-9
    assert qp["certificate"]["lower"] <= 0.2 + 1e-9
    # overrides as --set takes them: a gain of 0.5 gives |1 − 0.8·0.5| = 0.6
    doc = ilc.check(ROOT / "configs" / "seed.toml", set=["run[ilc-qp].gain=0.5"])
    qp = next(r for r in doc["runs"] if r["name"] == "ilc-qp")
    assert abs(qp["certificate"]["upper"] - 0.6) < 1e-9
    with pytest.raises(ValueError, match=r"expected usize \(after --set time.steps=-3\)"):
        ilc.check(ROOT / "configs" / "seed.toml", set=["time.steps=-3"])


def test_learn_drives_a_folder_from_python(tmp_path):
    # ilc.learn.init/step/status on the seed's ILC-QP, the machine played here as the
    # examples/play_machine.py stand-in does; it converges in the seed's 4 iterations, as
    # `ilc run` does (the test_ilc suite checks that figure against 0.2^k).
    folder = tmp_path / "qp"
    s = ilc.learn.init(ROOT / "configs" / "seed.toml", "ilc-qp", folder)
    plant = ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(DT), N)
    steps = 0
    while s["next"] is not None:
        nxt = s["next"]
        text = (folder / nxt["input"]).read_text()
        tag = text.splitlines()[0]
        rows = [line for line in text.splitlines() if line and not line.startswith("#")][1:]
        u = np.array([[float(v) for v in row.split(",")[1:]] for row in rows])
        y = plant(np.ascontiguousarray(u))
        t = (np.arange(y.shape[0]) + 1) * DT
        with open(folder / nxt["output"], "w") as f:
            f.write(tag + "\n")
            np.savetxt(f, np.column_stack([t, y]), delimiter=",", header="t,x,y", comments="",
                       fmt="%.17g")
        s = ilc.learn.step(folder)
        steps += 1
        assert steps < 20
    assert s["status"] == "converged"
    assert s["result"]["iterations"] == 4
    assert ilc.learn.status(folder)["status"] == "converged"
    assert ilc.learn.step(folder, verify=True)["status"] == "converged"
    with pytest.raises(ValueError, match="no-such-run"):
        ilc.learn.init(ROOT / "configs" / "seed.toml", "no-such-run", tmp_path / "x")


def test_help_lists_every_kind_with_its_keys():
    doc = ilc.law.__doc__
    for kind, keys in ilc.kinds().items():
        assert f"``{kind}``" in doc
        for k in keys:
            assert f"``{k}``" in doc


def test_ctrl_c_stops_after_the_trial_it_arrived_in(monkeypatch):
    import _thread
    import signal

    # A process started in the background (CI's shell) ignores SIGINT, and then
    # interrupt_main does nothing: install Python's own handler, as an interactive session has.
    monkeypatch.setattr(signal, "_ilc_test_previous", signal.getsignal(signal.SIGINT), raising=False)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    nom, actual, ref = seed()
    calls = {"n": 0}

    def plant(u):
        calls["n"] += 1
        if calls["n"] == 3:
            _thread.interrupt_main()  # as if Ctrl-C arrived during this trial
        return actual(u)

    try:
        with pytest.raises(KeyboardInterrupt) as err:
            ilc.TrialLoop(tolerance=1e-12, max_iterations=50).run(
                ilc.law("qp", nom, gain=0.5), plant, ref, np.zeros((N, 2)))
    finally:
        signal.signal(signal.SIGINT, signal._ilc_test_previous)
    assert calls["n"] == 3
    assert len(err.value.ilc_outcome["error_norms"]) == 2


def test_a_continuous_model_gets_the_python_hint():
    sys = ilc.StateSpace.double_integrator_2d(1.0)  # continuous
    with pytest.raises(ValueError) as err:
        ilc.Nominal(sys, 10)
    msg = str(err.value)
    assert "sys.discretize(dt)" in msg and "Discretization::" not in msg
