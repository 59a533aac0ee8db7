"""A python-control user's script: tf → ss → discretize → the plant as forced_response, with
ilc.StateSpace(sys) the only ilc-specific step; its result equal to the same scenario through
`ilc run` (a config with the same matrices and reference, written here).

The plant's output window is the point a user must get right: ilc's y[k] is the output at
step k + first_output_step (1 here: the ZOH of a strictly proper model), so the plant
simulates N + 1 samples and returns y[1:].
"""
import json
import pathlib

import numpy as np
import pytest

import ilc

control = pytest.importorskip("control")

N, DT = 200, 0.05


def mass_spring_damper(mass, damping, stiffness):
    return control.tf([1.0], [mass, damping, stiffness])


def setup():
    nominal = control.c2d(control.ss(mass_spring_damper(1.0, 0.4, 1.0)), DT, method="zoh")
    actual = control.c2d(control.ss(mass_spring_damper(1.3, 0.6, 1.0)), DT, method="zoh")
    nom = ilc.Nominal(ilc.StateSpace(nominal), N)
    t = (np.arange(N) + nom.first_output_step) * DT
    reference = np.sin(2 * np.pi * t / (N * DT)) * (1 - np.cos(2 * np.pi * t / (N * DT)))
    return nominal, actual, nom, reference


def test_the_users_script_runs_and_equals_ilc_run(tmp_path):
    nominal, actual, nom, reference = setup()
    assert nom.first_output_step == 1

    def plant(u):  # u: (N, 1), time-major
        U = np.append(np.asarray(u)[:, 0], 0.0)
        response = control.forced_response(actual, U=U, X0=0)
        return response.outputs[1:]  # steps 1..N

    out = ilc.TrialLoop(tolerance=1e-4, max_iterations=30).run(
        ilc.law("qp", nom), plant, reference, np.zeros((N, 1)))
    assert out["status"] == "converged", out

    # The same scenario as a config: the discrete matrices, the sampled reference.
    def mat(m):
        return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]"
                               for row in np.atleast_2d(m)) + "]"

    (tmp_path / "ref.csv").write_text("y\n" + "\n".join(repr(float(v)) for v in reference) + "\n")
    plants = "".join(
        f"""
[plant.{name}]
kind = "state_space"
time = "discrete"
a = {mat(sys.A)}
b = {mat(sys.B)}
c = {mat(sys.C)}
""" for name, sys in (("nominal", nominal), ("actual", actual)))
    (tmp_path / "msd.toml").write_text(f"""name = "msd"
[time]
dt = {DT!r}
steps = {N}
{plants}
[reference]
kind = "csv"
path = "ref.csv"
[initial_input]
kind = "zero"
[stop]
tolerance = 1e-4
max_iterations = 30
[[run]]
name = "qp"
kind = "qp"
""")
    summary = ilc.run(tmp_path / "msd.toml")
    run = summary["runs"][0]
    assert run["status"] == "converged"
    ours, theirs = np.array(out["error_norms"]), np.array(run["error_norms"])
    assert ours.shape == theirs.shape
    assert np.allclose(ours, theirs, rtol=1e-9, atol=1e-12), (ours, theirs)


def test_forced_response_outputs_as_they_come_are_refused():
    # A two-output system: forced_response's outputs are (p, N+1) — channel-major.
    a = control.ss([[0.9, 0.0], [0.0, 0.8]], [[1.0, 0.0], [0.0, 1.0]], np.eye(2), np.zeros((2, 2)), DT)
    nom = ilc.Nominal(ilc.StateSpace(a), N)

    def plant(u):
        U = np.asarray(u).T
        return control.forced_response(a, U=U, X0=0).outputs  # (2, N): not transposed

    with pytest.raises(ValueError, match=r"channel-major.*plant output\.T"):
        ilc.TrialLoop(max_iterations=5).run(ilc.law("qp", nom), plant, np.ones((N, 2)),
                                            np.zeros((N, 2)))
