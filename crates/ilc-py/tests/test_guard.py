"""The machine guard of ``ilc.TrialLoop`` on a callable plant (on by default): no call hands the
plant an input beyond ``input_limit``, for every learning kind, probes included; the seed's
ILC-QP on the robot with an actuator lag (configs/robot-lag.toml, real-machines.md §1) stops
with status ``diverging`` at k ≤ 4 and hands back u_2 (‖e₂‖ = 3.890902); a machine that raises
or returns NaN mid-run keeps the history so far."""
import pathlib

import numpy as np
import pytest

import ilc

ROOT = pathlib.Path(__file__).resolve().parents[3]
ROBOT_LAG = ROOT / "configs" / "robot-lag.toml"

# Keys per kind as configs/robot-lag.toml has them (newton needs a nonlinear plant).
KEYS = {
    "qp": {},
    "norm_optimal": {"q": 1.0, "r": 1e-4},
    "lqr": {"q": 10.0, "r": 0.1},
    "gradient": {"step": "barzilai_borwein", "fallback_step": 0.01},
    "filter": {"learning": "d2", "gamma": 1.0, "q_filter": "none"},
    "constrained": {"q": 1.0, "r": 1e-4, "alpha": 1.0, "u_max": 2.0},
    "kalman": {"sigma": 0.01},
    # One training path (TrialLoop.run tracks one reference).
    "basis": {
        "bases": ["velocity", "acceleration", "jerk"],
        "references": [str(ROOT / "configs" / "data" / "train-circle.csv")],
    },
}


class Recording:
    """The config's simulated robot, recording every input it is handed."""

    def __init__(self, nominal, fail_at=None, nan_at=None):
        self.plant = nominal.plant()
        self.inputs = []
        self.fail_at, self.nan_at = fail_at, nan_at

    def __call__(self, u):
        self.inputs.append(np.array(u, copy=True))
        if self.fail_at is not None and len(self.inputs) > self.fail_at:
            raise RuntimeError("the robot's emergency stop")
        y = self.plant(u)
        if self.nan_at is not None and len(self.inputs) > self.nan_at:
            y = np.full_like(y, np.nan)
        return y


@pytest.fixture(scope="module")
def nominal():
    return ilc.Nominal.from_config(str(ROBOT_LAG))


def test_the_lagged_robot_stops_ilc_qp_and_hands_back_u2(nominal):
    robot = Recording(nominal)
    out = ilc.TrialLoop(max_iterations=10).run(ilc.law("qp", nominal), robot, nominal.reference, nominal.u0)
    assert out["status"] == "diverging", out["message"]
    assert out["iterations"] <= 4
    assert out["best_iteration"] == 2
    assert abs(out["best_error"] - 3.890902) < 1e-6
    np.testing.assert_array_equal(out["next_input"], robot.inputs[2])
    assert "sustained growth" in out["stop_reason"]
    assert len(robot.inputs) == out["iterations"] + 1, "nothing ran after the stop"
    # Without the guard: the spec's divergence, 73.27883 at k = 3, on to 10 iterations.
    robot = Recording(nominal)
    raw = ilc.TrialLoop(max_iterations=10, guard=False).run(
        ilc.law("qp", nominal), robot, nominal.reference, nominal.u0
    )
    assert abs(raw["error_norms"][3] - 73.27883) < 1e-4
    assert raw["next_input"] is None and raw["status"] != "diverging"


@pytest.mark.parametrize("limit", [2.0, 40.0])
def test_no_call_exceeds_the_limit_for_any_kind(nominal, limit):
    for kind in ilc.kinds():
        if kind == "newton":
            continue
        robot = Recording(nominal)
        out = ilc.TrialLoop(max_iterations=25, input_limit=limit).run(
            ilc.law(kind, nominal, **KEYS[kind]), robot, nominal.reference, nominal.u0
        )
        peak = max(float(np.max(np.abs(u))) for u in robot.inputs)
        assert peak <= limit, f"{kind}: the robot was handed |u| = {peak} > {limit}"
        asked = [c["max_requested"] for c in out["clipped"] if c["beyond_limit"] > 0]
        assert all(a > limit for a in asked), (kind, out["clipped"])
        if kind in ("qp", "filter"):
            assert asked, f"{kind} asks beyond {limit} on this robot: the guard must have clipped"


def test_a_machine_that_raises_or_returns_nan_keeps_the_history(nominal):
    law = ilc.law("norm_optimal", nominal, q=1.0, r=1e-4)
    with pytest.raises(RuntimeError, match="emergency stop") as info:
        ilc.TrialLoop(max_iterations=10).run(law, Recording(nominal, fail_at=3), nominal.reference, nominal.u0)
    kept = info.value.ilc_outcome
    assert kept["status"] == "failed"
    assert len(kept["error_norms"]) == 3 and all(np.isfinite(kept["error_norms"]))
    assert kept["best_iteration"] == 2
    law = ilc.law("norm_optimal", nominal, q=1.0, r=1e-4)
    out = ilc.TrialLoop(max_iterations=10).run(law, Recording(nominal, nan_at=3), nominal.reference, nominal.u0)
    assert out["status"] == "diverged" and "non-finite" in out["message"]
    assert len(out["error_norms"]) == 4 and np.isnan(out["error_norms"][3])
    assert out["best_iteration"] == 2


def test_bad_guard_settings_are_refused(nominal):
    for kwargs in [
        {"input_limit": 0.0},
        {"input_limit": -1.0},
        {"max_input_change": float("nan")},
        {"growth": 1.0},
        {"patience": 0},
        {"guard": False, "input_limit": 2.0},
        {"input_limit": "two"},
    ]:
        with pytest.raises(ValueError):
            ilc.TrialLoop(**kwargs)
    with pytest.raises(ValueError, match="input_limit"):
        # u_0 reaches 0.808
        ilc.TrialLoop(input_limit=0.5).run(ilc.law("qp", nominal), Recording(nominal), nominal.reference, nominal.u0)
    with pytest.raises(ValueError):
        ilc.TrialLoop(input_limit=[1.0, 1.0, 1.0]).run(ilc.law("qp", nominal), Recording(nominal), nominal.reference, nominal.u0)


def test_a_config_declares_the_limit(tmp_path):
    text = ROBOT_LAG.read_text().replace("actuator_lag = 0.02      # τ, s", "actuator_lag = 0.02\ninput_limit = 40.0")
    path = tmp_path / "robot.toml"
    path.write_text(text)
    assert ilc.Nominal.from_config(str(path)).input_limit == [40.0, 40.0]
    assert ilc.Nominal.from_config(str(ROBOT_LAG)).input_limit is None
