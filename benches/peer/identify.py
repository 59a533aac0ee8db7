#!/usr/bin/env python3
"""The Python peer of `benches/benches/identify.rs`: the same Markov-block estimate of robot-lag
from the same trials, in numpy/scipy, timed beside ours and compared with our blocks.

The data are ours: `identify_case` (benches/examples/identify_case.rs) writes each case's trials
and our estimate into target/ident-bench/<case>-<N>/ (u.npy: trials x N x m, y.npy: trials x N x p,
markov.npy: L x p x m, free_response.npy: N x p, ours.json). The peer then does, from the raw trials,
what `ilc_ident::identify` does:

* the Helmert contrasts of the trials (orthonormal, orthogonal to the mean: the unknown free
  response d drops out), as `Trials::contrasts`;
* the blocks T_0..T_{L-1} (L = N) by one of
  - `lstsq`: the dense regressor Phi[(s, i), (k, j)] = v_s[i - k, j] and numpy.linalg.lstsq
    (LAPACK gelsd, an SVD), the peer of our `least_squares` path;
  - `triangular`: the same system with its rows in time-major order (i, s): block lower-triangular
    Toeplitz with diagonal blocks V_0^T, which for these impulse trials is lower triangular, so
    scipy.linalg.solve_triangular on the dense matrix; the peer of our `triangular` path;
  - `recursion`: our block recursion T_k = (Z_k - sum_{i=1..k} T_{k-i} V_i) V_0^{-1}, one numpy
    einsum over i per k (O(N^2), no dense matrix);
  - `kernel`: our kernel estimate, ported line by line from crates/ilc-ident/src/kernel.rs and
    estimate.rs (TC kernel on the 0/1/2-times differenced impulse response, the same grids and
    golden-section searches over alpha and gamma, the marginal likelihood, the posterior mean);
* d = the mean over the trials of y - G^ u (FFT convolution).

Each (case, method) runs in its own subprocess with a timeout; times are wall-clock medians of
`--reps` calls (time.perf_counter) after one untimed call, the peak RSS is the child's ru_maxrss.
`--threads T` sets OPENBLAS_NUM_THREADS=T in the children (ours runs faer sequentially: T = 1 is the
like-for-like figure; on a loaded 2-core machine OpenBLAS's 2 threads made the 400 x 400 kernel
evaluations up to 50x slower). The difference to our
estimate is max_k ||T_k(peer) - T_k(ours)||_F / ||T_k(ours)||_F. Prints one JSON line per run and
writes them all to --json.

    target/py-venv/bin/python benches/peer/identify.py --data target/ident-bench \\
        --runs exact-200:lstsq exact-1000:lstsq exact-1000:triangular exact-10000:triangular \\
               exact-10000:recursion kernel-200:kernel exact-10000:lstsq \\
        --threads 1 --timeout 600 --json target/ident-bench/peer.json
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

import numpy as np
import scipy
import scipy.linalg as sla
import scipy.signal as sig


# ---------------------------------------------------------------- common to every method
def contrasts(x):
    """Helmert contrasts of the trials x (K x N x w): K-1 orthonormal combinations orthogonal to
    the mean, in the order and with the arithmetic of `Trials::contrasts`."""
    k = x.shape[0]
    out = np.empty((k - 1,) + x.shape[1:])
    for s in range(1, k):
        scale = 1.0 / np.sqrt(s * (s + 1))
        acc = np.zeros(x.shape[1:])
        for t in range(s + 1):
            w = scale if t < s else -s * scale
            acc += w * x[t]
        out[s - 1] = acc
    return out


def regressor(v, length):
    """Phi (S*N x L*m), rows (s, i), columns (k, j): Phi[(s, i), (k, j)] = v_s[i - k, j]."""
    s_count, n, m = v.shape
    phi = np.zeros((s_count, n, length, m))
    zeros = np.zeros(length)
    for s in range(s_count):
        for j in range(m):
            phi[s, :, :, j] = sla.toeplitz(v[s, :, j], zeros)
    return phi.reshape(s_count * n, length * m)


def theta_to_markov(theta, length, m, p):
    """theta (L*m x p), row k*m + j, column c  ->  markov (L x p x m), T_k[c, j]."""
    return theta.reshape(length, m, p).transpose(0, 2, 1)


def free_response(markov, u, y):
    """d = mean_t (y_t - G^ u_t), G^ u by FFT convolution of each (c, j) pair."""
    k, n, m = u.shape
    p = y.shape[2]
    d = np.zeros((n, p))
    for t in range(k):
        g = np.zeros((n, p))
        for c in range(p):
            for j in range(m):
                g[:, c] += sig.fftconvolve(markov[:, c, j], u[t, :, j])[:n]
        d += (y[t] - g) / k
    return d


# ---------------------------------------------------------------- the exact paths
def solve_lstsq(vu, vy, length):
    phi = regressor(vu, length)
    z = vy.reshape(-1, vy.shape[2])
    theta, _, rank, _ = np.linalg.lstsq(phi, z, rcond=None)
    if rank < phi.shape[1]:
        raise RuntimeError(f"rank {rank} < {phi.shape[1]}")
    return theta_to_markov(theta, length, vu.shape[2], vy.shape[2])


def solve_triangular(vu, vy, length):
    s_count, n, m = vu.shape
    if s_count != m or length != n:
        raise RuntimeError("the triangular peer needs m contrasts and L = N")
    # Rows (i, s), columns (k, j): A[(i, s), (k, j)] = v_s[i - k, j], block (i, k) = V_{i-k}^T.
    a = np.zeros((n, s_count, length, m))
    zeros = np.zeros(length)
    for s in range(s_count):
        for j in range(m):
            a[:, s, :, j] = sla.toeplitz(vu[s, :, j], zeros)
    a = a.reshape(n * s_count, length * m)
    if np.any(np.triu(a[: 2 * m, : 2 * m], 1)):
        raise RuntimeError("V_0^T is not lower triangular: solve_triangular does not apply")
    z = vy.transpose(1, 0, 2).reshape(n * s_count, -1)  # rows (i, s)
    theta = sla.solve_triangular(a, z, lower=True, check_finite=False)
    return theta_to_markov(theta, length, m, vy.shape[2])


def solve_recursion(vu, vy, length):
    s_count, n, m = vu.shape
    p = vy.shape[2]
    used_u, used_y = vu[:m], vy[:m]
    vmat = used_u.transpose(1, 2, 0)  # V_i[j, s] = v_s[i, j]
    zmat = used_y.transpose(1, 2, 0)  # Z_k[c, s] = z_s[k, c]
    lu = sla.lu_factor(vmat[0])
    t = np.zeros((length, p, m))
    for k in range(length):
        rhs = zmat[k].copy()
        if k:
            # sum_{i=1..k} T_{k-i} V_i
            rhs -= np.einsum("icj,ijs->cs", t[k - 1 :: -1][:k], vmat[1 : k + 1])
        # T_k V_0 = rhs  <=>  V_0^T T_k^T = rhs^T
        t[k] = sla.lu_solve(lu, rhs.T, trans=1).T
    return t


# ---------------------------------------------------------------- the kernel path
def golden(lo, hi, iterations, f):
    r = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - r * (hi - lo), lo + r * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(iterations):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - r * (hi - lo)
            fa = f(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + r * (hi - lo)
            fb = f(b)
    return a if fa < fb else b


def tc_factor(length, alpha, integrators):
    q = np.arange(length)
    a2 = alpha ** (q + 1.0) * (1.0 - alpha)
    a2[-1] = alpha ** float(length)
    r = np.triu(np.broadcast_to(np.sqrt(a2), (length, length)))
    for _ in range(integrators):
        r = np.cumsum(r, axis=0)
    return r


def kernel_evaluate(gram, b, zz, rows, m, length, integrators, alpha):
    p = zz.size
    rf = np.kron(tc_factor(length, alpha, integrators), np.eye(m))
    a = rf.T @ (gram @ rf)
    a = 0.5 * (a + a.T)
    lam, v = np.linalg.eigh(a)
    lam = np.maximum(lam, 0.0)
    c = v.T @ (rf.T @ b)
    n_tot = float(rows * p)
    c2 = c**2

    def objective(log_gamma):
        gamma = 10.0**log_gamma
        q = max(float(np.sum(zz) - np.sum(c2 / (lam[:, None] + gamma))), np.finfo(float).tiny)
        logdet = float(np.sum(np.log1p(lam / gamma)))
        return n_tot * np.log(q / n_tot) + p * logdet

    top = np.log10(max(lam.max(), np.finfo(float).tiny))
    grid = top - 11.0 + 17.0 * np.arange(61) / 60.0
    ibest = int(np.argmin([objective(g) for g in grid]))
    lo, hi = grid[max(ibest - 1, 0)], grid[min(ibest + 1, grid.size - 1)]
    log_gamma = golden(lo, hi, 30, objective)
    gamma = 10.0**log_gamma
    q = float(np.sum(zz) - np.sum(c2 / (lam[:, None] + gamma)))
    w = rf @ (v / np.sqrt(lam + gamma))
    theta = w @ (c / np.sqrt(lam + gamma)[:, None])
    return {"objective": objective(log_gamma), "integrators": integrators, "alpha": alpha,
            "sigma2": max(q / n_tot, 0.0), "gamma": gamma, "theta": theta}


def solve_kernel(vu, vy, length):
    m, p = vu.shape[2], vy.shape[2]
    phi = regressor(vu, length)
    z = vy.reshape(-1, p)
    gram = phi.T @ phi
    b = phi.T @ z
    zz = np.sum(z**2, axis=0)
    rows = phi.shape[0]
    best = None
    for d in (0, 1, 2):
        def ev(x):
            return kernel_evaluate(gram, b, zz, rows, m, length, d, 1.0 - 10.0 ** (-x))

        grid = 0.05 + 4.0 * np.arange(14) / 13.0
        scores = [ev(x)["objective"] for x in grid]
        ib = int(np.argmin(scores))
        lo, hi = grid[max(ib - 1, 0)], grid[min(ib + 1, grid.size - 1)]
        x = golden(lo, hi, 10, lambda x: ev(x)["objective"])
        e = ev(x)
        if best is None or e["objective"] < best["objective"]:
            best = e
    solve_kernel.last = {k: best[k] for k in ("integrators", "alpha", "sigma2", "gamma", "objective")}
    solve_kernel.last["scale"] = best["sigma2"] / best["gamma"]
    return theta_to_markov(best["theta"], length, m, p)


METHODS = {"lstsq": solve_lstsq, "triangular": solve_triangular, "recursion": solve_recursion,
           "kernel": solve_kernel}


# ---------------------------------------------------------------- one run (in a subprocess)
def one(folder, method, reps):
    u, y = np.load(os.path.join(folder, "u.npy")), np.load(os.path.join(folder, "y.npy"))
    ours = np.load(os.path.join(folder, "markov.npy"))
    ours_d = np.load(os.path.join(folder, "free_response.npy"))
    n = u.shape[1]
    solve = METHODS[method]
    times, solve_times = [], []
    if reps > 1:  # one untimed call first (imports, BLAS threads), as criterion warms up
        solve(contrasts(u), contrasts(y), n)
    for _ in range(reps):
        t0 = time.perf_counter()
        vu, vy = contrasts(u), contrasts(y)
        t1 = time.perf_counter()
        markov = solve(vu, vy, n)
        t2 = time.perf_counter()
        d = free_response(markov, u, y)
        t3 = time.perf_counter()
        times.append(t3 - t0)
        solve_times.append(t2 - t1)
    diff = np.linalg.norm(markov - ours, axis=(1, 2)) / np.linalg.norm(ours, axis=(1, 2))
    out = {
        "n": n, "method": method, "reps": reps,
        "seconds": statistics.median(times), "seconds_all": times,
        "solve_seconds": statistics.median(solve_times),
        "max_relative_block_difference": float(diff.max()),
        "argmax_block": int(diff.argmax()),
        "relative_difference_all_blocks": float(np.linalg.norm(markov - ours) / np.linalg.norm(ours)),
        "free_response_max_abs_difference": float(np.abs(d - ours_d).max()),
        "peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    }
    if method == "kernel":
        out["hyperparameters"] = solve_kernel.last
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="target/ident-bench")
    ap.add_argument("--runs", nargs="+", default=["exact-200:lstsq", "exact-1000:lstsq",
                    "exact-1000:triangular", "exact-10000:triangular", "exact-10000:recursion",
                    "kernel-200:kernel"], help="CASE-N:METHOD ...")
    ap.add_argument("--reps", type=int, default=0, help="calls per run (0: 7 below N = 1000, 3 up to 10^4, 1 for lstsq at 10^4)")
    ap.add_argument("--timeout", type=float, default=600)
    ap.add_argument("--threads", type=int, help="OPENBLAS_NUM_THREADS for the children (default: OpenBLAS's own)")
    ap.add_argument("--json")
    ap.add_argument("--one", nargs=3, metavar=("FOLDER", "METHOD", "REPS"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(one(a.one[0], a.one[1], int(a.one[2]))))
        return
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    if a.threads:
        env["OPENBLAS_NUM_THREADS"] = str(a.threads)
    results = []
    for run in a.runs:
        case, method = run.split(":")
        n = int(case.rsplit("-", 1)[1])
        reps = a.reps or (7 if n < 1000 else 1 if (n >= 10000 and method == "lstsq") else 3)
        rec = {"case": case, "method": method}
        folder = os.path.join(a.data, case)
        cmd = [sys.executable, os.path.abspath(__file__), "--one", folder, method, str(reps)]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=a.timeout, env=env)
            if p.returncode == 0:
                rec.update(json.loads(p.stdout.strip().splitlines()[-1]))
                rec["status"] = "ok"
            else:
                rec["status"] = f"failed (exit {p.returncode})"
                rec["stderr"] = p.stderr.strip()[-2000:]
        except subprocess.TimeoutExpired:
            rec["status"] = f"timeout (> {a.timeout:g} s for {reps} call(s))"
        with open(os.path.join(folder, "ours.json")) as f:
            ours = json.loads(f.readline())
        rec["ours_path"], rec["ours_seconds_one_call"] = ours["path"], ours["seconds"]
        results.append(rec)
        print(json.dumps({k: v for k, v in rec.items() if k != "seconds_all"}), flush=True)
    if a.json:
        doc = {"numpy": np.__version__, "scipy": scipy.__version__,
               "python": sys.version.split()[0], "openblas_num_threads": env.get("OPENBLAS_NUM_THREADS", "default"),
               "runs": results}
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
