#!/usr/bin/env bash
# run_configs.sh BIN OUTDIR: runs every config of configs/ with the `ilc` binary BIN (`sweep` for
# mismatch-sweep, `run` for the others) into OUTDIR/<name>, printing each one's exit code and
# seconds. With compare_results.py, the check that a change leaves every result as it was:
#   benches/peer/run_configs.sh OLD_ILC target/before; benches/peer/run_configs.sh target/release/ilc target/after
#   python3 benches/peer/compare_results.py target/before target/after
set -u
bin=$(realpath "$1"); out=$(realpath -m "$2"); mkdir -p "$out"
cd "$(dirname "$0")/../.."
for c in configs/*.toml; do
  n=$(basename "$c" .toml)
  if [[ $n == mismatch-sweep ]]; then sub=sweep; else sub=run; fi
  s=$(date +%s.%N)
  if [[ $sub == sweep ]]; then rm -rf "$out/$n"; "$bin" sweep "$c" --out "$out/$n" > "$out/$n.log" 2>&1; else "$bin" run "$c" --out "$out/$n" --force --no-plots --quiet > "$out/$n.log" 2>&1; fi
  echo "$n rc=$? $(echo "$(date +%s.%N) - $s" | bc) s"
done
