"""The warehouse robot as a MuJoCo model: "a machine nobody modelled" for ilc's learning laws.

`mujoco_robot.xml` (beside this file) is the seed's planar robot as a physical model: a 1.25 kg
body on two slide joints (x, y), viscous damping 0.2 N·s/m, dry friction 0.05 N per joint, and
force actuators with a first-order lag τ = 0.01 s limited to ±40 N; the physics runs at 1 ms.
The laws are designed on the seed's nominal model (a double integrator of gain 1) and never see
the damping, the lag, the friction or the limit: they see only the positions measured after
every control period (dt = 0.05 s, N = 200, the input held over each period, output k after
k inputs, the robot at rest at the origin before every trial).

Usage, from the repository root, after ``pip install mujoco ./crates/ilc-py``:

    python crates/ilc-py/examples/mujoco_robot.py loop [--iterations 40] [--out table.json]
    python crates/ilc-py/examples/mujoco_robot.py loop --quick          # CI: 3 kinds, 5 iterations
    python crates/ilc-py/examples/mujoco_robot.py learn DIR [--init RUN] [--ilc BIN] [--iterations 40]

``loop`` drives every learning kind of ``ilc.kinds()`` with ``ilc.TrialLoop`` on the robot
(the keys of each kind are ``KEYS`` below, the ``[[run]]`` tables of
``configs/robot-mujoco.toml``) and prints a table: status, best ‖e‖₂ and its iteration, the
last ‖e‖₂, max|u| over every input the robot was handed (probes included), how many of those
inputs the actuator clamped at ±40 N, the trials and the time per trial (the MuJoCo
simulation, ms); ``--out`` writes it as JSON with every error history.

``learn DIR`` is the machine of an ``ilc learn`` folder: it runs the input the folder asks for
(``summary.json``'s ``next``, a trial or the gradient's probe), saves the output file with the
input's ``# ilc learn:`` line, and calls ``ilc learn step DIR``, until the run ends or the
folder's iteration reaches ``--iterations``. ``--init RUN`` first runs
``ilc learn init configs/robot-mujoco.toml --run RUN --out DIR`` when DIR is not a folder yet.
The ``ilc`` binary: ``--ilc``, else ``$ILC_BIN``, else ``ilc`` on PATH.

The loop guards the robot as ``ilc learn`` does (``--no-guard`` turns it off): no input
beyond the config's ``input_limit`` (±40 N) is handed to it, and a law whose error grows for
good stops with status ``diverging`` and hands back its best input.

Use ``MujocoRobot`` as the plant of your own loop: ``robot(u) -> y`` with u an (N, 2) array of
forces [N] and y the (N, 2) positions [m].

How MuJoCo's actuator integrates the lag (measured against the closed form of
ṗ = v, M v̇ = f − c v, τ ḟ = u − f for 1 N held 10 s, frictionless, mujoco 4.2):
``dyntype="filter"`` steps the activation by Euler (w += h (u − w)/τ) and, with the default
``actearly="false"``, applies the activation of the start of the physics step. Under the Euler
integrator that is the closest of the four combinations (at most 9.2e-4 m off over the 25 m,
3e-5 relative), and under RK4 it is the ODE to 1e-12. ``filterexact`` (the exact exponential
update) is not closer: 1.2e-3 m under Euler, where the rest of the error is the semi-implicit
mechanics' and the Euler filter's lag happens to cancel part of it, and 2.0e-3 m under RK4;
``actearly="true"`` makes the force lead by one physics step (Euler: 4.8e-3 m with
``filter``, 2.8e-3 m with ``filterexact``).
"""
import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np

import ilc

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
MODEL = HERE / "mujoco_robot.xml"
CONFIG = ROOT / "configs" / "robot-mujoco.toml"
TOLERANCE = 0.01  # configs/robot-mujoco.toml's [stop] tolerance

# Each learning kind's keys on the robot: the [[run]] tables of configs/robot-mujoco.toml
# (the seed's settings; norm-optimal with the weights of the robot-lag case of
# shared/spec/real-machines.md §1; the constrained law bounded by the actuator's ±40 N).
KEYS = {
    "qp": {},
    "norm_optimal": {"q": 1.0, "r": 1e-4},
    "lqr": {"q": 10.0, "r": 0.1},
    "gradient": {"step": "barzilai_borwein", "fallback_step": 0.01},
    "filter": {"learning": "d2", "gamma": 1.0, "q_filter": "none"},
    "constrained": {"u_max": 40.0},
    "newton": {},
}
QUICK_KINDS = ("qp", "norm_optimal", "filter")
QUICK_ITERATIONS = 5


class NonFiniteInput(ValueError):
    """An input handed to the robot holds a NaN or an infinity (nothing was run)."""


