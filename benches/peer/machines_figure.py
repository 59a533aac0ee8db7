"""docs/img/machines.png: ‖e_k‖₂ of every learning kind on the seed, on robot-lag and on the
MuJoCo robot, side by side, with the machine guard on (docs/analysis.md, "A machine nobody
modelled"). Reads the results the commands below write (needs matplotlib):

    ilc run configs/seed.toml --out target/mach/seed --set guard.enabled=true --no-plots --quiet
    ilc run configs/robot-lag.toml --out target/mach/robot-lag --set guard.enabled=true --no-plots --quiet
    python crates/ilc-py/examples/mujoco_robot.py loop --out target/mach/mujoco.json
    python benches/peer/machines_figure.py target/mach docs/img/machines.png
"""
import json
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

src, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])


def runs_of(summary):
    return [(f"{r['name']} ({r['kind']})", r["error_norms"], r["status"]) for r in summary["runs"] if r["kind"] != "mpc"]


panels = [
    ("the seed (gain 0.8)", runs_of(json.loads((src / "seed" / "summary.json").read_text()))),
    ("robot-lag (damping, τ = 20 ms)", runs_of(json.loads((src / "robot-lag" / "summary.json").read_text()))),
    (
        "MuJoCo robot (friction, τ = 10 ms, ±40 N)",
        [(r["kind"], r["error_norms"], r["status"]) for r in json.loads((src / "mujoco.json").read_text())["rows"] if "error_norms" in r],
    ),
]
fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), sharey=True)
for ax, (title, runs) in zip(axes, panels):
    for label, e, status in runs:
        k = range(len(e))
        line, = ax.semilogy(k, [x if x is not None else float("nan") for x in e], label=f"{label}: {status}")
        if status == "diverging":
            ax.plot(len(e) - 1, e[-1], "x", color=line.get_color(), markersize=9)
    ax.axhline(0.01, color="grey", lw=0.8, ls="--")
    ax.set_xlim(0, 50)
    ax.set_title(title)
    ax.set_xlabel("iteration k")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
axes[0].set_ylabel("‖e_k‖₂ [m]")
fig.suptitle("Every learning kind with the machine guard on (× : stopped, status diverging; dashed: tolerance 0.01)")
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"wrote {out}")
