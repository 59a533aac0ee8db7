#!/usr/bin/env bash
# learn_step_cli.sh BIN RUN DIR: `BIN learn init configs/seed.toml --run RUN --out DIR`, then the
# machine played by crates/ilc-py/examples/play_machine.py (needs the Python package: set
# PYTHON to an interpreter that imports ilc) and every `BIN learn step DIR` timed, whole process.
# The medians at trials 1-5 and 96-100 are printed (docs/learn.md).
bin=$1; run=$2; dir=$3
rm -rf "$dir"; "$bin" learn init configs/seed.toml --run "$run" --out "$dir" > /dev/null
k=0; times=()
while python3 -c "import json,sys; sys.exit(0 if json.load(open('$dir/summary.json'))['next'] else 1)"; do
  "${PYTHON:-python3}" crates/ilc-py/examples/play_machine.py "$dir" > /dev/null
  s=$(date +%s%N); "$bin" learn step "$dir" --no-plots > /dev/null; e=$(date +%s%N)
  times+=($(( (e - s) / 1000 ))); k=$((k+1))
done
python3 - "$bin" "$run" "${times[@]}" <<'PY'
import sys, statistics as st
b, r, t = sys.argv[1], sys.argv[2], [int(x)/1000 for x in sys.argv[3:]]
print(f"{b} {r}: {len(t)} steps; step at trials 1-5: {st.median(t[0:5]):.1f} ms, at 96-100: {st.median(t[95:100]):.1f} ms (medians, whole process)")
PY