class MujocoRobot:
    """The MuJoCo robot as a plant callable ``robot(u) -> y`` for ``ilc.TrialLoop.run``.

    Every call is one trial: the simulation is reset to rest at the origin, ``u[k]`` (the two
    actuator commands, N) is held for one control period of ``dt`` (``dt / timestep`` physics
    steps), and row k of ``y`` is the body's (x, y) position at the end of period k, after the
    inputs u[0..k]: the toolkit's output step k + 1 (its window is steps 1..N).

    Arguments: ``model`` (an MJCF path), ``dt`` (the control period, a multiple of the
    model's timestep), ``steps`` (N, or None for any trial length), ``noise_std`` (Gaussian
    measurement noise on every position, m; 0 = off) with ``seed``, and overrides of the
    model's numbers for experiments: ``tau`` (the actuator's time constant), ``frictionloss``
    (per joint, N), ``integrator`` ("Euler", "RK4", "implicit", "implicitfast") and
    ``ctrl_limit`` (the actuator's ±limit, N; ``float("inf")``: no limit).

    Counters: ``trials``, ``max_abs_input`` (over every input handed, clamped or not),
    ``clamped_trials`` (inputs the actuator's ctrlrange clamped), ``seconds`` (the wall time of
    each trial's simulation); ``reset_counters()`` clears them.
    """

    def __init__(
        self,
        model=MODEL,
        dt=0.05,
        steps=200,
        noise_std=0.0,
        seed=None,
        tau=None,
        frictionloss=None,
        integrator=None,
        ctrl_limit=None,
    ):
        import mujoco

        self._mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_path(str(model))
        if tau is not None:
            self.model.actuator_dynprm[:, 0] = tau
        if frictionloss is not None:
            self.model.dof_frictionloss[:] = frictionloss
        if integrator is not None:
            self.model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
        if ctrl_limit is not None:
            self.model.actuator_ctrllimited[:] = bool(np.isfinite(ctrl_limit))
            self.model.actuator_ctrlrange[:] = [-ctrl_limit, ctrl_limit] if np.isfinite(ctrl_limit) else 0.0
        self.data = mujoco.MjData(self.model)
        substeps = dt / self.model.opt.timestep
        if abs(substeps - round(substeps)) > 1e-9 or round(substeps) < 1:
            raise ValueError(f"dt = {dt} is not a multiple of the model's timestep {self.model.opt.timestep}")
        self.dt, self.substeps, self.steps = dt, int(round(substeps)), steps
        self.qpos = [self.model.joint(name).qposadr[0] for name in ("x", "y")]
        limited = self.model.actuator_ctrllimited.astype(bool)
        self.limit = np.where(limited[:, None], self.model.actuator_ctrlrange, [-np.inf, np.inf])
        self.noise_std = noise_std
        self._rng = np.random.default_rng(seed)
        self.reset_counters()

    def reset_counters(self):
        """Forget the trials so far (the counters, not the model)."""
        self.trials = 0
        self.max_abs_input = 0.0
        self.clamped_trials = 0
        self.seconds = []

    def _inputs(self, u):
        u = np.asarray(u, dtype=float)
        if u.ndim == 1 and u.size % 2 == 0:
            u = u.reshape(-1, 2)  # a lifted, time-major vector
        if u.ndim != 2 or u.shape[1] != 2:
            raise ValueError(f"MujocoRobot: input of shape {u.shape}, expected (N, 2)")
        if self.steps is not None and u.shape[0] != self.steps:
            raise ValueError(f"MujocoRobot: input of {u.shape[0]} steps, expected {self.steps}")
        bad = np.argwhere(~np.isfinite(u))
        if bad.size:
            k, j = bad[0]
            raise NonFiniteInput(
                f"MujocoRobot: trial {self.trials + 1}: input u[{k}, {j}] = {u[k, j]} is not finite "
                f"({len(bad)} non-finite entries); nothing was run"
            )
        return u

    def __call__(self, u):
        """Run one trial of the input ``u`` ((N, 2) or flat, time-major) and return the
        (N, 2) positions measured at the end of each control period."""
        mujoco = self._mujoco
        u = self._inputs(u)
        start = time.perf_counter()
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        y = np.empty_like(u)
        for k in range(u.shape[0]):
            d.ctrl[:] = u[k]
            mujoco.mj_step(m, d, nstep=self.substeps)
            y[k] = d.qpos[self.qpos]
        self.seconds.append(time.perf_counter() - start)
        unstable = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
        if unstable or not np.all(np.isfinite(y)):
            raise RuntimeError(f"MujocoRobot: trial {self.trials + 1}: the simulation became unstable")
        self.trials += 1
        self.max_abs_input = max(self.max_abs_input, float(np.abs(u).max(initial=0.0)))
        if np.any(u < self.limit[:, 0]) or np.any(u > self.limit[:, 1]):
            self.clamped_trials += 1
        if self.noise_std > 0:
            y = y + self._rng.normal(0.0, self.noise_std, size=y.shape)
        return y


