#!/usr/bin/env python3
"""The scaling table of docs/performance.md in one run: every law of the seed scenario through
the whole `ilc run` process at N = 200 … 10⁵ (time per iteration, wall time and peak memory),
and the Python peer (`../shared/peer/ilc_peer.py`) on the same machine in the same run at the
sizes it can reach, with the ratio per iteration.

    cargo build --release -p ilc-run
    target/peer-venv/bin/python benches/peer/scaling_run.py [--sizes 200,1000,2000,10000,100000]
        [--peer-sizes 200,1000,2000] [--timeout 120] [--out target/scaling]

The scenario is the seed's at a fixed dt = 0.05 (T = N·dt grows with N, as in the criterion
benches and the peer's own scaling run): double integrator, nominal gain 1, actual 0.8, the
circle, collocation u_0 with waypoints at N/4, N/2, 3N/4, 5 learning iterations per law. One
config per (law, N), so each row is one process: `/usr/bin/time` gives its wall time and
maximum resident set size; `seconds.per_iteration` of summary.json is the loop's own clock
(update + trial). The peer runs the same methods (`--method` qp, lqr, mf, mpc, `--lqr-backends
svd`, iterations capped to 5), one process per (method, N), killed after --timeout seconds; its
per-iteration figure is the median of its own per-iteration clock. Writes table.md and
scaling.json into --out and prints the table.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
PEER = os.path.join(ROOT, "..", "shared", "peer", "ilc_peer.py")

LAWS = {
    # name: (TOML of the run, largest N, peer method key)
    "qp": ('kind = "qp"', 10**9, "ilc_qp"),
    "norm_optimal": ('kind = "norm_optimal"\nq = 1.0\nr = 1e-4', 10**9, None),
    "lqr": ('kind = "lqr"\nq = 10.0\nr = 0.1', 2000, "ilc_lqr"),
    "mf": ('kind = "gradient"\nstep = "barzilai_borwein"\nfallback_step = 1e-6', 10**9,
           "ilc_mf_bb1"),
    "pd": ('kind = "filter"\nlearning = "d2"\ngamma = 1.0\nq_filter = "none"', 10**9, None),
    "mpc": ('kind = "mpc"\nhorizon = 20\nq = 10.0\nr = 0.1\nu_max = 2.0\ntrials = 2', 10**9,
            "mpc"),
}

TEMPLATE = """name = "scaling-{law}-n{n}"
[time]
dt = 0.05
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
tolerance = 1e-12
max_iterations = 5
[[run]]
name = "{law}"
{body}
"""


def timed(cmd, timeout):
    """(returncode, wall seconds, max RSS MB) of cmd under /usr/bin/time; on a timeout the
    whole process group is killed (not only /usr/bin/time, whose child would run on and load
    the machine for the measurements after it)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(["/usr/bin/time", "-f", "%M"] + cmd, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, stderr = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        return None, time.perf_counter() - t0, None
    wall = time.perf_counter() - t0
    rss = None
    for line in reversed(stderr.strip().splitlines()):
        if line.strip().isdigit():
            rss = int(line.strip()) / 1024.0
            break
    if p.returncode != 0:
        sys.stderr.write(stderr[-2000:])
    return p.returncode, wall, rss


def ours(law, n, out, timeout):
    body, nmax, _ = LAWS[law]
    if n > nmax:
        return {"law": law, "N": n, "status": f"not run above N = {nmax} (dense O(N³) design)"}
    d = os.path.join(out, "configs")
    os.makedirs(d, exist_ok=True)
    cfg = os.path.join(d, f"{law}-n{n}.toml")
    with open(cfg, "w") as f:
        f.write(TEMPLATE.format(law=law, n=n, body=body, q1=n // 4, q2=n // 2, q3=3 * n // 4))
    res = os.path.join(out, "runs", f"{law}-n{n}")
    exe = os.path.join(ROOT, "target", "release", "ilc")
    rc, wall, rss = timed([exe, "run", cfg, "--out", res, "--no-plots", "--quiet", "--force"],
                          timeout)
    row = {"law": law, "N": n, "wall_s": wall, "max_rss_mb": rss, "returncode": rc}
    try:
        with open(os.path.join(res, "summary.json")) as f:
            run = json.load(f)["runs"][0]
        row.update(status=run["status"], per_iteration_s=run["seconds"]["per_iteration"],
                   setup_s=run["seconds"]["setup"], final_error=run["final_error"])
    except (OSError, KeyError, IndexError, ValueError):
        row["status"] = "timeout" if rc is None else f"exit {rc}"
    return row


PEER_METHODS = {"qp": ["--method", "qp", "--qp-max-iter", "5"],
                "lqr": ["--method", "lqr", "--lqr-backends", "svd", "--lqr-max-iter", "5"],
                "mf": ["--method", "mf", "--mf-variants", "bb1", "--mf-max-iter", "5"],
                "mpc": ["--method", "mpc"]}


def peer(n, out, timeout):
    """One peer process per method (a timeout loses only that method)."""
    row = {"N": n, "methods": {}, "processes": {}}
    for method, args in PEER_METHODS.items():
        js = os.path.join(out, f"peer-{method}-n{n}.json")
        cmd = [sys.executable, PEER, "--n", str(n), "--no-diagnostics", "--quiet", "--json",
               js] + args
        rc, wall, rss = timed(cmd, timeout)
        row["processes"][method] = {"wall_s": wall, "max_rss_mb": rss,
                                    "status": "completed" if rc == 0 else
                                    ("timeout" if rc is None else f"exit {rc}")}
        if rc != 0:
            continue
        with open(js) as f:
            d = json.load(f)
        for key, m in d["methods"].items():
            if key == "mpc":
                # per trial = N steps, to compare with ours per trial
                row["methods"][key] = m.get("per_step_time_s", 0.0) * n
            elif key != "dc":
                row["methods"][key] = m.get("per_iteration_time_median_s")
    return row


def fmt_t(s):
    if s is None:
        return "—"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.2f} ms"
    return f"{s * 1e6:.1f} µs"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="200,1000,2000,10000,100000")
    ap.add_argument("--peer-sizes", default="200,1000,2000")
    ap.add_argument("--laws", default=",".join(LAWS))
    ap.add_argument("--timeout", type=float, default=120)
    ap.add_argument("--out", default=os.path.join(ROOT, "target", "scaling"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    load0 = os.getloadavg()
    sizes = [int(s) for s in a.sizes.split(",")]
    rows = []
    for n in sizes:
        for law in a.laws.split(","):
            r = ours(law, n, a.out, a.timeout)
            print(json.dumps(r), flush=True)
            rows.append(r)
    peers = []
    for n in [int(s) for s in a.peer_sizes.split(",")]:
        r = peer(n, a.out, a.timeout)
        print(json.dumps(r), flush=True)
        peers.append(r)
    load1 = os.getloadavg()
    peer_at = {p["N"]: p for p in peers}
    lines = [f"Measured {started}, load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end.",
             "",
             "| law | N | per iteration (MPC: per trial) | wall, whole process | max RSS | peer per iteration | ratio |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        p = peer_at.get(r["N"])
        key = LAWS[r["law"]][2]
        pt = None
        note = ""
        if p is not None and key is not None:
            pt = p["methods"].get(key)
            if pt is None:
                method = {"ilc_qp": "qp", "ilc_lqr": "lqr", "ilc_mf_bb1": "mf"}.get(key, key)
                status = p["processes"].get(method, {}).get("status", "not run")
                note = f"{status} (> {a.timeout:.0f} s whole process)" if status == "timeout" else status
        elif key is None:
            note = "no peer"
        else:
            note = "beyond the peer's reach (dense G)"
        ours_t = r.get("per_iteration_s")
        ratio = f"{pt / ours_t:.0f}×" if pt and ours_t else "—"
        rss = f"{r['max_rss_mb']:.0f} MB" if r.get("max_rss_mb") else "—"
        wall = f"{r['wall_s']:.2f} s" if "per_iteration_s" in r else r.get("status", "—")
        lines.append(f"| {r['law']} | {r['N']} | {fmt_t(ours_t)} | {wall} | {rss} | "
                     f"{fmt_t(pt) if pt else note} | {ratio} |")
    lines.append("")
    lines.append("| peer process (method, N) | wall | max RSS | status |")
    lines.append("|---|---|---|---|")
    for p in peers:
        for method, pr in p["processes"].items():
            rss = f"{pr['max_rss_mb']:.0f} MB" if pr.get("max_rss_mb") else "—"
            lines.append(f"| {method}, {p['N']} | {pr['wall_s']:.1f} s | {rss} | {pr['status']} |")
    table = "\n".join(lines)
    print(table)
    with open(os.path.join(a.out, "table.md"), "w") as f:
        f.write(table + "\n")
    with open(os.path.join(a.out, "scaling.json"), "w") as f:
        json.dump({"started": started, "load": [load0, load1], "ours": rows, "peer": peers}, f,
                  indent=1)


if __name__ == "__main__":
    main()
