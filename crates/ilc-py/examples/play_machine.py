"""A stand-in for the machine of an `ilc learn` folder: runs the input the folder asks for on
the seed's actual plant (the planar double integrator with velocity gain 0.8, dt = 0.05,
N = 200, simulated by ilc) and saves the output file it names, with the input's
`# ilc learn:` line copied in. Replace the simulation by your machine's run.

    python crates/ilc-py/examples/play_machine.py DIR
"""
import json
import pathlib
import sys

import numpy as np

import ilc

folder = pathlib.Path(sys.argv[1])
nxt = json.loads((folder / "summary.json").read_text())["next"]
if nxt is None:
    sys.exit(f"{folder}: the run has ended (`ilc learn status {folder}`)")
text = (folder / nxt["input"]).read_text()
tag = text.splitlines()[0]
rows = [line for line in text.splitlines() if line and not line.startswith("#")][1:]
u = np.array([[float(v) for v in row.split(",")[1:]] for row in rows])
N, dt = u.shape[0], 0.05
plant = ilc.simulate_plant(ilc.StateSpace.double_integrator_2d(0.8).discretize(dt), N)
y = plant(np.ascontiguousarray(u))
t = (np.arange(y.shape[0]) + 1) * dt
with open(folder / nxt["output"], "w") as f:
    f.write(tag + "\n")
    np.savetxt(f, np.column_stack([t, y]), delimiter=",", header="t,x,y", comments="", fmt="%.17g")
print(f"ran {nxt['input']}, saved {nxt['output']}")