def drive(kind, keys, nominal, robot, iterations, tolerance=TOLERANCE, guard=True):
    """One learning kind on the robot with ``ilc.TrialLoop``: a row of the table.

    With ``guard`` (the default) the loop guards the machine: no input beyond the config's
    ``[plant.actual] input_limit`` reaches the robot, and a run stops at its first sustained
    growth (status ``diverging``) and hands back its best input (``next_input``)."""
    row = {"kind": kind, "keys": keys}
    try:
        law = ilc.law(kind, nominal, **keys)
    except ValueError as e:  # newton on a linear nominal model: the registry's refusal
        return {**row, "status": "refused", "message": str(e).splitlines()[0]}
    robot.reset_counters()
    if guard:
        loop = ilc.TrialLoop(tolerance=tolerance, max_iterations=iterations, input_limit=nominal.input_limit)
    else:
        loop = ilc.TrialLoop(tolerance=tolerance, max_iterations=iterations, guard=False)
    out = loop.run(law, plant=robot, reference=nominal.reference, u0=nominal.u0)
    e = [float(v) for v in out["error_norms"]]
    best = int(np.nanargmin(e))
    return {
        **row,
        "status": out["status"],
        "message": out["message"],
        "iterations": out["iterations"],
        "best_error": e[best],
        "best_iteration": best,
        "last_error": e[-1],
        "max_abs_input": robot.max_abs_input,
        "clamped_trials": robot.clamped_trials,
        "trials": robot.trials,
        "ms_per_trial": 1e3 * float(np.mean(robot.seconds)),
        "error_norms": e,
        "stop_reason": out.get("stop_reason"),
        "guard_clipped": len(out.get("clipped", [])),
        "hands_back": None if out.get("next_input") is None else out["best_iteration"],
    }


def run_loop(kinds=None, iterations=40, config=CONFIG, robot=None, guard=True):
    """Every kind (or ``kinds``) on the robot: the rows of the ``loop`` table."""
    nominal = ilc.Nominal.from_config(str(config))
    robot = robot or MujocoRobot()
    kinds = list(ilc.kinds()) if kinds is None else list(kinds)
    return [drive(kind, KEYS.get(kind, {}), nominal, robot, iterations, guard=guard) for kind in kinds]


def print_table(rows):
    """The ``loop`` table, then the error history of every run that ended at more than twice
    its best error (it diverged, or learned and then unlearned)."""
    head = f"{'kind':<13} {'status':<15} {'best ‖e‖₂':>11} {'at k':>5} {'last ‖e‖₂':>11} {'max|u|':>10} {'clamped':>8} {'trials':>7} {'ms/trial':>9}"
    print(head)
    print("-" * len(head))
    for r in rows:
        if r["status"] == "refused":
            print(f"{r['kind']:<13} {'refused':<15} {r['message']}")
            continue
        print(
            f"{r['kind']:<13} {r['status']:<15} {r['best_error']:>11.4e} {r['best_iteration']:>5} "
            f"{r['last_error']:>11.4e} {r['max_abs_input']:>10.4g} {r['clamped_trials']:>8} "
            f"{r['trials']:>7} {r['ms_per_trial']:>9.1f}"
        )
    for r in rows:
        e = r.get("error_norms", [])
        if e and not e[-1] <= 2 * min(e):
            shown = ", ".join(f"{v:.4g}" for v in e[:12]) + (", …" if len(e) > 12 else "")
            print(f"\n{r['kind']}: ended at {e[-1] / min(e):.3g}× its best ({r['status']}): ‖e_k‖₂ = {shown}")


def read_input(path):
    """An ``ilc learn`` input file: its ``# ilc learn:`` line, the time step and the (N, m) input."""
    lines = path.read_text().splitlines()
    rows = [line for line in lines if line and not line.startswith("#")][1:]
    data = np.array([[float(v) for v in row.split(",")] for row in rows])
    dt = float(data[1, 0] - data[0, 0]) if len(data) > 1 else None
    return lines[0], dt, data[:, 1:]


def write_output(path, tag, y, dt):
    """The measured output file: the input's tag line, a header ``t,x,y``, one row per output step."""
    t = (np.arange(y.shape[0]) + 1) * dt
    rows = np.column_stack([t, y]).tolist()  # Python floats: repr reads back exactly
    text = tag + "\nt,x,y\n" + "".join(",".join(map(repr, row)) + "\n" for row in rows)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text)
    tmp.replace(path)  # `ilc learn step` never sees half a file


