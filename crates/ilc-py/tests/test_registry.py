"""``ilc.law`` is the runner's registry: for every learning kind, the law that ``ilc.law``
designs from keyword arguments is the law ``ilc run`` runs from the same keys in a
``[[run]]`` table (the same error history on the seed's plant, to 1e-12), and a key that the
runner refuses is refused by ``ilc.law`` in the same words.

Each case is the seed (configs/seed.toml) with its runs replaced by one ``[[run]]``.
"""
import pathlib
import re

import numpy as np
import pytest

import ilc

ROOT = pathlib.Path(__file__).resolve().parents[3]
SEED = ROOT / "configs" / "seed.toml"
N, DT = 200, 0.05
TOLERANCE = 0.01  # the seed's [stop] tolerance


def toml_value(v):
    """A Python value as TOML text (the values the cases below use)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def seed_with_one_run(tmp_path, kind, keys, max_iterations=None, name="case"):
    """configs/seed.toml with its runs replaced by one [[run]] of `kind` with `keys`."""
    head = SEED.read_text().split("[[run]]")[0]
    lines = [f'name = "{name}"', f"kind = {toml_value(kind)}"]
    if max_iterations is not None:
        lines.append(f"max_iterations = {max_iterations}")
    lines += [f"{k} = {toml_value(v)}" for k, v in keys.items()]
    path = tmp_path / f"{name}.toml"
    path.write_text(head + "[[run]]\n" + "\n".join(lines) + "\n")
    return path


def nominal():
    return ilc.Nominal(ilc.StateSpace.double_integrator_2d(1.0).discretize(DT), N)


def actual_plant():
    return ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(DT), N)


LINEAR_KINDS = {"qp", "norm_optimal", "lqr", "gradient", "filter", "constrained", "kalman"}

# (case, kind, keys, max_iterations): one run of every learning kind on the seed's plant.
SAME_LAW = [
    ("qp", "qp", {"gain": 0.5}, 10),
    ("qp-lu", "qp", {"solver": "lu"}, 6),
    ("norm_optimal", "norm_optimal", {"q": 1.0, "r": 1e-4, "effort": 1e-3}, 10),
    ("lqr", "lqr", {"q": 10.0, "r": 0.1}, 10),
    ("gradient-fixed-nominal", "gradient", {"step": "fixed", "alpha": 0.5, "model": "nominal"}, 10),
    ("gradient-bb", "gradient", {}, 10),
    ("filter-pd", "filter", {"learning": "pd", "kp": 0.5, "kd": 0.1}, 10),
    ("filter-d2-butterworth", "filter", {"learning": "d2", "q_filter": "butterworth", "cutoff_hz": 4.0}, 10),
    ("constrained", "constrained", {"u_max": 2.0, "alpha": 2.0}, 10),
    ("kalman", "kalman", {"sigma": 0.01, "p0": 1.0}, 10),
]

DIFFS = {}


def test_kinds_are_the_registrys_learning_kinds():
    kinds = ilc.kinds()
    assert list(kinds) == ["qp", "norm_optimal", "lqr", "gradient", "filter", "constrained", "newton", "basis", "kalman"]
    assert "mpc" not in kinds  # it runs its own trials: no law to hand out
    assert set(kinds["qp"]) == {"gain", "solver"}
    assert {"effort"} <= set(kinds["norm_optimal"])
    assert {"taps", "start", "kp", "kd"} <= set(kinds["filter"])
    assert {"u_max", "du_max", "previous_input"} <= set(kinds["constrained"])
    for _, kind, keys, _ in SAME_LAW:
        assert set(keys) <= set(kinds[kind])
    # basis learns over its own list of references: tests/test_tasks.py compares it with ilc run.
    assert {kind for _, kind, _, _ in SAME_LAW} == LINEAR_KINDS == set(kinds) - {"newton", "basis"}


@pytest.mark.parametrize("case,kind,keys,cap", SAME_LAW, ids=[c[0] for c in SAME_LAW])
def test_ilc_law_is_the_law_ilc_run_runs(tmp_path, case, kind, keys, cap):
    config = seed_with_one_run(tmp_path, kind, keys, max_iterations=cap)
    want = ilc.run(config, out=tmp_path / "out")["runs"][0]
    # ilc run's u_0 (the seed's collocation input) and reference, from the files it writes.
    u0 = np.load(tmp_path / "out" / "u0.npy")
    r = np.load(tmp_path / "out" / "y_ref.npy")
    law = ilc.law(kind, nominal(), **keys)
    plant = actual_plant()
    # ilc run does not guard (its default): neither does this comparison.
    got = ilc.TrialLoop(tolerance=TOLERANCE, max_iterations=cap, guard=False).run(law, plant=plant, reference=r, u0=u0)
    assert got["status"] == want["status"]
    assert got["iterations"] == want["iterations"]
    assert got["trials"] == want["trials"] == plant.trials
    assert len(got["error_norms"]) == len(want["error_norms"]) >= 2
    diff = float(np.max(np.abs(np.subtract(got["error_norms"], want["error_norms"]))))
    DIFFS[case] = (kind, keys, want["status"], len(want["error_norms"]), diff)
    assert diff <= 1e-12, f"{case}: max |Δ‖e_k‖| = {diff:.3e}"


def test_write_the_history_differences():
    """Runs after the parametrized cases (file order): the per-case differences as markdown."""
    assert set(DIFFS) == {c[0] for c in SAME_LAW}
    rows = ["| case | kind | keys | status | trials compared | max abs difference of ‖e_k‖ |", "|---|---|---|---|---|---|"]
    for case, (kind, keys, status, n, diff) in DIFFS.items():
        keys = ", ".join(f"{k} = {toml_value(v)}" for k, v in keys.items()) or "(defaults)"
        rows.append(f"| {case} | {kind} | {keys} | {status} | {n} | {diff:.3e} |")
    text = "\n".join(rows) + "\n"
    print("\n" + text)
    (ROOT / "target").mkdir(exist_ok=True)
    (ROOT / "target" / "py-same-law.md").write_text(text)


def test_newton_needs_a_nonlinear_model_in_the_runners_words(tmp_path):
    with pytest.raises(ValueError) as law_error:
        ilc.law("newton", nominal())
    assert str(law_error.value).startswith('law "newton": kind: `newton` is for nonlinear plants')
    with pytest.raises(ValueError) as run_error:
        ilc.run(seed_with_one_run(tmp_path, "newton", {}))
    assert after_location(str(run_error.value)) == after_law("newton", str(law_error.value))


# (case, kind, keys): keys that the runner refuses, and ilc.law in the same words.
BAD_KEYS = [
    ("unknown key", "qp", {"gian": 0.5}),
    ("gain < 0", "qp", {"gain": -1}),
    ("unknown solver", "qp", {"solver": "fast"}),
    ("effort < 0", "norm_optimal", {"effort": -1}),
    ("no u_max", "constrained", {}),
    ("du_max without previous_input", "constrained", {"u_max": 2.0, "du_max": 0.5}),
    ("pd without kp", "filter", {"learning": "pd", "kd": 0.1}),
    ("unknown lqr method", "lqr", {"method": "x"}),
    ("nominal model with BB step", "gradient", {"model": "nominal"}),
    ("unknown kind", "qpp", {"gain": 1.0}),
    ("kalman: repeats < 2", "kalman", {"repeats": 1}),
    ("kalman: sigma and repeats", "kalman", {"sigma": 0.01, "repeats": 5}),
    ("newton on a linear plant", "newton", {}),
]


def after_location(message):
    """`file:line:col: run[0].KEY: MESSAGE` → `KEY: MESSAGE` (`run[0]: MESSAGE` → `MESSAGE`)."""
    m = re.search(r"\.toml:\d+:\d+: run\[0\](?:\.|: )(.*)$", message, re.S)
    assert m, message
    return m.group(1)


def after_law(kind, message):
    """`law "KIND": KEY: MESSAGE` → `KEY: MESSAGE`."""
    prefix = f'law "{kind}": '
    assert message.startswith(prefix), message
    return message[len(prefix):]


def test_bad_keys_are_refused_in_the_runners_words(tmp_path):
    rows = ["| case | kind | keys | `ilc run` (after `file:line:col: run[0].`) | `ilc.law` (after `law \"KIND\": `) |", "|---|---|---|---|---|"]
    mismatches = []
    for i, (case, kind, keys) in enumerate(BAD_KEYS):
        config = seed_with_one_run(tmp_path, kind, keys, name=f"bad{i}")
        with pytest.raises(ValueError) as run_error:
            ilc.run(config)
        with pytest.raises(ValueError) as law_error:
            ilc.law(kind, nominal(), **keys)
        from_run = after_location(str(run_error.value))
        from_law = after_law(kind, str(law_error.value))
        if from_run != from_law:
            mismatches.append((case, from_run, from_law))
        shown = ", ".join(f"{k} = {toml_value(v)}" for k, v in keys.items()) or "(none)"
        cell = from_run.replace("|", "\\|").replace("\n", " ")
        same = cell if from_run == from_law else from_law.replace("|", "\\|").replace("\n", " ")
        rows.append(f"| {case} | {kind} | {shown} | {cell} | {'same' if from_run == from_law else same} |")
    text = "\n".join(rows) + "\n"
    print("\n" + text)
    (ROOT / "target").mkdir(exist_ok=True)
    (ROOT / "target" / "py-bad-keys.md").write_text(text)
    assert not mismatches, mismatches


def test_keyword_values_without_a_toml_form_are_refused():
    with pytest.raises(ValueError, match=r'^law "qp": gain: None: a Python NoneType'):
        ilc.law("qp", nominal(), gain=None)
    with pytest.raises(ValueError, match=r"^law \"constrained\": u_max\[1\]: .*a Python complex"):
        ilc.law("constrained", nominal(), u_max=[2.0, 1j])
    # Tuples are arrays, numpy floats are floats: the law of u_max = [2.0, 2.0].
    law = ilc.law("constrained", nominal(), u_max=(np.float64(2.0), 2.0))
    assert law.kind == "constrained"


def test_discretize_accepts_the_tomls_method_names():
    sys = ilc.StateSpace.double_integrator_2d(1.0)
    a = ilc.lift(sys.discretize(DT, "forward_euler"), 5)[0]
    b = ilc.lift(sys.discretize(DT, "euler"), 5)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, ilc.lift(sys.discretize(DT, "zoh"), 5)[0])
    with pytest.raises(ValueError, match='expected "zoh" or "forward_euler"'):
        sys.discretize(DT, "tustin")


def test_every_law_of_the_nonlinear_robot_from_python_is_ilc_runs():
    """configs/unicycle.toml's laws (Newton, norm-optimal, the nominal gradient, constrained)
    designed by ``ilc.law`` on ``ilc.Nominal.from_config`` and run on its ``plant()`` give
    ``ilc run``'s error history to 1e-12."""
    import tomllib

    config = ROOT / "configs" / "unicycle.toml"
    text = tomllib.loads(config.read_text())
    summary = ilc.run(str(config))
    nominal = ilc.Nominal.from_config(str(config))
    assert nominal.u0.shape == (200, 2) and nominal.reference.shape == (200, 2)
    common = {"name", "kind", "max_iterations", "tolerance", "divergence_factor", "stall_window", "signal"}
    kinds = []
    for spec in text["run"]:
        want = next(r for r in summary["runs"] if r["name"] == spec["name"])
        keys = {k: v for k, v in spec.items() if k not in common}
        law = ilc.law(spec["kind"], nominal, **keys)
        cap = spec.get("max_iterations", text["stop"]["max_iterations"])
        out = ilc.TrialLoop(tolerance=text["stop"]["tolerance"], max_iterations=cap, guard=False).run(
            law, plant=nominal.plant(), reference=nominal.reference, u0=nominal.u0
        )
        got, ref = np.array(out["error_norms"]), np.array(want["error_norms"])
        assert out["status"] == want["status"], spec["name"]
        assert got.shape == ref.shape, spec["name"]
        assert np.max(np.abs(got - ref)) <= 1e-12, spec["name"]
        kinds.append(spec["kind"])
    assert "newton" in kinds


def test_a_linear_nominal_has_no_config_parts():
    nominal = ilc.Nominal(ilc.StateSpace.double_integrator_2d(1.0).discretize(DT), N)
    with pytest.raises(ValueError, match="only a nominal model read by ilc.Nominal.from_config"):
        nominal.plant()
