#!/usr/bin/env python3
"""Writes the dense-study configs of docs/performance.md ("Dense studies at N = 200..2000"):
the seed scenario at dt = 10/N with collocation u_0 (waypoints at N/4, N/2, 3N/4), one `qp` and
one `lqr` run, 5 iterations each, as target/dense-study/n{N}.toml, and prints the commands that
time them beside the Python peer. Standard library only.

    python3 benches/peer/dense_study.py 200 500 1000 2000
"""
import os
import sys

TEMPLATE = """name = "seed-n{n}"
[time]
dt = {dt!r}
steps = {n}
[plant.nominal]
kind = "double_integrator"
velocity_gain = 1.0
[plant.actual]
kind = "double_integrator"
velocity_gain = 0.8
[reference]
kind = "circle"
center = [-1.0, 0.0]
radius = 1.0
[initial_input]
kind = "collocation"
u_max = 2.0
final_state = [0.0, 0.0, 0.0, 0.0]
waypoints = [
  {{ step = {q1}, position = [-1.0, 1.0] }},
  {{ step = {q2}, position = [-2.0, 0.0] }},
  {{ step = {q3}, position = [-1.0, -1.0] }},
]
[stop]
tolerance = 0.01
max_iterations = 5
[[run]]
name = "ilc-qp"
kind = "qp"
[[run]]
name = "ilc-lqr"
kind = "lqr"
q = 10.0
r = 0.1
"""


def main():
    sizes = [int(a) for a in sys.argv[1:]] or [200, 500, 1000, 2000]
    out = os.path.join("target", "dense-study")
    os.makedirs(out, exist_ok=True)
    for n in sizes:
        path = os.path.join(out, f"n{n}.toml")
        with open(path, "w") as f:
            f.write(TEMPLATE.format(n=n, dt=10.0 / n, q1=n // 4, q2=n // 2, q3=3 * n // 4))
        print(f"/usr/bin/time -f '%e s %M KB' target/release/ilc run {path} "
              f"--out {out}/out{n} --no-plots --quiet --force")
        print(f"/usr/bin/time -f '%e s %M KB' python3 ../shared/peer/ilc_peer.py --n {n} "
              f"--dt {10.0 / n!r} --method dc,qp,lqr --lqr-backends svd --qp-max-iter 5 "
              f"--lqr-max-iter 5 --no-diagnostics --quiet --json {out}/peer{n}.json")


if __name__ == "__main__":
    main()
