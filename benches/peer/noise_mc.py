#!/usr/bin/env python3
"""The Monte Carlo loop of `benches/benches/monte_carlo.rs` in numpy/scipy, beside it for
honest ratios, and a second, independent computation of the noise floor of issue 16.

ILC-QP with gain g on the seed (N = 200, dt = 0.05, G_actual = 0.8 G_nominal, the circle
reference, u_0 = 0): y = G_a u, y_measured = y + sigma * randn, u += g G_n^{-1} (r - y_measured),
60 updates, S = 100 seeds; the true error r - y per iteration. Closed form of the stationary
E|r - y|^2: 2 N sigma^2 (0.8 g)^2 / (1 - (1 - 0.8 g)^2).

    python3 benches/peer/noise_mc.py --seeds 100 --reps 5
(in the peer's venv: ../shared/peer/README.md). Prints JSON.
"""
import argparse
import json
import time

import numpy as np
import scipy.linalg as sla

from constrained_qp import circle, lifted_g


def monte_carlo(gn_lu, ga, r, gain, sigma, seeds, iterations, rng):
    n2 = r.size
    ms = np.zeros(iterations + 1)
    for _ in range(seeds):
        u = np.zeros(n2)
        for k in range(iterations + 1):
            y = ga @ u
            ms[k] += np.sum((r - y) ** 2)
            e = r - (y + sigma * rng.standard_normal(n2))
            u += gain * sla.lu_solve(gn_lu, e)
    return ms / seeds


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--sigma", type=float, default=0.01)
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args()
    gn = lifted_g(a.n)
    ga = 0.8 * gn
    r = circle(a.n)
    out = {"n": a.n, "seeds": a.seeds, "iterations": a.iterations, "sigma": a.sigma}
    for gain in (1.0, 0.25):
        times = []
        for rep in range(a.reps):
            t = time.perf_counter()
            lu = sla.lu_factor(gn)
            ms = monte_carlo(lu, ga, r, gain, a.sigma, a.seeds, a.iterations,
                             np.random.default_rng(rep))
            times.append(time.perf_counter() - t)
        x = 0.8 * gain
        closed = 2 * a.n * a.sigma ** 2 * x * x / (1 - (1 - x) ** 2)
        out[f"gain_{gain}"] = {
            "median_seconds": float(np.median(times)),
            "true_error_ms_last": float(ms[-1]),
            "closed_form": closed,
        }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
