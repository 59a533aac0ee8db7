#!/usr/bin/env python3
"""Writes servo-reference.csv: the reference of IterativeLearningControl2.jl's test suite
(docs/servo.md, ../shared/spec/servo-case.md), r(t) = sgn(sin t)((|sin t| + 0.01)^0.2 − 0.01^0.2)
at t_k = k·0.02 s, k = 0..471 (472 rows r(t_0)..r(t_471): a feedback plant's N + 1 rows), and
servo-square.csv: the square reference sgn(r(t)) of its constrained case.

Run from this folder: python3 servo-reference.py  (standard library only; repr() prints the
shortest decimal that round-trips the double, so the file is exact).
"""
import math

TS, STEPS = 0.02, 471


def r(t: float) -> float:
    s = math.sin(t)
    sgn = (s > 0) - (s < 0)
    return sgn * ((abs(s) + 0.01) ** 0.2 - 0.01 ** 0.2)


def sgn(v: float) -> float:
    return float((v > 0) - (v < 0))


for name, signal in (("servo-reference.csv", r), ("servo-square.csv", lambda t: sgn(r(t)))):
    with open(name, "w") as f:
        f.write("r\n")
        for k in range(STEPS + 1):
            f.write(repr(signal(k * TS)) + "\n")
