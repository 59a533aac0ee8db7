#!/usr/bin/env python3
"""Writes the smooth references of the basis-function feedforward (docs/tasks.md): planar paths
(x(s), y(s)) through the origin, traversed with the progress s(t) = S7(t / T), T = N·dt = 10 s,
S7(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷. S7 has zero velocity, acceleration and jerk at τ = 0 and 1,
so every path starts and ends at rest at the origin (or at its end point), which a smooth input
can follow: the seed's circle starts with a velocity jump that no input of a force actuator
achieves.

Rows: the output steps k = 1..N (t_k = k·dt), columns x, y: the `csv` reference of a
double-integrator robot (dt = 0.05, N = 200).

Training: train-circle (the seed's circle), train-eight (a figure eight), train-line (out and
back along a line). Testing (never seen in training): test-ellipse, test-sbend (an S-shaped
transfer to (2, 1)), test-rose (a three-petal rose: the fastest of them).

Run from this folder: python3 smooth-paths.py  (standard library only; repr() prints the
shortest decimal that round-trips the double, so the files are exact).
"""
import math

DT, STEPS = 0.05, 200
TAU = 2.0 * math.pi


def s7(tau: float) -> float:
    return tau**4 * (35.0 - 84.0 * tau + 70.0 * tau**2 - 20.0 * tau**3)


PATHS = {
    "train-circle": lambda s: (math.cos(TAU * s) - 1.0, math.sin(TAU * s)),
    "train-eight": lambda s: (math.sin(TAU * s), 0.5 * math.sin(2.0 * TAU * s)),
    "train-line": lambda s: (1.5 * math.sin(math.pi * s), -0.75 * math.sin(math.pi * s)),
    "test-ellipse": lambda s: (1.2 * (1.0 - math.cos(TAU * s)), 0.7 * math.sin(TAU * s)),
    "test-sbend": lambda s: (2.0 * s, s - 0.35 * math.sin(TAU * s)),
    "test-rose": lambda s: (
        0.8 * math.sin(3.0 * math.pi * s) * math.cos(math.pi * s),
        0.8 * math.sin(3.0 * math.pi * s) * math.sin(math.pi * s),
    ),
}

for name, path in PATHS.items():
    with open(f"{name}.csv", "w") as f:
        f.write("x,y\n")
        for k in range(1, STEPS + 1):
            x, y = path(s7(k * DT / (STEPS * DT)))
            f.write(f"{x!r},{y!r}\n")
