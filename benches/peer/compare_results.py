"""compare_results.py BEFORE AFTER: every summary.json / sweep.json / run.json / history.csv / *.csv under
BEFORE against AFTER, field by field; keys about wall time are ignored."""
import json, os, sys, csv, math
TIME = ("seconds", "time", "elapsed", "per_iteration", "setup", "total", "other", "wall")
def timey(k): return any(t in k.lower() for t in TIME)
diffs = []
def cmp(a, b, path):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if timey(k): continue
            if k not in a or k not in b:
                diffs.append(f"{path}.{k}: only in {'after' if k in b else 'before'}"); continue
            cmp(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b): diffs.append(f"{path}: length {len(a)} vs {len(b)}"); return
        for i, (x, y) in enumerate(zip(a, b)): cmp(x, y, f"{path}[{i}]")
    elif a != b:
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b): return
        diffs.append(f"{path}: {a!r} vs {b!r}")
def cmp_csv(p, q, path):
    ra = list(csv.reader(open(p))); rb = list(csv.reader(open(q)))
    if not ra or not rb: 
        if ra != rb: diffs.append(f"{path}: empty vs not")
        return
    ha, hb = ra[0], rb[0]
    if ha != hb: diffs.append(f"{path}: header {ha} vs {hb}"); return
    keep = [i for i, h in enumerate(ha) if not timey(h)]
    if len(ra) != len(rb): diffs.append(f"{path}: {len(ra)} vs {len(rb)} rows"); return
    for n, (x, y) in enumerate(zip(ra, rb)):
        for i in keep:
            if i < len(x) and i < len(y) and x[i] != y[i]:
                diffs.append(f"{path}: row {n} {ha[i]}: {x[i]} vs {y[i]}"); break
before, after = sys.argv[1], sys.argv[2]
files = 0
for root, _, names in os.walk(before):
    for n in names:
        p = os.path.join(root, n); rel = os.path.relpath(p, before); q = os.path.join(after, rel)
        if not (n.endswith(".json") or n.endswith(".csv")): continue
        if not os.path.exists(q): diffs.append(f"{rel}: missing after"); continue
        files += 1
        if n.endswith(".json"): cmp(json.load(open(p)), json.load(open(q)), rel)
        else: cmp_csv(p, q, rel)
for root, _, names in os.walk(after):
    for n in names:
        rel = os.path.relpath(os.path.join(root, n), after)
        if (n.endswith(".json") or n.endswith(".csv")) and not os.path.exists(os.path.join(before, rel)):
            diffs.append(f"{rel}: new after")
print(f"{files} files compared, {len(diffs)} differences")
for d in diffs[:60]: print("  " + d)
sys.exit(1 if diffs else 0)
