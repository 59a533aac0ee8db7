#!/usr/bin/env python3
"""The MPC step with an active bound: our active-set method and clarabel (Rust) against osqp and
clarabel (Python) on the same QPs, measured in one run on one machine.

    cargo build --release -p ilc-bench --example mpc_qps
    target/peer-venv/bin/python benches/peer/mpc_box_qp.py [--reps 2000] [--json target/mpc-box-qp.json]

The script first runs `target/release/examples/mpc_qps`, which replays the seed's MPC trial
(N_p = 20, Q = 10, R = 0.1, |u| <= 2, and the same with |u| <= 0.5), times our two solvers per
bound-active step and writes every step's QP (H, q_k) and both plans. Then it replays the same
q_k sequence through osqp set up exactly as the peer's MPC (`../shared/peer/ilc_peer.py`:
P = triu(H), A = I, eps_abs = eps_rel = 1e-7, warm_starting, no polishing; the whole trial's
q_k in order, so osqp warm-starts from the previous step as in the peer) and through Python
clarabel (a new solver per step, as the peer does), timing the bound-active steps only.
Differences are the largest |U - U_ours| over the horizon and over the bound-active steps, and
each solver's objective excess over ours, ½UᵀHU + qᵀU − (the same at U_ours).
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import scipy.sparse as sp

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def objective(H, q, u):
    return 0.5 * u @ H @ u + q @ u


def osqp_replay(H, steps, u_max, reps):
    import osqp

    n = H.shape[0]
    prob = osqp.OSQP()
    prob.setup(P=sp.triu(sp.csc_matrix(H), format="csc"), q=np.zeros(n),
               A=sp.identity(n, format="csc"), l=-u_max * np.ones(n), u=u_max * np.ones(n),
               verbose=False, eps_abs=1e-7, eps_rel=1e-7, warm_starting=True, polishing=False,
               max_iter=20000)
    per_rep, sols, bad = [], {}, 0
    for _ in range(reps):
        total, count = 0.0, 0
        for s in steps:
            q = np.asarray(s["q"])
            t0 = time.perf_counter()
            prob.update(q=q)
            r = prob.solve()
            t = time.perf_counter() - t0
            if s["bound_active"]:
                total += t
                count += 1
                sols[s["k"]] = np.array(r.x)
                bad += r.info.status != "solved"
        per_rep.append(total / max(count, 1))
    return float(np.median(per_rep)), sols, bad // reps


def clarabel_replay(H, steps, u_max, reps):
    import clarabel

    n = H.shape[0]
    P = sp.triu(sp.csc_matrix(H), format="csc")
    A = sp.vstack([sp.identity(n), -sp.identity(n)], format="csc")
    b = u_max * np.ones(2 * n)
    cones = [clarabel.NonnegativeConeT(2 * n)]
    st = clarabel.DefaultSettings()
    st.verbose = False
    per_rep, sols = [], {}
    active = [s for s in steps if s["bound_active"]]
    for _ in range(reps):
        t0 = time.perf_counter()
        for s in active:
            r = clarabel.DefaultSolver(P, np.asarray(s["q"]), A, b, cones, st).solve()
            sols[s["k"]] = np.array(r.x)
        per_rep.append((time.perf_counter() - t0) / max(len(active), 1))
    return float(np.median(per_rep)), sols


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000, help="replays of the trial (Rust, osqp)")
    ap.add_argument("--json", default=os.path.join(ROOT, "target", "mpc-box-qp.json"))
    ap.add_argument("--qps", default=os.path.join(ROOT, "target", "mpc-qps.json"))
    args = ap.parse_args()
    exe = os.path.join(ROOT, "target", "release", "examples", "mpc_qps")
    if not os.path.exists(exe):
        sys.exit(f"{exe} is missing: cargo build --release -p ilc-bench --example mpc_qps")
    subprocess.run([exe, args.qps, str(args.reps)], check=True)
    with open(args.qps) as f:
        data = json.load(f)
    rows = []
    for c in data["cases"]:
        H = np.array(c["hessian"])
        steps = c["steps"]
        u_max = c["u_max"]
        ours = {s["k"]: np.array(s["u_active_set"]) for s in steps if s["bound_active"]}
        ipm_rust = {s["k"]: np.array(s["u_clarabel"]) for s in steps if s["bound_active"]}
        t_osqp, osqp_sol, osqp_bad = osqp_replay(H, steps, u_max, max(args.reps // 10, 20))
        t_cl, cl_sol = clarabel_replay(H, steps, u_max, max(args.reps // 200, 3))
        q_of = {s["k"]: np.asarray(s["q"]) for s in steps}

        def diff(sol):
            return max(float(np.abs(sol[k] - ours[k]).max()) for k in ours)

        def excess(sol):
            return max(objective(H, q_of[k], sol[k]) - objective(H, q_of[k], ours[k])
                       for k in ours)

        r = c["rust_seconds_per_bound_active_step"]
        row = {
            "case": c["name"], "u_max": u_max, "bound_active_steps": len(ours),
            "active_set_solves": c["active_set_solves"], "fallbacks": c["fallbacks"],
            "ours_active_set_us": 1e6 * r["active_set"], "ours_clarabel_us": 1e6 * r["clarabel"],
            "osqp_us": 1e6 * t_osqp, "osqp_not_solved": osqp_bad, "clarabel_py_us": 1e6 * t_cl,
            "ratio_osqp_to_ours": t_osqp / r["active_set"],
            "max_diff_osqp": diff(osqp_sol), "max_diff_clarabel_rust": diff(ipm_rust),
            "max_diff_clarabel_py": diff(cl_sol),
            "objective_excess_osqp": excess(osqp_sol),
            "objective_excess_clarabel_rust": excess(ipm_rust),
            "objective_excess_clarabel_py": excess(cl_sol),
            "seed_error_norm_2": c["error_norm_2"],
        }
        rows.append(row)
    print("| case | bound-active steps | ours: active set | ours: clarabel | osqp (Python) | clarabel (Python) | osqp / ours | max |U − U_ours|: osqp / clarabel Rust / clarabel Py |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} (\\|u\\| ≤ {r['u_max']}) | {r['bound_active_steps']} ({r['active_set_solves']} solves, {r['fallbacks']} fallbacks) "
              f"| {r['ours_active_set_us']:.2f} µs | {r['ours_clarabel_us']:.0f} µs | {r['osqp_us']:.1f} µs "
              f"| {r['clarabel_py_us']:.0f} µs | {r['ratio_osqp_to_ours']:.0f}× "
              f"| {r['max_diff_osqp']:.1e} / {r['max_diff_clarabel_rust']:.1e} / {r['max_diff_clarabel_py']:.1e} |")
    for r in rows:
        print(f"{r['case']}: objective excess over ours: osqp {r['objective_excess_osqp']:.2e}, "
              f"clarabel Rust {r['objective_excess_clarabel_rust']:.2e}, clarabel Py {r['objective_excess_clarabel_py']:.2e}; "
              f"osqp steps not 'solved': {r['osqp_not_solved']}")
    with open(args.json, "w") as f:
        json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