def ilc_binary(given=None):
    """The ``ilc`` CLI: ``given``, else ``$ILC_BIN``, else ``ilc`` on PATH."""
    found = given or os.environ.get("ILC_BIN") or shutil.which("ilc")
    if not found:
        raise FileNotFoundError("no `ilc` binary: pass --ilc, set ILC_BIN, or put ilc on PATH")
    return str(found)


def _ilc(ilc_bin, *args):
    """Run the ilc CLI; a failure is a RuntimeError with its exit code and its error line."""
    done = subprocess.run([ilc_bin, *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"ilc {' '.join(args)}: exit {done.returncode}: {done.stderr.strip()}")


def learn(folder, ilc_bin, iterations=40, robot=None, init=None, config=CONFIG, echo=print):
    """Play the machine of the ``ilc learn`` folder until the run ends or its iteration reaches
    ``iterations``; returns one record per step (what was run, the status after it)."""
    folder = pathlib.Path(folder)
    robot = robot or MujocoRobot()
    if init is not None and not (folder / "learn.json").exists():
        _ilc(ilc_bin, "learn", "init", str(config), "--run", init, "--out", str(folder))
    summary = json.loads((folder / "summary.json").read_text())
    records = []
    while summary["next"] is not None and summary["result"]["iterations"] < iterations:
        nxt = summary["next"]
        tag, dt, u = read_input(folder / nxt["input"])
        if dt is not None and abs(dt - robot.dt) > 1e-12:
            raise ValueError(f"{folder / nxt['input']}: dt = {dt}, the robot's control period is {robot.dt}")
        write_output(folder / nxt["output"], tag, robot(u), robot.dt)
        _ilc(ilc_bin, "learn", "step", str(folder))
        summary = json.loads((folder / "summary.json").read_text())
        e = summary["result"]["error_norms"]
        record = {
            "ran": nxt["input"],
            "saved": nxt["output"],
            "probe": nxt["probe"],
            "status": summary["status"],
            "iteration": summary["result"]["iterations"],
            "error": e[-1] if e else None,
        }
        records.append(record)
        err = "" if record["error"] is None else f"‖e‖₂ = {record['error']:.4e}"
        echo(f"ran {record['ran']:<15} saved {record['saved']:<17} → {record['status']:<16} iteration {record['iteration']:>3}  {err}")
    echo(f"{folder}: {summary['status']} ({robot.trials} runs on the robot, max|u| {robot.max_abs_input:.4g})")
    return records


def main(argv=None):
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="mode", required=True)
    lp = sub.add_parser("loop", help="every learning kind with ilc.TrialLoop on the robot")
    lp.add_argument("--iterations", type=int, default=None, help="per kind (default 40, --quick 5)")
    lp.add_argument("--quick", action="store_true", help=f"the CI version: {', '.join(QUICK_KINDS)}, {QUICK_ITERATIONS} iterations")
    lp.add_argument("--kinds", nargs="+", help="only these kinds")
    lp.add_argument("--config", default=str(CONFIG), help="the nominal model, reference and u0")
    lp.add_argument("--out", help="write the table as JSON here")
    lp.add_argument("--no-guard", action="store_true", help="run without the machine guard (to see what it prevents)")
    le = sub.add_parser("learn", help="play the machine of an `ilc learn` folder")
    le.add_argument("dir", help="the ilc learn folder")
    le.add_argument("--iterations", type=int, default=40, help="stop when the folder's iteration reaches it (default 40)")
    le.add_argument("--ilc", help="the ilc binary (default $ILC_BIN, else ilc on PATH)")
    le.add_argument("--init", metavar="RUN", help="ilc learn init --config's RUN first if DIR is not a folder yet")
    le.add_argument("--config", default=str(CONFIG), help="the config of --init (default configs/robot-mujoco.toml)")
    args = p.parse_args(argv)

    if args.mode == "loop":
        kinds = args.kinds or (QUICK_KINDS if args.quick else None)
        iterations = args.iterations or (QUICK_ITERATIONS if args.quick else 40)
        rows = run_loop(kinds, iterations, args.config, guard=not args.no_guard)
        print_table(rows)
        if args.out:
            pathlib.Path(args.out).write_text(json.dumps({"iterations": iterations, "rows": rows}, indent=1) + "\n")
            print(f"\nwrote {args.out}")
        return 0
    try:
        learn(args.dir, ilc_binary(args.ilc), args.iterations, init=args.init, config=args.config)
    except (OSError, RuntimeError, ValueError) as e:  # the robot's or ilc's refusal, one line
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
