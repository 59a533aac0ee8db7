"""Tasks instead of trajectories from Python (issue 29): a point-to-point task designed from its
config (configs/seed-points.toml) meets the four points with Σuᵀu = 58.402789; the basis law,
driven along the training paths in turn with ``law.update``, is the law ``ilc run`` runs (the
same error history, the same θ as configs/data/robot-lag-feedforward.json gives)."""
import json
import pathlib

import numpy as np
import pytest

import ilc

ROOT = pathlib.Path(__file__).resolve().parents[3]
CONFIGS = ROOT / "configs"
TRAIN = ["train-circle", "train-eight", "train-line"]


def test_points_task_meets_the_spec():
    nominal = ilc.Nominal.from_config(str(CONFIGS / "seed-points.toml"))
    out = ilc.TrialLoop(tolerance=1e-7, max_iterations=50).run(
        ilc.law("qp", nominal), nominal.plant(), nominal.reference, nominal.u0
    )
    assert out["status"] == "converged", out["message"]
    assert abs(out["error_norms"][1] - 0.565685) < 1e-6  # ρ = 0.2 on the four points
    energy = float(np.sum(out["u"] ** 2))
    assert abs(energy / 58.402789 - 1.0) < 1e-6, energy


def test_basis_law_driven_along_the_paths_is_ilc_runs():
    config = CONFIGS / "robot-lag-basis.toml"
    nominal = ilc.Nominal.from_config(str(config))
    paths = [CONFIGS / "data" / f"{name}.csv" for name in TRAIN]
    law = ilc.law(
        "basis",
        nominal,
        bases=["velocity", "acceleration", "jerk"],
        references=[str(p) for p in paths],
    )
    references = [np.loadtxt(p, delimiter=",", skiprows=1) for p in paths]
    robot = nominal.plant()
    u = np.zeros((200, 2))  # θ_0 = 0
    errors = []
    for k in range(31):
        r = references[k % 3]
        y = robot(u)
        errors.append(float(np.linalg.norm(r - y)))
        if k < 30:
            u = law.update(u, y, r)
    ran = ilc.run(str(config))
    assert ran["runs"][0]["error_norms"] == pytest.approx(errors, rel=1e-10, abs=1e-12)
    committed = json.loads((CONFIGS / "data" / "robot-lag-feedforward.json").read_text())
    learned = ran["runs"][0]["feedforward"]["theta"]
    assert learned == pytest.approx(committed["theta"], rel=1e-9)
    with pytest.raises(ValueError, match=r"learns over 3 references in turn"):
        ilc.TrialLoop().run(law, robot, references[0], np.zeros((200, 2)))
