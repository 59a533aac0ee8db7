"""Quickstart: the seed's Table 1 from Python, then a learning law driven by a Python plant.

Run from the repository root after `pip install ./crates/ilc-py`:

    python crates/ilc-py/examples/quickstart.py [--out FOLDER]

With matplotlib installed it also saves the convergence figure as FOLDER/quickstart.png
(default FOLDER: results/quickstart under the current directory, created if missing).
"""
import argparse
import pathlib

import numpy as np

import ilc

ap = argparse.ArgumentParser(description="The seed's Table 1 from Python, then a Python plant.")
ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results") / "quickstart",
                help="folder for quickstart.png (default: results/quickstart)")
args = ap.parse_args()

root = pathlib.Path(__file__).resolve().parents[3]
summary = ilc.run(root / "configs" / "seed.toml")

# Table 1: every method of the seed, how it ended and after how many iterations.
print(f"{'run':<10} {'kind':<9} {'status':<15} {'iterations':>10} {'final ‖e‖₂':>12}")
for r in summary["runs"]:
    print(
        f"{r['name']:<10} {r['kind']:<9} {r['status']:<15} {r['iterations']:>10} {r['final_error']:>12.3e}"
    )

# Your own plant: any callable u -> y. Here the seed's actual plant (velocity gain 0.8),
# simulated by ilc; replace `machine` by a call to your hardware or simulator.
N, dt = 200, 0.05
nominal = ilc.StateSpace.double_integrator_2d(1.0).discretize(dt)
actual = ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(dt), N)
nom = ilc.Nominal(nominal, N)
t = (np.arange(N) + nom.first_output_step) * dt
theta = 2 * np.pi * t / (N * dt)
reference = np.column_stack([np.cos(theta) - 2.0, np.sin(theta)])


def machine(u):
    return actual(u)


law = ilc.law("qp", nom, gain=0.5)
out = ilc.TrialLoop(tolerance=1e-3, max_iterations=50).run(
    law, plant=machine, reference=reference, u0=np.zeros((N, 2))
)
print(f"\nILC-QP (gain 0.5) on a Python plant: {out['status']} after {out['iterations']} iterations")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    plt = None
if plt is not None:
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in summary["runs"]:
        if r["error_norms"]:
            ax.semilogy(r["error_norms"], label=r["name"])
    ax.set_xlabel("iteration k")
    ax.set_ylabel("‖e_k‖₂")
    ax.set_xlim(0, 60)
    ax.legend()
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "quickstart.png", dpi=120)
    print(f"saved {args.out / 'quickstart.png'}")
