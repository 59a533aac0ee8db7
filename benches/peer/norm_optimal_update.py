# Run: ILC from crates/ilc-py installed (pip install ./crates/ilc-py), then python3 benches/peer/norm_optimal_update.py
"""norm_optimal's update from Python at N = 200 and 2000 (the two-pass Riccati form) against
numpy with a precomputed dense gain L = (GᵀG + rI)⁻¹Gᵀ on the same machine; the same u."""
import time
import numpy as np
import ilc

DT, R = 0.05, 1e-4
for n in (200, 2000):
    nom = ilc.Nominal(ilc.StateSpace.double_integrator_2d(1.0).discretize(DT), n)
    law = ilc.law("norm_optimal", nom, q=1.0, r=R)
    rng = np.random.default_rng(1)
    u = rng.standard_normal((n, 2)) * 0.1
    y = rng.standard_normal((n, 2))
    r = rng.standard_normal((n, 2))
    got = law.update(u, y, r)
    reps = 3000 if n == 200 else 300
    t = time.perf_counter()
    for _ in range(reps):
        law.update(u, y, r)
    ours = (time.perf_counter() - t) / reps
    # numpy: the ZOH double integrator's lifted G (window from y_1), time-major, 2 channels
    i, j = np.indices((n, n))
    g1 = np.where(i >= j, DT * DT * (i - j + 0.5), 0.0)
    g = np.kron(g1, np.eye(2))
    L = np.linalg.solve(g.T @ g + R * np.eye(2 * n), g.T)
    e = (r - y).reshape(-1)
    uf = u.reshape(-1)
    t = time.perf_counter()
    for _ in range(reps if n == 200 else 30):
        want = uf + L @ e
    theirs = (time.perf_counter() - t) / (reps if n == 200 else 30)
    # A third algorithm: Δu = V diag(s/(s² + r)) Uᵀe from the SVD of G (no normal equations).
    U, sv, Vt = np.linalg.svd(g)
    exact = Vt.T @ ((sv / (sv * sv + R)) * (U.T @ e))
    scale = np.max(np.abs(exact))
    ours_off = np.max(np.abs(got.reshape(-1) - uf - exact)) / scale
    numpy_off = np.max(np.abs(want - uf - exact)) / scale
    print(f"N = {n}: ilc {ours * 1e6:.1f} µs, numpy precomputed gain {theirs * 1e6:.1f} µs ({theirs / ours:.0f}×); off the SVD's Δu: ilc {ours_off:.1e}, numpy's gain {numpy_off:.1e} of max|Δu|")
