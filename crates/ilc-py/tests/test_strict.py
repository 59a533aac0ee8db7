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
