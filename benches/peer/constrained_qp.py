#!/usr/bin/env python3
"""One constrained-ILC update in Python, the same QP as `benches/benches/constrained.rs`.

min_v (v - u)' W (v - u) + alpha v' F,  W = q G'G + r I,  F = q G'(-e) + r u,  |v|_inf <= 2,
on the seed's planar double integrator (ZOH, dt = 10/N), q = 1, r = 1e-6, alpha = 2, u = 0,
e = the circle reference. Built once (numpy for G and P, clarabel's Python API), then timed as
`solver.update(q=...)` + `solver.solve()`, as the Rust law does per iteration. Two
formulations: `dense` (P = 2(q G'G + r I), what a script would write) and `sparse` (the Rust
law's: the states as variables, the dynamics as equalities). Prints JSON.

    python3 benches/peer/constrained_qp.py --n 200 1000 --reps 20
(in the peer's venv: ../shared/peer/README.md; run beside `cargo bench --bench constrained`).
"""
import argparse
import json
import time

import clarabel
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp


def seed_model(n):
    dt = 10.0 / n
    a = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]], float)
    b = np.array([[0, 0], [1, 0], [0, 0], [0, 1]], float)
    c = np.array([[1, 0, 0, 0], [0, 0, 1, 0]], float)
    m = np.zeros((6, 6))
    m[:4, :4], m[:4, 4:] = a, b
    e = sla.expm(m * dt)
    return e[:4, :4], e[:4, 4:], c


def lifted_g(n):
    ad, bd, c = seed_model(n)
    blocks = np.empty((n, 2, 2))
    x = bd.copy()
    for k in range(n):
        blocks[k] = c @ x
        x = ad @ x
    i = np.arange(n)
    d = i[:, None] - i[None, :]
    mask = d >= 0
    g4 = np.zeros((n, n, 2, 2))
    g4[mask] = blocks[d[mask]]
    return g4.transpose(0, 2, 1, 3).reshape(2 * n, 2 * n)


def circle(n):
    th = 2 * np.pi * np.arange(1, n + 1) / n
    return np.column_stack([-1 + np.cos(th), np.sin(th)]).ravel()


def timed(solver, linear, reps):
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        solver.update(q=linear())
        sol = solver.solve()
        times.append(time.perf_counter() - t)
    return sol, times


def sparse(n, reps, q=1.0, r=1e-6, alpha=2.0, u_max=2.0):
    """The formulation of the Rust law: z = [v; w_1..w_N], w_{t+1} = A w_t + B v_t as
    equalities, y_t = C w_{t+1}; P = 2 blockdiag(r I, q C'C ...)."""
    t0 = time.perf_counter()
    ad, bd, c = seed_model(n)
    nx, nu = 4, 2
    nv, nw = n * nu, n * nx
    # y = H z with H = [0, blockdiag(C)].
    h = sp.hstack([sp.csc_matrix((2 * n, nv)), sp.kron(sp.eye(n), c)], format="csc")
    p = sp.block_diag([2 * r * sp.eye(nv), 2 * q * (h[:, nv:].T @ h[:, nv:])], format="csc")
    p = sp.triu(p, format="csc")
    # w_{t+1} - A w_t - B v_t = 0.
    shift = sp.kron(sp.eye(n, k=-1), ad)
    a_eq = sp.hstack([-sp.kron(sp.eye(n), bd), sp.eye(nw) - shift], format="csc")
    a_box = sp.hstack([sp.eye(nv), sp.csc_matrix((nv, nw))], format="csc")
    a = sp.vstack([a_eq, a_box, -a_box], format="csc")
    b = np.concatenate([np.zeros(nw), np.full(2 * nv, u_max)])
    cones = [clarabel.ZeroConeT(nw), clarabel.NonnegativeConeT(2 * nv)]
    u, e = np.zeros(nv), circle(n)
    g = lifted_g(n) if n <= 2000 else None

    def linear():
        gu = g @ u if g is not None else np.zeros(2 * n)
        w = 2 * gu + alpha * e
        lin = -q * (h.T @ w)
        lin[:nv] += (alpha - 2) * r * u
        return lin

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.static_regularization_constant = 1e-10
    solver = clarabel.DefaultSolver(p, linear(), a, b, cones, settings)
    setup = time.perf_counter() - t0
    sol, times = timed(solver, linear, reps)
    return report("sparse", n, setup, times, sol, np.array(sol.x)[:nv])


def report(form, n, setup, times, sol, v):
    return {
        "formulation": form,
        "n": n,
        "setup_seconds": setup,
        "update_median_seconds": float(np.median(times)),
        "update_min_seconds": float(np.min(times)),
        "clarabel_iterations": sol.iterations,
        "status": str(sol.status),
        "max_abs_v": float(np.max(np.abs(v))),
        "clarabel": clarabel.__version__,
        "numpy": np.__version__,
    }


def dense(n, reps, q=1.0, r=1e-6, alpha=2.0, u_max=2.0):
    """The textbook formulation: P = 2(q G'G + r I) dense, bounds as rows."""
    t0 = time.perf_counter()
    g = lifted_g(n)
    nv = g.shape[1]
    w = q * (g.T @ g) + r * np.eye(nv)
    p = sp.triu(sp.csc_matrix(2 * w), format="csc")
    a = sp.vstack([sp.eye(nv), -sp.eye(nv)], format="csc")
    bvec = np.full(2 * nv, u_max)
    u, e = np.zeros(nv), circle(n)

    def linear():
        f = q * (g.T @ (-e)) + r * u
        return -2.0 * (w @ u) + alpha * f

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(p, linear(), a, bvec, [clarabel.NonnegativeConeT(2 * nv)], settings)
    setup = time.perf_counter() - t0
    sol, times = timed(solver, linear, reps)
    return report("dense", n, setup, times, sol, np.array(sol.x))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[200, 1000])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--form", choices=["dense", "sparse", "both"], default="both")
    args = ap.parse_args()
    forms = {"dense": [dense], "sparse": [sparse], "both": [dense, sparse]}[args.form]
    print(json.dumps([f(n, args.reps) for n in args.n for f in forms], indent=1))


if __name__ == "__main__":
    main()
